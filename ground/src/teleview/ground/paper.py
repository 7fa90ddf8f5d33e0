"""Seed 000's algorithm, steps 5-8 taken literally, as a baseline to compare against.

The omni image (front lens) is undistorted once per omni frame with OpenCV's fisheye functions into a
cropped pinhole view (``balance=0``, as seed 000's Fig. 4); the homographies of eq. 5-7 warp it and the
delayed PTZ frame; ``cv2.subtract`` removes what the warped PTZ already covers and ``cv2.add`` joins them.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import KannalaBrandt
from teleview.common.geometry import Mat3
from teleview.common.images import Image, as_image
from teleview.ground.predict import InspectionPlane

F64 = NDArray[np.float64]


def plane_homography(r_wp: Mat3, centre_p: F64, r_wo: Mat3, centre_o: F64, plane: InspectionPlane) -> F64:
    """Euclidean homography H (seed eq. 5) taking omni-frame rays to PTZ-frame rays via the plane."""
    r_po = r_wp.T @ r_wo
    if plane.at_infinity:
        return r_po
    t_po = r_wp.T @ (centre_o - centre_p)
    n_w = np.asarray(plane.normal, dtype=np.float64)
    n_o = r_wo.T @ n_w
    d_o = plane.distance_m - float(n_w @ centre_o)
    return np.asarray(r_po + np.outer(t_po, n_o) / d_o)


class PaperBaseline:
    """Seed steps 5-8 for one omni lens: undistort, four ``warpPerspective``, ``subtract``, ``add``."""

    def __init__(self, lens: KannalaBrandt, *, balance: float = 0.0) -> None:
        size = (lens.width, lens.height)
        self.lens = lens
        self.k_undistorted = np.asarray(
            cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
                lens.matrix, lens.distortion, size, np.eye(3), balance=balance
            )
        )
        self._maps = cv2.fisheye.initUndistortRectifyMap(
            lens.matrix, lens.distortion, np.eye(3), self.k_undistorted, size, cv2.CV_16SC2
        )
        self._cache_key: tuple[int, int] | None = None
        self._cache: Image | None = None

    def undistort(self, omni: Image, key: int) -> Image:
        """The front lens's undistorted (cropped pinhole) image; computed once per omni frame ``key``."""
        cache_key = (key, id(omni))
        if self._cache_key != cache_key or self._cache is None:
            front = omni[:, : self.lens.width]
            self._cache = as_image(
                cv2.remap(
                    front, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
                )
            )
            self._cache_key = cache_key
        return self._cache

    def compose(
        self,
        *,
        ptz: Image,
        undistorted_omni: Image,
        k_capture: F64,
        k_out: F64,
        h_capture: F64,
        h_display: F64,
        size: tuple[int, int],
    ) -> Image:
        """Steps 5-8 given the eq. 5 homographies at capture (t) and display (t + tau) time."""
        k_o_inv = np.linalg.inv(self.k_undistorted)
        g_t = k_capture @ h_capture @ k_o_inv  # eq. 6 at t
        g_t_tau = k_out @ h_display @ k_o_inv  # eq. 6 at t + tau
        g_tt = g_t_tau @ np.linalg.inv(g_t)  # eq. 7
        cap_size = (ptz.shape[1], ptz.shape[0])
        o_t_tau = cv2.warpPerspective(undistorted_omni, g_t_tau, size)  # step 5
        o_t = cv2.warpPerspective(undistorted_omni, g_t, cap_size)
        ptz_tt = cv2.warpPerspective(ptz, g_tt, size)  # step 6
        o_tt = cv2.warpPerspective(o_t, g_tt, size)  # step 7
        uncovered = cv2.subtract(o_t_tau, o_tt)
        return as_image(cv2.add(uncovered, ptz_tt))  # step 8
