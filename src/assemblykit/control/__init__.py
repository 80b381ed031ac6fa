"""Closed loops: the Robot protocol, predictors, strategies, the safety layer and trials.

Importing this package registers the strategies in :data:`assemblykit.registry.STRATEGIES`.
"""

from assemblykit.control import (
    _btb_robot,  # noqa: F401  (registers the BtB strategies)
    caec,  # noqa: F401  (registers the CAEC strategies)
    mpcc,  # noqa: F401  (registers the MPCC strategies)
    strategies,  # noqa: F401  (registers the strategies)
)
from assemblykit.control.predictor import (
    INPUT_GROUPS,
    INPUT_SETS,
    Prediction,
    Predictor,
    input_channels,
)
from assemblykit.control.robot import Robot
from assemblykit.control.safety import SafeRobot, SafetyEvent, SafetyLimits
from assemblykit.control.strategies import (
    Action,
    ForceSearch,
    SearchAndHop,
    SearchAndInsert,
    SpiralSearch,
    StraightDescent,
)

__all__ = [
    "INPUT_GROUPS",
    "INPUT_SETS",
    "Action",
    "ForceSearch",
    "Prediction",
    "Predictor",
    "Robot",
    "SafeRobot",
    "SafetyEvent",
    "SafetyLimits",
    "SearchAndHop",
    "SearchAndInsert",
    "SpiralSearch",
    "StraightDescent",
    "input_channels",
]
