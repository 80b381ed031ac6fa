"""The teaching arm of seed 004: its URDF, parsed with ``xml.etree``, and its MuJoCo twin.

The URDF (``assets/teach_arm.urdf``, shipped as package data) is the one description of
the arm: forward kinematics (:mod:`assemblykit.teach.kinematics`) walks its joint chain
from ``base_link`` to ``tcp`` as tf2 does on the real robot (seed 004 §2.3.4), and the
MuJoCo scene is compiled from the same file, so the two can be checked against each other.

Choices the paper leaves open (its Tables 1-2 are not in the text) are documented in the
URDF's header comment: link lengths, joint limits, link masses.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from assemblykit.errors import FormatError

#: Joint axis sequence of seed 004 §2.2.1.
AXIS_SEQUENCE = "ZXZXZX"
BASE_LINK = "base_link"
TCP_LINK = "tcp"


def urdf_path() -> Path:
    """Path of the shipped URDF."""
    return Path(str(resources.files("assemblykit.teach") / "assets" / "teach_arm.urdf"))


def urdf_text(path: str | Path | None = None) -> str:
    """The URDF as text (the shipped one when ``path`` is None)."""
    p = Path(path) if path is not None else urdf_path()
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(f"{p}: no such URDF file") from None


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of the chain: origin transform, axis (in the child frame) and limits."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float
    velocity: float
    damping: float

    @property
    def origin(self) -> np.ndarray:
        """The 4x4 homogeneous transform parent -> joint frame."""
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(np.asarray(self.rpy))
        T[:3, 3] = self.xyz
        return T


@dataclass(frozen=True)
class ArmModel:
    """The serial chain ``base_link -> ... -> tcp`` read from a URDF.

    Attributes
    ----------
    name : str
    chain : tuple of UrdfJoint
        Every joint from ``base_link`` to ``tcp`` in order (revolute and fixed).
    """

    name: str
    chain: tuple[UrdfJoint, ...]

    @property
    def joints(self) -> tuple[UrdfJoint, ...]:
        """The movable (revolute) joints, base to tip."""
        return tuple(j for j in self.chain if j.type in ("revolute", "continuous"))

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF/tf2 fixed-axis roll-pitch-yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)``; (..., 3) -> (..., 3, 3)."""
    rpy = np.asarray(rpy, dtype=float)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_matrix` (tf2's ``getRPY``); (..., 3, 3) -> (..., 3), pitch in
    [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def _floats(text: str | None, n: int, default: float, where: str) -> tuple[float, ...]:
    if text is None:
        return (default,) * n
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise FormatError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise FormatError(f"{where}: expected {n} numbers, got {text!r}")
    return vals


def load_arm(path: str | Path | None = None, *, tip: str = TCP_LINK) -> ArmModel:
    """Parse a URDF into the serial chain from ``base_link`` to ``tip``.

    Parameters
    ----------
    path : path-like, optional
        URDF file; default the shipped ``teach_arm.urdf``.
    tip : str, default="tcp"

    Raises
    ------
    FormatError
        The file is not a URDF, or has no chain ``base_link -> tip``.
    """
    where = str(path or urdf_path())
    try:
        root = ET.fromstring(urdf_text(path))
    except ET.ParseError as exc:
        raise FormatError(f"{where}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise FormatError(f"{where}: root element is <{root.tag}>, expected <robot>")
    by_child: dict[str, UrdfJoint] = {}
    for el in root.findall("joint"):
        name = el.get("name", "?")
        jw = f"{where}: joint {name!r}"
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            raise FormatError(f"{jw}: needs <parent link=...> and <child link=...>")
        origin = el.find("origin")
        axis = el.find("axis")
        limit = el.find("limit")
        dyn = el.find("dynamics")
        jtype = el.get("type", "")
        if jtype not in ("revolute", "continuous", "fixed"):
            raise FormatError(f"{jw}: type {jtype!r}; this chain takes revolute or fixed joints")
        lo, hi = -np.inf, np.inf
        effort = velocity = np.inf
        if limit is not None and jtype == "revolute":
            lo, hi = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
            effort = float(limit.get("effort", "inf"))
            velocity = float(limit.get("velocity", "inf"))
        by_child[child.get("link", "")] = UrdfJoint(
            name=name,
            type=jtype,
            parent=parent.get("link", ""),
            child=child.get("link", ""),
            xyz=_floats(origin.get("xyz") if origin is not None else None, 3, 0.0, jw + " xyz"),
            rpy=_floats(origin.get("rpy") if origin is not None else None, 3, 0.0, jw + " rpy"),
            axis=_floats(axis.get("xyz") if axis is not None else "1 0 0", 3, 0.0, jw + " axis"),
            lower=lo,
            upper=hi,
            effort=effort,
            velocity=velocity,
            damping=float(dyn.get("damping", "0")) if dyn is not None else 0.0,
        )
    chain: list[UrdfJoint] = []
    link = tip
    while link != BASE_LINK:
        if link not in by_child or len(chain) > len(by_child):
            raise FormatError(f"{where}: no joint chain from {BASE_LINK!r} to {tip!r}")
        joint = by_child[link]
        chain.append(joint)
        link = joint.parent
    return ArmModel(name=root.get("name", "arm"), chain=tuple(reversed(chain)))
