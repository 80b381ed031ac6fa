"""Digital twin: MuJoCo scenes built with MjSpec, sensor models and data-collection runs.

Importing this package registers its scenes in :data:`assemblykit.registry.SCENES`.
"""

from assemblykit.sim import (
    btb,  # noqa: F401  (registers the "btb" scene)
    caec,  # noqa: F401  (registers the "caec" scene)
    mpcc,  # noqa: F401  (registers the "mpcc" scene)
    peg,  # noqa: F401  (registers the "peg" scene)
)
