"""Classical vision for assembly: calibration, localisation, yaw and ROI crops (OpenCV).

Seed 003 §3.1 (board of 9 circles, homography image -> world, yaw from three markers) and
seed 001 §4.4 (lens distortion correction, px -> mm scale, camera-to-TCP offset), with no
training. Images are numpy arrays ``(H, W, 3)`` uint8 RGB (or ``(H, W)`` gray where noted);
points are float64 ``(n, 2)`` arrays ``(u, v)`` in px, ``u`` to the right, ``v`` down, integer
values at pixel centres; world points are ``(x, y)`` in mm on the board plane; angles are in
degrees. OpenCV (``opencv-python-headless``) is imported only inside the functions that use it.
"""

from assemblykit.vision._board import BoardCalibration, board_points, calibrate_board
from assemblykit.vision._camera import (
    CameraIntrinsics,
    calibrate_intrinsics,
    distort_points,
    undistort_image,
    undistort_points,
)
from assemblykit.vision._circles import Blob, find_circles, find_circular_blobs, sort_grid
from assemblykit.vision._eye_in_hand import EyeInHand
from assemblykit.vision._homography import (
    ReprojectionError,
    apply_homography,
    fit_homography,
    reprojection_error,
)
from assemblykit.vision._localise import (
    HSVRange,
    estimate_yaw,
    hsv_mask,
    locate_connector,
    marker_centroids,
    order_markers,
    yaw_from_markers,
)
from assemblykit.vision._plot import plot_vision_panel
from assemblykit.vision._roi import bbox_centre, crop_bbox, crop_roi, roi_box

__all__ = [
    "Blob",
    "BoardCalibration",
    "CameraIntrinsics",
    "EyeInHand",
    "HSVRange",
    "ReprojectionError",
    "apply_homography",
    "bbox_centre",
    "board_points",
    "calibrate_board",
    "calibrate_intrinsics",
    "crop_bbox",
    "crop_roi",
    "distort_points",
    "estimate_yaw",
    "find_circles",
    "find_circular_blobs",
    "fit_homography",
    "hsv_mask",
    "locate_connector",
    "marker_centroids",
    "order_markers",
    "plot_vision_panel",
    "reprojection_error",
    "roi_box",
    "sort_grid",
    "undistort_image",
    "undistort_points",
    "yaw_from_markers",
]
