"""What the ground sends the pages that compose the view themselves (design §8): the attitude to show at
the attitude rate (and at once on a command), each picture's capture rotation once it is due, and the
omni's model every second. The history, the clock mapping and the feed-forward stay here; the page does
the per-pixel work."""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from teleview.common import messages
from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.common.geometry import optical_rotation, rate_between
from teleview.common.handoff import Delay
from teleview.ground.compositor import Compositor
from teleview.ground.compositor.view import F64
from teleview.ground.frame_queue import Received
from teleview.ground.history import AttitudeHistory, HistoryError
from teleview.ground.ingest import CommandModel
from teleview.ground.plane_tracker import PlaneTracker
from teleview.ground.positions import PositionHistory

#: The step over which the pose's angular rate is measured (the history's own prediction, so it turns
#: towards a commanded rate as the view will).
RATE_STEP_NS = 5_000_000


def _rows(m: F64) -> messages.Mat3Rows:
    r = [float(v) for v in np.asarray(m, np.float64).ravel()]
    return (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])


def _triple(v: F64) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _gain(gain: F64) -> tuple[float, float, float]:
    """The omni's exposure gain to three decimals (a tenth of a grey level at full scale)."""
    return (round(float(gain[0]), 3), round(float(gain[1]), 3), round(float(gain[2]), 3))


def _lens(lens: KannalaBrandt) -> messages.PageLens:
    k = lens.k
    return messages.PageLens(
        fx=lens.fx,
        fy=lens.fy,
        cx=lens.cx,
        cy=lens.cy,
        k=(float(k[0]), float(k[1]), float(k[2]), float(k[3])),
        width=lens.width,
        height=lens.height,
        max_theta_deg=lens.max_theta_deg,
    )


class PageFeed:
    """Publishes on ``page/pose``, ``page/picture`` and ``page/cameras`` once :meth:`bind` gives it their
    publishers, whether a page listens or not: it is the vehicle's, not a viewer's, about 1 % of a core at
    130 attitude samples a second, and a recording keeps what the pages were told. However many pages
    compose, the ground does the same."""

    def __init__(
        self,
        compositor: Compositor,
        *,
        history: AttitudeHistory,
        body: AttitudeHistory,
        positions: PositionHistory,
        delay: Delay,
        commands: CommandModel,
        mode: str,
    ) -> None:
        self.compositor, self.history, self.body, self.positions = compositor, history, body, positions
        self.delay, self.commands, self.mode = delay, commands, mode
        self.errors: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        #: The plane measured from the PTZ's motion, where the prior is wrong (the display's).
        self.plane_tracker: PlaneTracker | None = None
        self._pub: dict[str, zenoh.Publisher] = {}

    def bind(self, publishers: dict[str, zenoh.Publisher]) -> None:
        """``page/{pose,picture,cameras}``'s publishers, by name."""
        self._pub = publishers

    def _put(self, name: str, message: messages.Message) -> None:
        self._pub[name].put(messages.encode(message))
        self.sent[name] += 1

    def listening(self) -> bool:
        """Bound (the service started)."""
        return bool(self._pub)

    def pose(self) -> None:
        """The attitude to show now, from the history (called after each sample and each command)."""
        if not self.listening():
            return
        now = time.time_ns()
        try:
            at, later = self.history.lookup(now), self.history.lookup(now + RATE_STEP_NS)
        except HistoryError:
            self.errors["pose_history"] += 1
            return
        rate = rate_between(at.q, later.q, RATE_STEP_NS / 1e9)
        c = self.history.commanded
        held = c is not None and now - c.t_ns < c.hold_ns
        pose = messages.PagePose(
            t_ns=now,
            q=(float(at.q[0]), float(at.q[1]), float(at.q[2]), float(at.q[3])),
            rate=(float(rate[0]), float(rate[1]), float(rate[2])),
            command=(c.yaw_deg_s, c.pitch_deg_s) if held and c is not None else None,
            command_ns=c.t_ns if held and c is not None else 0,
            extrapolated_s=at.extrapolated_ns / 1e9,
            clamped=at.clamped,
            delay_s=self.delay.seconds,
            **self._moving(now),
        )
        self._put("pose", pose)

    def _moving(self, now: int) -> dict[str, Any]:
        """The vehicle's position, velocity and the plane at ``now``, for a page that moves the view
        through it; or why it only turns it (:meth:`PositionHistory.motion`)."""
        motion, why = self.positions.motion(
            ptz_capture_ns=now, omni_capture_ns=None, display_ns=now, plane=self.compositor.plane, now_ns=now
        )
        if self.plane_tracker is not None:
            motion, why = self.plane_tracker.apply(motion, now, why)
        if motion is None or motion.plane is None:
            return {"translation": why}
        return {
            "position": _triple(self.positions.at(now)),
            "velocity": _triple(self.positions.velocity()),
            "plane_m": motion.plane.distance_m,
            "translation": why,
        }

    def _position(self, capture_ns: int) -> tuple[float, float, float] | None:
        try:
            return _triple(self.positions.at(capture_ns))
        except HistoryError:
            return None

    def due(self, camera: str, items: list[Received]) -> None:
        """``camera``'s frames released to the decoder (the display delay has passed): the newest one's
        capture rotation, for the pages that decode the same frames themselves."""
        if not items or not self.listening():
            return
        item = items[-1]
        header = item.header
        try:
            if camera == "ptz":
                focal = header.focal_mm or self.compositor.rig.ptz.focal_min_mm
                rotation = optical_rotation(self.history.at(item.capture_ns))
                k = self.compositor.ptz_model.intrinsics(focal, (header.width, header.height))
                centre = np.zeros(3)
            else:
                body = self.body if len(self.body) else None
                rotation, centre = self.compositor.omni_pose(body, item.capture_ns)
                k, focal = None, None
        except (HistoryError, ValueError):
            self.errors[f"picture_{camera}"] += 1
            return
        picture = messages.PagePicture(
            camera="ptz" if camera == "ptz" else "omni",
            frame_seq=header.seq,
            capture_ns=item.capture_ns,
            rotation=_rows(rotation),
            width=header.width,
            height=header.height,
            k=None if k is None else _rows(k),
            focal_mm=focal,
            centre=(float(centre[0]), float(centre[1]), float(centre[2])),
            gain=(1.0, 1.0, 1.0) if camera == "ptz" else _gain(self.compositor.gain),
            position=self._position(item.capture_ns),
        )
        self._put("picture", picture)

    def cameras(self) -> None:
        """The omni's model, the plane, the seam and the feed-forward: every second, for a page joining."""
        if not self.listening():
            return
        model, plane, c = self.compositor.omni_model, self.compositor.plane, self.commands
        dual = model if isinstance(model, DualFisheye) else None
        cameras = messages.PageCameras(
            front=_lens(dual.front if dual is not None else model),  # type: ignore[arg-type]
            back=None if dual is None else _lens(dual.back),
            r_back=None if dual is None else _rows(dual.r_back),
            plane_normal=plane.normal,
            plane_distance_m=None if plane.at_infinity else plane.distance_m,
            feather_px=self.compositor.feather_px,
            feed_forward=c.enabled,
            lag_s=c.lag_s,
            rate_limit_deg_s=c.rate_limit_deg_s,
            hold_ns=c.hold_ns,
            mode=self.mode,
        )
        self._put("cameras", cameras)
