"""A MAVLink 2 gimbal over UDP (a gimbal device, or a Pixhawk relaying one).

Reads ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (earth or vehicle frame, as its flags say; vehicle-frame
attitudes are turned into the earth frame with the body attitude from ``ATTITUDE_QUATERNION``) and
``HEARTBEAT``; sends heartbeats and ``GIMBAL_MANAGER_SET_PITCHYAW`` rate and angle set-points. With a
signing key, outgoing messages are signed and unsigned or wrongly signed ones are refused and counted.

Capture time: the device's ``time_boot_ms`` mapped onto this host's clock by the smallest
arrival-minus-boot offset seen (a minimum filter, so link jitter does not move the stamps), kept
strictly increasing.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from teleview.common.devices import MavlinkGimbal
from teleview.common.geometry import InvalidQuaternion, as_quat, quat_multiply, quat_to_matrix
from teleview.onboard.gimbal.base import AttitudeReading, Gimbal, GimbalError
from teleview.onboard.gimbal.mavlink_link import BootClock, MavlinkLink, MavlinkPeer, mavlink2

log = logging.getLogger("teleview.onboard.gimbal")

EARTH_FLAGS = mavlink2.GIMBAL_DEVICE_FLAGS_YAW_LOCK | mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


class MavlinkGimbalDriver(Gimbal):
    def __init__(self, config: MavlinkGimbal) -> None:
        super().__init__()
        self.config = config
        self._peer = MavlinkPeer(
            config, name="gimbal", mav_type=mavlink2.MAV_TYPE_GCS, handle=self._handle, log=log
        )
        self._clock = BootClock()
        self._body_clock = BootClock()
        self.invalid_attitude = 0

    @property
    def _link(self) -> MavlinkLink | None:
        return self._peer.link

    def connect(self) -> None:
        try:
            self._peer.start()
        except (ValueError, OSError) as exc:
            raise GimbalError(f"gimbal {self.config.endpoint}: {exc}") from exc

    def _handle(self, message: Any, arrival_ns: int) -> None:
        kind = message.get_type()
        if kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            try:
                q = as_quat(list(message.q))
            except InvalidQuaternion:
                self.invalid_attitude += 1
                return
            rate = np.array(
                [message.angular_velocity_x, message.angular_velocity_y, message.angular_velocity_z]
            )
            rate = np.where(np.isfinite(rate), rate, 0.0)
            stamp = self._clock.stamp(int(message.time_boot_ms), arrival_ns)
            flags = int(message.flags)
            if flags & EARTH_FLAGS:
                self._emit_attitude(AttitudeReading(stamp, q, rate, "earth", flags))
                return
            body = self.latest_body()
            if body is None:  # vehicle frame and no autopilot attitude: pass on as it is
                self._emit_attitude(AttitudeReading(stamp, q, rate, "vehicle", flags))
                return
            r_wb = quat_to_matrix(body.q)
            self._emit_attitude(
                AttitudeReading(stamp, quat_multiply(body.q, q), body.rate + r_wb @ rate, "earth", flags)
            )
        elif kind == "ATTITUDE_QUATERNION":
            try:
                q = as_quat([message.q1, message.q2, message.q3, message.q4])
            except InvalidQuaternion:
                self.invalid_attitude += 1
                return
            rate_b = np.array([message.rollspeed, message.pitchspeed, message.yawspeed])
            stamp = self._body_clock.stamp(int(message.time_boot_ms), arrival_ns)
            self._emit_body(AttitudeReading(stamp, q, quat_to_matrix(q) @ rate_b, "earth"))

    def _send_pitchyaw(self, *, pitch: float, yaw: float, pitch_rate: float, yaw_rate: float) -> None:
        link = self._link
        if link is None:
            return
        flags = mavlink2.GIMBAL_MANAGER_FLAGS_YAW_LOCK | mavlink2.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
        link.send(
            link.mav.gimbal_manager_set_pitchyaw_encode(0, 0, flags, 0, pitch, yaw, pitch_rate, yaw_rate)
        )

    def set_rates(self, yaw_deg_s: float, pitch_deg_s: float) -> None:
        nan = math.nan
        self._send_pitchyaw(
            pitch=nan, yaw=nan, pitch_rate=math.radians(pitch_deg_s), yaw_rate=math.radians(yaw_deg_s)
        )

    def set_angles(self, yaw_deg: float, pitch_deg: float) -> None:
        nan = math.nan
        self._send_pitchyaw(
            pitch=math.radians(pitch_deg), yaw=math.radians(yaw_deg), pitch_rate=nan, yaw_rate=nan
        )

    def close(self) -> None:
        self._peer.close()

    def link(self) -> dict[str, float | int | str]:
        return {**self._peer.health(), "invalid_attitude": self.invalid_attitude}
