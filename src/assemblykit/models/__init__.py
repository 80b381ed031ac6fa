"""Models: estimators (scikit-learn API) and networks, found by name in ``MODELS``.

Importing this package registers every model; each module that registers is imported below,
one line per module (new model modules append their import here).
"""

from assemblykit.models import _knn_dtw  # noqa: F401  (registers "knn-dtw")
from assemblykit.models._knn_dtw import KNeighborsDTWClassifier

__all__ = ["KNeighborsDTWClassifier"]

# networks (torch, through skorch) and non-network baselines; each module registers its names
from assemblykit.models import _baselines, _conv1d, _image_cnn, _inception, _lstm_fcn, _recurrent  # noqa: F401, E501, I001
from assemblykit.models._baselines import MiniRocketSeriesClassifier, RandomForestSeriesClassifier
from assemblykit.models._conv1d import CNN1dClassifier, TCNClassifier
from assemblykit.models._image_cnn import ImageCNNClassifier
from assemblykit.models._inception import InceptionTimeClassifier
from assemblykit.models._lstm_fcn import LSTMFCNClassifier
from assemblykit.models._persist import load_model, save_model
from assemblykit.models._recurrent import RecurrentClassifier
from assemblykit.models._torch_base import SeriesNetClassifier, SquaredHinge, squared_hinge

__all__ += [
    "CNN1dClassifier",
    "ImageCNNClassifier",
    "InceptionTimeClassifier",
    "LSTMFCNClassifier",
    "MiniRocketSeriesClassifier",
    "RandomForestSeriesClassifier",
    "RecurrentClassifier",
    "SeriesNetClassifier",
    "SquaredHinge",
    "TCNClassifier",
    "load_model",
    "save_model",
    "squared_hinge",
]
from assemblykit.models._dnn import DNNClassifier, DNNRegressor, load_regressor, save_regressor  # noqa: E402, F401  (registers "dnn-regression", "dnn-classifier")
from assemblykit.models._hvdssn import HVDSSNRegressor  # noqa: E402, F401  (registers "hvdssn", "hv-*", "dssn-*")
from assemblykit.models._siamese import DSNNRegressor  # noqa: E402, F401  (registers "vgg16-fc", "dsnn-*")
