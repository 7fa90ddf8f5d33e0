"""The compositor's modes, metadata and error handling, scored against the exact renderer."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from teleview.common.cameras import ZoomOutOfRange
from teleview.common.geometry import InvalidQuaternion, as_quat, quat_from_euler
from teleview.common.rig import OmniConfig, RigConfig
from teleview.ground.compositor import MODES, Compositor, Frame, FrameError, Motion
from teleview.ground.history import NS, AttitudeHistory, HistoryEmpty, TimeTooOld
from teleview.ground.predict import InspectionPlane
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import Plane, World, default_world

SIZE = (640, 360)


def q(yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    return quat_from_euler(math.radians(yaw_deg), math.radians(pitch_deg), 0.0)


def turning(start_deg: float, end_deg: float, pitch_deg: float = 0.0) -> AttitudeHistory:
    """The gimbal turning from ``start_deg`` at t=0 to ``end_deg`` at t=1 s, sampled at 100 Hz."""
    h = AttitudeHistory()
    for i in range(101):
        h.add(i * NS // 100, q(start_deg + (end_deg - start_deg) * i / 100, pitch_deg))
    return h


@pytest.fixture(scope="module")
def omni_frame(world: World, rig: RigConfig) -> Frame:
    return Frame(render_omni(world, rig.omni.camera(), rig.omni.r_bo(), rig.omni.t_bo()), 0)


def ptz_frame(world: World, rig: RigConfig, yaw_deg: float, focal: float = 5.0, pitch: float = 0.0) -> Frame:
    return Frame(render_ptz(world, rig.ptz.model(), q(yaw_deg, pitch), focal, size=(960, 540)), 0, focal)


def truth(world: World, rig: RigConfig, yaw_deg: float, focal: float = 5.0, pitch: float = 0.0) -> np.ndarray:
    return render_ptz(world, rig.ptz.model(), q(yaw_deg, pitch), focal, size=SIZE)


def test_every_mode_gives_an_image_and_metadata(world: World, rig: RigConfig, omni_frame: Frame) -> None:
    comp = Compositor(rig)
    ptz = ptz_frame(world, rig, 0)
    for mode in MODES:
        out = comp.compose(
            mode=mode, ptz=ptz, omni=omni_frame, gimbal=turning(0, 20), display_ns=NS, size=SIZE
        )
        assert out.image.shape == (SIZE[1], SIZE[0], 3) and out.image.dtype == np.uint8
        m = out.meta
        assert m.mode == mode and m.content_age_s == pytest.approx(1.0) and m.omni_age_s == pytest.approx(1.0)
        assert m.rotation_deg == pytest.approx(20.0, abs=1e-6)
        assert m.ptz_fraction + m.omni_fraction + m.empty_fraction == pytest.approx(1.0, abs=0.02)
        fractions = (m.ptz_fraction, m.omni_fraction, m.empty_fraction)
        assert all(type(f) is float for f in fractions), fractions  # the header's encoder takes no numpy


def test_predictive_fills_everything_and_beats_the_baselines(
    world: World, rig: RigConfig, omni_frame: Frame
) -> None:
    comp = Compositor(rig)
    ptz = ptz_frame(world, rig, 0)
    true_view = truth(world, rig, 30)
    scores = {}
    for mode in MODES:
        comp.reset()
        out = comp.compose(
            mode=mode, ptz=ptz, omni=omni_frame, gimbal=turning(0, 30), display_ns=NS, size=SIZE
        )
        scores[mode] = cv2.PSNR(out.image, true_view)
        if mode == "predictive":
            assert out.meta.empty_fraction == 0.0
            assert 0.35 < out.meta.omni_fraction < 0.65  # 30° of a 60° view comes from the omni
    assert scores["predictive"] > scores["delayed"] + 6
    assert scores["predictive"] > scores["warp-only"] + 3
    assert scores["predictive"] > 28


def test_no_motion_is_the_ptz_frame(world: World, rig: RigConfig, omni_frame: Frame) -> None:
    comp = Compositor(rig)
    ptz = ptz_frame(world, rig, 10)
    out = comp.compose(
        mode="predictive", ptz=ptz, omni=omni_frame, gimbal=turning(10, 10), display_ns=NS, size=SIZE
    )
    assert out.meta.omni_fraction == 0.0 and out.meta.ptz_fraction == 1.0
    assert cv2.PSNR(out.image, truth(world, rig, 10)) > 35


def test_the_fill_comes_from_the_back_lens_across_the_seam(
    world: World, rig: RigConfig, omni_frame: Frame
) -> None:
    """Looking sideways, the view straddles the two lenses; the fill is still the true view."""
    comp = Compositor(rig)
    ptz = ptz_frame(world, rig, 20)  # far from where the view ends up: all of it is omni fill
    out = comp.compose(
        mode="predictive", ptz=ptz, omni=omni_frame, gimbal=turning(20, 90), display_ns=NS, size=SIZE
    )
    assert out.meta.omni_fraction > 0.95 and out.meta.empty_fraction == 0.0
    assert cv2.PSNR(out.image, truth(world, rig, 90)) > 24


def test_gain_matches_a_darker_omni_to_the_ptz(world: World, rig: RigConfig, omni_frame: Frame) -> None:
    dark = Frame(cv2.convertScaleAbs(omni_frame.image, alpha=0.8), 0)
    comp = Compositor(rig)
    out = comp.compose(
        mode="predictive",
        ptz=ptz_frame(world, rig, 0),
        omni=dark,
        gimbal=turning(0, 30),
        display_ns=NS,
        size=SIZE,
    )
    assert out.meta.gain == pytest.approx((1.25, 1.25, 1.25), abs=0.04)
    true_view = truth(world, rig, 30)
    right = np.s_[:, SIZE[0] * 3 // 4 :]  # omni fill only
    assert abs(float(out.image[right].mean()) - float(true_view[right].mean())) < 3.0
    comp.reset()
    assert comp.compose(
        mode="warp-only",
        ptz=ptz_frame(world, rig, 0),
        omni=dark,
        gimbal=turning(0, 30),
        display_ns=NS,
        size=SIZE,
    ).meta.gain == (1.0, 1.0, 1.0)


def test_gain_is_measured_once_per_pair_of_frames(world: World, rig: RigConfig, omni_frame: Frame) -> None:
    """The display runs faster than the cameras: more composites of the same two frames leave the gain
    alone; a new omni frame with another exposure moves it."""
    comp = Compositor(rig)
    ptz = ptz_frame(world, rig, 0)
    dark = Frame(cv2.convertScaleAbs(omni_frame.image, alpha=0.8), 0)
    first = comp.compose(
        mode="predictive", ptz=ptz, omni=dark, gimbal=turning(0, 30), display_ns=NS, size=SIZE
    )
    assert first.meta.gain == pytest.approx((1.25, 1.25, 1.25), abs=0.04)
    comp._predictive.exposure.gain = np.ones(3)  # were the pair measured again, the gain would move back up
    again = comp.compose(
        mode="predictive", ptz=ptz, omni=dark, gimbal=turning(0, 25), display_ns=NS, size=SIZE
    )
    assert again.meta.gain == (1.0, 1.0, 1.0)
    brighter = Frame(cv2.convertScaleAbs(omni_frame.image, alpha=0.9), 1)
    moved = comp.compose(
        mode="predictive", ptz=ptz, omni=brighter, gimbal=turning(0, 30), display_ns=NS, size=SIZE
    )
    assert moved.meta.gain[0] > 1.02  # measured again: 0.7 x 1.0 + 0.3 x 1.11


def test_the_gain_is_measured_without_a_composite_as_a_composite_measures_it(
    world: World, rig: RigConfig, omni_frame: Frame
) -> None:
    """When only the pages compose, the ground measures the gain on each new pair all the same."""
    dark = Frame(cv2.convertScaleAbs(omni_frame.image, alpha=0.8), 0)
    ptz = ptz_frame(world, rig, 0)
    comp = Compositor(rig)
    assert comp.measure_gain(ptz=ptz, omni=dark, gimbal=turning(0, 30))
    measured = tuple(comp.gain)
    assert measured == pytest.approx((1.25, 1.25, 1.25), abs=0.04)
    composed = Compositor(rig).compose(
        mode="predictive", ptz=ptz, omni=dark, gimbal=turning(0, 30), display_ns=NS, size=SIZE
    )
    assert measured == pytest.approx(composed.meta.gain, abs=0.02)
    comp._predictive.exposure.gain = np.ones(3)  # the same pair again is not measured again
    assert not comp.measure_gain(ptz=ptz, omni=dark, gimbal=turning(0, 30))
    assert tuple(comp.gain) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("plane_m", [3.0, 6.0])
def test_a_drifting_vehicle_is_predicted_through_the_plane(rig: RigConfig, plane_m: float) -> None:
    """0.5 m of lateral drift during a 1 s delay while the gimbal pans 10°, the plane at 3 and 6 m: the
    view moved through the plane beats the rotation alone by 6 dB and more against the true view from
    where the vehicle is at display time (issue 31's warp and fill, offline)."""
    world = default_world(plane_distance_m=plane_m)
    plane = InspectionPlane(distance_m=plane_m)
    capture = np.array([0.0, -0.5, 0.0])  # where the PTZ was, from where it is now
    ptz = Frame(render_ptz(world, rig.ptz.model(), q(0), 5.0, size=(960, 540), centre=capture), 0, 5.0)
    omni_at = capture + rig.omni.t_bo()
    omni = Frame(render_omni(world, rig.omni.camera(), rig.omni.r_bo(), omni_at), 0)
    true_view = render_ptz(world, rig.ptz.model(), q(10), 5.0, size=SIZE)
    scores = {}
    for name, motion in (("translation", Motion(tuple(capture), tuple(capture))), ("rotation only", None)):
        out = Compositor(rig, plane=plane).compose(
            mode="predictive",
            ptz=ptz,
            omni=omni,
            gimbal=turning(0, 10),
            display_ns=NS,
            size=SIZE,
            motion=motion,
        )
        scores[name] = float(cv2.PSNR(out.image, true_view))
    print(
        f"plane at {plane_m:g} m, PSNR dB against the true view:", {k: round(v, 1) for k, v in scores.items()}
    )
    assert scores["translation"] >= scores["rotation only"] + 6.0, scores
    if plane_m == 6.0:
        assert scores["translation"] >= 28.0, scores


def test_parallax_through_the_inspection_plane(rig: RigConfig) -> None:
    """With the plane 2 m ahead and the omni 30 cm away, knowing the plane makes the fill line up."""
    plane_world = default_world(plane_distance_m=2.0)
    near = RigConfig(omni=OmniConfig(t_bo_m=(-0.1, -0.3, -0.1)))
    omni = Frame(render_omni(plane_world, near.omni.camera(), near.omni.r_bo(), near.omni.t_bo()), 0)
    ptz = Frame(render_ptz(plane_world, near.ptz.model(), q(0), 5.0, size=(960, 540)), 0, 5.0)
    true_view = render_ptz(plane_world, near.ptz.model(), q(40), 5.0, size=SIZE)
    scores = {}
    for name, plane in [("plane", InspectionPlane(distance_m=2.0)), ("rotation", None)]:
        out = Compositor(near, plane=plane).compose(
            mode="predictive", ptz=ptz, omni=omni, gimbal=turning(0, 40), display_ns=NS, size=SIZE
        )
        scores[name] = cv2.PSNR(out.image, true_view)
    assert scores["plane"] > scores["rotation"] + 3


def test_plane_geometry_is_validated() -> None:
    with pytest.raises(ValueError, match="positive"):
        InspectionPlane(distance_m=0.0)
    with pytest.raises(ValueError, match="unit vector"):
        InspectionPlane(normal=(1.0, 1.0, 0.0), distance_m=3.0)
    with pytest.raises(ValueError, match="positive"):
        Plane(distance_m=-1.0)


def test_bad_input_names_the_problem_and_the_loop_survives(
    world: World, rig: RigConfig, omni_frame: Frame
) -> None:
    comp = Compositor(rig)
    history = turning(0, 20)
    good = ptz_frame(world, rig, 0)
    kwargs = {"omni": omni_frame, "gimbal": history, "display_ns": NS, "size": SIZE}
    bad_calls: list[tuple[dict[str, object], type[Exception], str]] = [
        ({"ptz": Frame(good.image[:, :, 0], 0, 5.0)}, FrameError, r"ptz frame: expected shape \(H, W, 3\)"),
        (
            {"ptz": Frame(good.image.astype(np.float32), 0, 5.0)},
            FrameError,
            "ptz frame: expected dtype uint8",
        ),
        ({"ptz": Frame(good.image[:, :500], 0, 5.0)}, FrameError, "aspect ratio"),
        ({"ptz": Frame([[1, 2]], 0, 5.0)}, FrameError, "expected a numpy array"),  # type: ignore[arg-type]
        ({"ptz": Frame(good.image, 0, None)}, FrameError, "missing focal length"),
        ({"ptz": Frame(good.image, 0, 70.0)}, ZoomOutOfRange, "zoom 70.0 mm is outside"),
        ({"ptz": good, "zoom_mm": 2.0}, ZoomOutOfRange, "zoom 2.0 mm is outside"),
        ({"ptz": Frame(good.image, -5 * NS, 5.0)}, TimeTooOld, "before the oldest attitude sample"),
        ({"ptz": good, "omni": Frame(omni_frame.image[:100], 0)}, FrameError, "omni frame"),
        ({"ptz": good, "mode": "magic"}, ValueError, "unknown compositor mode 'magic'"),
        ({"ptz": good, "size": (0, 10)}, ValueError, "output size"),
        ({"ptz": good, "gimbal": AttitudeHistory()}, HistoryEmpty, "empty"),
    ]
    survived = 0
    for override, error, message in bad_calls:
        call = {"mode": "predictive", **kwargs, **override}
        with pytest.raises(error, match=message):
            comp.compose(**call)  # type: ignore[arg-type]
        out = comp.compose(mode="predictive", ptz=good, **kwargs)  # type: ignore[arg-type]
        survived += out.image.shape == (SIZE[1], SIZE[0], 3)
    assert survived == len(bad_calls)


def test_zero_quaternion_is_refused_by_name() -> None:
    with pytest.raises(InvalidQuaternion, match="zero"):
        as_quat([0.0, 0.0, 0.0, 0.0])
    h = AttitudeHistory()
    assert not h.add(0, [0.0, 0.0, 0.0, 0.0])
    assert h.rejected["zero"] == 1
