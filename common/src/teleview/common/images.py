"""Image array types shared by the camera, simulator and compositor code."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: A BGR (or grey) 8-bit image, as OpenCV holds them.
Image = NDArray[np.uint8]


def as_image(array: object) -> Image:
    """``array`` typed as an 8-bit image; no copy when it already is one."""
    return np.asarray(array, dtype=np.uint8)
