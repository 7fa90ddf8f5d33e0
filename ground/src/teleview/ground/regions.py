"""Where each pixel of a ``predictive`` composite came from: the PTZ footprint, the seam band where the
two are blended, the omni fill, or nothing (for scoring each part on its own: ``teleview bench
fidelity``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from teleview.common.grid import upsample
from teleview.ground.compositor.view import Coarse

EMPTY, PTZ, SEAM, OMNI = 0, 1, 2, 3
NAMES = {PTZ: "ptz", OMNI: "omni", SEAM: "seam"}
#: A PTZ weight this close to 0 or 1 is the omni or the PTZ alone (the blend's 8-bit weights round so).
EDGE = 0.5 / 255


def region_labels(coarse: Coarse, size: tuple[int, int]) -> NDArray[np.uint8]:
    """One label per output pixel from the grid's PTZ weights and omni validity, upsampled as the blend
    upsamples them."""
    width, height = size
    weight = upsample(coarse.weight, width, height)
    seen = upsample(coarse.omni_ok.astype(np.float64), width, height) > 0.5
    labels = np.full((height, width), EMPTY, np.uint8)
    labels[weight >= 1.0 - EDGE] = PTZ
    labels[(weight > EDGE) & (weight < 1.0 - EDGE)] = SEAM
    labels[(weight <= EDGE) & seen] = OMNI
    return labels
