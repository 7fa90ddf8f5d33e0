"""What every calibration shares: a view's found corners, its reprojection error, and a fit made again
without the views far worse than the rest (each dropped with the reason)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from teleview.common.cameras import F64

#: A view whose error is over this many times the median (and over ``OUTLIER_FLOOR_PX``) is dropped.
OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_PX = 0.5
#: Rounds of dropping: a dropped view can show the next, a few rounds at most.
ROUNDS = 3

T = TypeVar("T")


class Observed(Protocol):
    """A view as a fit sees it: its name and the pixels it found."""

    @property
    def name(self) -> str: ...
    @property
    def pixels(self) -> F64: ...


V = TypeVar("V", bound=Observed)


class CalibrationError(ValueError):
    """Views that cannot give a calibration; the message says why."""


@dataclass(frozen=True)
class Detection:
    """One view's found corners: the board's points (N, 3) and their pixels (N, 2)."""

    name: str
    board: F64
    pixels: F64


@dataclass(frozen=True)
class ViewError:
    name: str
    rms_px: float
    points: int


@dataclass(frozen=True)
class Fitted(Generic[T]):
    """A fit's result, the views it kept with their errors and residuals, and the views it dropped."""

    result: T
    rms_px: float
    views: list[ViewError]
    dropped: list[tuple[str, str]]  # (view, why)
    residuals: dict[str, F64]  # view -> fitted minus found, pixels (N, 2)


def rms(diff: F64) -> float:
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=-1))))


def fit_dropping_outliers(
    views: Sequence[V],
    fit: Callable[[Sequence[V]], tuple[T, list[F64]]],
    *,
    min_views: int,
    what: str = "views",
) -> Fitted[T]:
    """``fit`` (views -> result and each view's residuals) made, then made again without the views whose
    error is over ``OUTLIER_FACTOR`` times the median; :class:`CalibrationError` when fewer than
    ``min_views`` are left."""
    kept, dropped = list(views), []
    if len(kept) < min_views:
        raise CalibrationError(f"{len(kept)} {what} with the board found; at least {min_views} are needed")
    for _ in range(ROUNDS):
        result, diffs = fit(kept)
        errors = [rms(d) for d in diffs]
        limit = max(OUTLIER_FACTOR * float(np.median(errors)), OUTLIER_FLOOR_PX)
        bad = {i for i, e in enumerate(errors) if e > limit}
        if not bad:
            break
        dropped += [
            (kept[i].name, f"reprojection error {errors[i]:.2f} px, over {limit:.2f} px "
             f"({OUTLIER_FACTOR:g}x the median)")
            for i in sorted(bad)
        ]  # fmt: skip
        kept = [v for i, v in enumerate(kept) if i not in bad]
        if len(kept) < min_views:
            raise CalibrationError(
                f"{len(kept)} {what} left after dropping outliers; at least {min_views} are needed"
            )
    points = sum(len(v.pixels) for v in kept)
    total = math.sqrt(sum(e**2 * len(v.pixels) for e, v in zip(errors, kept, strict=True)) / points)
    return Fitted(
        result,
        total,
        [ViewError(v.name, e, len(v.pixels)) for v, e in zip(kept, errors, strict=True)],
        dropped,
        {v.name: d for v, d in zip(kept, diffs, strict=True)},
    )
