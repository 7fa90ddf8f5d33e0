"""The display: composites on the ground's own clock (and just after an attitude sample, and at once on a
command), made by the compositor from the pictures shown, then encoded and published on their own thread
while the next is made (``view/composite``, and ``view/delayed`` while someone watches it)."""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
import zenoh

from teleview.common import messages
from teleview.common.geometry import Quat, euler_from_quat
from teleview.common.handoff import Delay, InOrder
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Composite, Compositor, Frame, FrameError, Motion
from teleview.ground.history import AttitudeHistory, HistoryError
from teleview.ground.ingest import Arrivals, Arrived
from teleview.ground.pacing import DisplayClock, RenderPacer
from teleview.ground.plane_tracker import PlaneTracker
from teleview.ground.positions import PositionHistory
from teleview.ground.predict import InspectionPlane
from teleview.ground.shown import Shown
from teleview.ground.stages import FrameTimes, StageCpu, StageStats

if TYPE_CHECKING:
    from teleview.ground.rerun_log import RerunLogger

STALE_AFTER_S = 2.0
View = Literal["composite", "delayed"]


@dataclass(frozen=True)
class DisplaySettings:
    """``mode``: the composite's (the delayed view is always ``delayed``); ``ahead_ns``: how far past
    the time it is made a composite predicts; ``delay``: the display delay (the ground's one), for the
    stale mark."""

    size: tuple[int, int]
    mode: str
    jpeg_quality: int
    ahead_ns: int
    delay: Delay
    render_on_attitude: bool
    #: The configured inspection plane's distance (m; None: only a rangefinder's).
    plane_m: float | None = None


@dataclass(frozen=True)
class _Composed:
    """A composite on its way from the display loop to the encoder: the image and what its header says."""

    view: View
    mode: str
    out: Composite
    ptz: Frame
    omni: Frame | None
    seq: int  # the newest attitude sample's number when it was composed
    arrival: int  # that sample's arrival (ground clock)
    display_ns: int
    times: dict[str, FrameTimes | None]
    moving: _Moving | None = None


@dataclass(frozen=True)
class _Moving:
    """How a composite was predicted through the vehicle's motion (None: only turned), and why."""

    motion: Motion | None
    translation: str
    speed_m_s: float | None
    position_m: tuple[float, float, float] | None = None


def _moving_plane_m(moving: _Moving | None) -> float | None:
    """The distance of the plane a composite was moved through (None: it was only turned)."""
    plane = None if moving is None or moving.motion is None else moving.motion.plane
    return None if plane is None else round(plane.distance_m, 3)


def quat_tuple(q: Quat) -> tuple[float, float, float, float]:
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def watched(pub: zenoh.Publisher) -> bool:
    """Whether a subscriber matches ``pub`` (the stubs say bool; the binding returns a MatchingStatus)."""
    status: object = pub.matching_status
    return bool(getattr(status, "matching", status))


class Display:
    """The render loop and the encode loop; :meth:`bind` gives it its publishers before they start."""

    def __init__(
        self,
        rig: RigConfig,
        settings: DisplaySettings,
        *,
        shown: Shown,
        arrivals: Arrivals,
        history: AttitudeHistory,
        body: AttitudeHistory,
        positions: PositionHistory,
        pacer: RenderPacer,
        cpu: StageCpu,
        rerun: RerunLogger | None = None,
    ) -> None:
        self.rig, self.settings = rig, settings
        self.shown, self.arrivals, self.history, self.body = shown, arrivals, history, body
        self.pacer, self.cpu, self.rerun = pacer, cpu, rerun
        self.positions = positions
        plane = None if settings.plane_m is None else InspectionPlane(distance_m=settings.plane_m)
        self.compositor = Compositor(rig, plane=plane)
        #: The plane's distance measured from the PTZ's own motion, where the prior is wrong.
        self.plane_tracker = PlaneTracker(
            self.compositor.ptz_model, history, positions, self.compositor.plane
        )
        #: How the last composite was predicted through the vehicle's motion: the plane's source, or
        #: why it was only turned (:meth:`PositionHistory.motion`).
        self.translation = "no pose"
        self.stage_stats = StageStats()
        self.latencies_ms: deque[float] = deque(maxlen=4096)
        self.compose_ms: deque[float] = deque(maxlen=4096)  # the compositor's own wall time per composite
        self.errors: Counter[str] = Counter()
        self.published = 0
        self.gains_measured = 0  # pairs whose exposure gain was measured without a composite
        self._seq = 0
        # One place: the display loop composes the next while the encoder thread encodes this one, and a
        # display loop that outruns its encoder is held back by it (which the pacer then sees).
        self._to_encoder: InOrder[_Composed] = InOrder(limit=1, block=True)
        self._pub: dict[View, zenoh.Publisher] = {}

    def bind(self, composite: zenoh.Publisher, delayed: zenoh.Publisher) -> None:
        self._pub = {"composite": composite, "delayed": delayed}

    def pictures_wanted(self) -> bool:
        """Whether the display needs every decoded picture: a composite or the delayed view watched, or the
        rerun viewer (else only pages compose, from the video itself)."""
        if not self._pub or self.rerun is not None:
            return True
        return watched(self._pub["composite"]) or watched(self._pub["delayed"])

    def close(self) -> None:
        """Ends the render loop's wait, and the encode loop once it has published what it holds."""
        self.arrivals.close()
        self._to_encoder.close()

    # -- composing -------------------------------------------------------------------------------------
    def _wait_for_tick(self, clock: DisplayClock, stop: threading.Event, seen: Arrived) -> Arrived:
        """Until the display clock, an attitude sample or a command says compose; what had arrived then
        (``seen``: what had arrived at the last composite)."""
        arrived = self.arrivals.peek() or seen
        while not stop.is_set():
            wait_ns = clock.wait_ns(
                time.monotonic_ns(),
                self.pacer.interval_ns,
                attitude_ns=arrived.attitude_mono_ns,
                command=arrived.commands != seen.commands,
            )
            if wait_ns == 0:
                break
            arrived = self.arrivals.take(wait_ns / 1e9) or arrived
        return arrived

    def render_loop(self, stop: threading.Event) -> None:
        """Composites at the display rate, slowed by the pacer when composing costs more than its share of
        the machine. With ``render_on_attitude`` each starts just after an attitude sample near its tick
        arrives, and at once on a command (:class:`DisplayClock`)."""
        clock = DisplayClock(sync=self.settings.render_on_attitude, start_ns=time.monotonic_ns())
        last_ptz: Frame | None = None
        last_offered: Frame | None = None
        arrived = Arrived()
        while not stop.is_set():
            arrived = self._wait_for_tick(clock, stop, arrived)
            seq, arrival = arrived.attitude_seq, arrived.attitude_arrival_ns
            started = time.monotonic_ns()
            clock.started(started, self.pacer.interval_ns)
            ptz, omni, times = self.shown.snapshot()
            if ptz is None or len(self.history) == 0:
                continue
            if ptz is not last_offered and len(self.positions):
                self.plane_tracker.offer(ptz)
                last_offered = ptz
            # Nobody watching (no subscriber, no rerun): no composite to make, and the CPU stays free.
            if watched(self._pub["composite"]) or self.rerun is not None:
                self._render("composite", ptz, omni, seq, arrival, times=times)
            elif omni is not None:  # the pages compose: they still need the gain, from each new pair
                self._measure_gain(ptz, omni)
            # The delayed view changes only with a new PTZ frame, and is made only while someone watches it.
            if ptz is not last_ptz and watched(self._pub["delayed"]):
                self._render("delayed", ptz, omni, seq, arrival, times=times)
                last_ptz = ptz
            self.pacer.record(time.monotonic_ns() - started)
            self.pacer.update_pressure()

    def _render(
        self,
        view: View,
        ptz: Frame,
        omni: Frame | None,
        seq: int,
        arrival: int,
        *,
        times: dict[str, FrameTimes | None],
    ) -> None:
        display = time.time_ns()
        mode = self.settings.mode if view == "composite" else "delayed"
        motion = None
        if view == "composite":
            motion, self.translation = self.positions.motion(
                ptz_capture_ns=ptz.capture_ns,
                omni_capture_ns=None if omni is None else omni.capture_ns,
                display_ns=display + self.settings.ahead_ns,
                plane=self.compositor.plane,
                now_ns=display,
            )
            motion, self.translation = self.plane_tracker.apply(
                motion, display + self.settings.ahead_ns, self.translation
            )
        try:
            with self.cpu.stage("compose"):
                started = time.perf_counter_ns()
                out = self.compositor.compose(
                    mode=mode,
                    ptz=ptz,
                    omni=omni,
                    gimbal=self.history,
                    display_ns=display,
                    size=self.settings.size,
                    body=self.body if len(self.body) else None,
                    ahead_ns=self.settings.ahead_ns if view == "composite" else 0,
                    motion=motion,
                )
                if view == "composite":
                    self.compose_ms.append((time.perf_counter_ns() - started) / 1e6)
        except (HistoryError, FrameError, ValueError, cv2.error) as exc:  # counted; the loop goes on
            self.errors[type(exc).__name__] += 1
            return
        moving = None
        if view == "composite":
            moving = _Moving(motion, self.translation, self._speed(), self._position(display))
        self._to_encoder.put(_Composed(view, mode, out, ptz, omni, seq, arrival, display, times, moving))

    def _position(self, display_ns: int) -> tuple[float, float, float] | None:
        """Where the vehicle is predicted to be when the composite is seen."""
        try:
            p = self.positions.at(display_ns + self.settings.ahead_ns)
        except HistoryError:
            return None
        return (round(float(p[0]), 4), round(float(p[1]), 4), round(float(p[2]), 4))

    def _speed(self) -> float | None:
        try:
            return float(np.linalg.norm(self.positions.velocity()))
        except HistoryError:
            return None

    def _measure_gain(self, ptz: Frame, omni: Frame) -> None:
        try:
            with self.cpu.stage("compose"):
                body = self.body if len(self.body) else None
                if self.compositor.measure_gain(ptz=ptz, omni=omni, gimbal=self.history, body=body):
                    self.gains_measured += 1
        except (HistoryError, FrameError, ValueError, cv2.error) as exc:  # counted; the loop goes on
            self.errors[type(exc).__name__] += 1

    # -- publishing ------------------------------------------------------------------------------------
    def encode_loop(self) -> None:
        """Encodes and publishes each composite the display loop hands over, while it makes the next."""
        while items := self._to_encoder.take():
            for item in items:
                self._publish(item)

    def _stages(self, item: _Composed, published_ns: int) -> dict[str, dict[str, float]]:
        """The stage times of the very frames this composite shows."""
        shown = {"ptz": item.ptz, "omni": item.omni}
        return {
            camera: t.stages_ms(item.display_ns, published_ns)
            for camera, t in item.times.items()
            if t is not None and (f := shown[camera]) is not None and t.capture_ns == f.capture_ns
        }

    def _header(
        self, item: _Composed, published_ns: int, stages: dict[str, dict[str, float]]
    ) -> messages.CompositeHeader:
        m = item.out.meta
        # The attitude the composite was made for; the delayed view shows its frame's capture attitude (as
        # the history had it then: by now the history may have let it go, after an outage).
        q = m.q_display if item.view == "composite" else m.q_capture
        yaw, pitch, _ = euler_from_quat(q)
        size = self.settings.size
        return messages.CompositeHeader(
            seq=self._seq,
            view=item.view,
            mode=item.mode,
            display_ns=item.display_ns,
            publish_ns=published_ns,
            ptz_capture_ns=m.ptz_capture_ns,
            omni_capture_ns=m.omni_capture_ns,
            content_age_s=m.content_age_s,
            rotation_deg=m.rotation_deg,
            ptz_fraction=m.ptz_fraction,
            omni_fraction=m.omni_fraction,
            empty_fraction=m.empty_fraction,
            predicting=item.view == "composite" and item.mode != "delayed",
            stale=m.content_age_s > self.settings.delay.seconds + STALE_AFTER_S or m.extrapolation_clamped,
            attitude_seq=item.seq,
            attitude_arrival_ns=item.arrival,
            yaw_deg=math.degrees(yaw),
            pitch_deg=math.degrees(pitch),
            width=size[0],
            height=size[1],
            ptz_stages_ms=stages.get("ptz", {}),
            omni_stages_ms=stages.get("omni", {}),
            render_hz=round(self.pacer.rate_hz, 1),
            q_display=quat_tuple(m.q_display),
            q_capture=quat_tuple(m.q_capture),
            ahead_ns=self.settings.ahead_ns if item.view == "composite" else 0,
            zoom_mm=item.ptz.focal_mm,
            ptz_seq=item.ptz.seq,
            omni_seq=0 if item.omni is None else item.omni.seq,
            quality=self.shown.qualities(),
            speed_m_s=None
            if item.moving is None or item.moving.speed_m_s is None
            else round(item.moving.speed_m_s, 3),
            plane_m=_moving_plane_m(item.moving),
            translation="" if item.moving is None else item.moving.translation,
            position_m=None if item.moving is None else item.moving.position_m,
        )

    def _publish(self, item: _Composed) -> None:
        with self.cpu.stage("encode"):
            quality = [cv2.IMWRITE_JPEG_QUALITY, self.settings.jpeg_quality]
            ok, jpeg = cv2.imencode(".jpg", item.out.image, quality)
        if not ok:
            self.errors["encode"] += 1
            return
        self._seq += 1
        published = time.time_ns()
        stages = self._stages(item, published)
        if item.view == "composite":
            for camera, st in stages.items():
                self.stage_stats.add(camera, st)
        header = self._header(item, published, stages)
        with self.cpu.stage("publish"):
            self._pub[item.view].put(jpeg.tobytes(), attachment=messages.encode(header))
        if item.view == "composite":
            self._count_composite(item, jpeg.tobytes(), published)

    def _count_composite(self, item: _Composed, jpeg: bytes, published_ns: int) -> None:
        self.published += 1
        arrival = item.arrival
        latency_ms = (published_ns - arrival) / 1e6 if arrival else 0.0
        if arrival:
            self.latencies_ms.append(latency_ms)
        if self.rerun is not None:
            ptz, m = item.ptz, item.out.meta
            k_out = self.compositor.ptz_model.intrinsics(
                ptz.focal_mm or self.rig.ptz.focal_min_mm, self.settings.size
            )
            self.rerun.composite(
                jpeg,
                display_ns=item.display_ns,
                latency_ms=latency_ms,
                content_age_s=m.content_age_s,
                q_display=m.q_display,
                k_out=k_out,
                omni_width=None if item.omni is None else item.omni.image.shape[1],
            )
