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
from typing import Any

import numpy as np

from teleview.common.devices import MavlinkAutopilot
from teleview.common.geometry import InvalidQuaternion, Quat, as_quat, quat_to_matrix
from teleview.onboard.autopilot.base import Autopilot, AutopilotError, PoseReading, RangeReading
from teleview.onboard.gimbal.mavlink_link import BootClock, MavlinkPeer, mavlink2

log = logging.getLogger("teleview.onboard.autopilot")

#: ODOMETRY's velocity frames that are the body's (turned into NED with the odometry's attitude).
BODY_FRAMES = {mavlink2.MAV_FRAME_BODY_FRD, mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED}


class MavlinkAutopilotDriver(Autopilot):
    def __init__(self, config: MavlinkAutopilot) -> None:
        super().__init__()
        self.config = config
        self._peer = MavlinkPeer(
            config,
            name="autopilot",
            mav_type=mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
            handle=self._handle,
            log=log,
            link_id=2,
        )
        self._clocks = {kind: BootClock() for kind in ("position", "odometry", "range")}
        self._q: Quat | None = None
        self.poses = 0
        self.ranges = 0

    def connect(self) -> None:
        try:
            self._peer.start()
        except (ValueError, OSError) as exc:
            raise AutopilotError(f"autopilot {self.config.endpoint}: {exc}") from exc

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
        self._peer.close()

    def link(self) -> dict[str, float | int | str]:
        return {**self._peer.health(), "poses": self.poses, "ranges": self.ranges}
