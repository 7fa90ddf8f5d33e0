"""The ``predictive`` render's fast path (fixed-point maps, buffers kept between composites, the seam
blend over the band only) against the figures the straightforward render gave on the same inputs."""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np
import pytest

from teleview.common.geometry import quat_from_euler
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Compositor, Frame
from teleview.ground.compositor.cells import merge_runs as _merge_runs
from teleview.ground.history import NS, AttitudeHistory
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import World

SIZE = (640, 360)

#: (start yaw, end yaw, pitch, omni exposure) and the PSNR (dB) against the exact render at the end
#: attitude that the render gave before the fast path (strips of float maps, float blend over boxes).
CASES = [
    (0.0, 30.0, 0.0, 1.0, 38.46),  # the PTZ on the left, omni fill on the right
    (0.0, 25.0, -8.0, 1.0, 35.88),  # a diagonal move: the omni fill is L-shaped
    (20.0, 90.0, 0.0, 1.0, 42.64),  # all omni, across the seam of the two lenses
    (0.0, 30.0, 0.0, 0.8, 38.43),  # a darker omni: the gain at work
    (10.0, -35.0, 6.0, 0.8, 38.32),
]


def q(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    return quat_from_euler(math.radians(yaw_deg), math.radians(pitch_deg), 0.0)


def turning(start_deg: float, end_deg: float, pitch_deg: float) -> AttitudeHistory:
    h = AttitudeHistory()
    for i in range(101):
        h.add(i * NS // 100, q(start_deg + (end_deg - start_deg) * i / 100, pitch_deg))
    return h


@pytest.fixture(scope="module")
def omni_image(world: World, rig: RigConfig) -> np.ndarray:
    return render_omni(world, rig.omni.camera(), rig.omni.r_bo(), rig.omni.t_bo())


def compose(
    comp: Compositor,
    world: World,
    rig: RigConfig,
    omni: np.ndarray,
    case: tuple[float, float, float, float, float],
    *,
    size: tuple[int, int] = SIZE,
) -> np.ndarray:
    start, end, pitch, exposure, _ = case
    ptz = Frame(render_ptz(world, rig.ptz.model(), q(start, pitch), 5.0, size=(960, 540)), 0, 5.0)
    dimmed = omni if exposure == 1.0 else np.asarray(cv2.convertScaleAbs(omni, alpha=exposure))
    return comp.compose(
        mode="predictive",
        ptz=ptz,
        omni=Frame(dimmed, 0),
        gimbal=turning(start, end, pitch),
        display_ns=NS,
        size=size,
    ).image


@pytest.mark.parametrize("case", CASES)
def test_the_fast_render_scores_as_before(
    world: World, rig: RigConfig, omni_image: np.ndarray, case: tuple[float, float, float, float, float]
) -> None:
    image = compose(Compositor(rig), world, rig, omni_image, case)
    _, end, pitch, _, before_db = case
    truth = render_ptz(world, rig.ptz.model(), q(end, pitch), 5.0, size=SIZE)
    assert cv2.PSNR(image, truth) == pytest.approx(before_db, abs=0.1)


def test_buffers_kept_between_composites_change_nothing(
    world: World, rig: RigConfig, omni_image: np.ndarray
) -> None:
    """One compositor through every case, two sizes and repeats gives what a fresh one gives each time."""
    kept = Compositor(rig)
    for size in (SIZE, (480, 270), SIZE):
        for case in CASES + CASES[:1]:
            fresh = compose(Compositor(rig), world, rig, omni_image, case, size=size)
            kept.reset()
            assert np.array_equal(compose(kept, world, rig, omni_image, case, size=size), fresh), (size, case)
            # The same grid again: its maps converted to fixed point once, then reused. The float maps
            # are rounded to 1/32 pixel a little differently: a few levels on a few per cent of the pixels.
            repeats = []
            for _ in range(2):
                kept.reset()
                repeats.append(compose(kept, world, rig, omni_image, case, size=size))
            assert np.array_equal(repeats[0], repeats[1]), (size, case)
            assert cv2.PSNR(repeats[0], fresh) > 55, (size, case)


def test_each_composite_is_a_new_image(world: World, rig: RigConfig, omni_image: np.ndarray) -> None:
    """A caller may keep a composite: the next one does not overwrite it."""
    comp = Compositor(rig)
    first = compose(comp, world, rig, omni_image, CASES[0])
    kept = first.copy()
    compose(comp, world, rig, omni_image, CASES[1])
    assert np.array_equal(first, kept)


@pytest.mark.parametrize(
    "example",
    [
        (CASES[0], (1280, 720), True),
        (CASES[4], (1280, 720), True),
        (CASES[2], (1280, 720), False),  # near the lenses' rim the omni resolves finer: every pixel
        (CASES[0], SIZE, False),
    ],
)
def test_the_omni_sampled_sparsely_scores_as_every_pixel(
    world: World,
    rig: RigConfig,
    omni_image: np.ndarray,
    example: tuple[tuple[float, float, float, float, float], tuple[int, int], bool],
) -> None:
    """Where an omni pixel spans two output pixels or more (1280x720 looking ahead), the omni is remapped
    once per 2 x 2 block and upsampled bicubically, and scores within 0.05 dB of remapping every pixel;
    where it spans fewer, every pixel is remapped."""
    case, size, sparse = example
    _, end, pitch, _, _ = case
    image = compose(Compositor(rig), world, rig, omni_image, case, size=size)
    full = compose(Compositor(rig, max_omni_stride=1), world, rig, omni_image, case, size=size)
    assert np.array_equal(image, full) is not sparse
    truth = render_ptz(world, rig.ptz.model(), q(end, pitch), 5.0, size=size)
    assert cv2.PSNR(image, truth) == pytest.approx(cv2.PSNR(full, truth), abs=0.05)


def test_runs_of_strips_merge_only_where_the_blend_keeps_every_pixel() -> None:
    run = ((0, 32), (600, 1280), (600, 640))
    same = ((32, 64), (600, 1280), (600, 640))
    shifted = ((64, 96), (616, 1280), (616, 656))  # 16 px further right: those 16 columns join the band
    far = ((96, 128), (700, 1280), (700, 740))  # 100 px: beyond the slack, a run of its own
    two = [((128, 160), (0, 40), (0, 40)), ((128, 160), (700, 1280), (700, 740))]
    merged = list(_merge_runs([[run], [same], [shifted], [far], two, [two[1]]], slack=32))
    assert merged == [((0, 96), (600, 1280), (600, 656)), far, *two, two[1]]
    # Columns one strip does not need join the band, which is then blended (weight 255: the PTZ kept).
    wide = ((32, 64), (570, 1280), None)
    assert list(_merge_runs([[run], [wide]], slack=32)) == [((0, 64), (570, 1280), (570, 640))]
    # ... but the band may not grow far past the runs' own: a long stretch of PTZ stays unblended.
    apart = [[((0, 32), (500, 1280), None)], [((32, 64), (530, 1250), None)]]
    assert list(_merge_runs(apart, slack=32)) == [apart[0][0], apart[1][0]]


def test_a_composite_predicts_for_the_time_it_will_be_seen(
    world: World, rig: RigConfig, omni_image: np.ndarray
) -> None:
    """With ``ahead_ns`` the gimbal's attitude is taken that much later than the time the composite is made
    (the time it reaches the eye): the view of a turn leads by that much, and its content age does not."""
    history = turning(0.0, 30.0, 0.0)  # 30° over one second
    ptz = Frame(render_ptz(world, rig.ptz.model(), q(0.0, 0.0), 5.0, size=(960, 540)), 0, 5.0)
    made_at = NS // 2

    def composite(ahead_ns: int) -> tuple[np.ndarray, float, float]:
        out = Compositor(rig).compose(
            mode="predictive",
            ptz=ptz,
            omni=Frame(omni_image, 0),
            gimbal=history,
            display_ns=made_at,
            size=SIZE,
            ahead_ns=ahead_ns,
        )
        return out.image, out.meta.rotation_deg, out.meta.content_age_s

    now_image, now_deg, now_age = composite(0)
    later_image, later_deg, later_age = composite(NS // 10)
    assert now_deg == pytest.approx(15.0, abs=0.1) and later_deg == pytest.approx(18.0, abs=0.1)
    assert later_age == now_age == pytest.approx(0.5)
    truth = render_ptz(world, rig.ptz.model(), q(18.0, 0.0), 5.0, size=SIZE)
    assert cv2.PSNR(later_image, truth) > cv2.PSNR(now_image, truth) + 3
    with pytest.raises(ValueError, match="ahead_ns"):
        composite(-1)


def test_the_ptz_warped_beside_the_omni_fill_gives_the_same_composite(
    world: World, rig: RigConfig, omni_image: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The PTZ warp runs on a worker thread while the caller fills the omni; the composite is the one the
    two in turn give, pixel for pixel, wherever the fill and the warp's box meet."""
    threads: list[str] = []
    warp = cv2.warpPerspective

    def recorded(*args: object, **kwargs: object) -> object:
        threads.append(threading.current_thread().name)
        return warp(*args, **kwargs)

    monkeypatch.setattr(cv2, "warpPerspective", recorded)
    parallel, serial = Compositor(rig), Compositor(rig, parallel=False)
    for size in (SIZE, (1280, 720)):
        for case in CASES:
            threads.clear()
            image = compose(parallel, world, rig, omni_image, case, size=size)
            assert threads and all(name.startswith("ptz-warp") for name in threads), (case, threads)
            threads.clear()
            in_turn = compose(serial, world, rig, omni_image, case, size=size)
            assert np.array_equal(image, in_turn), (size, case)
            assert threads == [threading.current_thread().name]
