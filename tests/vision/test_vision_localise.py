"""Connector centre from edges/contours and yaw from HSV markers (seed 003 Eq. 3-4)."""

from __future__ import annotations

import numpy as np
import pytest

from assemblykit.errors import ConfigError, DataError
from assemblykit.vision import (
    HSVRange,
    estimate_yaw,
    hsv_mask,
    locate_connector,
    marker_centroids,
    order_markers,
    yaw_from_markers,
)

YELLOW = ((15, 120, 120), (40, 255, 255))


def _angle_diff(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


def test_yaw_error_below_one_degree_over_random_angles(synth):
    rng = np.random.default_rng(2024)
    errors = []
    for k in range(16):
        yaw = rng.uniform(-180, 180)
        centre = (160 + rng.uniform(-15, 15), 120 + rng.uniform(-15, 15))
        img = synth.render_connector(centre, yaw, noise=5.0, blur=1.0, seed=k)
        got = estimate_yaw(img, YELLOW)
        assert -180 <= got < 180
        errors.append(_angle_diff(got, yaw))
    assert np.abs(errors).max() < 1.0, errors


def test_half_turn_is_told_apart_by_the_apex_side(synth):
    # the base line is the same at yaw and yaw + 180; only T3's side differs (Eq. 4's phi)
    for yaw in (0.0, 37.0, 90.0, -120.0):
        a = estimate_yaw(synth.render_connector((160, 120), yaw), YELLOW)
        b = estimate_yaw(synth.render_connector((160, 120), yaw + 180.0), YELLOW)
        assert abs(_angle_diff(a, yaw)) < 0.5
        assert abs(_angle_diff(b, yaw + 180.0)) < 0.5


def test_yaw_from_markers_convention():
    base = ([-30.0, 15.0], [30.0, 15.0])
    assert yaw_from_markers(*base, [0.0, -30.0]) == 0.0  # apex above the base: yaw 0
    assert yaw_from_markers(*base, [0.0, 45.0]) == -180.0  # apex below: a half turn
    assert yaw_from_markers(base[1], base[0], [0.0, -30.0]) == 0.0  # base order is irrelevant
    assert yaw_from_markers([0, 0], [0, 10]) == 90.0  # labelled pair: direction T1 -> T2
    assert yaw_from_markers([0, 0], [10, 0], [5, -5]) == 0.0
    assert yaw_from_markers([0, 0], [10, 0.0001], [5, 5]) == pytest.approx(-180 + 0.00057, abs=1e-4)
    with pytest.raises(DataError, match="on the line"):
        yaw_from_markers([0, 0], [10, 0], [20, 0])
    pts = np.array([[0.0, -30.0], [-30.0, 15.0], [30.0, 15.0]])
    np.testing.assert_array_equal(order_markers(pts)[2], [0.0, -30.0])


def test_one_colour_per_marker_labels_them(synth):
    cols = ((230, 40, 40), (40, 60, 230), (230, 200, 30))  # red, blue, yellow
    # labelled T1 (red) -> T2 (blue) base; an equilateral pattern would be ambiguous unlabelled
    markers = ((-30.0, 17.3), (30.0, 17.3), (0.0, -34.6))
    ranges = [((170, 120, 120), (8, 255, 255)), ((105, 120, 120), (130, 255, 255)), YELLOW]
    for yaw in (-150.0, 10.0, 95.0):
        img = synth.render_connector((160, 120), yaw, markers=markers, marker_rgb=cols, blur=0.8)
        assert abs(_angle_diff(estimate_yaw(img, ranges), yaw)) < 0.5
        assert abs(_angle_diff(estimate_yaw(img, ranges[:2], n_markers=2), yaw)) < 0.5


def test_marker_centroids_are_subpixel_and_red_hue_wraps(synth):
    img = synth.render_connector((151.3, 118.6), 23.0, marker_rgb=((230, 40, 40),) * 3)
    truth = synth.marker_positions((151.3, 118.6), 23.0)
    got = marker_centroids(img, ((172, 120, 120), (6, 255, 255)), 3)
    d = np.hypot(*(got[:, None] - truth[None]).transpose(2, 0, 1)).min(axis=1)
    assert d.max() < 0.1
    assert hsv_mask(img, YELLOW).max() == 0


def test_locate_connector_picks_the_largest_circular_blob(synth):
    import cv2

    img = synth.render_connector((180.4, 130.7), 0.0, noise=4.0, blur=1.0)
    cv2.rectangle(img, (5, 5), (110, 100), (200, 200, 200), -1)  # bigger, but a square
    cv2.circle(img, (290, 30), 18, (20, 20, 20), -1, lineType=cv2.LINE_AA)  # round, smaller
    blob = locate_connector(img, min_radius_px=10)
    np.testing.assert_allclose(blob.centre, (180.4, 130.7), atol=0.2)
    assert abs(blob.radius - 60.0) < 1.5


def test_errors_on_bad_input(synth):
    img = synth.render_connector((160, 120), 0.0)
    with pytest.raises(DataError, match="expected 3 marker regions"):
        estimate_yaw(img, ((100, 120, 120), (110, 255, 255)))
    with pytest.raises(DataError, match="no circular blob"):
        locate_connector(np.full((60, 60, 3), 90, np.uint8))
    with pytest.raises(DataError, match=r"\(H, W, 3\) RGB"):
        estimate_yaw(img[:, :, 0], YELLOW)
    with pytest.raises(ConfigError, match="hue bounds"):
        HSVRange((190, 0, 0), (20, 255, 255))
    with pytest.raises(ConfigError, match="lower <= upper"):
        HSVRange((10, 200, 0), (20, 100, 255))
    with pytest.raises(ConfigError, match="1 range or 3"):
        estimate_yaw(img, [YELLOW, YELLOW])
    with pytest.raises(ConfigError, match="two colours"):
        estimate_yaw(img, YELLOW, n_markers=2)
