"""Synthetic images for the vision tests, rendered analytically with supersampling.

Each pixel's value is the area fraction of the pixel covered by the shapes (estimated on an
``ss x ss`` sub-grid), so edges are anti-aliased like a real camera's and the true centres are
known exactly. Pixel convention as in :mod:`assemblykit.vision`: integer ``(u, v)`` are pixel
centres.
"""

from __future__ import annotations

import types

import numpy as np
import pytest


def _subpixel_grid(shape: tuple[int, int], ss: int) -> tuple[np.ndarray, np.ndarray]:
    h, w = shape
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(w)[:, None] + off[None, :]).ravel()
    v = (np.arange(h)[:, None] + off[None, :]).ravel()
    return np.meshgrid(u, v)  # each (h*ss, w*ss)


def _downsample(cover: np.ndarray, ss: int) -> np.ndarray:
    h, w = cover.shape[0] // ss, cover.shape[1] // ss
    return cover.reshape(h, ss, w, ss).mean(axis=(1, 3))


def apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    x, y = pts[:, 0], pts[:, 1]
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return np.stack(
        [(h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w, (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w],
        axis=1,
    )


def finish(gray_or_rgb: np.ndarray, rng, noise: float, blur: float) -> np.ndarray:
    import cv2

    img = gray_or_rgb.astype(np.float64)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_board(
    h_world_to_image: np.ndarray,
    centres_mm: np.ndarray,
    radius_mm: float,
    shape: tuple[int, int] = (480, 640),
    *,
    ss: int = 4,
    board_level: float = 220.0,
    circle_level: float = 40.0,
    noise: float = 0.0,
    blur: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """RGB image of dark circles (world mm) seen through ``h_world_to_image``."""
    hinv = np.linalg.inv(h_world_to_image)
    cover = np.zeros(shape)
    ring = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    for c in centres_mm:
        # supersample only the projected circle's bounding box (plus a margin)
        rim = apply_h(h_world_to_image, c + radius_mm * np.c_[np.cos(ring), np.sin(ring)])
        u0, v0 = np.maximum(np.floor(rim.min(axis=0)).astype(int) - 2, 0)
        u1 = min(int(np.ceil(rim[:, 0].max())) + 3, shape[1])
        v1 = min(int(np.ceil(rim[:, 1].max())) + 3, shape[0])
        uu, vv = _subpixel_grid((v1 - v0, u1 - u0), ss)
        world = apply_h(hinv, np.c_[uu.ravel() + u0, vv.ravel() + v0])
        inside = np.hypot(world[:, 0] - c[0], world[:, 1] - c[1]) <= radius_mm
        cover[v0:v1, u0:u1] += _downsample(inside.reshape(uu.shape).astype(np.float64), ss)
    gray = board_level + (circle_level - board_level) * np.clip(cover, 0.0, 1.0)
    rgb = np.repeat(gray[:, :, None], 3, axis=2)
    return finish(rgb, np.random.default_rng(seed), noise, blur)


def render_connector(
    centre: tuple[float, float],
    yaw_deg: float,
    shape: tuple[int, int] = (240, 320),
    *,
    body_radius: float = 60.0,
    marker_radius: float = 6.0,
    markers: tuple = ((-30.0, 15.0), (30.0, 15.0), (0.0, -30.0)),
    marker_rgb=((230, 200, 30), (230, 200, 30), (230, 200, 30)),
    ss: int = 3,
    noise: float = 0.0,
    blur: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """RGB image of a grey connector face with coloured markers, rotated by ``yaw_deg``.

    Marker offsets are in the connector frame at yaw 0 (px; T1, T2 = base, T3 = apex above the
    base, i.e. at smaller ``v``); the pattern is rotated by ``yaw_deg`` from +u towards +v.
    """
    uu, vv = _subpixel_grid(shape, ss)
    bg = np.array([40.0, 90.0, 40.0])
    body = np.array([150.0, 150.0, 160.0])
    img = np.empty((*uu.shape, 3))
    img[:] = bg
    disk = np.hypot(uu - centre[0], vv - centre[1]) <= body_radius
    img[disk] = body
    a = np.deg2rad(yaw_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for off, col in zip(markers, marker_rgb, strict=True):
        mc = np.asarray(centre) + rot @ np.asarray(off)
        img[np.hypot(uu - mc[0], vv - mc[1]) <= marker_radius] = col
    out = np.stack([_downsample(img[:, :, k], ss) for k in range(3)], axis=2)
    return finish(out, np.random.default_rng(seed), noise, blur)


def marker_positions(centre, yaw_deg, markers=((-30.0, 15.0), (30.0, 15.0), (0.0, -30.0))):
    a = np.deg2rad(yaw_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.array([np.asarray(centre) + rot @ np.asarray(m) for m in markers])


# World -> image homography of a mildly tilted board: ~5 px/mm, small perspective.
H_BOARD = np.array(
    [
        [5.0, 0.35, 170.0],
        [-0.25, 4.9, 90.0],
        [2.0e-4, 1.5e-4, 1.0],
    ]
)


@pytest.fixture(scope="session")
def synth() -> types.SimpleNamespace:
    """The renderers, shared by the vision test files."""
    return types.SimpleNamespace(
        render_board=render_board,
        render_connector=render_connector,
        marker_positions=marker_positions,
        apply_h=apply_h,
        finish=finish,
        H_BOARD=H_BOARD,
    )
