"""The vehicle's cameras as the ground receives them, for a live calibration capture: the ground's own
ingest (frames whole and checked, on the ground's clock; the gimbal's attitude into a history) and
decoding, at the cameras' full size, without the compositor."""

from __future__ import annotations

import functools
import time
from collections import Counter
from collections.abc import Sequence

import numpy as np
import zenoh

from teleview.common import keys, messages
from teleview.common.handoff import Delay, shared_condition
from teleview.common.rig import RigConfig
from teleview.common.service import ServiceBase
from teleview.common.session import COMMANDS, FRAMES, publisher
from teleview.ground.compositor import Frame
from teleview.ground.decode import Decoding
from teleview.ground.frame_queue import frame_queue
from teleview.ground.history import AttitudeHistory, HistoryError
from teleview.ground.ingest import Ingest, new_arrivals
from teleview.ground.positions import PositionHistory
from teleview.ground.service import command_model
from teleview.ground.shown import CAMERAS, Shown
from teleview.ground.stages import StageCpu


class LiveCameras(ServiceBase):
    """Receives ``cameras`` of the rig's vehicle; :meth:`newest` gives each one's newest decoded frame."""

    def __init__(
        self,
        rig: RigConfig,
        cameras: Sequence[str],
        *,
        connect: Sequence[str],
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
    ) -> None:
        super().__init__("calibrate", rig.vehicle, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.rig, self.cameras = rig, tuple(cameras)
        self.history = AttitudeHistory(duration_s=10.0)
        self.cpu, self.rejected = StageCpu(), Counter[str]()
        arrived = shared_condition()  # shared: one decode thread takes from both
        self.queues = {cam: frame_queue(Delay(0.0), arrived) for cam in CAMERAS}  # shown as they come
        self.shown = Shown()
        self.ingest = Ingest(
            queues=self.queues,
            shown=self.shown,
            arrivals=new_arrivals(),  # nothing composes: nothing waits on them
            history=self.history,
            body=AttitudeHistory(duration_s=10.0),
            positions=PositionHistory(),  # not listened to: a calibration does not move the view
            commands=command_model(rig, feed_forward=False),
            cpu=self.cpu,
            rejected=self.rejected,
        )
        self.decoding = Decoding(
            rig,
            queues=self.queues,
            shown=self.shown,
            size=(rig.ptz.width, rig.ptz.height),  # decoded whole: the calibration needs every pixel
            request_keyframe=self._request_keyframe,
            cpu=self.cpu,
            rejected=self.rejected,
        )
        self._pub_keyframe: dict[str, zenoh.Publisher] = {}
        self._pub_coverage: zenoh.Publisher | None = None

    def start(self) -> None:
        session = self.open()
        v, ingest = self.entity, self.ingest
        self._pub_keyframe = {
            cam: publisher(session, keys.keyframe_request(v, cam), COMMANDS) for cam in CAMERAS
        }
        self._pub_coverage = publisher(session, keys.calibration(v), FRAMES)
        self.declare(
            *(
                session.declare_subscriber(
                    keys.camera(v, cam, codec), functools.partial(ingest.on_frame, cam, codec)
                )
                for cam in self.cameras
                for codec in keys.CODECS
            ),
            session.declare_subscriber(keys.gimbal_attitude(v), ingest.on_attitude),
        )
        stop = self.stopping
        self.spawn(functools.partial(ingest.clock_loop, session, v, stop), "calibrate-clock")
        self.spawn(functools.partial(self.decoding.loop, stop), "calibrate-decode")
        for cam in self.cameras:  # a picture at once rather than at the next keyframe
            self._request_keyframe(cam, "calibration capture")
        self.announce_up(f"capturing {', '.join(self.cameras)}")

    def newest(self, camera: str) -> Frame | None:
        shown = self.shown.picture(camera)
        return None if shown is None else shown.frame

    def attitude_at(self, capture_ns: int) -> np.ndarray | None:
        """The gimbal's attitude (w, x, y, z) when a frame was captured, or None if it is not known."""
        try:
            return self.history.lookup(capture_ns).q
        except HistoryError:
            return None

    def publish_coverage(self, state: bytes) -> None:
        if self._pub_coverage is not None:
            self._pub_coverage.put(state)

    def _request_keyframe(self, camera: str, reason: str) -> None:
        pub = self._pub_keyframe.get(camera)
        if pub is not None:
            pub.put(messages.encode(messages.KeyframeRequest(sent_ns=time.time_ns(), reason=reason)))

    def close(self) -> None:
        self.request_stop()
        self.decoding.close()
        self.close_base()
