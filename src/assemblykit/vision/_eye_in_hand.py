"""Eye-in-hand camera: px -> mm scale and camera-to-TCP offset (seed 001 §3.1, §4.4).

Seed 001 images the work plane from a camera on the flange, converts a detected object's
pixel offset to mm with a fixed scale (2448 x 2048 px over a 306 x 256 mm field of view:
0.125 mm/px) and adds the offset of the camera origin from the TCP, giving the move that
brings the TCP over the object. That holds for a camera looking perpendicular onto a plane at
a fixed working distance, with lens distortion corrected first; a tilted view needs the
homography (:func:`~assemblykit.vision.calibrate_board`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assemblykit.errors import ConfigError
from assemblykit.vision._checks import check_points, check_positive


def _pair(value, name: str) -> tuple[float, float]:
    if np.isscalar(value):
        value = (value, value)
    try:
        a, b = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{name}: expected a number or a pair of numbers, got {value!r}"
        ) from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(f"{name}: expected finite numbers, got {value!r}")
    return a, b


@dataclass(frozen=True)
class EyeInHand:
    """Maps image points of an eye-in-hand camera to TCP-frame offsets in mm.

    ``offset_tcp = camera_offset_mm + R(rotation_deg) @ diag(sx, ±sy) @ (p - principal_point_px)``

    Parameters
    ----------
    mm_per_px : float or (float, float)
        Scale on the work plane, mm per px along ``u`` and ``v`` (seed 001: 0.125).
    principal_point_px : (float, float)
        Pixel ``(u, v)`` of the camera origin (optical axis), usually the image centre
        ``((W - 1) / 2, (H - 1) / 2)``.
    camera_offset_mm : (float, float), default=(0.0, 0.0)
        Where the camera origin lies relative to the TCP, in the TCP frame ``(x, y)``, mm.
    rotation_deg : float, default=0.0
        Angle from the TCP x axis to the image ``u`` axis, about the TCP z axis, degrees.
    flip_v : bool, default=False
        The image ``v`` axis points along ``-y`` of the rotated TCP frame (a mirrored mount:
        ``v`` runs downwards in the image, and which way that is in the TCP frame depends on
        how the camera is mounted).
    """

    mm_per_px: float | tuple[float, float]
    principal_point_px: tuple[float, float]
    camera_offset_mm: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0
    flip_v: bool = False

    def __post_init__(self):
        sx, sy = _pair(self.mm_per_px, "mm_per_px")
        check_positive(sx, "mm_per_px")
        check_positive(sy, "mm_per_px")
        object.__setattr__(self, "mm_per_px", (sx, sy))
        object.__setattr__(
            self, "principal_point_px", _pair(self.principal_point_px, "principal_point_px")
        )
        object.__setattr__(
            self, "camera_offset_mm", _pair(self.camera_offset_mm, "camera_offset_mm")
        )
        rot = float(self.rotation_deg)
        if not math.isfinite(rot):
            raise ConfigError(f"rotation_deg: expected a finite angle, got {self.rotation_deg!r}")
        object.__setattr__(self, "rotation_deg", rot)
        object.__setattr__(self, "flip_v", bool(self.flip_v))

    @classmethod
    def from_field_of_view(
        cls,
        *,
        width_px: int,
        height_px: int,
        fov_width_mm: float,
        fov_height_mm: float,
        camera_offset_mm: tuple[float, float] = (0.0, 0.0),
        rotation_deg: float = 0.0,
        flip_v: bool = False,
    ) -> EyeInHand:
        """Scale from the field of view on the work plane (seed 001: 2448 px over 306 mm)."""
        w = check_positive(width_px, "width_px")
        h = check_positive(height_px, "height_px")
        sx = check_positive(fov_width_mm, "fov_width_mm") / w
        sy = check_positive(fov_height_mm, "fov_height_mm") / h
        return cls(
            mm_per_px=(sx, sy),
            principal_point_px=((w - 1) / 2.0, (h - 1) / 2.0),
            camera_offset_mm=camera_offset_mm,
            rotation_deg=rotation_deg,
            flip_v=flip_v,
        )

    def to_dict(self) -> dict:
        """Plain values for a TOML/JSON config."""
        return {
            "mm_per_px": list(self.mm_per_px),
            "principal_point_px": list(self.principal_point_px),
            "camera_offset_mm": list(self.camera_offset_mm),
            "rotation_deg": self.rotation_deg,
            "flip_v": self.flip_v,
        }

    @classmethod
    def from_dict(cls, data: dict) -> EyeInHand:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"EyeInHand: unknown field(s) {sorted(unknown)}")
        return cls(**data)

    @property
    def linear_map(self) -> np.ndarray:
        """The 2x2 matrix ``R @ diag(sx, ±sy)`` from px offsets to TCP mm."""
        a = math.radians(self.rotation_deg)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        sx, sy = self.mm_per_px
        return rot @ np.diag([sx, -sy if self.flip_v else sy])

    def image_to_tcp(self, points) -> np.ndarray:
        """Image points px ``(n, 2)`` -> offsets of those points from the TCP, mm, ``(n, 2)``."""
        pts = check_points(points, "points")
        d = pts - np.asarray(self.principal_point_px)
        return d @ self.linear_map.T + np.asarray(self.camera_offset_mm)

    def tcp_to_image(self, offsets_mm) -> np.ndarray:
        """Inverse of :meth:`image_to_tcp`: TCP-frame offsets mm ``(n, 2)`` -> image px."""
        d = check_points(offsets_mm, "offsets_mm") - np.asarray(self.camera_offset_mm)
        return d @ np.linalg.inv(self.linear_map).T + np.asarray(self.principal_point_px)
