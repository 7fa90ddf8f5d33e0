"""``teleview ground``: the live predictive display (DESIGN §2, §4).

Subscribes to the vehicle's frames (newest wins) and attitude, maps onboard times to the ground clock
through the ``clock`` queryable, keeps the attitude history, and runs the compositor on its own display
clock (and at once on a new attitude sample), publishing ``view/composite`` and ``view/delayed``. JPEG
decoding runs off the render thread. ``delay_s`` holds frames until they are that old (the seed's
experimental condition); attitude is never held.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
import zlib
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import cv2
import msgspec
import numpy as np
import zenoh

from teleview.common import annexb, chunks, keys, messages
from teleview.common.clock import ClockOffsetEstimator
from teleview.common.devices import SimGimbal
from teleview.common.geometry import euler_from_quat
from teleview.common.memory import MemoryReturner
from teleview.common.peers import PeerWatch
from teleview.common.rig import RigConfig
from teleview.common.session import (
    ATTITUDE,
    COMMANDS,
    FRAMES,
    HOUSEKEEPING,
    close_session,
    open_session,
    publisher,
)
from teleview.ground.composite import Composite, Compositor, Frame, FrameError
from teleview.ground.frame_queue import FrameQueue, Received
from teleview.ground.handoff import Handoff
from teleview.ground.history import AttitudeHistory, Commanded, HistoryError
from teleview.ground.link_report import ReceptionStats
from teleview.ground.pacing import CpuPressure, DisplayClock, RenderPacer
from teleview.ground.stages import FrameTimes, StageCpu, StageStats
from teleview.ground.video_decoder import StreamDecoder

if TYPE_CHECKING:
    from teleview.ground.rerun_log import RerunLogger

log = logging.getLogger("teleview.ground")
MAX_FRAME_BYTES = 8 * 1024 * 1024
CLOCK_PERIOD_S = 0.5
#: Longer than any link's round trip (a satellite link's is over a second): a late reply still counts.
CLOCK_TIMEOUT_S = 5.0
#: The query period until the clock estimate has all the exchanges it averages.
CLOCK_START_S = 0.05
#: How often the onboard service hears how its video arrives.
FEEDBACK_PERIOD_S = 0.5
#: How far ahead of the ground clock a capture stamp may be before it is refused as a bad stamp.
FUTURE_TOLERANCE_NS = 2_000_000_000
#: Attitude samples remembered to recognise a repeat (a few seconds at 100 Hz).
RECENT_ATTITUDE = 512
STALE_AFTER_S = 2.0


#: How far past the time it is made a composite predicts the gimbal: the time from composing to the
#: operator's page painting it (encode, publish, the page's decode and paint: ~30 ms on loopback,
#: ``teleview bench motion-to-photon``), so the view shows where the camera points when it is seen.
AHEAD_S = 0.03


@dataclass(frozen=True)
class _Composed:
    """A composite on its way from the display loop to the encoder: the image and what its header says."""

    view: Literal["composite", "delayed"]
    mode: str
    out: Composite
    ptz: Frame
    omni: Frame | None
    seq: int  # the newest attitude sample's number when it was composed
    arrival: int  # that sample's arrival (ground clock)
    display_ns: int
    times: dict[str, FrameTimes | None]


class GroundService:
    def __init__(
        self,
        rig: RigConfig,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        delay_s: float = 0.0,
        rate_hz: float = 60.0,
        size: tuple[int, int] = (1280, 720),
        on_attitude: bool = True,
        jpeg_quality: int = 80,
        mode: str = "predictive",
        rerun: RerunLogger | None = None,
        ahead_s: float = AHEAD_S,
        feed_forward: bool = True,
    ) -> None:
        if not 0 <= ahead_s <= 0.2:
            raise ValueError(f"look-ahead must be within 0..0.2 s, got {ahead_s}")
        if not 0 <= delay_s <= 10:
            raise ValueError(f"display delay must be within 0..10 s, got {delay_s}")
        if not 1 <= rate_hz <= 240:
            raise ValueError(f"display rate must be within 1..240 Hz, got {rate_hz}")
        self.rig = rig
        self.vehicle = rig.vehicle
        self._connect, self._listen = list(connect), list(listen)
        self.delay_ns = int(delay_s * 1e9)
        self.ahead_ns = int(ahead_s * 1e9)
        # The gimbal's response to a command, for the views between the command and the samples showing it.
        # A gimbal the rig does not model (a real one) is taken to respond as the simulated one's defaults.
        gimbal = rig.onboard.gimbal if isinstance(rig.onboard.gimbal, SimGimbal) else SimGimbal()
        self.feed_forward = feed_forward
        self.gimbal_lag_s = gimbal.lag_s
        self.gimbal_rate_limit = gimbal.rate_limit_deg_s
        self.command_hold_ns = int(rig.onboard.command_timeout_s * 1e9)
        self.rate_hz = rate_hz
        self.pacer = RenderPacer(rate_hz, pressure=CpuPressure())
        self.stage_stats = StageStats()
        self.cpu = StageCpu()  # CPU time per stage: ingest, decode, compose, encode, publish
        self.size = size
        self.render_on_attitude = on_attitude
        self.jpeg_quality = jpeg_quality
        self.mode = mode
        self.rerun = rerun
        self.compositor = Compositor(rig)
        self.history = AttitudeHistory(duration_s=max(10.0, delay_s + 5.0))
        self.body = AttitudeHistory(duration_s=max(10.0, delay_s + 5.0))
        self.clock = ClockOffsetEstimator()
        limit = max(4, math.ceil(delay_s * 60 * 1.5) + 4)
        self._queues = {"ptz": FrameQueue(limit), "omni": FrameQueue(limit)}
        self._decoders = {
            cam: StreamDecoder(cam, functools.partial(self._request_keyframe, cam)) for cam in ("ptz", "omni")
        }
        self._pub_keyframe: dict[str, zenoh.Publisher] = {}
        self.reception = {"ptz": ReceptionStats(), "omni": ReceptionStats()}
        self.attitude_reception = ReceptionStats()
        self._recent_attitude: set[tuple[int, int]] = set()
        self._recent_order: deque[tuple[int, int]] = deque()
        self._assemblers = {"ptz": chunks.Assembler(), "omni": chunks.Assembler()}
        self._frames: dict[str, Frame | None] = {"ptz": None, "omni": None}
        self._frame_headers: dict[str, messages.FrameHeader | None] = {"ptz": None, "omni": None}
        self._times: dict[str, FrameTimes | None] = {"ptz": None, "omni": None}
        self._jpegs: dict[str, bytes] = {}
        self._lock = threading.Lock()
        self._wake = threading.Condition()
        self._to_encoder: Handoff[_Composed] = Handoff()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self.session: zenoh.Session | None = None
        self.rejected: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.published = 0
        self._seq = 0
        self._last_attitude: tuple[int, int, int] = (0, 0, 0)  # seq, arrival ns (ground), capture ns (ground)
        self._attitude_mono_ns = 0  # when the newest attitude sample arrived (monotonic)
        self._new_command = False
        self._new_frame = False
        self.latencies_ms: deque[float] = deque(maxlen=4096)
        self.compose_ms: deque[float] = deque(maxlen=4096)  # the compositor's own wall time per composite
        self.errors: Counter[str] = Counter()

    # -- wiring ----------------------------------------------------------------------------------------
    def start(self) -> None:
        self.session = session = open_session(connect=self._connect, listen=self._listen)
        v = self.vehicle
        self._pub_composite = publisher(session, keys.view(v, "composite"), FRAMES)
        self._pub_delayed = publisher(session, keys.view(v, "delayed"), FRAMES)
        self._pub_health = publisher(session, keys.health(v, "ground"), HOUSEKEEPING)
        self._pub_feedback = publisher(session, keys.link_feedback(v), ATTITUDE)
        self._pub_keyframe = {
            cam: publisher(session, keys.keyframe_request(v, cam), COMMANDS) for cam in ("ptz", "omni")
        }
        self._declared += [
            session.liveliness().declare_token(keys.health(v, "ground")),
            *(
                session.declare_subscriber(
                    keys.camera(v, cam, codec), functools.partial(self._on_frame, cam, codec)
                )
                for cam in ("ptz", "omni")
                for codec in keys.CODECS
            ),
            session.declare_subscriber(keys.gimbal_attitude(v), self._on_attitude),
            session.declare_subscriber(keys.body_attitude(v), self._on_body),
            session.declare_subscriber(keys.gimbal_cmd(v), self._on_command),
        ]
        self.peers = PeerWatch(session, self._connect, name=f"ground {v}", log=log)
        self.peers.start()
        for target, name in [
            (self._clock_loop, "clock"),
            (self._decode_loop, "decode"),
            (self._render_loop, "render"),
            (self._encode_loop, "encode"),
            (self._health_loop, "health"),
        ]:
            thread = threading.Thread(target=target, name=f"ground-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        log.info(
            "ground %s: up (listen %s, connect %s, delay %.2f s)",
            v,
            self._listen or "-",
            self._connect or "-",
            self.delay_ns / 1e9,
        )

    def close(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        self._to_encoder.close()
        for thread in self._threads:
            thread.join(3.0)
        if self.session is not None:
            self.peers.close()
        close_session(self.session, self._declared)
        self.session = None
        if self.rerun is not None:  # after the threads that log to it have stopped
            self.rerun.close()
        log.info("ground %s: stopped", self.vehicle)

    # -- inputs ----------------------------------------------------------------------------------------
    def _to_ground(self, onboard_ns: int) -> int:
        return self.clock.to_local(onboard_ns)

    def _on_frame(self, camera: str, codec: str, sample: zenoh.Sample) -> None:
        with self.cpu.stage("ingest"):
            self._take_frame(camera, codec, sample)

    def _take_frame(self, camera: str, codec: str, sample: zenoh.Sample) -> None:
        arrival = time.time_ns()
        payload = sample.payload.to_bytes()
        attachment = sample.attachment
        if len(payload) > MAX_FRAME_BYTES:
            self.rejected[f"{camera}_too_large"] += 1
            return
        if attachment is None:
            self.rejected[f"{camera}_no_header"] += 1
            return
        try:
            header = messages.decode(attachment.to_bytes(), messages.FrameHeader)
        except messages.MessageError as exc:
            self.rejected[f"{camera}_{exc.reason}"] += 1
            return
        if header.camera != camera or header.codec != codec:  # the key says which camera and codec
            self.rejected[f"{camera}_malformed"] += 1
            return
        try:
            whole = self._assemblers[camera].add(header, payload)
        except chunks.ChunkError as exc:
            self.rejected[f"{camera}_{exc.reason}"] += 1
            return
        if whole is None:
            return  # more pieces to come
        header, payload = whole
        if header.repeat:  # a still camera's picture again: a new capture time and nothing else
            looks_right = codec != "jpeg" and not payload
        elif codec == "jpeg":
            looks_right = payload.startswith(b"\xff\xd8")
        else:
            looks_right = annexb.starts_with_start_code(payload)
        if header.width <= 0 or header.height <= 0 or len(payload) > MAX_FRAME_BYTES or not looks_right:
            self.rejected[f"{camera}_malformed"] += 1
            return
        if header.crc32 is not None and zlib.crc32(payload) != header.crc32:
            self.rejected[f"{camera}_damaged"] += 1  # the decoder sees the gap this leaves
            return
        capture = self._to_ground(header.capture_ns)
        if self._from_the_future(capture):
            self.rejected[f"{camera}_future"] += 1  # it would hold back every real frame behind it
            return
        if self._older_than_shown(camera, capture):
            self.rejected[f"{camera}_out_of_order"] += 1  # late: a newer frame is already on display
            return
        self.received[camera] += 1
        self.reception[camera].add(time.time_ns(), capture, len(payload), header.seq)
        self._queues[camera].put(
            Received(header, capture, payload, self._to_ground(header.publish_ns), arrival)
        )
        if self.rerun is not None:
            self.rerun.frame(camera, payload, capture)
        with self._wake:
            self._new_frame = True
            self._wake.notify_all()

    def _attitude(self, sample: zenoh.Sample, kind: str) -> messages.AttitudeSample | None:
        try:
            msg = messages.decode(sample.payload.to_bytes(), messages.AttitudeSample)
        except messages.MessageError as exc:
            self.rejected[f"{kind}_{exc.reason}"] += 1
            return None
        return msg

    def _on_command(self, sample: zenoh.Sample) -> None:
        """A gimbal command heard on its way to the vehicle: the view follows the gimbal's response to it
        before the attitude samples show it (a rate set-point; an angle one clears it)."""
        try:
            cmd = messages.decode(sample.payload.to_bytes(), messages.GimbalCommand)
        except messages.MessageError as exc:
            self.rejected[f"command_{exc.reason}"] += 1
            return
        if cmd.mode != "rate" or not self.feed_forward:
            self.history.command(None)
            return
        limit = self.gimbal_rate_limit
        self.history.command(
            Commanded(
                t_ns=time.time_ns(),
                yaw_deg_s=max(-limit, min(limit, cmd.yaw)),
                pitch_deg_s=max(-limit, min(limit, cmd.pitch)),
                lag_s=self.gimbal_lag_s,
                hold_ns=self.command_hold_ns,
            )
        )
        with self._wake:  # shown at once
            self._new_command = True
            self._wake.notify_all()

    def _on_attitude(self, sample: zenoh.Sample) -> None:
        with self.cpu.stage("ingest"):
            self._take_attitude(sample)

    def _take_attitude(self, sample: zenoh.Sample) -> None:
        arrival = time.time_ns()
        msg = self._attitude(sample, "attitude")
        if msg is None:
            return
        # A repeat is the same sample from the sender (its number and stamp), whatever the clock offset
        # estimate has become since the first copy came: compare before mapping to the ground clock.
        identity = (msg.seq, msg.capture_ns)
        if identity in self._recent_attitude:
            self.rejected["attitude_duplicate"] += 1
            return
        self._recent_attitude.add(identity)
        self._recent_order.append(identity)
        if len(self._recent_order) > RECENT_ATTITUDE:
            self._recent_attitude.discard(self._recent_order.popleft())
        capture = self._to_ground(msg.capture_ns)
        if self._from_the_future(capture):
            self.rejected["attitude_future"] += 1  # it would push every real sample out of the history
            return
        self.attitude_reception.add(arrival, capture, 0)
        if not self.history.add(capture, msg.q, msg.rate):
            return  # counted by the history (nan, zero, non_unit, duplicate, too_old)
        self.received["attitude"] += 1
        if self.rerun is not None:
            self.rerun.attitude(capture, np.asarray(msg.q))
        with self._wake:
            if capture >= self._last_attitude[2]:
                self._last_attitude = (msg.seq, arrival, capture)
                self._attitude_mono_ns = time.monotonic_ns()
                self._wake.notify_all()

    def _on_body(self, sample: zenoh.Sample) -> None:
        msg = self._attitude(sample, "body")
        if msg is None:
            return
        capture = self._to_ground(msg.capture_ns)
        if self._from_the_future(capture):
            self.rejected["body_future"] += 1
        elif self.body.add(capture, msg.q, msg.rate):
            self.received["body"] += 1

    @staticmethod
    def _from_the_future(capture_ns: int) -> bool:
        """Stamped later than now by more than two clocks that were synchronised can disagree."""
        return capture_ns > time.time_ns() + FUTURE_TOLERANCE_NS

    def _clock_period(self) -> float:
        return CLOCK_START_S if len(self.clock) < self.clock.best_count else CLOCK_PERIOD_S

    def _clock_loop(self) -> None:
        assert self.session is not None
        key = keys.clock(self.vehicle)
        # Quickly at first, until the estimate has its fill of exchanges: the first seconds' stamps need it.
        while not self._stop.wait(self._clock_period()):
            t0 = time.time_ns()
            try:
                replies = self.session.get(
                    key, payload=messages.encode(messages.ClockRequest(sent_ns=t0)), timeout=CLOCK_TIMEOUT_S
                )
                for reply in replies:
                    t3 = time.time_ns()
                    if reply.ok is None:
                        continue
                    r = messages.decode(reply.ok.payload.to_bytes(), messages.ClockReply)
                    if r.request_sent_ns == t0:
                        self.clock.add(t0, r.received_ns, r.replied_ns, t3)
            except messages.MessageError as exc:
                self.rejected[f"clock_{exc.reason}"] += 1
            except zenoh.ZError as exc:
                self.errors["clock_query"] += 1
                log.debug("clock query failed: %s", exc)

    # -- decoding --------------------------------------------------------------------------------------
    def _decode_loop(self) -> None:
        # Decoding runs at the render thread's priority: the composite is only as fresh as its frames, and
        # a decoder that yields to a display loop that is always runnable never gets the CPU (the omni
        # fill once arrived 20 s late that way). The render loop keeps its own share (RenderPacer).
        while not self._stop.is_set():
            with self._wake:
                self._wake.wait(0.02)  # new frames wake us; the timeout releases held (delayed) frames
                self._new_frame = False
            now = time.time_ns()
            for camera, queue in self._queues.items():
                items = queue.due(now, self.delay_ns)
                if items:
                    with self.cpu.stage("decode"):
                        self._decode(camera, items)

    def _older_than_shown(self, camera: str, capture_ns: int) -> bool:
        with self._lock:
            shown = self._frames[camera]
        return shown is not None and capture_ns <= shown.capture_ns

    def _decode(self, camera: str, items: list[Received]) -> None:
        """Decode what is due, in order; show the newest picture that decoded cleanly."""
        taken = time.time_ns()
        with self._lock:
            previous, previous_jpeg = self._frames[camera], self._jpegs.get(camera)
        item = items[-1]
        if previous is not None and item.capture_ns <= previous.capture_ns:
            self.rejected[f"{camera}_out_of_order"] += 1
            return
        if item.coded:
            decoder = self._decoders[camera]
            units = [it for it in items if not it.header.repeat]
            for earlier in units[:-1]:  # each needed by the ones after it; no picture made of it
                decoder.feed(earlier.header, earlier.data)
            if not units:  # only repeats: the picture on display again, if it is the one they repeat
                if decoder.shows(item.header.seq) and previous is not None:
                    self._show_again(camera, previous, item, taken)
                return
            last = units[-1]
            image = decoder.feed(last.header, last.data, size=self._decode_size(camera, last.header))
            if image is None:
                return  # waiting for a keyframe, or an error (counted): the last good picture stays
            if item is not last and not decoder.shows(item.header.seq):
                item = last  # a repeat of another picture: not this one
        elif previous is not None and previous_jpeg == item.data:  # the same picture again: a new time only
            self._show_again(camera, previous, item, taken)
            return
        else:
            reduced = self._decode_size(camera, item.header) != (item.header.width, item.header.height)
            flags = cv2.IMREAD_REDUCED_COLOR_2 if reduced else cv2.IMREAD_COLOR
            decoded = cv2.imdecode(np.frombuffer(item.data, np.uint8), flags)
            if decoded is None:
                self.rejected[f"{camera}_undecodable"] += 1
                return
            image = np.asarray(decoded, np.uint8)
        frame = Frame(image, item.capture_ns, item.header.focal_mm)
        times = self._frame_times(item, taken, time.time_ns())
        with self._lock:
            self._frames[camera] = frame
            self._frame_headers[camera] = item.header
            self._times[camera] = times
            self._jpegs[camera] = b"" if item.coded else item.data
        with self._wake:
            self._wake.notify_all()

    def _show_again(self, camera: str, previous: Frame, item: Received, taken: int) -> None:
        """The picture on display, captured again at ``item``'s time (a still camera)."""
        with self._lock:
            self._frames[camera] = Frame(previous.image, item.capture_ns, item.header.focal_mm)
            self._frame_headers[camera] = item.header
            self._times[camera] = self._frame_times(item, taken, taken)

    def _decode_size(self, camera: str, header: messages.FrameHeader) -> tuple[int, int]:
        """The size to decode a frame at: half the camera's where the output needs no more."""
        if camera == "omni":
            half = self._omni_reduction() == 2
        else:  # the output needs no more than half the camera's pixels
            half = header.width >= 2 * self.size[0] and header.height >= 2 * self.size[1]
        return (-(-header.width // 2), -(-header.height // 2)) if half else (header.width, header.height)

    def _request_keyframe(self, camera: str, reason: str) -> None:
        """Ask the camera's encoder for a keyframe (the decoder rate-limits its asking)."""
        publisher_ = self._pub_keyframe.get(camera)
        if publisher_ is not None:
            publisher_.put(messages.encode(messages.KeyframeRequest(sent_ns=time.time_ns(), reason=reason)))

    @staticmethod
    def _frame_times(item: Received, taken_ns: int, decoded_ns: int) -> FrameTimes:
        return FrameTimes(item.capture_ns, item.publish_ns, item.arrival_ns, taken_ns, decoded_ns)

    def _omni_reduction(self) -> int:
        """2 when the output's angular resolution is at most half the omni's, else 1."""
        header = self._frame_headers["ptz"]
        focal = self.rig.ptz.focal_min_mm if header is None or header.focal_mm is None else header.focal_mm
        out_px_per_rad = self.rig.ptz.model().focal_px(focal) * self.size[0] / self.rig.ptz.width
        omni_px_per_rad = self.rig.omni.front.fx
        return 2 if out_px_per_rad * 2 <= omni_px_per_rad else 1

    # -- display ---------------------------------------------------------------------------------------
    def _render_loop(self) -> None:
        """Composites at the display rate, slowed by the pacer when composing costs more than its share of
        the machine. With ``render_on_attitude`` each starts just after an attitude sample near its tick
        arrives, and at once on a command (:class:`DisplayClock`)."""
        clock = DisplayClock(sync=self.render_on_attitude, start_ns=time.monotonic_ns())
        last_ptz: Frame | None = None
        while not self._stop.is_set():
            with self._wake:
                while not self._stop.is_set():
                    wait_ns = clock.wait_ns(
                        time.monotonic_ns(),
                        self.pacer.interval_ns,
                        attitude_ns=self._attitude_mono_ns,
                        command=self._new_command,
                    )
                    if wait_ns == 0:
                        break
                    self._wake.wait(wait_ns / 1e9)  # the display clock, an attitude sample or a command
                self._new_command = False
                seq, arrival, _ = self._last_attitude
            started = time.monotonic_ns()
            clock.started(started, self.pacer.interval_ns)
            with self._lock:
                ptz, omni = self._frames["ptz"], self._frames["omni"]
                times = dict(self._times)
            if ptz is None or len(self.history) == 0:
                continue
            # Nobody watching (no subscriber, no rerun): no composite to make, and the CPU stays free.
            if self._watched(self._pub_composite) or self.rerun is not None:
                self._render("composite", ptz, omni, seq, arrival, times=times)
            # The delayed view changes only with a new PTZ frame, and is made only while someone watches it.
            if ptz is not last_ptz and self._watched(self._pub_delayed):
                self._render("delayed", ptz, omni, seq, arrival, times=times)
                last_ptz = ptz
            self.pacer.record(time.monotonic_ns() - started)
            self.pacer.update_pressure()

    @staticmethod
    def _watched(pub: zenoh.Publisher) -> bool:
        """Whether a subscriber matches ``pub`` (the stubs say bool; the binding returns a MatchingStatus)."""
        status: object = pub.matching_status
        return bool(getattr(status, "matching", status))

    def _render(
        self,
        view: Literal["composite", "delayed"],
        ptz: Frame,
        omni: Frame | None,
        seq: int,
        arrival: int,
        *,
        times: dict[str, FrameTimes | None],
    ) -> None:
        display = time.time_ns()
        mode = self.mode if view == "composite" else "delayed"
        try:
            with self.cpu.stage("compose"):
                started = time.perf_counter_ns()
                out = self.compositor.compose(
                    mode=mode,
                    ptz=ptz,
                    omni=omni,
                    gimbal=self.history,
                    display_ns=display,
                    size=self.size,
                    body=self.body if len(self.body) else None,
                    ahead_ns=self.ahead_ns if view == "composite" else 0,
                )
                if view == "composite":
                    self.compose_ms.append((time.perf_counter_ns() - started) / 1e6)
        except (HistoryError, FrameError, ValueError, cv2.error) as exc:  # counted; the loop goes on
            self.errors[type(exc).__name__] += 1
            return
        self._to_encoder.put(_Composed(view, mode, out, ptz, omni, seq, arrival, display, times))

    def _encode_loop(self) -> None:
        """Encodes and publishes each composite the display loop hands over, while it makes the next."""
        while (item := self._to_encoder.take()) is not None:
            self._publish(item)

    def _publish(self, item: _Composed) -> None:
        view, mode, out, ptz, omni = item.view, item.mode, item.out, item.ptz, item.omni
        seq, arrival, display, times = item.seq, item.arrival, item.display_ns, item.times
        with self.cpu.stage("encode"):
            ok, jpeg = cv2.imencode(".jpg", out.image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            self.errors["encode"] += 1
            return
        m = out.meta
        # The attitude the composite was made for; the delayed view shows its frame's capture attitude.
        yaw, pitch, _ = euler_from_quat(
            m.q_display if view == "composite" else self.history.at(ptz.capture_ns)
        )
        self._seq += 1
        published = time.time_ns()
        shown = {"ptz": ptz, "omni": omni}
        stages = {  # the times of the very frames this composite shows
            camera: t.stages_ms(display, published)
            for camera, t in times.items()
            if t is not None and (f := shown[camera]) is not None and t.capture_ns == f.capture_ns
        }
        if view == "composite":
            for camera, st in stages.items():
                self.stage_stats.add(camera, st)
        header = messages.CompositeHeader(
            seq=self._seq,
            view=view,
            mode=mode,
            display_ns=display,
            publish_ns=published,
            ptz_capture_ns=m.ptz_capture_ns,
            omni_capture_ns=m.omni_capture_ns,
            content_age_s=m.content_age_s,
            rotation_deg=m.rotation_deg,
            ptz_fraction=m.ptz_fraction,
            omni_fraction=m.omni_fraction,
            empty_fraction=m.empty_fraction,
            predicting=view == "composite" and mode != "delayed",
            stale=m.content_age_s > self.delay_ns / 1e9 + STALE_AFTER_S or m.extrapolation_clamped,
            attitude_seq=seq,
            attitude_arrival_ns=arrival,
            yaw_deg=math.degrees(yaw),
            pitch_deg=math.degrees(pitch),
            width=self.size[0],
            height=self.size[1],
            ptz_stages_ms=stages.get("ptz", {}),
            omni_stages_ms=stages.get("omni", {}),
            render_hz=round(self.pacer.rate_hz, 1),
        )
        publisher_ = self._pub_composite if view == "composite" else self._pub_delayed
        with self.cpu.stage("publish"):
            publisher_.put(jpeg.tobytes(), attachment=messages.encode(header))
        if view == "composite":
            self.published += 1
            latency_ms = (published - arrival) / 1e6 if arrival else 0.0
            if arrival:
                self.latencies_ms.append(latency_ms)
            if self.rerun is not None:
                k_out = self.compositor.ptz_model.intrinsics(
                    ptz.focal_mm or self.rig.ptz.focal_min_mm, self.size
                )
                self.rerun.composite(
                    jpeg.tobytes(),
                    display_ns=display,
                    latency_ms=latency_ms,
                    content_age_s=m.content_age_s,
                    q_display=m.q_display,
                    k_out=k_out,
                    omni_width=None if omni is None else omni.image.shape[1],
                )

    def health(self) -> messages.Health:
        offset = self.clock.offset_ns
        rtt = self.clock.rtt_ns
        error = self.clock.error_ns
        now = time.time_ns()
        arrivals = {**self.reception, "attitude": self.attitude_reception}
        return messages.Health(
            service="ground",
            stamp_ns=now,
            cameras={  # how each stream arrived over the last second, and its p95 age over 30 s
                name: {**msgspec.structs.asdict(r), "age_p95_ms_30s": stats.age_p95_ms(now) or 0.0}
                for name, stats in arrivals.items()
                if (r := stats.report(now)) is not None
            },
            stages={
                **self.stage_stats.summary(),
                "display": {
                    "rate_hz": round(self.pacer.rate_hz, 1),
                    "render_ms": round(self.pacer.cost_ms, 2),
                    "render_share": round(self.pacer.effective_share, 3),
                    "cpu_pressure": round(self.pacer.pressure.value, 3) if self.pacer.pressure else -1.0,
                    "target_hz": self.rate_hz,
                },
                "cpu_s": {k: round(v / 1e9, 3) for k, v in self.cpu.totals_ns().items()},  # since start
            },
            gimbal={
                "attitude_samples": len(self.history),
                **{f"history_rejected_{k}": v for k, v in self.history.rejected.items()},
            },
            commands={
                "published": self.published,
                "clock_offset_ms": -1.0 if offset is None else round(offset / 1e6, 3),
                "clock_rtt_ms": -1.0 if rtt is None else round(rtt / 1e6, 3),
                "clock_error_ms": -1.0 if error is None else round(error / 1e6, 3),
                **{f"received_{k}": v for k, v in self.received.items()},
                **{f"rejected_{k}": v for k, v in self.rejected.items()},
                **{f"error_{k}": v for k, v in self.errors.items()},
                **{f"dropped_{k}": q.dropped for k, q in self._queues.items()},
                **{f"incomplete_{k}": a.incomplete for k, a in self._assemblers.items()},
                **{
                    f"decoder_{cam}_{k}": v for cam, d in self._decoders.items() for k, v in d.stats().items()
                },
            },
            peers=self.peers.health(),
        )

    def _health_loop(self) -> None:
        ticks = 0
        memory = MemoryReturner()
        while not self._stop.wait(FEEDBACK_PERIOD_S):  # the feedback period; health every other tick
            now = time.time_ns()
            arrivals = {**self.reception, "attitude": self.attitude_reception}
            cameras = {c: r for c, stats in arrivals.items() if (r := stats.report(now)) is not None}
            if cameras:
                self._pub_feedback.put(messages.encode(messages.LinkFeedback(stamp_ns=now, cameras=cameras)))
            ticks += 1
            if ticks % 2 == 0:
                memory.release()  # what a burst of frames left in the allocator (after an outage) goes back
                self._pub_health.put(messages.encode(self.health()))
