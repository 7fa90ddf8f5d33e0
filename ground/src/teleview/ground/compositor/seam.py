"""The seam between the two cameras: over the band where the PTZ's feathered edge meets the omni fill,
the two are blended with 8-bit weights; and the omni's exposure is matched to the PTZ's where both see
the scene, so the seam does not show as a step in brightness."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.images import Image
from teleview.ground.compositor.cells import Cells
from teleview.ground.compositor.omni_fill import Buffers
from teleview.ground.compositor.view import F64, Coarse, CompositeView
from teleview.ground.predict import Box, apply_homography


def blend(out: Image, buf: Buffers, cells: Cells, box: Box) -> None:
    """Over ``box`` of the seam band: out = (ptz w + omni (255 - w)) / 255, with 8-bit weights, the PTZ
    in ``out`` and the omni in the scratch buffer."""
    width, height = out.shape[1], out.shape[0]
    x0, y0, x1, y1 = box
    w1, w, iw, omni, dst = (b[y0:y1, x0:x1] for b in (buf.w1, buf.w, buf.iw, buf.omni, out))
    sx, sy = (cells.nx - 1) / (width - 1), (cells.ny - 1) / (height - 1)
    m = np.array([[sx, 0.0, x0 * sx], [0.0, sy, y0 * sy]])
    cv2.warpAffine(
        cells.weight8,
        m,
        (x1 - x0, y1 - y0),
        dst=w1,
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    cv2.cvtColor(w1, cv2.COLOR_GRAY2BGR, dst=w)  # one channel resampled, then copied: 40 % cheaper
    cv2.bitwise_not(w, dst=iw)
    cv2.multiply(dst, w, dst=dst, scale=1 / 255)
    cv2.multiply(omni, iw, dst=omni, scale=1 / 255)
    cv2.add(dst, omni, dst=dst)


class ExposureGain:
    """The per-channel gain that brings the omni to the PTZ's exposure, kept between composites (a moving
    average, ``alpha`` of each new measurement)."""

    def __init__(self, alpha: float) -> None:
        if not 0 <= alpha <= 1:
            raise ValueError(f"gain_alpha must be in [0, 1], got {alpha}")
        self.alpha = alpha
        self.gain = np.ones(3)
        self._measured = False
        self._frames: tuple[Image, Image] | None = None  # the pair the gain was last measured on

    def reset(self) -> None:
        """Forget the estimate (a new scene or camera)."""
        self.gain = np.ones(3)
        self._measured = False
        self._frames = None

    def matrix(self) -> NDArray[np.float32] | None:
        """The gain as a diagonal colour matrix for ``cv2.transform`` (3.4 x faster than a per-channel
        lookup table on a 32-row strip, and rounding to nearest as the table did); None if identity."""
        if float(np.max(np.abs(self.gain - 1.0))) * 255 < 0.5:
            return None
        return np.diag(self.gain).astype(np.float32)

    def measured_on(self, ptz: Image, omni: Image) -> bool:
        """Whether the gain was last measured on this very pair of pictures."""
        last = self._frames
        return last is not None and last[0] is ptz and last[1] is omni

    def match(self, view: CompositeView, omni: Image, c: Coarse) -> None:
        """Per-channel gain so the omni fill matches the PTZ exposure where both see the scene.

        Both sources are sampled at the grid points inside the PTZ footprint that the omni also sees, once
        per new pair of frames: the display runs faster than the cameras, and another composite of the same
        two frames would measure the same exposures.
        """
        if self.alpha <= 0:
            return
        if self.measured_on(view.ptz, omni):
            return
        both = c.omni_ok & (c.weight >= 1.0)
        if np.count_nonzero(both) < 16:
            return
        src, _ = apply_homography(np.linalg.inv(view.homography), c.grid[both])
        p = _sample(view.ptz, src).sum(axis=0)
        o = _sample(omni, c.omni_uv[both]).sum(axis=0)
        measured = np.clip(p / np.maximum(o, 1.0), 0.5, 2.0)
        alpha = self.alpha if self._measured else 1.0
        self.gain = (1 - alpha) * self.gain + alpha * measured
        self._measured = True
        self._frames = (view.ptz, omni)


def _sample(image: Image, points: F64) -> F64:
    """Bilinear samples (N, 3) of ``image`` at ``points`` (N, 2), as the warps themselves sample."""
    xy = points.astype(np.float32).reshape(1, -1, 2)
    return np.asarray(
        cv2.remap(image, xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), np.float64
    )[0]
