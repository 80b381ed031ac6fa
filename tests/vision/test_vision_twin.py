"""The vision toolkit on the twin's own renders: board calibration [mm] and marker yaw [deg].

The eye-in-hand ``cam_top`` is moved over the calibration board (9 circles, 30 mm pitch)
and then over the spare female lying on the material panel at a random yaw; the board's
homography maps image points to the panel plane. Renders happen in a spawned process
(offscreen EGL, see :func:`assemblykit.sim.mpcc.ensure_offscreen_gl`).
"""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from assemblykit.sim.mpcc import ensure_offscreen_gl

CAM_OFFSET_M = np.array([0.0, 0.07, 0.0])  # cam_top beside the TCP (sim/mpcc.py views)
HEIGHT_M = 0.04  # TCP above the panel: the board fills the view
SIZE = 480


def _measure(episodes):
    from assemblykit import vision as V
    from assemblykit.sim.mpcc import MpccConfig, MpccScene

    yellow = V.HSVRange((20, 120, 120), (35, 255, 255))
    red = V.HSVRange((170, 120, 100), (8, 255, 255))
    out = []
    for ep in episodes:
        with MpccScene(MpccConfig.quick(), episode=ep) as sc:
            c = sc.board_circle_centres()
            sc.teleport_tcp(c[4] - CAM_OFFSET_M + [0, 0, HEIGHT_M])
            rgb, _ = sc.render("cam_top", height=SIZE, width=SIZE, segmentation=False)
            # image rows run along -x, columns along -y (cam_top: up = +x, right = -y)
            xs = sorted(set(np.round(c[:, 0], 6)), reverse=True)
            ys = sorted(set(np.round(c[:, 1], 6)), reverse=True)
            world = np.array([[x * 1e3, y * 1e3] for x in xs for y in ys])
            cal = V.calibrate_board(rgb, world, grid_shape=(3, 3), plane_z_mm=c[0, 2] * 1e3)
            pts = cal.image_points
            loo = []  # each circle predicted by the homography of the other eight
            for i in range(9):
                keep = np.arange(9) != i
                h = V.fit_homography(pts[keep], world[keep])
                loo.append(float(np.linalg.norm(V.apply_homography(h, pts[i : i + 1]) - world[i])))
            # the camera over the spare female's expected place; markers in a centred ROI
            x, y, yaw = sc.spare_female_pose()
            sc.teleport_tcp(np.array([x, y, c[0, 2] + HEIGHT_M]) - CAM_OFFSET_M)
            img, _ = sc.render("cam_top", height=SIZE, width=SIZE, segmentation=False)
            centre, size = np.array([SIZE / 2, SIZE / 2]), 160
            roi = V.crop_roi(img, centre, size)
            off = centre - size / 2
            t_red = V.marker_centroids(roi, red, 1)[0] + off
            t_yel = V.marker_centroids(roi, yellow, 1)[0] + off
            # red -> yellow is the female's +x axis (YAW_MARKERS); the homography maps it
            # to the panel plane (a translation and a height change keep its direction)
            w = V.apply_homography(cal.homography, np.array([t_red, t_yel]))
            est = np.degrees(np.arctan2(*(w[1] - w[0])[::-1]))
            out.append(
                {
                    "mean_mm": cal.error.mean,
                    "max_mm": cal.error.max,
                    "loo_max_mm": max(loo),
                    "yaw_error_deg": float((est - np.degrees(yaw) + 180.0) % 360.0 - 180.0),
                }
            )
    return out


def test_board_homography_and_marker_yaw_on_the_twin():
    ensure_offscreen_gl()
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:
        res = ex.submit(_measure, [0, 1, 2]).result()
    for r in res:
        # measured: mean 0.006-0.008 mm, max <= 0.023 mm, leave-one-out <= 0.034 mm at
        # ~0.2 mm/px; bounds leave room for renderer differences, not for a wrong model
        assert r["mean_mm"] < 0.05 and r["max_mm"] < 0.1
        assert r["loo_max_mm"] < 0.15
        # measured |error| <= 0.08 deg over six random yaws
        assert abs(r["yaw_error_deg"]) < 0.5
