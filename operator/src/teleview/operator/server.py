"""``teleview operator``: a local web server and one page for the operator.

The page gets the composite (or the delayed view, toggled with ``P``) over a WebSocket as binary JPEG,
each preceded by its metadata as JSON, and paints it at once. Keyboard and gamepad input arrive as JSON
and become gimbal rate commands on Zenoh. Many pages may watch; one pilot's page holds control at a time.
Who may open the page, and from where, is :mod:`teleview.operator.page_access`; what a page may send, and
how much, :mod:`teleview.operator.page_limits`.
"""

from __future__ import annotations

import asyncio
import functools
import itertools
import json
import logging
import os
import ssl
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from importlib import resources

import zenoh
from aiohttp import web

from teleview.common import keys, messages
from teleview.common.command_auth import signer_for
from teleview.common.service import ServiceBase
from teleview.common.session import COMMANDS, EndpointError, check_endpoint, publisher
from teleview.operator import page_limits as limits
from teleview.operator.control import Control
from teleview.operator.observer import PageObserver
from teleview.operator.outbox import Outbox
from teleview.operator.page_access import ROLE, ROLES, PageAccess, load_tokens
from teleview.operator.page_messages import PageMessages
from teleview.operator.relay import ViewRelay
from teleview.operator.video_relay import CAMERAS, VideoRelay
from teleview.operator.viewer import Viewer

log = logging.getLogger("teleview.operator")
INPUT_PERIOD_S = 0.05
HEALTH_PERIOD_S = 1.0


#: The page's JavaScript modules, each served from ``static/`` at ``/static/{name}``.
SCRIPTS = ("page.js", "pagepath.js", "compose.js", "shaders.js", "geometry.js", "video.js", "predict.js")
#: A new version of the page takes effect at the next load.
NO_STORE = {"Cache-Control": "no-store"}


def _static(name: str) -> str:
    return resources.files("teleview.operator").joinpath("static", name).read_text(encoding="utf-8")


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
        study: PageObserver | None = None,
        tokens: Mapping[str, str] | None = None,
        tls: ssl.SSLContext | None = None,
        hostnames: Sequence[str] = (),
        page_compose: str = "auto",
    ) -> None:
        """``tokens``: each role's (:data:`~teleview.operator.page_access.ROLES`; None: made now);
        ``tls``: serve HTTPS with it; ``hostnames``: the names the page may be reached by, besides IP
        addresses and ``localhost``; ``page_compose``: who composes (the rig's ``operator.page_compose``)."""
        super().__init__("operator", vehicle, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.vehicle = vehicle
        #: What a page may pick: the service's own vehicle first (a new page's), then the others.
        self.vehicles = [keys.check_id(v) for v in dict.fromkeys([vehicle, *vehicles])]
        self._signer = signer_for(zenoh_config)
        self.study = study
        self.connect = [check_endpoint(e, role="connect") for e in connect]  # bad input before any start
        self.listen = [check_endpoint(e, role="listen") for e in listen]
        self.host, self.port = host, port
        self.tls = tls
        self.access = PageAccess(
            load_tokens({}) if tokens is None else tokens,
            port=port,
            tls=tls is not None,
            hostnames=tuple(hostnames),
        )
        self.viewers: dict[str, Viewer] = {}
        self.control = Control(self.vehicles, zoom_range_mm)
        self.relay = ViewRelay(vehicle, self.viewers, self.control.holders)
        self.relay.study = study
        self.page_compose = page_compose
        self.video = VideoRelay(self.viewers, self._publish_keyframe)
        self._pub_keyframe: dict[tuple[str, str], zenoh.Publisher] = {}
        self._names = itertools.count(1)
        #: Each vehicle's newest calibration coverage (``teleview calibrate capture``), as the page gets it.
        self.coverage: dict[str, str] = {}
        self.outbox: Outbox | None = None
        self.messages = PageMessages(
            vehicles=self.vehicles,
            control=self.control,
            relay=self.relay,
            full_stick_deg_s=full_stick_deg_s,  # the rig's operator.full_stick_deg_s
            command=self.send_command,
            delay=self._set_delay,
            coverage=self.coverage,
            video=self.video,
        )
        self.messages.study = study
        self.runner: web.AppRunner | None = None

    # -- Zenoh side (callbacks on Zenoh threads hand over to the event loop) --------------------------
    @property
    def controller(self) -> str | None:
        """Who steers the service's own vehicle."""
        return self.control.holders[self.vehicle]

    def _on_coverage(self, loop: asyncio.AbstractEventLoop, vehicle: str, sample: object) -> None:
        """A live calibration capture's state: to the pages watching ``vehicle`` (a bad one is dropped)."""
        try:
            state = json.loads(sample.payload.to_bytes())  # type: ignore[attr-defined]
        except ValueError:
            return
        if isinstance(state, dict):
            text = json.dumps({**state, "type": "calibration", "vehicle": vehicle})
            loop.call_soon_threadsafe(self._deliver_coverage, vehicle, text)

    def _deliver_coverage(self, vehicle: str, text: str) -> None:
        self.coverage[vehicle] = text
        for viewer in self.viewers.values():
            if viewer.vehicle == vehicle and not viewer.ws.closed:
                self.relay.send_text(viewer, text)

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
        """Rates (deg/s), or with ``mode="angle"`` angles (deg), to ``vehicle``'s gimbal: signed and put
        by the :class:`Outbox`'s thread, not here on the event loop."""
        assert self.outbox is not None, "start() first"
        cmd = messages.GimbalCommand(
            sent_ns=time.time_ns(),
            mode="angle" if mode == "angle" else "rate",
            yaw=yaw,
            pitch=pitch,
            zoom_mm=zoom_mm,
            source=source,
        )
        self.outbox.gimbal(vehicle, cmd)

    def _publish_keyframe(self, vehicle: str, camera: str) -> None:
        """A composing page's ask for a keyframe (rate-limited by the :class:`VideoRelay`)."""
        request = messages.KeyframeRequest(sent_ns=time.time_ns(), reason="page")
        self._pub_keyframe[(vehicle, camera)].put(messages.encode(request))

    def _set_delay(self, vehicle: str, delay_s: float) -> None:
        assert self.outbox is not None, "start() first"
        self.outbox.display_delay(vehicle, delay_s)

    # -- web side -------------------------------------------------------------------------------------
    async def index(self, _request: web.Request) -> web.Response:
        return web.Response(text=_static("index.html"), content_type="text/html")

    async def script(self, request: web.Request) -> web.Response:
        """One of the page's modules (:data:`SCRIPTS`), served as it is in the package: no build step."""
        name = request.match_info["name"]
        if name not in SCRIPTS:
            raise web.HTTPNotFound(text=f"teleview operator: no script {name!r}\n")
        return web.Response(text=_static(name), content_type="text/javascript", headers=NO_STORE)

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        if len(self.viewers) >= limits.MAX_CONNECTIONS:
            self.access.refused["connections"] += 1
            raise web.HTTPServiceUnavailable(text=f"{limits.MAX_CONNECTIONS} pages are connected already\n")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=limits.MAX_MESSAGE_BYTES)
        await ws.prepare(request)
        role = request[ROLE]
        viewer = Viewer(f"{role}-{next(self._names)}", ws, self.vehicle, role=role)
        self.viewers[viewer.name] = viewer
        self.relay.follow()  # the server path's views until the page says it composes
        log.info("operator: %s connected (%d watching)", viewer.name, len(self.viewers))
        hello = {
            "type": "hello",
            "name": viewer.name,
            "role": role,
            "controller": self.controller,
            # A study records its runs from the ground's views: its pages show them.
            "compose": "off" if self.study is not None else self.page_compose,
            "fullStickDegS": self.messages.full_stick_deg_s,
        }
        await ws.send_str(json.dumps(hello | {"vehicle": viewer.vehicle, "vehicles": self.vehicles}))
        if self.study is not None:
            await ws.send_str(json.dumps(self.study.hello()))
        if viewer.vehicle in self.coverage:  # a calibration under way: the page shows it at once
            await ws.send_str(self.coverage[viewer.vehicle])
        try:
            async for msg in ws:
                await self.messages.on_frame(viewer, msg)
        finally:
            del self.viewers[viewer.name]
            self.video.leave(viewer)
            self.relay.follow()
            self.messages.release(viewer)
            log.info("operator: %s left (%d watching)", viewer.name, len(self.viewers))
        return ws

    async def start(self) -> None:
        """Serve the page, then join Zenoh; :class:`ServeError` naming the address when it cannot be
        served (whatever was started is closed again)."""
        app = web.Application(middlewares=[self.access.middleware])
        app.router.add_get("/", self.index)
        app.router.add_get("/static/{name}", self.script)
        app.router.add_get("/ws", self.websocket)
        self.runner = web.AppRunner(app)
        await self.runner.setup()
        where = f"{self.access.scheme}://{self.host}:{self.port}/"
        try:
            await web.TCPSite(self.runner, self.host, self.port, ssl_context=self.tls).start()
        except OSError as exc:
            await self.close()
            reason = os.strerror(exc.errno).lower() if exc.errno and exc.errno > 0 else str(exc)
            raise ServeError(f"cannot serve {where}: {reason}") from None
        try:
            session = self.open()
        except EndpointError:
            await self.close()
            raise
        self.outbox = Outbox(
            {v: publisher(session, keys.gimbal_cmd(v), COMMANDS) for v in self.vehicles},
            {v: publisher(session, keys.display_delay(v), COMMANDS) for v in self.vehicles},
            self._signer,
            self.follow_clocks(self.vehicles) if self._signer else {},
        )
        on_coverage = functools.partial(self._on_coverage, asyncio.get_running_loop())
        self.declare(
            *(
                session.declare_subscriber(keys.calibration(v), functools.partial(on_coverage, v))
                for v in self.vehicles
            )
        )
        self._pub_keyframe = {
            (v, camera): publisher(session, keys.keyframe_request(v, camera), COMMANDS)
            for v in self.vehicles
            for camera in CAMERAS
        }
        self.relay.attach(asyncio.get_running_loop(), session)
        self.video.attach(asyncio.get_running_loop(), session)
        self.start_health(HEALTH_PERIOD_S, self._counters)
        for role in ROLES:  # the only place the tokens are ever written: the URLs to open
            log.info("operator %s: %s %s", self.vehicle, role, self.access.url(self.host, role))
        self.announce_up(f"serving {where}")

    def _counters(self) -> dict[str, float | int | str]:
        """Read from the health thread; the event loop writes them."""
        controllers = dict(self.control.holders)
        refused = Counter(dict(self.messages.refused)) + Counter(dict(self.access.refused))  # copies first
        return {
            "sent": 0 if self.outbox is None else self.outbox.sent,
            "viewers": len(self.viewers),
            "controller": controllers[self.vehicle] or "",
            "vehicles": ",".join(self.vehicles),
            **{f"refused_{reason}": n for reason, n in sorted(refused.items())},
            **{f"video_{what}": n for what, n in sorted(dict(self.video.counts).items())},
            "composing": sum(v.composing for v in list(self.viewers.values())),
        }

    async def close(self) -> None:
        """Stop what :meth:`start` started, however far it got: Zenoh's views first, so no frame arrives
        for a loop that is ending, then the viewers (each pilot's stop sent), the web server, Zenoh."""
        self.relay.close()
        self.video.close()
        for viewer in list(self.viewers.values()):
            await viewer.ws.close()
        if self.runner is not None:
            await self.runner.cleanup()
            self.runner = None
        if self.outbox is not None:
            self.outbox.close()
        self.close_base()
