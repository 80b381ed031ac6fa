"""Teaching-based arm of seed 004: URDF arm, kinematics, demonstrations, protocol, replay.

Modules: :mod:`~assemblykit.teach.arm` (URDF, MuJoCo twin), :mod:`~assemblykit.teach.kinematics`
(FK, DLS IK), :mod:`~assemblykit.teach.demonstrations` (teaching mode in the twin, CSV files),
:mod:`~assemblykit.teach.preprocess`, :mod:`~assemblykit.teach.augment`,
:mod:`~assemblykit.teach.protocol` (``teach bench``), :mod:`~assemblykit.teach.replay`,
:mod:`~assemblykit.teach.motor` (AK units, homing, teaching mode), :mod:`~assemblykit.teach.lerobot`
(LeRobot v3 export). Submodules are imported on use; nothing registers at import time.
"""
