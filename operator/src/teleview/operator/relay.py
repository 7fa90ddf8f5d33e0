"""The views on their way to the pages: each vehicle's composite (or delayed view) from Zenoh to every page
that shows it, the newest only, as fast as each page paints."""

from __future__ import annotations

import asyncio
import functools
import json
import threading
import time
from collections.abc import Coroutine, Mapping

import zenoh

from teleview.common import keys, messages
from teleview.operator.observer import PageObserver
from teleview.operator.viewer import Viewer


class ViewRelay:
    """Newest wins on the way from Zenoh to each page, twice, and neither is a ``Latest``: the consumer is
    the event loop, which must never block on a condition. Zenoh's threads leave the newest view of each
    source in ``_incoming`` (a dict under a lock) and wake the loop once with ``call_soon_threadsafe``;
    on the loop, each page's ``Viewer.pending`` keeps the newest of each view until its socket is free
    (one thread: no lock)."""

    def __init__(
        self, vehicle: str, viewers: Mapping[str, Viewer], controllers: Mapping[str, str | None]
    ) -> None:
        """``viewers`` and ``controllers``: the server's, read as they change."""
        self.vehicle = vehicle
        self.viewers, self.controllers = viewers, controllers
        self.study: PageObserver | None = None  # sees each frame's metadata on its way
        self._loop: asyncio.AbstractEventLoop | None = None
        self._session: zenoh.Session | None = None
        self._incoming: dict[tuple[str, str], tuple[bytes, bytes]] = {}  # from Zenoh's threads, for the loop
        self._incoming_lock = threading.Lock()
        self._subs: dict[tuple[str, str], zenoh.Subscriber[None]] = {}
        self._tasks: set[asyncio.Future[None]] = set()

    def attach(self, loop: asyncio.AbstractEventLoop, session: zenoh.Session) -> None:
        self._loop, self._session = loop, session
        self.follow()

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

    def _take_incoming(self) -> None:
        with self._incoming_lock:
            incoming, self._incoming = self._incoming, {}
        for (vehicle, view), item in incoming.items():
            for viewer in self.viewers.values():
                if (
                    viewer.vehicle == vehicle
                    and not viewer.composing
                    and (view == "composite") == viewer.predicting
                ):
                    viewer.pending[view] = item  # newest wins: a slow browser skips frames, never queues them
                    self.kick(viewer)

    def send_text(self, viewer: Viewer, text: str) -> None:
        """``text`` to ``viewer``'s page, without waiting for it."""
        self._spawn(viewer.ws.send_str(text))

    def _spawn(self, coroutine: Coroutine[object, object, None]) -> None:
        task = asyncio.ensure_future(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def kick(self, viewer: Viewer) -> None:
        """Send what is pending for ``viewer`` if it is not being sent already."""
        if not viewer.sending and viewer.pending:
            viewer.sending = True
            self._spawn(self._send_pending(viewer))

    async def _send_pending(self, viewer: Viewer) -> None:
        try:
            while viewer.pending and not viewer.ws.closed and viewer.ready(time.monotonic()):
                _, (header_bytes, jpeg) = viewer.pending.popitem()
                try:
                    header = messages.decode(header_bytes, messages.CompositeHeader)
                except messages.MessageError:
                    continue
                meta = self._meta(viewer, header)
                viewer.in_flight[header.seq] = time.monotonic()
                await viewer.ws.send_str(json.dumps(meta))
                await viewer.ws.send_bytes(jpeg)
        except (ConnectionResetError, RuntimeError):
            pass
        finally:
            viewer.sending = False

    def _meta(self, viewer: Viewer, header: messages.CompositeHeader) -> dict[str, object]:
        controller = self.controllers[viewer.vehicle]
        meta: dict[str, object] = {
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
            "speedMS": header.speed_m_s,
            "planeM": header.plane_m,
            "translation": header.translation,
            "controlHeld": controller == viewer.name,
            "controller": controller,
            "role": viewer.role,
        }
        if self.study is not None:
            self.study.on_meta(meta, viewer.run, header)  # the run's state; nothing that tells a delay
        return meta

    def follow(self) -> None:
        """Subscribe to the views the pages on the server path show, and no others: the ground composes
        only for a subscriber, and a view nobody watches is work the cameras need the CPU for (a page
        that composes itself is sent the video instead: :mod:`.video_relay`)."""
        if self._session is None:
            return
        wanted = {
            (v.vehicle, "composite" if v.predicting else "delayed")
            for v in self.viewers.values()
            if not v.composing
        }
        for source in set(self._subs) - wanted:
            self._subs.pop(source).undeclare()
        for source in sorted(wanted - set(self._subs)):
            key = keys.view(*source)
            self._subs[source] = self._session.declare_subscriber(
                key, functools.partial(self._on_view, source)
            )

    def close(self) -> None:
        """No more views: Zenoh's subscriptions ended before the loop ends."""
        for sub in self._subs.values():
            sub.undeclare()
        self._subs.clear()
        self._session = None
