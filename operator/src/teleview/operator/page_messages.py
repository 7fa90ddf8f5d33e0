"""What a page says, by its ``type``: a dispatch table of handlers, each with its fields checked
(:mod:`teleview.operator.page_limits`), and a viewer's page held to watching."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from collections.abc import Awaitable, Callable, Sequence
from typing import Protocol

from aiohttp import WSCloseCode, WSMsgType

from teleview.operator import page_limits as limits
from teleview.operator.control import Control
from teleview.operator.observer import PageObserver
from teleview.operator.relay import ViewRelay
from teleview.operator.stick import shape_input
from teleview.operator.video_relay import CAMERAS, VideoRelay
from teleview.operator.viewer import Viewer

log = logging.getLogger("teleview.operator")


class Command(Protocol):
    """Sends a gimbal command: rates (deg/s), or with ``mode="angle"`` angles (deg)."""

    def __call__(
        self,
        vehicle: str,
        yaw: float,
        pitch: float,
        zoom_mm: float | None,
        source: str,
        *,
        mode: str = "rate",
    ) -> None: ...


class PageMessages:
    def __init__(
        self,
        *,
        vehicles: Sequence[str],
        control: Control,
        relay: ViewRelay,
        full_stick_deg_s: float,
        command: Command,
        delay: Callable[[str, float], None],
        coverage: dict[str, str],
        video: VideoRelay,
    ) -> None:
        """``command``: sends a gimbal command; ``delay``: sets a vehicle's display delay (a study run);
        ``coverage``: each vehicle's newest calibration state, for a page that picks it."""
        self.vehicles, self.control, self.relay = list(vehicles), control, relay
        self.full_stick_deg_s = full_stick_deg_s
        self._command, self._delay, self.coverage = command, delay, coverage
        self.video = video
        self.study: PageObserver | None = None
        #: What the pages sent that was refused, by reason.
        self.refused: Counter[str] = Counter()
        self._handlers: dict[str, Callable[[Viewer, dict[str, object]], Awaitable[None]]] = {
            "painted": self._painted,
            "mode": self._mode,
            "vehicle": self._vehicle,
            "input": self._input,
            "release": self._release_asked,
            "path": self._path,
            "keyframe": self._keyframe,
        }

    async def on_frame(self, viewer: Viewer, msg: object) -> None:
        """One WebSocket message: a text one handled; one over the size limit refused (aiohttp closes
        that socket: reading on would take the memory the limit is there to keep); a binary one answered
        as malformed."""
        kind, data = msg.type, msg.data  # type: ignore[attr-defined]
        if kind == WSMsgType.TEXT:
            try:
                await self._dispatch(viewer, limits.read_message(data))
            except limits.Malformed as exc:
                self.refused["malformed"] += 1
                await _error(viewer, f"malformed: {exc}")
        elif kind == WSMsgType.ERROR and getattr(data, "code", None) == WSCloseCode.MESSAGE_TOO_BIG:
            self.refused["oversize"] += 1
            log.warning("operator: %s sent more than %d bytes at once", viewer.name, limits.MAX_MESSAGE_BYTES)
        elif kind == WSMsgType.BINARY:
            self.refused["malformed"] += 1
            await _error(viewer, "malformed: the page sends text")

    async def _dispatch(self, viewer: Viewer, msg: dict[str, object]) -> None:
        kind = str(msg["type"])
        if viewer.role != "pilot" and kind not in limits.VIEWER_MESSAGES:
            self.refused["viewer"] += 1
            await _error(viewer, f"a viewer's page may not {kind}")
        elif kind in self._handlers:
            await self._handlers[kind](viewer, msg)
        elif kind.startswith("study-") and self.study is not None:
            await self._study(viewer, msg)

    async def _painted(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """The page has a frame on screen and may take the next."""
        viewer.in_flight.pop(int(limits.number(msg, "seq", -1, -1, 2**63)), None)
        viewer.painted += 1
        self.relay.kick(viewer)

    async def _mode(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """The composite or the delayed view (not in a study session: the case sets it)."""
        if not (self.study is not None and self.study.session):
            viewer.predicting = limits.flag(msg, "predicting", True)
            self.relay.follow()

    async def _path(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """The page composes the view itself (``page``: it is sent the video) or shows the ground's."""
        path = limits.text(msg, "path")
        if path not in ("page", "server"):
            raise limits.Malformed(f"path must be 'page' or 'server', not {path!r}")
        viewer.composing = path == "page"
        if viewer.composing:
            self.video.join(viewer)
        else:
            self.video.leave(viewer)
        self.relay.follow()

    async def _keyframe(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """A composing page lost its place in a camera's stream (a gap, a decode error)."""
        camera = limits.text(msg, "camera")
        if camera not in CAMERAS:
            raise limits.Malformed(f"no camera {camera!r}")
        if viewer.composing:
            self.video.keyframe(viewer.vehicle, camera)

    async def _vehicle(self, viewer: Viewer, msg: dict[str, object]) -> None:
        await self.pick(viewer, limits.text(msg, "vehicle"))

    async def _release_asked(self, viewer: Viewer, _msg: dict[str, object]) -> None:
        self.control.release(viewer.vehicle, viewer.name)

    async def _input(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """A stick or key input: the page takes control if nobody holds it, then the command goes out
        (at most :data:`~teleview.operator.page_limits.MAX_INPUTS_PER_S` a second per page)."""
        yaw = shape_input(limits.number(msg, "yaw", 0.0, -1.0, 1.0)) * self.full_stick_deg_s
        pitch = shape_input(limits.number(msg, "pitch", 0.0, -1.0, 1.0)) * self.full_stick_deg_s
        step = limits.optional_number(msg, "zoom", -1.0, 1.0)
        v = viewer.vehicle
        holder = self.control.holders[v]
        if holder not in (None, viewer.name):
            await viewer.ws.send_str(json.dumps({"type": "control", "controller": holder, "held": False}))
            return
        if not viewer.inputs.take(time.monotonic()):
            self.refused["input_rate"] += 1
            return
        if self.control.take(v, viewer.name) is None:
            log.info("operator: %s took control of %s", viewer.name, v)
            if viewer.composing:  # no frame header tells a composing page that it holds control
                answer = {"type": "control", "controller": viewer.name, "held": True}
                await viewer.ws.send_str(json.dumps(answer))
        zoom_mm = None if step is None else self.control.zoom(v, step)
        self._command(v, yaw, pitch, zoom_mm, viewer.name)

    async def _study(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """A study message: the page's run started (the gimbal sent to the task's start), stopped, rated."""
        assert self.study is not None
        try:
            viewer.run, answer, start = self.study.message(viewer.run, msg, viewer.predicting)
        except ValueError as exc:
            await _error(viewer, str(exc))
            return
        if start is not None and viewer.run is not None:  # a run starts: the ground set to its delay
            self._command(viewer.vehicle, start[0], start[1], None, viewer.name, mode="angle")
            self._delay(viewer.vehicle, viewer.run.delay_s)
            if self.study.session:  # ... and the page to the case's view
                viewer.predicting = viewer.run.prediction
                self.relay.follow()
        await viewer.ws.send_str(json.dumps(answer))

    def release(self, viewer: Viewer) -> None:
        """Control of the viewer's vehicle given up, the gimbal stopped, if it held it."""
        if self.control.release(viewer.vehicle, viewer.name):
            self._command(viewer.vehicle, 0.0, 0.0, None, viewer.name)
            log.info("operator: %s released control of %s", viewer.name, viewer.vehicle)

    async def pick(self, viewer: Viewer, vehicle: str) -> None:
        """The page shows (and steers) another vehicle: control of the one it left is released."""
        if vehicle not in self.vehicles:
            await _error(viewer, f"no vehicle {vehicle!r} here")
            return
        if vehicle != viewer.vehicle:
            self.release(viewer)
            viewer.vehicle = vehicle
            viewer.pending.clear()
            viewer.in_flight.clear()
            if viewer.composing:
                self.video.join(viewer)  # the new vehicle's stream, from its next keyframe
            self.relay.follow()
            log.info("operator: %s watches %s", viewer.name, vehicle)
        answer = {"type": "vehicle", "vehicle": vehicle, "controller": self.control.holders[vehicle]}
        await viewer.ws.send_str(json.dumps(answer))
        if vehicle in self.coverage:
            await viewer.ws.send_str(self.coverage[vehicle])


async def _error(viewer: Viewer, text: str) -> None:
    await viewer.ws.send_str(json.dumps({"type": "error", "error": text}))
