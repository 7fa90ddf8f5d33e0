"""The gimbal's command gate: commands within the configured limits reach the gimbal, the rest are refused
and counted by reason; a watchdog stops the gimbal when rate commands stop (design §2)."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter

import zenoh

from teleview.common import messages
from teleview.common.command_auth import CommandRefused, CommandVerifier, RefusalLog
from teleview.common.devices import OnboardConfig
from teleview.common.rig import RigConfig
from teleview.onboard.gimbal.base import Gimbal

log = logging.getLogger("teleview.onboard")
WATCHDOG_PERIOD_S = 0.01


class CommandRejected(ValueError):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def check_command(cmd: messages.GimbalCommand, config: OnboardConfig, rig: RigConfig) -> None:
    """Raise :class:`CommandRejected` if ``cmd`` is outside the configured limits."""
    lim = config.limits
    if not (math.isfinite(cmd.yaw) and math.isfinite(cmd.pitch)):
        raise CommandRejected("not_finite", f"yaw {cmd.yaw}, pitch {cmd.pitch}")
    if cmd.mode == "rate":
        if abs(cmd.yaw) > lim.yaw_rate_deg_s or abs(cmd.pitch) > lim.pitch_rate_deg_s:
            raise CommandRejected(
                "out_of_range",
                f"rates yaw {cmd.yaw}, pitch {cmd.pitch} deg/s beyond "
                f"{lim.yaw_rate_deg_s}/{lim.pitch_rate_deg_s}",
            )
    elif not (
        lim.pitch_min_deg <= cmd.pitch <= lim.pitch_max_deg and lim.yaw_min_deg <= cmd.yaw <= lim.yaw_max_deg
    ):
        raise CommandRejected(
            "out_of_range", f"angles yaw {cmd.yaw}, pitch {cmd.pitch} deg outside the limits"
        )
    if cmd.zoom_mm is not None and not (rig.ptz.focal_min_mm <= cmd.zoom_mm <= rig.ptz.focal_max_mm):
        raise CommandRejected(
            "out_of_range", f"zoom {cmd.zoom_mm} mm outside {rig.ptz.focal_min_mm}-{rig.ptz.focal_max_mm}"
        )


class CommandGate:
    """Between ``teleview/{v}/gimbal/cmd`` and the gimbal. ``rejected`` is the service's count of refused
    input by reason (shared with its other subscribers)."""

    def __init__(
        self,
        rig: RigConfig,
        gimbal: Gimbal,
        rejected: Counter[str],
        verifier: CommandVerifier | None = None,
    ) -> None:
        """``verifier``: who may send commands (:mod:`teleview.common.command_auth`); None: anyone."""
        self.rig, self.config, self.gimbal, self.rejected = rig, rig.onboard, gimbal, rejected
        self.verifier = verifier
        self._refusals = RefusalLog(log, "gimbal command")
        self.zoom_mm = self.config.zoom_mm
        self.commands: Counter[str] = Counter()
        self.watchdog_stops = 0
        self._last_command = 0.0
        self._moving = False
        self._lock = threading.Lock()

    def on_command(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if self.verifier is not None:
            attachment = sample.attachment
            try:
                self.verifier.check(
                    str(sample.key_expr), payload, None if attachment is None else attachment.to_bytes()
                )
            except CommandRefused as exc:
                self.rejected[exc.reason] += 1
                self._refusals.note(exc)
                return
        try:
            cmd = messages.decode(payload, messages.GimbalCommand)
            check_command(cmd, self.config, self.rig)
        except (messages.MessageError, CommandRejected) as exc:
            self.rejected[exc.reason] += 1
            log.debug("gimbal command rejected: %s", exc)
            return
        with self._lock:
            self._last_command = time.monotonic()
            if cmd.mode == "rate":
                self.gimbal.set_rates(cmd.yaw, cmd.pitch)
                self._moving = cmd.yaw != 0.0 or cmd.pitch != 0.0
            else:
                self.gimbal.set_angles(cmd.yaw, cmd.pitch)
                self._moving = False
            if cmd.zoom_mm is not None:
                self.zoom_mm = cmd.zoom_mm
        self.commands[cmd.mode] += 1

    def watchdog_loop(self, stop: threading.Event) -> None:
        """Until ``stop``: a gimbal moving at a commanded rate with no command for the configured timeout
        is stopped."""
        timeout = self.config.command_timeout_s
        while not stop.wait(WATCHDOG_PERIOD_S):  # a periodic check, not a synchronisation
            with self._lock:
                if self._moving and time.monotonic() - self._last_command > timeout:
                    self.gimbal.set_rates(0.0, 0.0)
                    self._moving = False
                    self.watchdog_stops += 1
                    log.info(
                        "command watchdog: no command for %.0f ms, gimbal rates set to zero", timeout * 1000
                    )

    def counters(self) -> dict[str, float | int | str]:
        # dict() copies in one step: Zenoh's threads add keys while the health thread reads.
        return {
            **{f"accepted_{k}": v for k, v in dict(self.commands).items()},
            **{f"rejected_{k}": v for k, v in dict(self.rejected).items()},
            "watchdog_stops": self.watchdog_stops,
            "zoom_mm": self.zoom_mm,
        }
