"""``teleview operator``: a local web server and one page for the operator.

The page gets the composite (or the delayed view, toggled with ``P``) over a WebSocket as binary JPEG,
each preceded by its metadata as JSON, and paints it at once. Keyboard and gamepad input arrive as JSON
and become gimbal rate commands on Zenoh. Many viewers may watch; one holds control at a time.
"""

from __future__ import annotations

import asyncio
import functools
import itertools
import json
import logging
import os
import threading
import time
from collections.abc import Sequence
from importlib import resources

import zenoh
from aiohttp import WSMsgType, web

from teleview.common import keys, messages
from teleview.common.command_auth import signer_for
from teleview.common.service import ServiceBase
from teleview.common.session import COMMANDS, EndpointError, check_endpoint, publisher
from teleview.operator.stick import shape_input
from teleview.operator.study_desk import StudyDesk
from teleview.operator.viewer import Viewer

log = logging.getLogger("teleview.operator")
INPUT_PERIOD_S = 0.05
HEALTH_PERIOD_S = 1.0


class ServeError(RuntimeError):
    """The page cannot be served where asked (the port in use, not an address of this host)."""


class OperatorServer(ServiceBase):
    def __init__(
        self,
        *,
        vehicle: str,
        vehicles: Sequence[str] = (),
        connect: Sequence[str],
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        zoom_range_mm: tuple[float, float] = (5.0, 50.0),
        full_stick_deg_s: float = 60.0,
        study: StudyDesk | None = None,
    ) -> None:
        super().__init__("operator", vehicle, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.vehicle = vehicle
        #: What a page may pick: the service's own vehicle first (a new page's), then the others.
        self.vehicles = [keys.check_id(v) for v in dict.fromkeys([vehicle, *vehicles])]
        self._signer = signer_for(zenoh_config)
        self.full_stick_deg_s = full_stick_deg_s  # the rig's operator.full_stick_deg_s
        self.study = study
        self.zoom_min_mm, self.zoom_max_mm = zoom_range_mm
        self.zoom_mm = dict.fromkeys(self.vehicles, zoom_range_mm[0])
        self.connect = [check_endpoint(e, role="connect") for e in connect]  # bad input before any start
        self.listen = [check_endpoint(e, role="listen") for e in listen]
        self.host, self.port = host, port
        self.viewers: dict[str, Viewer] = {}
        #: Who steers each vehicle: one page at a time per vehicle.
        self.controllers: dict[str, str | None] = dict.fromkeys(self.vehicles)
        self._names = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._latest: dict[tuple[str, str], tuple[bytes, bytes]] = {}  # (vehicle, view) -> the newest
        self._incoming: dict[tuple[str, str], tuple[bytes, bytes]] = {}  # from Zenoh's threads, for the loop
        self._incoming_lock = threading.Lock()
        self._subs: dict[tuple[str, str], zenoh.Subscriber[None]] = {}
        #: Each vehicle's newest calibration coverage (``teleview calibrate capture``), as the page gets it.
        self.coverage: dict[str, str] = {}
        self._pub_cmd: dict[str, zenoh.Publisher] = {}
        self._pub_delay: dict[str, zenoh.Publisher] = {}
        self.commands_sent = 0
        self.runner: web.AppRunner | None = None
        self._tasks: set[asyncio.Future[None]] = set()

    # -- Zenoh side (callbacks on Zenoh threads hand over to the event loop) --------------------------
    @property
    def controller(self) -> str | None:
        """Who steers the service's own vehicle."""
        return self.controllers[self.vehicle]

    def _on_view(self, source: tuple[str, str], sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        if attachment is None or self._loop is None:
            return
        item = (attachment.to_bytes(), sample.payload.to_bytes())
        # Newest wins on the way into the event loop too: a loop that falls behind (a busy CPU) finds the
        # newest composite of each view when it gets to it, never a queue of callbacks holding old ones.
        with self._incoming_lock:
            first = not self._incoming
            self._incoming[source] = item
        if first:
            self._loop.call_soon_threadsafe(self._take_incoming)

    def _on_coverage(self, vehicle: str, sample: zenoh.Sample) -> None:
        """A live calibration capture's state: to the pages watching ``vehicle`` (a bad one is dropped)."""
        try:
            state = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if not isinstance(state, dict) or self._loop is None:
            return
        text = json.dumps({**state, "type": "calibration", "vehicle": vehicle})
        self._loop.call_soon_threadsafe(self._deliver_coverage, vehicle, text)

    def _deliver_coverage(self, vehicle: str, text: str) -> None:
        self.coverage[vehicle] = text
        for viewer in self.viewers.values():
            if viewer.vehicle == vehicle and not viewer.ws.closed:
                self._send_text(viewer, text)

    def _send_text(self, viewer: Viewer, text: str) -> None:
        task = asyncio.ensure_future(viewer.ws.send_str(text))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _take_incoming(self) -> None:
        with self._incoming_lock:
            incoming, self._incoming = self._incoming, {}
        for source, item in incoming.items():
            self._deliver(source, item)

    def _deliver(self, source: tuple[str, str], item: tuple[bytes, bytes]) -> None:
        self._latest[source] = item
        vehicle, view = source
        for viewer in self.viewers.values():
            if viewer.vehicle == vehicle and (view == "composite") == viewer.predicting:
                viewer.pending[view] = item  # newest wins: a slow browser skips frames, it never queues them
                self._kick(viewer)

    def _kick(self, viewer: Viewer) -> None:
        """Send what is pending for ``viewer`` if it is not being sent already."""
        if not viewer.sending and viewer.pending:
            viewer.sending = True
            task = asyncio.ensure_future(self._send_pending(viewer))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _send_pending(self, viewer: Viewer) -> None:
        try:
            while viewer.pending and not viewer.ws.closed and viewer.ready(time.monotonic()):
                _, (header_bytes, jpeg) = viewer.pending.popitem()
                try:
                    header = messages.decode(header_bytes, messages.CompositeHeader)
                except messages.MessageError:
                    continue
                controller = self.controllers[viewer.vehicle]
                meta = {
                    "type": "frame",
                    "vehicle": viewer.vehicle,
                    "view": header.view,
                    "predicting": header.predicting,
                    "contentAgeMs": round(header.content_age_s * 1000, 1),
                    "seq": header.seq,
                    "displayNs": header.display_ns,
                    "publishNs": header.publish_ns,
                    "sentNs": time.time_ns(),
                    "stale": header.stale,
                    "yawDeg": round(header.yaw_deg, 3),
                    "pitchDeg": round(header.pitch_deg, 3),
                    "omniFraction": round(header.omni_fraction, 3),
                    "emptyFraction": round(header.empty_fraction, 3),
                    "quality": header.quality,
                    "controlHeld": controller == viewer.name,
                    "controller": controller,
                }
                if self.study is not None:
                    self.study.on_meta(
                        meta, viewer.run, header
                    )  # the run's state; nothing that tells a delay
                viewer.in_flight[header.seq] = time.monotonic()
                await viewer.ws.send_str(json.dumps(meta))
                await viewer.ws.send_bytes(jpeg)
        except (ConnectionResetError, RuntimeError):
            pass
        finally:
            viewer.sending = False

    def send_command(
        self,
        vehicle: str,
        yaw: float,
        pitch: float,
        zoom_mm: float | None,
        source: str,
        *,
        mode: str = "rate",
    ) -> None:
        """Rates (deg/s), or with ``mode="angle"`` angles (deg), to ``vehicle``'s gimbal."""
        cmd = messages.GimbalCommand(
            sent_ns=time.time_ns(),
            mode="angle" if mode == "angle" else "rate",
            yaw=yaw,
            pitch=pitch,
            zoom_mm=zoom_mm,
            source=source,
        )
        payload = messages.encode(cmd)
        if self._signer is None:
            self._pub_cmd[vehicle].put(payload)
        else:  # who sent it, for a vehicle that takes commands from named senders only
            signature = self._signer.attachment(
                keys.gimbal_cmd(vehicle), payload, receiver=self._clocks[vehicle]
            )
            self._pub_cmd[vehicle].put(payload, attachment=signature)
        self.commands_sent += 1

    # -- web side -------------------------------------------------------------------------------------
    async def index(self, _request: web.Request) -> web.Response:
        page = resources.files("teleview.operator").joinpath("static/index.html").read_text(encoding="utf-8")
        return web.Response(text=page, content_type="text/html")

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        viewer = Viewer(f"viewer-{next(self._names)}", ws, self.vehicle)
        self.viewers[viewer.name] = viewer
        log.info("operator: %s connected (%d watching)", viewer.name, len(self.viewers))
        hello = {"type": "hello", "name": viewer.name, "controller": self.controller}
        await ws.send_str(json.dumps(hello | {"vehicle": viewer.vehicle, "vehicles": self.vehicles}))
        if self.study is not None:
            await ws.send_str(json.dumps(self.study.hello()))
        if viewer.vehicle in self.coverage:  # a calibration under way: the page shows it at once
            await ws.send_str(self.coverage[viewer.vehicle])
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._on_message(viewer, msg.data)
        finally:
            del self.viewers[viewer.name]
            self._follow_views()
            self._release(viewer)
            log.info("operator: %s left (%d watching)", viewer.name, len(self.viewers))
        return ws

    async def _on_message(self, viewer: Viewer, data: str) -> None:
        try:
            msg = json.loads(data)
            kind = msg["type"]
        except (ValueError, KeyError, TypeError):
            return
        if kind == "painted":  # the page has a frame on screen and may take the next
            viewer.in_flight.pop(int(msg.get("seq", -1)), None)
            viewer.painted += 1
            self._kick(viewer)
        elif kind == "mode" and not (self.study is not None and self.study.session):
            viewer.predicting = bool(msg.get("predicting", True))
            self._follow_views()
        elif kind == "vehicle":
            await self._pick(viewer, str(msg.get("vehicle", "")))
        elif kind == "input":
            v = viewer.vehicle
            if self.controllers[v] not in (None, viewer.name):
                await viewer.ws.send_str(
                    json.dumps({"type": "control", "controller": self.controllers[v], "held": False})
                )
                return
            if self.controllers[v] is None:
                self.controllers[v] = viewer.name
                log.info("operator: %s took control of %s", viewer.name, v)
            yaw = shape_input(float(msg.get("yaw", 0.0))) * self.full_stick_deg_s
            pitch = shape_input(float(msg.get("pitch", 0.0))) * self.full_stick_deg_s
            step = msg.get("zoom")
            if step is not None:  # zoom keys: one step of 25 % in or out, within the lens range
                factor = 1.25 if float(step) > 0 else 0.8
                self.zoom_mm[v] = min(self.zoom_max_mm, max(self.zoom_min_mm, self.zoom_mm[v] * factor))
            self.send_command(v, yaw, pitch, self.zoom_mm[v] if step is not None else None, viewer.name)
        elif kind.startswith("study-") and self.study is not None:
            await self._on_study(viewer, msg)
        elif kind == "release" and self.controllers[viewer.vehicle] == viewer.name:
            self.controllers[viewer.vehicle] = None

    async def _on_study(self, viewer: Viewer, msg: dict[str, object]) -> None:
        """A study message: the page's run started (the gimbal sent to the task's start), stopped, rated."""
        assert self.study is not None
        try:
            viewer.run, answer, start = self.study.message(viewer.run, msg, viewer.predicting)
        except ValueError as exc:
            await viewer.ws.send_str(json.dumps({"type": "error", "error": str(exc)}))
            return
        if start is not None and viewer.run is not None:  # a run starts: the ground set to its delay
            self.send_command(viewer.vehicle, start[0], start[1], None, viewer.name, mode="angle")
            delay = messages.DisplayDelay(sent_ns=time.time_ns(), delay_s=viewer.run.delay_s)
            self._pub_delay[viewer.vehicle].put(messages.encode(delay))
            if self.study.session:  # ... and the page to the case's view
                viewer.predicting = viewer.run.prediction
                self._follow_views()
        await viewer.ws.send_str(json.dumps(answer))

    def _release(self, viewer: Viewer) -> None:
        """Control of the viewer's vehicle given up, the gimbal stopped, if it held it."""
        if self.controllers[viewer.vehicle] == viewer.name:
            self.controllers[viewer.vehicle] = None
            self.send_command(viewer.vehicle, 0.0, 0.0, None, viewer.name)
            log.info("operator: %s released control of %s", viewer.name, viewer.vehicle)

    async def _pick(self, viewer: Viewer, vehicle: str) -> None:
        """The page shows (and steers) another vehicle: control of the one it left is released."""
        if vehicle not in self.vehicles:
            await viewer.ws.send_str(json.dumps({"type": "error", "error": f"no vehicle {vehicle!r} here"}))
            return
        if vehicle != viewer.vehicle:
            self._release(viewer)
            viewer.vehicle = vehicle
            viewer.pending.clear()
            viewer.in_flight.clear()
            self._follow_views()
            log.info("operator: %s watches %s", viewer.name, vehicle)
        answer = {"type": "vehicle", "vehicle": vehicle, "controller": self.controllers[vehicle]}
        await viewer.ws.send_str(json.dumps(answer))
        if vehicle in self.coverage:
            await viewer.ws.send_str(self.coverage[vehicle])

    async def start(self) -> None:
        """Serve the page, then join Zenoh; :class:`ServeError` naming the address when it cannot be
        served (whatever was started is closed again)."""
        self._loop = asyncio.get_running_loop()
        app = web.Application()
        app.router.add_get("/", self.index)
        app.router.add_get("/ws", self.websocket)
        self.runner = web.AppRunner(app)
        await self.runner.setup()
        try:
            await web.TCPSite(self.runner, self.host, self.port).start()
        except OSError as exc:
            await self.close()
            reason = os.strerror(exc.errno).lower() if exc.errno and exc.errno > 0 else str(exc)
            raise ServeError(f"cannot serve http://{self.host}:{self.port}/: {reason}") from None
        try:
            session = self.open()
        except EndpointError:
            await self.close()
            raise
        self._pub_cmd = {v: publisher(session, keys.gimbal_cmd(v), COMMANDS) for v in self.vehicles}
        self._clocks = self.follow_clocks(self.vehicles) if self._signer else {}
        self._pub_delay = {v: publisher(session, keys.display_delay(v), COMMANDS) for v in self.vehicles}
        self.declare(
            *(
                session.declare_subscriber(keys.calibration(v), functools.partial(self._on_coverage, v))
                for v in self.vehicles
            )
        )
        self._follow_views()
        self.start_health(HEALTH_PERIOD_S, self._counters)
        self.announce_up(f"serving http://{self.host}:{self.port}/")

    def _counters(self) -> dict[str, float | int | str]:
        """Read from the health thread; the event loop writes them."""
        controllers = dict(self.controllers)
        return {
            "sent": self.commands_sent,
            "viewers": len(self.viewers),
            "controller": controllers[self.vehicle] or "",
            "vehicles": ",".join(self.vehicles),
        }

    def _follow_views(self) -> None:
        """Subscribe to what the pages show: the own vehicle's composite always, another vehicle's while a
        page watches it, a delayed view only while a page shows it (the ground makes it only for a
        subscriber, and nobody watching it is work the cameras need the CPU for)."""
        if self.session is None:
            return
        wanted = {(self.vehicle, "composite")} | {
            (v.vehicle, "composite" if v.predicting else "delayed") for v in self.viewers.values()
        }
        for source in set(self._subs) - wanted:
            self._subs.pop(source).undeclare()
        for source in sorted(wanted - set(self._subs)):
            key = keys.view(*source)
            self._subs[source] = self.session.declare_subscriber(
                key, functools.partial(self._on_view, source)
            )

    async def close(self) -> None:
        """Stop what :meth:`start` started, however far it got: Zenoh first, so no frame arrives for a
        loop that is ending, then the viewers and the web server."""
        for sub in self._subs.values():
            sub.undeclare()
        self._subs.clear()
        self.close_base()
        for viewer in list(self.viewers.values()):
            await viewer.ws.close()
        if self.runner is not None:
            await self.runner.cleanup()
            self.runner = None
