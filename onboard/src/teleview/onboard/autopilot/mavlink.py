"""A MAVLink 2 autopilot over UDP, on a link of its own (the gimbal is another component).

Reads ``LOCAL_POSITION_NED`` (position and velocity, NED), ``ODOMETRY`` (position, attitude, velocity in
the frame its ``child_frame_id`` names, position covariance), ``ATTITUDE_QUATERNION`` (attached to the
poses that follow) and ``DISTANCE_SENSOR`` (a rangefinder: its distance in metres; 0 or a reading
outside the sensor's stated range is passed on as it is, for the ground to refuse and count);
sends heartbeats. With a signing key, outgoing messages are signed and unsigned or wrongly signed ones
are refused and counted.

Capture time: the autopilot's ``time_boot_ms`` (``time_usec`` for odometry) mapped onto this host's clock
by the smallest arrival-minus-boot offset seen (:class:`BootClock`), one clock per message kind.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from teleview.common.devices import MavlinkAutopilot, parse_udp_endpoint
from teleview.common.geometry import InvalidQuaternion, Quat, as_quat, quat_to_matrix
from teleview.onboard.autopilot.base import Autopilot, AutopilotError, PoseReading, RangeReading
from teleview.onboard.gimbal.mavlink_link import BootClock, MavlinkLink, load_signing_key, mavlink2

log = logging.getLogger("teleview.onboard.autopilot")

#: ODOMETRY's velocity frames that are the body's (turned into NED with the odometry's attitude).
BODY_FRAMES = {mavlink2.MAV_FRAME_BODY_FRD, mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED}


class MavlinkAutopilotDriver(Autopilot):
    def __init__(self, config: MavlinkAutopilot) -> None:
        super().__init__()
        self.config = config
        self._link: MavlinkLink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clocks = {kind: BootClock() for kind in ("position", "odometry", "range")}
        self._q: Quat | None = None
        self._state = "down"
        self.poses = 0
        self.ranges = 0

    def connect(self) -> None:
        try:
            peer = parse_udp_endpoint(self.config.endpoint)
            bind = parse_udp_endpoint(self.config.bind)
            key = load_signing_key(self.config.signing_key_file) if self.config.signing_key_file else None
            self._link = MavlinkLink(
                bind=bind,
                peer=peer,
                system_id=self.config.system_id,
                component_id=self.config.component_id,
                key=key,
                link_id=2,
            )
        except (ValueError, OSError) as exc:
            raise AutopilotError(f"autopilot {self.config.endpoint}: {exc}") from exc
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-autopilot", daemon=True)
        self._thread.start()
        log.info(
            "autopilot: MAVLink 2 to %s from %s%s",
            self.config.endpoint,
            self._link.address,
            " (signed)" if key else "",
        )

    def _run(self) -> None:
        link = self._link
        assert link is not None
        next_heartbeat = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                link.send(
                    link.mav.heartbeat_encode(
                        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
                    )
                )
                next_heartbeat = now + self.config.heartbeat_s
            for message, _ in link.poll(min(0.05, max(0.0, next_heartbeat - time.monotonic()))):
                self._handle(message, time.time_ns())
            last = link.last_rx_monotonic
            up = last is not None and time.monotonic() - last <= self.config.link_timeout_s
            state = "up" if up else ("lost" if last is not None else "down")
            if state != self._state:
                log.info("autopilot link %s (%s)", state, self.config.endpoint)
                self._state = state

    def _handle(self, message: Any, arrival_ns: int) -> None:
        kind = message.get_type()
        if kind == "ATTITUDE_QUATERNION":
            try:
                self._q = as_quat([message.q1, message.q2, message.q3, message.q4])
            except InvalidQuaternion:
                self._q = None
        elif kind == "LOCAL_POSITION_NED":
            stamp = self._clocks["position"].stamp(int(message.time_boot_ms), arrival_ns)
            position = np.array([message.x, message.y, message.z], np.float64)
            velocity = np.array([message.vx, message.vy, message.vz], np.float64)
            self._pose(PoseReading(stamp, position, velocity, self._q))
        elif kind == "ODOMETRY":
            self._odometry(message, arrival_ns)
        elif kind == "DISTANCE_SENSOR":
            stamp = self._clocks["range"].stamp(int(message.time_boot_ms), arrival_ns)
            self.ranges += 1
            self._emit_range(RangeReading(stamp, float(message.current_distance) / 100.0))

    def _odometry(self, message: Any, arrival_ns: int) -> None:
        stamp = self._clocks["odometry"].stamp(int(message.time_usec) // 1000, arrival_ns)
        position = np.array([message.x, message.y, message.z], np.float64)
        velocity = np.array([message.vx, message.vy, message.vz], np.float64)
        try:
            q = as_quat(list(message.q))
        except InvalidQuaternion:
            q = None
        if int(message.child_frame_id) in BODY_FRAMES:
            velocity = quat_to_matrix(q) @ velocity if q is not None else np.full(3, math.nan)
        cov = np.asarray(message.pose_covariance, np.float64)
        # The upper triangle of the 6x6 pose covariance, row by row: x, y and z's variances are its 0, 6, 11.
        covariance = cov[[0, 6, 11]] if np.all(np.isfinite(cov[[0, 6, 11]])) else None
        self._pose(PoseReading(stamp, position, velocity, q, covariance, source="odometry"))

    def _pose(self, reading: PoseReading) -> None:
        self.poses += 1
        self._emit_pose(reading)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._link is not None:
            self._link.close()
            self._link = None

    def link(self) -> dict[str, float | int | str]:
        link = self._link
        out: dict[str, float | int | str] = {
            "driver": "mavlink",
            "state": self._state,
            "endpoint": self.config.endpoint,
        }
        if link is None:
            return out
        last = link.last_rx_monotonic
        out["last_rx_age_s"] = -1.0 if last is None else round(time.monotonic() - last, 3)
        out["poses"] = self.poses
        out["ranges"] = self.ranges
        out.update({f"rx_{k.lower()}": v for k, v in link.received.items()})
        out.update({f"rejected_{k}": v for k, v in link.rejected.items()})
        return out
