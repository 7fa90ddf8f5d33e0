"""The gimbal interface every driver implements, and the factory that picks a driver by config type.

A driver reports attitude samples as they arrive (callbacks on its own thread), each stamped on this
host's clock, with the quaternion in the earth frame (NED) whenever it can be expressed there, and takes
rate or angle set-points in degrees.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleview.common.geometry import Quat


class GimbalError(RuntimeError):
    """The gimbal link cannot be set up; the message names the endpoint and why."""


@dataclass(frozen=True)
class AttitudeReading:
    """An attitude sample: host-clock capture time, quaternion, world-frame angular rate (rad/s)."""

    capture_ns: int
    q: Quat
    rate: NDArray[np.float64]
    frame: str = "earth"
    flags: int = 0


Listener = Callable[[AttitudeReading], None]


class Gimbal(abc.ABC):
    """One gimbal (and, through its autopilot, the body attitude when there is one)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._attitude_listeners: list[Listener] = []
        self._body_listeners: list[Listener] = []
        self._latest: AttitudeReading | None = None
        self._latest_body: AttitudeReading | None = None

    def on_attitude(self, listener: Listener) -> None:
        self._attitude_listeners.append(listener)

    def on_body(self, listener: Listener) -> None:
        self._body_listeners.append(listener)

    def _emit_attitude(self, reading: AttitudeReading) -> None:
        with self._lock:
            self._latest = reading
        for listener in self._attitude_listeners:
            listener(reading)

    def _emit_body(self, reading: AttitudeReading) -> None:
        with self._lock:
            self._latest_body = reading
        for listener in self._body_listeners:
            listener(reading)

    def latest(self) -> AttitudeReading | None:
        with self._lock:
            return self._latest

    def latest_body(self) -> AttitudeReading | None:
        with self._lock:
            return self._latest_body

    def pointing(self) -> Quat | None:
        """Where the camera on the gimbal points now, for a simulated camera to render: the latest
        reading here; a simulated gimbal knows its true attitude, without the IMU's noise."""
        reading = self.latest()
        return None if reading is None else reading.q

    @abc.abstractmethod
    def connect(self) -> None:
        """Start talking to the gimbal; raise :class:`GimbalError` if the link cannot be set up."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop; safe to call twice."""

    @abc.abstractmethod
    def set_rates(self, yaw_deg_s: float, pitch_deg_s: float) -> None:
        """Turn at these rates until told otherwise."""

    @abc.abstractmethod
    def set_angles(self, yaw_deg: float, pitch_deg: float) -> None:
        """Go to this attitude (earth frame)."""

    @abc.abstractmethod
    def link(self) -> dict[str, float | int | str]:
        """Link state and counters, for health."""
