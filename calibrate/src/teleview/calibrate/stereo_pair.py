"""The servo cell's stereo pair from views of a board seen by both cameras: each camera's intrinsics
(``cv2.calibrateCamera``), then the right camera's pose in the left's (``cv2.stereoCalibrate``), with
each view's reprojection error; views far worse than the rest are dropped, with the reason. The pair is
judged by how well its rectification lines up the board's corners along the rows.

Also the truth to check it against: the simulated cell's pair as a real one is built (a little distortion,
the right camera a little turned and off its line) and views of a board rendered through it.

The pose follows OpenCV (and :class:`~teleview.cell.stereo.Rectifier`): x_right = R x_left + t, so
a right camera ``b`` to the left camera's right has t = (-b, 0, 0)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from teleview.calibrate.fitting import CalibrationError, fit_dropping_outliers
from teleview.calibrate.synthetic import BoardView, Pinhole, Renderer, pinhole_poses
from teleview.cell.optics import FOCAL_PX
from teleview.cell.stereo import Calibration
from teleview.common.board import Board
from teleview.common.cameras import F64

#: Fewer pairs than this do not pin two cameras' intrinsics and distortion down.
MIN_PAIRS = 10
#: Corners both cameras must share for a pair to count.
MIN_SHARED_CORNERS = 6
#: The simulated cell's image size (``SimCell.size``).
CELL_SIZE = (1280, 960)
#: Distortion is fitted as k1, k2, p1, p2 (k3 held at 0): a 6 mm lens on a 1/3" sensor needs no more,
#: and a free k3 trades off against k1, k2 at the corners the board seldom reaches.
CALIBRATE_FLAGS = cv2.CALIB_FIX_K3
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


class StereoCalibrationError(CalibrationError):
    """Views that cannot give a stereo calibration; the message says why."""


@dataclass(frozen=True)
class PairDetection:
    """One pair's corners seen by both cameras: the board's points (N, 3) and their pixels (N, 2) in each."""

    name: str
    board: F64
    left: F64
    right: F64

    @property
    def pixels(self) -> F64:
        """Both views' corners, as the outlier test counts them."""
        return np.vstack([self.left, self.right])


@dataclass(frozen=True)
class PairError:
    name: str
    points: int
    rms_left_px: float
    rms_right_px: float


@dataclass(frozen=True)
class StereoFit:
    """The fitted pair; its rms over both cameras' points; each kept pair's errors; the rectified rows'
    misalignment over the kept pairs' corners (rms and largest, pixels); the pairs dropped (and why); each
    kept pair's residuals (fitted minus found, left and right, pixels (N, 2))."""

    calibration: Calibration
    rms_px: float
    views: list[PairError]
    rows_rms_px: float
    rows_max_px: float
    dropped: list[tuple[str, str]] = field(default_factory=list)
    residuals: dict[str, tuple[F64, F64]] = field(default_factory=dict)


def cell_pair(baseline_m: float = 0.03, size: tuple[int, int] = CELL_SIZE) -> Calibration:
    """The simulated cell's pair (focal ``FOCAL_PX``, right camera ``baseline_m`` along the left's x) as a
    real one is built: both lenses a little distorted, the right's focal length and principal point a
    little off, the right camera turned by about 0.5° and its centre off the line by under half a mm."""
    w, h = size
    k1 = np.array([[FOCAL_PX, 0.0, (w - 1) / 2], [0.0, FOCAL_PX, (h - 1) / 2], [0.0, 0.0, 1.0]])
    k2 = np.array(
        [[FOCAL_PX * 1.004, 0.0, (w - 1) / 2 + 6.5], [0.0, FOCAL_PX * 1.003, (h - 1) / 2 - 5.0], [0, 0, 1]]
    )
    rotation, _ = cv2.Rodrigues(np.array([0.003, -0.008, 0.002]))
    centre = np.array([baseline_m, 0.0004, -0.0003]) * (baseline_m / math.hypot(baseline_m, 0.0004, 0.0003))
    return Calibration(
        k1=k1,
        d1=np.array([-0.06, 0.09, 0.0003, -0.0002, 0.0]),
        k2=k2,
        d2=np.array([-0.045, 0.07, -0.0002, 0.0004, 0.0]),
        r=np.asarray(rotation, np.float64),
        t=-np.asarray(rotation, np.float64) @ centre,  # x_right = R x_left + t
        size=(w, h),
    )


def render_stereo_views(
    truth: Calibration, board: Board, count: int, *, seed: int = 0, noise: float = 2.0
) -> Iterator[tuple[BoardView, BoardView]]:
    """``count`` pairs of views of ``board`` through ``truth``'s two cameras, the board at random poses in
    front of the left one (each view's pose is the board's in that camera)."""
    rng = np.random.default_rng(seed)
    left = Pinhole(truth.k1, truth.d1, *truth.size)
    right = Pinhole(truth.k2, truth.d2, *truth.size)
    renderers = Renderer(left, board), Renderer(right, board)
    for rotation, translation in pinhole_poses(left, board, count, rng, fill=(0.45, 0.8)):
        yield (
            renderers[0].render(rotation, translation, rng=rng, noise=noise),
            renderers[1].render(truth.r @ rotation, truth.r @ translation + truth.t, rng=rng, noise=noise),
        )


def pair_detection(
    name: str,
    board: Board,
    left: tuple[np.ndarray, F64] | None,
    right: tuple[np.ndarray, F64] | None,
) -> PairDetection | str:
    """The corners both cameras found (by corner id), or why the pair does not count."""
    if left is None and right is None:
        return "board found in neither view"
    if left is None or right is None:
        return f"board found in the {'right' if left is None else 'left'} view only"
    shared, in_left, in_right = np.intersect1d(left[0], right[0], return_indices=True)
    if len(shared) < MIN_SHARED_CORNERS:
        return f"{len(shared)} corners seen by both cameras, at least {MIN_SHARED_CORNERS} needed"
    left_px, right_px = left[1][in_left], right[1][in_right]
    if board.kind == "chessboard" and _reversed(left_px, right_px):
        right_px = right_px[::-1]  # a chessboard found from its other corner
    return PairDetection(name, board.points()[shared], left_px, right_px)


def _reversed(left: F64, right: F64) -> bool:
    """Whether two cameras found a chessboard's corners in opposite orders."""
    return float(np.dot(left[-1] - left[0], right[-1] - right[0])) < 0


def _per_camera(views: Sequence[PairDetection], size: tuple[int, int], side: str) -> tuple[F64, F64]:
    objects = [v.board.reshape(-1, 1, 3) for v in views]
    images = [getattr(v, side).reshape(-1, 1, 2) for v in views]
    try:
        _, k, d, _, _ = cv2.calibrateCamera(
            objects, images, size, None, None, flags=CALIBRATE_FLAGS, criteria=_CRITERIA
        )
    except cv2.error as exc:
        raise StereoCalibrationError(
            f"the {side} camera's fit cannot start from the corners found: views of another board "
            f"(check --board)? (cv2: {' '.join(str(exc).split())[-160:]})"
        ) from None
    return np.asarray(k, np.float64), np.asarray(d, np.float64).reshape(-1)


def _fit(
    views: Sequence[PairDetection], size: tuple[int, int], refine: bool
) -> tuple[Calibration, list[tuple[F64, F64]]]:
    """The pair from ``views``, and each view's residuals (left, right)."""
    k1, d1 = _per_camera(views, size, "left")
    k2, d2 = _per_camera(views, size, "right")
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | CALIBRATE_FLAGS) if refine else cv2.CALIB_FIX_INTRINSIC
    try:
        done = cv2.stereoCalibrateExtended(
            [v.board.reshape(-1, 1, 3) for v in views],
            [v.left.reshape(-1, 1, 2) for v in views],
            [v.right.reshape(-1, 1, 2) for v in views],
            k1, d1, k2, d2, size, np.eye(3), np.zeros((3, 1)), flags=flags, criteria=_CRITERIA,
        )  # fmt: skip
    except cv2.error as exc:
        raise StereoCalibrationError(
            f"the pair's fit failed: views of another board (check --board)? "
            f"(cv2: {' '.join(str(exc).split())[-160:]})"
        ) from None
    cal = Calibration(
        k1=np.asarray(done[1], np.float64),
        d1=np.asarray(done[2], np.float64).reshape(-1),
        k2=np.asarray(done[3], np.float64),
        d2=np.asarray(done[4], np.float64).reshape(-1),
        r=np.asarray(done[5], np.float64),
        t=np.asarray(done[6], np.float64).reshape(3),
        size=size,
    )
    residuals = []
    for view, rvec, tvec in zip(views, done[9], done[10], strict=True):
        rotation = np.asarray(cv2.Rodrigues(rvec)[0], np.float64)
        translation = np.asarray(tvec, np.float64).reshape(3)
        seen = project(view.board, rotation, translation, cal.k1, cal.d1)
        seen_right = project(view.board, cal.r @ rotation, cal.r @ translation + cal.t, cal.k2, cal.d2)
        residuals.append((seen - view.left, seen_right - view.right))
    return cal, residuals


def project(points: F64, rotation: F64, translation: F64, k: F64, d: F64) -> F64:
    """Pixels (N, 2) of board ``points`` (N, 3) at a pose (board -> camera) through camera ``k``, ``d``."""
    rvec, _ = cv2.Rodrigues(rotation)
    pixels, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, translation, k, d)
    return np.asarray(pixels, np.float64).reshape(-1, 2)


def _rms(*diffs: F64) -> float:
    return math.sqrt(float(np.mean(np.concatenate([np.sum(d**2, axis=-1) for d in diffs]))))


def calibrate_stereo(
    detections: Sequence[PairDetection], size: tuple[int, int], *, refine: bool = True
) -> StereoFit:
    """The pair of ``size`` (width, height) from ``detections``. With ``refine`` both cameras' intrinsics
    are refined with the pose, from each camera's own fit (against the truth this halves the rectified
    rows' error and the rotation's over holding them fixed); without, they are held at each camera's own
    fit. :class:`StereoCalibrationError` when there are too few pairs (before and after the outliers are
    dropped)."""
    views = list(detections)
    if len(views) < MIN_PAIRS:
        raise StereoCalibrationError(
            f"{len(views)} pairs with the board found in both views; at least {MIN_PAIRS} are needed"
        )

    def fit(kept: Sequence[PairDetection]) -> tuple[tuple[Calibration, list[tuple[F64, F64]]], list[F64]]:
        cal, residuals = _fit(kept, size, refine)
        return (cal, residuals), [np.vstack(pair) for pair in residuals]

    done = fit_dropping_outliers(views, fit, min_views=MIN_PAIRS, what="pairs")
    cal, residuals = done.result
    kept = [v for v in views if v.name in done.residuals]
    rows = rectified_row_errors(cal, [(v.left, v.right) for v in kept])
    return StereoFit(
        cal,
        done.rms_px,
        [
            PairError(v.name, len(v.board), _rms(left), _rms(right))
            for v, (left, right) in zip(kept, residuals, strict=True)
        ],
        math.sqrt(float(np.mean(rows**2))),
        float(np.max(np.abs(rows))),
        done.dropped,
        {v.name: pair for v, pair in zip(kept, residuals, strict=True)},
    )


def rectification(cal: Calibration) -> tuple[F64, F64, F64, F64]:
    """The rectifying rotations and projections (R1, R2, P1, P2) of ``cal``, as ``Rectifier`` makes them."""
    done = cv2.stereoRectify(
        cal.k1, cal.d1.reshape(1, -1), cal.k2, cal.d2.reshape(1, -1), cal.size, cal.r,
        cal.t.reshape(3, 1), alpha=0,
    )  # fmt: skip
    r1, r2, p1, p2 = (np.asarray(m, np.float64) for m in done[:4])
    return r1, r2, p1, p2


def rectified_row_errors(cal: Calibration, pairs: Sequence[tuple[F64, F64]]) -> F64:
    """For each corner of each (left pixels, right pixels) pair, its row in the rectified left image less
    its row in the rectified right one, pixels: 0 where ``cal`` rectifies perfectly."""
    r1, r2, p1, p2 = rectification(cal)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    rows = []
    for left, right in pairs:
        y = [
            np.asarray(
                cv2.undistortPoints(px.reshape(-1, 1, 2), k, d.reshape(1, -1), None, rr, p, criteria),
                np.float64,
            ).reshape(-1, 2)[:, 1]
            for px, k, d, rr, p in ((left, cal.k1, cal.d1, r1, p1), (right, cal.k2, cal.d2, r2, p2))
        ]
        rows.append(y[0] - y[1])
    return np.concatenate(rows) if rows else np.zeros(0)
