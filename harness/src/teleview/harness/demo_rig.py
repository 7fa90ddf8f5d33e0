"""``teleview demo`` as the browser tests run it: small composites and a slow PTZ (the browser, the test
and the four services share two cores), the operator's health on an endpoint of the test's, and a probe
that records the views, the gimbal's attitude and the services' health."""

from __future__ import annotations

import math
import socket

import numpy as np

from teleview.common import keys, messages
from teleview.common.geometry import euler_from_quat
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"
COMPOSITE = keys.view(V, "composite")
DELAYED = keys.view(V, "delayed")
ATTITUDE = keys.gimbal_attitude(V)
ONBOARD_HEALTH = keys.health(V, "onboard")
OPERATOR_HEALTH = keys.health(V, "operator")


class DemoRig:
    def __init__(self, delay_s: float, *, views: bool = True) -> None:
        """``views``: the probe watches the ground's composites too (the ground composes for it)."""
        self.http = free_port()
        self.operator_endpoint = f"tcp/{LOOPBACK}:{free_port()}"
        self.zenoh = free_port()
        while True:  # three consecutive free ports: onboard, ground, (spare)
            if all(_free(self.zenoh + i) for i in range(3)):
                break
            self.zenoh = free_port()
        self.demo = Process(
            [
                "demo",
                "--delay",
                str(delay_s),
                "--http",
                f"{LOOPBACK}:{self.http}",
                "--zenoh-port",
                str(self.zenoh),
                "--gimbal-port",
                str(free_port(socket.SOCK_DGRAM)),
                "--operator-listen",  # its health, to the test's probe
                self.operator_endpoint,
                # The browser, the test and the four services share two cores: a smaller composite
                # leaves them room.
                "--size",
                "640x360",
                "--ptz-fps",
                "15",
            ]
        )
        self.demo.wait_for(r"operator \S+: up", 60)
        self.demo.wait_for(r"onboard uav1: up", 60)
        self.probe = Probe(
            [f"tcp/{LOOPBACK}:{self.zenoh}", f"tcp/{LOOPBACK}:{self.zenoh + 1}", self.operator_endpoint]
        )
        for key in (*((COMPOSITE, DELAYED) if views else ()), ATTITUDE, ONBOARD_HEALTH, OPERATOR_HEALTH):
            self.probe.watch(key)

    def health(self, key: str, since: float) -> messages.Health:
        """The first health message on ``key`` published after ``since`` (monotonic s)."""
        self.probe.wait_until(lambda: bool(self.probe.since(key, since)), 10, f"{key} after {since}")
        return messages.decode(self.probe.since(key, since)[0][1], messages.Health)

    def yaw(self) -> float:
        """The gimbal's yaw in its newest attitude sample, degrees."""
        return math.degrees(
            euler_from_quat(
                np.asarray(messages.decode(self.probe.samples[ATTITUDE][-1][1], messages.AttitudeSample).q)
            )[0]
        )

    def close(self) -> int:
        self.probe.close()
        return self.demo.stop(30)


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return False
    return True
