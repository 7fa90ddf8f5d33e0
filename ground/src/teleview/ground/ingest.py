"""What reaches the ground from the vehicle, checked and put on the ground's clock: frames (whole again,
validated, in each camera's queue), gimbal and body attitude (de-duplicated, into the histories),
the gimbal commands heard on their way (the feed-forward), and the clock offset (the ``clock``
queryable, asked quickly until the estimate has its fill)."""

from __future__ import annotations

import logging
import threading
import time
import zlib
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import zenoh

from teleview.common import annexb, chunks, keys, messages
from teleview.common.clock import ClockOffsetEstimator, RemoteClock
from teleview.common.handoff import Latest
from teleview.ground.frame_queue import FrameQueue, Received, put_frame
from teleview.ground.history import FUTURE_TOLERANCE_NS, AttitudeHistory, Commanded
from teleview.ground.link_report import ReceptionStats
from teleview.ground.positions import BadPose, PositionHistory
from teleview.ground.stages import StageCpu

if TYPE_CHECKING:
    from teleview.ground.rerun_log import RerunLogger
    from teleview.ground.shown import Shown

log = logging.getLogger("teleview.ground")
MAX_FRAME_BYTES = 8 * 1024 * 1024
#: Attitude samples remembered to recognise a repeat (a few seconds at 100 Hz).
RECENT_ATTITUDE = 512


@dataclass(frozen=True)
class Arrived:
    """What the display wakes for, as one value (in a :class:`~teleview.common.handoff.Latest`): the
    newest attitude sample (its number, arrival and capture on the ground clock, and when it arrived on
    the monotonic clock), and how many commands have come."""

    attitude_seq: int = 0
    attitude_arrival_ns: int = 0
    attitude_capture_ns: int = 0
    attitude_mono_ns: int = 0
    commands: int = 0

    def with_attitude(self, seq: int, arrival_ns: int, capture_ns: int) -> Arrived | None:
        """This with a newer sample in (None: ``capture_ns`` is older than the one held)."""
        if capture_ns < self.attitude_capture_ns:
            return None
        return replace(
            self,
            attitude_seq=seq,
            attitude_arrival_ns=arrival_ns,
            attitude_capture_ns=capture_ns,
            attitude_mono_ns=time.monotonic_ns(),
        )

    def with_command(self) -> Arrived:
        return replace(self, commands=self.commands + 1)


Arrivals = Latest[Arrived]


def new_arrivals() -> Arrivals:
    wakes: Arrivals = Latest()
    wakes.put(Arrived())
    return wakes


@dataclass(frozen=True)
class CommandModel:
    """How the gimbal answers a rate command, for the views between the command and the samples showing
    it; ``enabled`` False: commands are not followed (no feed-forward)."""

    enabled: bool
    lag_s: float
    rate_limit_deg_s: float
    hold_ns: int


class Ingest:
    """The ground's inputs. Zenoh calls the ``on_*`` methods on its threads; ``clock_loop`` runs on one
    of the service's."""

    def __init__(
        self,
        *,
        queues: dict[str, FrameQueue],
        shown: Shown,
        arrivals: Arrivals,
        history: AttitudeHistory,
        body: AttitudeHistory,
        positions: PositionHistory,
        commands: CommandModel,
        cpu: StageCpu,
        rejected: Counter[str],
        rerun: RerunLogger | None = None,
    ) -> None:
        self.queues, self.shown, self.arrivals = queues, shown, arrivals
        self.history, self.body, self.commands = history, body, commands
        self.positions = positions
        self._range_ns: int | None = None
        self.cpu, self.rejected, self.rerun = cpu, rejected, rerun
        self.clock = ClockOffsetEstimator()
        self.received: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self.reception = {"ptz": ReceptionStats(), "omni": ReceptionStats()}
        self.attitude_reception = ReceptionStats()
        self.assemblers = {"ptz": chunks.Assembler(), "omni": chunks.Assembler()}
        #: Called after each attitude sample and command is in (the pages' pose: :mod:`..page_feed`).
        self.after_attitude: Callable[[], None] = _nothing
        self._recent_attitude: set[tuple[int, int]] = set()
        self._recent_order: deque[tuple[int, int]] = deque()

    def arrivals_by_stream(self) -> dict[str, ReceptionStats]:
        return {**self.reception, "attitude": self.attitude_reception}

    # -- frames ----------------------------------------------------------------------------------------
    def on_frame(self, camera: str, codec: str, sample: zenoh.Sample) -> None:
        with self.cpu.stage("ingest"):
            self._take_frame(camera, codec, sample)

    def _header(self, camera: str, codec: str, sample: zenoh.Sample) -> messages.FrameHeader | None:
        """The frame header in the attachment, if the key's camera and codec are what it says."""
        if sample.attachment is None:
            self.rejected[f"{camera}_no_header"] += 1
            return None
        try:
            header = messages.decode(sample.attachment.to_bytes(), messages.FrameHeader)
        except messages.MessageError as exc:
            self.rejected[f"{camera}_{exc.reason}"] += 1
            return None
        if header.camera != camera or header.codec != codec:  # the key says which camera and codec
            self.rejected[f"{camera}_malformed"] += 1
            return None
        return header

    def _whole(
        self, camera: str, codec: str, sample: zenoh.Sample
    ) -> tuple[messages.FrameHeader, bytes] | None:
        """The frame whole again (None while pieces are missing, or when it is refused: counted)."""
        payload = sample.payload.to_bytes()
        if len(payload) > MAX_FRAME_BYTES:
            self.rejected[f"{camera}_too_large"] += 1
            return None
        header = self._header(camera, codec, sample)
        if header is None:
            return None
        try:
            whole = self.assemblers[camera].add(header, payload)
        except chunks.ChunkError as exc:
            self.rejected[f"{camera}_{exc.reason}"] += 1
            return None
        if whole is None:
            return None  # more pieces to come
        header, payload = whole
        if header.repeat:  # a still camera's picture again: a new capture time and nothing else
            looks_right = codec != "jpeg" and not payload
        elif codec == "jpeg":
            looks_right = payload.startswith(b"\xff\xd8")
        else:
            looks_right = annexb.starts_with_start_code(payload)
        if header.width <= 0 or header.height <= 0 or len(payload) > MAX_FRAME_BYTES or not looks_right:
            self.rejected[f"{camera}_malformed"] += 1
            return None
        if header.crc32 is not None and zlib.crc32(payload) != header.crc32:
            self.rejected[f"{camera}_damaged"] += 1  # the decoder sees the gap this leaves
            return None
        return header, payload

    def _take_frame(self, camera: str, codec: str, sample: zenoh.Sample) -> None:
        arrival = time.time_ns()
        whole = self._whole(camera, codec, sample)
        if whole is None:
            return
        header, payload = whole
        capture = self.clock.to_local(header.capture_ns)
        if from_the_future(capture):
            self.rejected[f"{camera}_future"] += 1  # it would hold back every real frame behind it
            return
        if self.shown.older_than_shown(camera, capture):
            self.rejected[f"{camera}_out_of_order"] += 1  # late: a newer frame is already on display
            return
        self.received[camera] += 1
        self.reception[camera].add(time.time_ns(), capture, len(payload), header.seq)
        publish = self.clock.to_local(header.publish_ns)
        put_frame(self.queues[camera], Received(header, capture, payload, publish, arrival))
        if self.rerun is not None:
            self.rerun.frame(camera, payload, capture)

    # -- attitude and commands -------------------------------------------------------------------------
    def _attitude(self, sample: zenoh.Sample, kind: str) -> messages.AttitudeSample | None:
        try:
            return messages.decode(sample.payload.to_bytes(), messages.AttitudeSample)
        except messages.MessageError as exc:
            self.rejected[f"{kind}_{exc.reason}"] += 1
            return None

    def on_command(self, sample: zenoh.Sample) -> None:
        """A gimbal command heard on its way to the vehicle: the view follows the gimbal's response to it
        before the attitude samples show it (a rate set-point; an angle one clears it)."""
        try:
            cmd = messages.decode(sample.payload.to_bytes(), messages.GimbalCommand)
        except messages.MessageError as exc:
            self.rejected[f"command_{exc.reason}"] += 1
            return
        model = self.commands
        if cmd.mode != "rate" or not model.enabled:
            self.history.command(None)
            return
        limit = model.rate_limit_deg_s
        self.history.command(
            Commanded(
                t_ns=time.time_ns(),
                yaw_deg_s=max(-limit, min(limit, cmd.yaw)),
                pitch_deg_s=max(-limit, min(limit, cmd.pitch)),
                lag_s=model.lag_s,
                hold_ns=model.hold_ns,
            )
        )
        self.arrivals.update(lambda arrived: None if arrived is None else arrived.with_command())  # at once
        self.after_attitude()

    def on_attitude(self, sample: zenoh.Sample) -> None:
        with self.cpu.stage("ingest"):
            self._take_attitude(sample)

    def _is_repeat(self, msg: messages.AttitudeSample) -> bool:
        """A repeat is the same sample from the sender (its number and stamp), whatever the clock offset
        estimate has become since the first copy came: compared before mapping to the ground clock."""
        identity = (msg.seq, msg.capture_ns)
        if identity in self._recent_attitude:
            return True
        self._recent_attitude.add(identity)
        self._recent_order.append(identity)
        if len(self._recent_order) > RECENT_ATTITUDE:
            self._recent_attitude.discard(self._recent_order.popleft())
        return False

    def _take_attitude(self, sample: zenoh.Sample) -> None:
        arrival = time.time_ns()
        msg = self._attitude(sample, "attitude")
        if msg is None:
            return
        if self._is_repeat(msg):
            self.rejected["attitude_duplicate"] += 1
            return
        capture = self.clock.to_local(msg.capture_ns)
        if from_the_future(capture):
            self.rejected["attitude_future"] += 1  # it would push every real sample out of the history
            return
        self.attitude_reception.add(arrival, capture, 0)
        if not self.history.add(capture, msg.q, msg.rate):
            return  # counted by the history (nan, zero, non_unit, duplicate, too_old)
        self.received["attitude"] += 1
        if self.rerun is not None:
            self.rerun.attitude(capture, np.asarray(msg.q))
        seq = msg.seq
        self.arrivals.update(lambda old: None if old is None else old.with_attitude(seq, arrival, capture))
        self.after_attitude()

    def on_pose(self, sample: zenoh.Sample) -> None:
        """``body/pose``: the vehicle's position and velocity, and the rangefinder's reading, into the
        position history; what it refuses is counted there, and turns the prediction rotation-only."""
        now = time.time_ns()
        try:
            msg = messages.decode(sample.payload.to_bytes(), messages.BodyPose)
        except messages.MessageError as exc:
            self.positions.refuse(f"pose_{exc.reason}", now)
            return
        try:
            self.positions.add(self.clock.to_local(msg.capture_ns), msg.position, msg.velocity, now_ns=now)
            if msg.range_m is not None and msg.range_ns is not None and msg.range_ns != self._range_ns:
                self._range_ns = msg.range_ns
                self.positions.add_range(self.clock.to_local(msg.range_ns), msg.range_m, now_ns=now)
        except BadPose:
            return  # counted by the history
        self.received["pose"] += 1

    def on_body(self, sample: zenoh.Sample) -> None:
        msg = self._attitude(sample, "body")
        if msg is None:
            return
        capture = self.clock.to_local(msg.capture_ns)
        if from_the_future(capture):
            self.rejected["body_future"] += 1
        elif self.body.add(capture, msg.q, msg.rate):
            self.received["body"] += 1

    # -- the clock -------------------------------------------------------------------------------------
    def clock_loop(self, session: zenoh.Session, vehicle: str, stop: threading.Event) -> None:
        """Asks the vehicle's clock (:class:`~teleview.common.clock.RemoteClock`): quickly at first,
        until the estimate has its fill of exchanges (the first seconds' stamps need it), then steadily."""
        RemoteClock(keys.clock(vehicle), self.clock).loop(session, stop, self.rejected)


def _nothing() -> None:
    return None


def from_the_future(capture_ns: int) -> bool:
    """Stamped later than now by more than two clocks that were synchronised can disagree."""
    return capture_ns > time.time_ns() + FUTURE_TOLERANCE_NS
