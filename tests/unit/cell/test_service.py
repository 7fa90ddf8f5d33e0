"""The servo service's image path in-process, over a real Zenoh session on loopback: a pair becomes a
pose (published on servo/pose, the loop engaged), and a pair whose measurement raises is a pair without a
pose, not the end of the vision thread."""

from __future__ import annotations

import time

import cv2
import numpy as np

from teleview.cell.camera.base import Image, side_by_side
from teleview.cell.robot.sim import SimRobot
from teleview.cell.service import ServoService
from teleview.cell.sim_cell import SimCell
from teleview.cell.stereo import Intrinsics
from teleview.cell.vision import Measurement, StereoVision, Taught, teach
from teleview.common import keys, messages
from teleview.common.sections import ServoConfig
from teleview.harness.processes import LOOPBACK, Probe, free_port

GOAL = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
START = np.array([0.4, 0.1, 0.4, 0.0, 0.0, np.radians(15)])


class FailingOnce(StereoVision):
    """The real front end, whose first measurement raises as OpenCV does on a pair it cannot take."""

    failed = False

    def measure(self, left: Image, right: Image) -> Measurement:
        if not self.failed:
            self.failed = True
            raise cv2.error("simulated OpenCV assertion")
        return super().measure(left, right)


def test_a_pair_becomes_a_pose_and_a_failing_measurement_is_survived() -> None:
    cell = SimCell(size=(640, 480), focal_px=800.0)
    cam = Intrinsics.ideal(cell.size, focal_px=800.0, baseline_m=cell.baseline_m)
    rec, _, points = teach(*cell.render(GOAL), (320, 240), cam)
    vision = FailingOnce(Taught(rec, points, GOAL, cell.size), cam, mount=cell.mount, desired_tcp=GOAL)
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    service = ServoService(
        ServoConfig(cell="cell1", start_running=True), SimRobot(START), GOAL, listen=[endpoint], vision=vision
    )
    service.start()
    probe = Probe([endpoint])
    try:
        probe.watch(keys.servo_pose("cell1"))
        probe.watch(keys.servo_state("cell1"))
        probe.watch(keys.health("cell1", "servo"))
        probe.wait_count(keys.servo_state("cell1"), 1, 10)
        ok, jpeg = cv2.imencode(".jpg", side_by_side(*cell.render(START)), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        pub = probe.session.declare_publisher(keys.stereo("cell1"))
        for i in range(2):  # the first raises, the second gives the pose
            header = messages.FrameHeader(
                seq=i + 1,
                camera="stereo",
                capture_ns=time.time_ns(),
                publish_ns=time.time_ns(),
                width=1280,
                height=480,
            )
            pub.put(jpeg.tobytes(), attachment=messages.encode(header))
            if i == 0:
                probe.wait_until(lambda: service.vision_error is not None, 10, "the failed measurement")
                assert service.vision_error == "measurement failed: error"
        probe.wait_count(keys.servo_pose("cell1"), 1, 10)
        pose = messages.decode(probe.since(keys.servo_pose("cell1"), 0)[0][1], messages.ServoPose)
        assert np.linalg.norm(np.array(pose.pose[:3]) - START[:3]) < 0.004
        assert service.engaged and service.vision_error is None
        # Its health, as every service's: what vision did, counted.
        health = keys.health("cell1", "servo")
        probe.wait_until(
            lambda: any(
                int(messages.decode(b, messages.Health).commands["pairs_measured"]) >= 1
                for _, b, _ in probe.since(health, 0)
            ),
            10,
            "the servo's health counting the measured pair",
        )
        last = messages.decode(probe.since(health, 0)[-1][1], messages.Health)
        assert last.service == "servo" and int(last.commands["engaged"]) == 1, last
        pub.undeclare()
    finally:
        probe.close()
        service.close()
