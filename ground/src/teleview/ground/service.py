"""``teleview ground``: the live predictive display (design §2, §4).

The parts, along the data flow: :mod:`~teleview.ground.ingest` (subscriptions, validation,
de-duplication, clock mapping, the delay lines), :mod:`~teleview.ground.decode` (pictures off the render
thread), :mod:`~teleview.ground.display` (the render clock, the compositor, publishing ``view/composite``
and ``view/delayed``), and the health and link reports here. ``delay_s`` holds frames until they are that
old (seed 000's experimental condition); attitude is never held.
"""

from __future__ import annotations

import functools
import logging
import time
from collections import Counter
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import msgspec
import zenoh

from teleview.common import keys, messages
from teleview.common.config import replaced
from teleview.common.devices import SimGimbal
from teleview.common.handoff import Delay, shared_condition
from teleview.common.rig import RigConfig
from teleview.common.service import ServiceBase
from teleview.common.session import (
    ATTITUDE,
    COMMANDS,
    FRAMES,
    HOUSEKEEPING,
    publisher,
)
from teleview.ground.decode import Decoding
from teleview.ground.display import Display, DisplaySettings
from teleview.ground.frame_queue import frame_queue
from teleview.ground.history import AttitudeHistory
from teleview.ground.ingest import Arrivals, CommandModel, Ingest, new_arrivals
from teleview.ground.pacing import CpuPressure, RenderPacer
from teleview.ground.page_feed import PageFeed
from teleview.ground.positions import PositionHistory
from teleview.ground.shown import CAMERAS, Shown
from teleview.ground.stages import StageCpu

if TYPE_CHECKING:
    from teleview.ground.rerun_log import RerunLogger

log = logging.getLogger("teleview.ground")
#: How often the onboard service hears how its video arrives.
FEEDBACK_PERIOD_S = 0.5


class GroundService(ServiceBase):
    """``teleview ground`` for ``rig``'s vehicle, as its ``ground`` section says (checked by the section's
    own constraints: :class:`~teleview.common.config.ConfigError` names a bad field)."""

    def __init__(
        self,
        rig: RigConfig,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        jpeg_quality: int = 80,
        rerun: RerunLogger | None = None,
    ) -> None:
        self.settings = replaced(rig.ground, name="ground")
        settings = self.settings
        super().__init__("ground", rig.vehicle, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.rig, self.vehicle, self.rerun = rig, rig.vehicle, rerun
        self.delay = Delay(settings.delay)  # the display delay: the queues and the stale mark read it
        self.ahead_ns = int(settings.look_ahead * 1e9)
        self.pacer = RenderPacer(settings.rate, pressure=CpuPressure())
        self.cpu = StageCpu()  # CPU time per stage: ingest, decode, compose, encode, publish
        # Long enough for any delay the display may be set to while it runs (at most 10 s).
        self.history = AttitudeHistory(duration_s=HISTORY_S)
        self.body = AttitudeHistory(duration_s=HISTORY_S)
        self.positions = PositionHistory(duration_s=HISTORY_S)
        self.rejected: Counter[str] = Counter()
        arrived = shared_condition()  # the cameras' queues share it: one decode thread takes from both
        self.queues = {cam: frame_queue(self.delay, arrived) for cam in CAMERAS}
        shown, arrivals = Shown(), new_arrivals()
        self.ingest = Ingest(
            queues=self.queues,
            shown=shown,
            arrivals=arrivals,
            history=self.history,
            body=self.body,
            positions=self.positions,
            commands=command_model(rig, settings.feed_forward),
            cpu=self.cpu,
            rejected=self.rejected,
            rerun=rerun,
        )
        self._pub_keyframe: dict[str, zenoh.Publisher] = {}
        self._make_decoding_and_display(self._display_settings(jpeg_quality), shown, arrivals)
        self.page_feed = PageFeed(
            self.display.compositor,
            history=self.history,
            body=self.body,
            positions=self.positions,
            delay=self.delay,
            commands=self.ingest.commands,
            mode=settings.mode,
        )
        self.page_feed.plane_tracker = self.display.plane_tracker
        self.ingest.after_attitude = self.page_feed.pose
        self.decoding.on_due = self.page_feed.due

    def _display_settings(self, jpeg_quality: int) -> DisplaySettings:
        s = self.settings
        return DisplaySettings(
            s.size, s.mode, jpeg_quality, self.ahead_ns, self.delay, s.attitude_trigger, plane_m=s.plane_m
        )

    def _make_decoding_and_display(self, settings: DisplaySettings, shown: Shown, arrivals: Arrivals) -> None:
        self.decoding = Decoding(
            self.rig,
            queues=self.queues,
            shown=shown,
            size=settings.size,
            request_keyframe=self._request_keyframe,
            cpu=self.cpu,
            rejected=self.rejected,
        )
        self.display = Display(
            self.rig,
            settings,
            shown=shown,
            arrivals=arrivals,
            history=self.history,
            body=self.body,
            positions=self.positions,
            pacer=self.pacer,
            cpu=self.cpu,
            rerun=self.rerun,
        )
        self.decoding.pictures_wanted = self.display.pictures_wanted

    # What benchmarks and tests read.
    @property
    def published(self) -> int:
        return self.display.published

    @property
    def latencies_ms(self) -> Any:
        return self.display.latencies_ms

    @property
    def compose_ms(self) -> Any:
        return self.display.compose_ms

    @property
    def received(self) -> Counter[str]:
        return self.ingest.received

    # -- wiring ----------------------------------------------------------------------------------------
    def start(self) -> None:
        session = self.open()
        v = self.vehicle
        self.display.bind(
            publisher(session, keys.view(v, "composite"), FRAMES),
            publisher(session, keys.view(v, "delayed"), FRAMES),
        )
        self._pub_feedback = publisher(session, keys.link_feedback(v), ATTITUDE)
        qos = {"pose": ATTITUDE, "picture": ATTITUDE, "cameras": HOUSEKEEPING}
        self.page_feed.bind({name: publisher(session, keys.page(v, name), qos[name]) for name in keys.PAGE})
        self._pub_keyframe = {
            cam: publisher(session, keys.keyframe_request(v, cam), COMMANDS) for cam in CAMERAS
        }
        ingest = self.ingest
        self.declare(
            *(
                session.declare_subscriber(
                    keys.camera(v, cam, codec), functools.partial(ingest.on_frame, cam, codec)
                )
                for cam in CAMERAS
                for codec in keys.CODECS
            ),
            session.declare_subscriber(keys.gimbal_attitude(v), ingest.on_attitude),
            session.declare_subscriber(keys.body_attitude(v), ingest.on_body),
            session.declare_subscriber(keys.body_pose(v), ingest.on_pose),
            session.declare_subscriber(keys.gimbal_cmd(v), ingest.on_command),
            session.declare_subscriber(keys.display_delay(v), self._on_delay),
        )
        stop = self.stopping
        self.spawn(functools.partial(ingest.clock_loop, session, v, stop), "ground-clock")
        self.spawn(functools.partial(self.decoding.loop, stop), "ground-decode")
        self.spawn(functools.partial(self.display.render_loop, stop), "ground-render")
        self.spawn(functools.partial(self.display.plane_tracker.loop, stop), "ground-plane")
        self.spawn(self.display.encode_loop, "ground-encode")
        self.spawn(functools.partial(self.health_loop, FEEDBACK_PERIOD_S, self._report), "ground-health")
        self.announce_up(f"delay {self.delay.seconds:.2f} s")

    def close(self) -> None:
        self.request_stop()
        self.decoding.close()
        self.display.close()
        self.close_base()
        if self.rerun is not None:  # after the threads that log to it have stopped
            self.rerun.close()

    def set_delay(self, delay_s: float) -> None:
        """The display delay from now on: frames are held until they are ``delay_s`` old."""
        self.settings = replaced(self.settings, name="ground", delay=delay_s)
        self.delay.set(self.settings.delay)  # the queues hold frames for it, and are bounded by it
        log.info("ground %s: display delay now %.2f s", self.vehicle, delay_s)

    def _on_delay(self, sample: zenoh.Sample) -> None:
        """``display/delay``: a new display delay (a study's next run); a bad one is counted, not used."""
        try:
            msg = messages.decode(sample.payload.to_bytes(), messages.DisplayDelay)
        except messages.MessageError as exc:
            self.rejected["display_delay"] += 1
            log.warning("ground %s: a display delay refused: %s", self.vehicle, exc)
            return
        self.set_delay(msg.delay_s)

    def _request_keyframe(self, camera: str, reason: str) -> None:
        """Ask the camera's encoder for a keyframe (the decoder rate-limits its asking)."""
        publisher_ = self._pub_keyframe.get(camera)
        if publisher_ is not None:
            publisher_.put(messages.encode(messages.KeyframeRequest(sent_ns=time.time_ns(), reason=reason)))

    # -- health ----------------------------------------------------------------------------------------
    def _display_stages(self) -> dict[str, float]:
        pacer = self.pacer
        return {
            "rate_hz": round(pacer.rate_hz, 1),
            "render_ms": round(pacer.cost_ms, 2),
            "render_share": round(pacer.effective_share, 3),
            "cpu_pressure": round(pacer.pressure.value, 3) if pacer.pressure else -1.0,
            "target_hz": self.settings.rate,
            "delay_s": self.delay.seconds,
        }

    def _counters(self) -> dict[str, float | int | str]:
        clock, ingest = self.ingest.clock, self.ingest
        offset, rtt, error = clock.offset_ns, clock.rtt_ns, clock.error_ns
        errors = Counter(dict(ingest.errors)) + Counter(dict(self.display.errors))  # copies first
        return {
            "published": self.published,
            "gains_measured": self.display.gains_measured,
            "clock_offset_ms": -1.0 if offset is None else round(offset / 1e6, 3),
            "clock_rtt_ms": -1.0 if rtt is None else round(rtt / 1e6, 3),
            "clock_error_ms": -1.0 if error is None else round(error / 1e6, 3),
            # dict() copies in one step: Zenoh's threads add keys while the health thread reads.
            **{f"received_{k}": v for k, v in dict(ingest.received).items()},
            **{f"rejected_{k}": v for k, v in dict(self.rejected).items()},
            **{f"error_{k}": v for k, v in dict(errors).items()},
            **{f"dropped_{k}": q.dropped + q.refused for k, q in self.queues.items()},
            **{f"incomplete_{k}": a.incomplete for k, a in ingest.assemblers.items()},
            **{
                f"decoder_{cam}_{k}": v
                for cam, d in self.decoding.decoders.items()
                for k, v in d.stats().items()
            },
        }

    def health(self) -> messages.Health:
        now = time.time_ns()
        quality = self.display.shown.qualities()
        return messages.Health(
            service="ground",
            stamp_ns=now,
            boot_id=self.boot_id,
            cameras={  # how each stream arrived over the last second, its p95 age over 30 s, its quality
                name: {
                    **msgspec.structs.asdict(r),
                    "age_p95_ms_30s": stats.age_p95_ms(now) or 0.0,
                    **{f"coded_{k}": v for k, v in quality.get(name, {}).items()},
                }
                for name, stats in self.ingest.arrivals_by_stream().items()
                if (r := stats.report(now)) is not None
            },
            stages={
                **self.display.stage_stats.summary(),
                "display": self._display_stages(),
                "cpu_s": {k: round(v / 1e9, 3) for k, v in self.cpu.totals_ns().items()},  # since start
            },
            gimbal={
                "attitude_samples": len(self.history),
                **{f"history_rejected_{k}": v for k, v in dict(self.history.rejected).items()},
                "positions": len(self.positions),
                **{f"pose_rejected_{k}": v for k, v in dict(self.positions.rejected).items()},
                "translation": self.display.translation,
                "plane_sweeps": self.display.plane_tracker.sweeps,
                "plane_fits": self.display.plane_tracker.fits,
            },
            commands=self._counters(),
            peers=self.peers.health() if self.peers is not None else {},
        )

    def _report(self, tick: int) -> None:
        """Every feedback period the link report to the onboard service; every other one, health."""
        now = time.time_ns()
        arrivals = self.ingest.arrivals_by_stream()
        cameras = {c: r for c, stats in arrivals.items() if (r := stats.report(now)) is not None}
        if cameras:
            self._pub_feedback.put(messages.encode(messages.LinkFeedback(stamp_ns=now, cameras=cameras)))
        if tick % 2 == 0:
            self.publish_health(messages.encode(self.health()))
            self.page_feed.cameras()


def command_model(rig: RigConfig, feed_forward: bool) -> CommandModel:
    """The gimbal's response to a command, for the views between the command and the samples showing it.
    A gimbal the rig does not model (a real one) is taken to respond as the simulated one's defaults."""
    gimbal = rig.onboard.gimbal if isinstance(rig.onboard.gimbal, SimGimbal) else SimGimbal()
    return CommandModel(
        enabled=feed_forward,
        lag_s=gimbal.lag_s,
        rate_limit_deg_s=gimbal.rate_limit_deg_s,
        hold_ns=int(rig.onboard.command_timeout_s * 1e9),
    )


#: The attitude history's span: the longest display delay (10 s) and the look back past it.
HISTORY_S = 15.0
