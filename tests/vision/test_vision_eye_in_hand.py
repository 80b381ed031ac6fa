"""px -> mm scale and camera-to-TCP offset (seed 001 §3.1, §4.4)."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision import EyeInHand


def test_seed_001_field_of_view_gives_0125_mm_per_px():
    eih = EyeInHand.from_field_of_view(
        width_px=2448, height_px=2048, fov_width_mm=306, fov_height_mm=256
    )
    assert eih.mm_per_px == (0.125, 0.125)
    assert eih.principal_point_px == (1223.5, 1023.5)
    # the image centre is the camera origin; 100 px right is 12.5 mm along TCP x
    np.testing.assert_allclose(
        eih.image_to_tcp([[1223.5, 1023.5], [1323.5, 1023.5]]), [[0, 0], [12.5, 0]]
    )


def test_offset_rotation_and_mirror_compose_and_invert():
    eih = EyeInHand(
        mm_per_px=(0.1, 0.2),
        principal_point_px=(320, 240),
        camera_offset_mm=(50.0, -20.0),
        rotation_deg=90.0,
    )
    # +u (10 px = 1 mm) turns into TCP +y; +v (10 px = 2 mm) into TCP -x; plus the offset
    np.testing.assert_allclose(eih.image_to_tcp([330, 240]), [[50.0, -19.0]], atol=1e-12)
    np.testing.assert_allclose(eih.image_to_tcp([320, 250]), [[48.0, -20.0]], atol=1e-12)
    mirrored = EyeInHand(mm_per_px=0.1, principal_point_px=(320, 240), flip_v=True)
    np.testing.assert_allclose(mirrored.image_to_tcp([320, 250]), [[0.0, -1.0]], atol=1e-12)
    pts = np.random.default_rng(0).uniform(0, 640, (20, 2))
    for e in (eih, mirrored):
        np.testing.assert_allclose(e.tcp_to_image(e.image_to_tcp(pts)), pts, atol=1e-9)
        assert EyeInHand.from_dict(e.to_dict()) == e


def test_bad_configuration_is_rejected():
    with pytest.raises(ConfigError, match="mm_per_px"):
        EyeInHand(mm_per_px=0.0, principal_point_px=(0, 0))
    with pytest.raises(ConfigError, match="principal_point_px"):
        EyeInHand(mm_per_px=0.1, principal_point_px="centre")
    with pytest.raises(ConfigError, match="rotation_deg"):
        EyeInHand(mm_per_px=0.1, principal_point_px=(0, 0), rotation_deg=float("inf"))
    with pytest.raises(ConfigError, match="fov_width_mm"):
        EyeInHand.from_field_of_view(width_px=100, height_px=100, fov_width_mm=-1, fov_height_mm=1)
    with pytest.raises(ConfigError, match="unknown"):
        EyeInHand.from_dict({"mm_per_px": 0.1, "principal_point_px": (0, 0), "scale": 2})
    with pytest.raises(DataError, match=r"\(n, 2\)"):
        EyeInHand(mm_per_px=0.1, principal_point_px=(0, 0)).image_to_tcp(np.zeros((3, 3)))
