"""The autopilot interface every driver implements.

A driver reports the vehicle's pose as it arrives (callbacks on its own thread), stamped on this host's
clock: the local position (NED, m), its velocity (m/s), the attitude when the autopilot gives one, and
the rangefinder's newest distance with its own stamp. It passes on what the autopilot says, bad values
too: the ground refuses them, counts why, and falls back to a rotation-only prediction.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from teleview.common.geometry import Quat

F64 = NDArray[np.float64]


class AutopilotError(RuntimeError):
    """The autopilot link cannot be set up; the message names the endpoint and why."""


@dataclass(frozen=True)
class PoseReading:
    """The vehicle's pose at ``capture_ns`` (this host's clock); ``covariance`` is the position's
    variances (m²) when the autopilot gives them."""

    capture_ns: int
    position: F64
    velocity: F64
    q: Quat | None = None
    covariance: F64 | None = None
    source: Literal["local_position_ned", "odometry", "sim"] = "local_position_ned"


@dataclass(frozen=True)
class RangeReading:
    capture_ns: int
    distance_m: float


PoseListener = Callable[[PoseReading, RangeReading | None], None]


class Autopilot(abc.ABC):
    """One vehicle's autopilot: its pose, and its rangefinder when it has one."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._listeners: list[PoseListener] = []
        self._latest: PoseReading | None = None
        self._range: RangeReading | None = None

    def on_pose(self, listener: PoseListener) -> None:
        """``listener(pose, newest range)`` for each pose."""
        self._listeners.append(listener)

    def _emit_range(self, reading: RangeReading) -> None:
        with self._lock:
            self._range = reading

    def _emit_pose(self, reading: PoseReading) -> None:
        with self._lock:
            self._latest = reading
            newest_range = self._range
        for listener in self._listeners:
            listener(reading, newest_range)

    def latest(self) -> PoseReading | None:
        with self._lock:
            return self._latest

    def centre(self) -> F64 | None:
        """Where the vehicle is now, for a simulated camera to render from: the latest reading here; a
        simulated vehicle knows its true position."""
        reading = self.latest()
        return None if reading is None else reading.position

    @abc.abstractmethod
    def connect(self) -> None:
        """Start listening; raise :class:`AutopilotError` if the link cannot be set up."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop; safe to call twice."""

    @abc.abstractmethod
    def link(self) -> dict[str, float | int | str]:
        """Link state and counters, for health."""
