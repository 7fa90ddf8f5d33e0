"""Dense disparity of a rectified pair by OpenCV's block matcher (``bm``) or semi-global matcher (``sgbm``),
kept only where the left and right views agree, its holes filled as occlusions usually are.

- Both views are matched: the right one's disparity comes from matching the pair mirrored (the right
  image as the left); a left pixel whose disparity and the right disparity it points at differ by more
  than :data:`LR_TOLERANCE_PX` is a hole (an occlusion or a mismatch).
- Each image is padded on its left with its own edge, so the leftmost columns are searched too (OpenCV
  gives nothing for the first ``max_disparity`` columns of an unpadded image).
- Small islands that differ from their surroundings (:data:`SPECKLE_AREA_PX` pixels or less) are holes.
- Sub-pixel: both matchers already give 1/16 px (a parabola through the matching costs about the best);
  nothing is added to that.
- Filling: a hole takes the smaller (farther) of the nearest valid disparities to its left and to its
  right on its row, since what an occlusion hides is background; rows without any valid pixel then take
  their column's neighbours the same way.

Disparities are float32 pixels, left image's columns, NaN for holes when they are not filled.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.cell.stereo import F32, StereoError

U8 = NDArray[np.uint8]
METHODS = ("bm", "sgbm")
#: Block sizes (odd) per method: the default, and the range allowed.
DEFAULT_BLOCK = {"bm": 9, "sgbm": 5}
BLOCK_LIMITS = {"bm": (5, 255), "sgbm": (1, 21)}
DEFAULT_MAX_DISPARITY = 128
LR_TOLERANCE_PX = 1.0
SPECKLE_AREA_PX = 100
SPECKLE_RANGE_PX = 2
_SCALE = 16  # OpenCV's fixed-point disparities: 1/16 px


def check_settings(method: str, max_disparity: int, block: int) -> None:
    """:class:`StereoError` naming the setting unless ``method``, ``max_disparity`` and ``block`` can
    match."""
    if method not in METHODS:
        raise StereoError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if max_disparity <= 0 or max_disparity % _SCALE:
        raise StereoError(f"max disparity {max_disparity}: must be a positive multiple of 16")
    lo, hi = BLOCK_LIMITS[method]
    if block % 2 == 0 or not lo <= block <= hi:
        raise StereoError(f"block size {block}: {method} needs an odd size within {lo}..{hi}")


def opencv_matcher(method: str, max_disparity: int, block: int) -> cv2.StereoMatcher:
    """OpenCV's matcher for ``method``, searching disparities 0..max_disparity-1, without post-filters.

    ``bm``: OpenCV's defaults otherwise (texture threshold 10, uniqueness 15). ``sgbm``: the smoothness
    penalties OpenCV's documentation suggests (8 and 32 times the block's area), three-way paths,
    uniqueness 10."""
    check_settings(method, max_disparity, block)
    if method == "bm":
        bm = cv2.StereoBM.create(numDisparities=max_disparity, blockSize=block)
        bm.setSpeckleWindowSize(0)
        return bm
    area = block * block
    return cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=max_disparity,
        blockSize=block,
        P1=8 * area,
        P2=32 * area,
        disp12MaxDiff=-1,
        preFilterCap=63,
        uniquenessRatio=10,
        speckleWindowSize=0,
        speckleRange=0,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )


def grey(img: U8) -> U8:
    """``img`` as one channel (BGR converted)."""
    return img if img.ndim == 2 else np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8)


def raw_disparity(matcher: cv2.StereoMatcher, left: U8, right: U8) -> F32:
    """The matcher's disparity of ``left``'s pixels as it comes: pixels, NaN where it found none."""
    fixed = matcher.compute(grey(left), grey(right))
    out = np.array(fixed, np.float32)
    out /= _SCALE
    out[fixed < matcher.getMinDisparity() * _SCALE] = np.nan
    return out


def left_disparity(matcher: cv2.StereoMatcher, left: U8, right: U8) -> F32:
    """Disparity of ``left``'s pixels, every column searched, speckles removed; NaN where none."""
    pad = matcher.getNumDisparities()
    padded = [cv2.copyMakeBorder(grey(img), 0, 0, pad, 0, cv2.BORDER_REPLICATE) for img in (left, right)]
    fixed = np.asarray(matcher.compute(padded[0], padded[1]), np.int16)
    invalid = -_SCALE
    fixed[fixed < 0] = invalid
    filtered, _ = cv2.filterSpeckles(fixed, invalid, SPECKLE_AREA_PX, SPECKLE_RANGE_PX * _SCALE)
    kept = np.asarray(filtered, np.int16)[:, pad:]
    out = kept.astype(np.float32)
    out /= _SCALE
    out[kept < 0] = np.nan
    return out


def right_disparity(matcher: cv2.StereoMatcher, left: U8, right: U8) -> F32:
    """Disparity of ``right``'s pixels (its match in ``left`` lies that far to the right): the mirrored
    pair matched as :func:`left_disparity` does."""
    mirrored = left_disparity(
        matcher, np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1])
    )
    return np.ascontiguousarray(mirrored[:, ::-1])


def consistent(d_left: F32, d_right: F32, tolerance_px: float = LR_TOLERANCE_PX) -> F32:
    """``d_left`` where the right view's disparity at each pixel's match agrees within ``tolerance_px``;
    NaN elsewhere (occluded in the right view, or a mismatch in either)."""
    width = d_left.shape[1]
    columns = np.arange(width, dtype=np.float32)[None, :] - np.nan_to_num(d_left, nan=0.0)
    matched = np.clip(np.rint(columns), 0, width - 1).astype(np.intp)
    back = np.take_along_axis(d_right, matched, axis=1)
    with np.errstate(invalid="ignore"):
        agree = np.abs(back - d_left) <= tolerance_px
    return np.where(agree, d_left, np.nan).astype(np.float32)


def _fill_rows(disp: F32) -> F32:
    """Each NaN takes the smaller of the nearest finite values left and right of it on its row."""
    width = disp.shape[1]
    valid = np.isfinite(disp)
    cols = np.arange(width)[None, :]
    before = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    after = width - 1 - np.maximum.accumulate(np.where(valid, width - 1 - cols, -1)[:, ::-1], axis=1)[:, ::-1]
    left_value = np.where(before >= 0, np.take_along_axis(disp, np.clip(before, 0, width - 1), 1), np.inf)
    right_value = np.where(after < width, np.take_along_axis(disp, np.clip(after, 0, width - 1), 1), np.inf)
    nearer_background = np.minimum(left_value, right_value)
    filled = np.where(valid, disp, nearer_background)
    filled[np.isinf(filled)] = np.nan
    return filled.astype(np.float32)


def fill_holes(disp: F32) -> F32:
    """``disp`` with every NaN filled from the farther (smaller) of its nearest valid neighbours along the
    row, or along the column on rows with none; all NaN only if ``disp`` has no valid pixel at all."""
    filled = _fill_rows(disp)
    if np.isnan(filled).any():
        filled = np.ascontiguousarray(_fill_rows(np.ascontiguousarray(filled.T)).T)
    return filled


@dataclass(frozen=True)
class Matcher:
    """A dense matcher: ``method`` (``bm`` or ``sgbm``) searching 0..max_disparity-1 px with blocks of
    ``block`` pixels (None: the method's default), holes where the two views disagree (``lr_check``),
    filled (``fill``) or left NaN."""

    method: str = "sgbm"
    max_disparity: int = DEFAULT_MAX_DISPARITY
    block: int | None = None
    lr_check: bool = True
    fill: bool = True

    def __post_init__(self) -> None:
        check_settings(self.method, self.max_disparity, self.block_size)

    @property
    def block_size(self) -> int:
        return DEFAULT_BLOCK.get(self.method, 0) if self.block is None else self.block

    def __call__(self, left: U8, right: U8) -> F32:
        """Disparity of the rectified pair's left image: float32 pixels, NaN for holes when not filled."""
        if left.shape[:2] != right.shape[:2]:
            raise StereoError(
                f"left is {left.shape[1]}x{left.shape[0]}, right {right.shape[1]}x{right.shape[0]}"
            )
        if left.shape[1] <= self.max_disparity:
            raise StereoError(
                f"max disparity {self.max_disparity}: must be below the image width, {left.shape[1]}"
            )
        if self.block_size > min(left.shape[:2]):
            raise StereoError(
                f"block size {self.block_size}: larger than the {left.shape[1]}x{left.shape[0]} image"
            )
        matcher = opencv_matcher(self.method, self.max_disparity, self.block_size)
        disp = left_disparity(matcher, left, right)
        if self.lr_check:
            disp = consistent(disp, right_disparity(matcher, left, right))
        return fill_holes(disp) if self.fill else disp
