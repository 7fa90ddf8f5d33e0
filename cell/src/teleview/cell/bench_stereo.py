"""``teleview bench stereo``: dense disparity against ground truth on real pairs, OpenCV's matchers as they
come against ``teleview stereo disparity``'s methods.

The pair: Middlebury 2014's Motorcycle as scikit-image ships it (``skimage.data.stereo_motorcycle``), the
default exposure down-sampled 4 times to 741x500, its ground truth valid at that size (disparities 7-60
px; unknown pixels infinite). Per method: the bad-pixel rate (|error| > 2 px over the pixels with ground
truth, holes counted bad), the holes, the bad rate over the pixels it matched, and the time per pair.
All search the same disparities, 0 to the ground truth's maximum rounded up to a multiple of 16.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np
from skimage.data import stereo_motorcycle

from teleview.cell.stereo import F32, disparity
from teleview.cell.stereo_match import U8, Matcher, grey, opencv_matcher, raw_disparity

BAD_PX = 2.0
#: StereoBM's block sizes tried, its best reported.
BM_BLOCKS = tuple(range(5, 42, 2))
SEED_BLOCK = 15


@dataclass(frozen=True)
class Pair:
    """A rectified pair (grey) and the left image's true disparity, non-finite where unknown."""

    name: str
    left: U8
    right: U8
    truth: F32

    @property
    def max_disparity(self) -> int:
        """The search range that holds every true disparity: a multiple of 16."""
        return int(np.ceil((float(np.max(self.truth[np.isfinite(self.truth)])) + 1) / 16) * 16)


def motorcycle() -> Pair:
    """Middlebury 2014's Motorcycle at a quarter of its size, as scikit-image ships it."""
    left, right, truth = stereo_motorcycle()
    return Pair(
        "Middlebury 2014 Motorcycle, 1/4 size (skimage.data.stereo_motorcycle)",
        grey(np.asarray(left[..., ::-1], np.uint8)),
        grey(np.asarray(right[..., ::-1], np.uint8)),
        np.asarray(truth, np.float32),
    )


def real_pairs() -> list[Pair]:
    """The public pairs with ground truth that an installed package ships."""
    return [motorcycle()]


def bad_pixel_rate(disp: F32, truth: F32, threshold_px: float = BAD_PX) -> float:
    """The share of pixels with a known truth whose disparity is off by more than ``threshold_px`` or
    missing (NaN)."""
    known = np.isfinite(truth)
    with np.errstate(invalid="ignore"):
        good = np.abs(disp[known] - truth[known]) <= threshold_px
    return float(1.0 - good.mean())


def stereo_bm(block: int, max_disparity: int) -> Callable[[U8, U8], F32]:
    """OpenCV's StereoBM with its defaults (texture threshold 10, uniqueness 15, no speckle filter)."""
    bm = cv2.StereoBM.create(numDisparities=max_disparity, blockSize=block)
    return lambda left, right: raw_disparity(bm, left, right)


def best_stereo_bm(pair: Pair) -> tuple[int, float]:
    """StereoBM's block size of :data:`BM_BLOCKS` with the fewest bad pixels on ``pair``, and that rate."""
    rates = {
        block: bad_pixel_rate(stereo_bm(block, pair.max_disparity)(pair.left, pair.right), pair.truth)
        for block in BM_BLOCKS
    }
    best = min(rates, key=rates.__getitem__)
    return best, rates[best]


@dataclass(frozen=True)
class StereoRow:
    method: str
    bad: float  # share of the pixels with ground truth
    holes: float
    bad_matched: float  # share of the matched pixels with ground truth
    ms: float  # per pair, median of the runs

    def line(self) -> str:
        return (
            f"{self.method:52}{self.bad * 100:8.1f}{self.holes * 100:8.1f}{self.bad_matched * 100:10.1f}"
            f"{self.ms:9.0f}"
        )


def measure(name: str, method: Callable[[U8, U8], F32], pair: Pair, repeat: int) -> StereoRow:
    """``method`` run ``repeat`` times on ``pair``: its figures against the truth and its median time."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        disp = method(pair.left, pair.right)
        times.append(time.perf_counter() - start)
    known = np.isfinite(pair.truth)
    matched = known & np.isfinite(disp)
    return StereoRow(
        name,
        bad_pixel_rate(disp, pair.truth),
        float(1.0 - matched.sum() / known.sum()),
        bad_pixel_rate(
            np.where(matched, disp, np.nan).astype(np.float32), np.where(matched, pair.truth, np.nan)
        ),
        float(np.median(times) * 1000),
    )


def methods(pair: Pair) -> Iterator[tuple[str, Callable[[U8, U8], F32]]]:
    """Each method compared, by name: OpenCV's as they come, then ``teleview stereo disparity``'s."""
    n = pair.max_disparity
    block, _ = best_stereo_bm(pair)
    yield f"OpenCV StereoBM, block {block} (best of {BM_BLOCKS[0]}..{BM_BLOCKS[-1]})", stereo_bm(block, n)
    defaults = cv2.StereoSGBM.create(minDisparity=0, numDisparities=n, blockSize=5)
    yield "OpenCV StereoSGBM, its defaults (P1 = P2 = 0)", lambda a, b: raw_disparity(defaults, a, b)
    tuned = opencv_matcher("sgbm", n, Matcher().block_size)
    yield "OpenCV StereoSGBM, stereo disparity's settings, raw", lambda a, b: raw_disparity(tuned, a, b)
    for method in ("bm", "sgbm"):
        matcher = Matcher(method, n)
        yield f"--method {method} (block {matcher.block_size}, LR check, fill)", matcher
        yield f"--method {method} --no-fill", Matcher(method, n, fill=False)
    ranges = ((0, n), (n // 2, n + n // 2))
    shown = " ".join(f"{lo}:{count}" for lo, count in ranges)
    yield (
        f"--method seed (ranges {shown}, block {SEED_BLOCK})",
        lambda a, b: disparity(a, b, ranges=ranges, block=SEED_BLOCK),
    )


def table(pair: Pair, rows: list[StereoRow]) -> str:
    """The figures of one pair as a text table."""
    known = np.isfinite(pair.truth)
    head = (
        f"{pair.name}: {pair.left.shape[1]}x{pair.left.shape[0]}, {int(known.sum())} pixels with ground "
        f"truth, disparities 0..{pair.max_disparity - 1} px searched\n"
        f"bad: |error| > {BAD_PX:g} px, holes counted bad\n"
        f"{'method':52}{'bad %':>8}{'holes %':>8}{'bad of':>10}{'ms/pair':>9}\n"
        f"{'':52}{'':8}{'':8}{'matched %':>10}"
    )
    return "\n".join([head, *(row.line() for row in rows)])


def bench(repeat: int = 3, progress: Callable[[str], None] | None = None) -> str:
    """Every method on every real pair, ``repeat`` runs each for the time: the tables."""
    if repeat < 1:
        raise ValueError(f"--repeat must be at least 1, got {repeat}")
    tables = []
    for pair in real_pairs():
        rows = []
        for name, method in methods(pair):
            if progress is not None:
                progress(name)
            rows.append(measure(name, method, pair, repeat))
        tables.append(table(pair, rows))
    return "\n\n".join(tables)
