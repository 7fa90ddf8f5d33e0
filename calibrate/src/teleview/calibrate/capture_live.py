"""``teleview calibrate capture`` from the live cameras: the frames the ground receives, each offered to
the recorder (:mod:`teleview.calibrate.recorder`), what it still lacks on the terminal and on
``teleview/{v}/calibrate/coverage`` for the operator page, until every step has its views."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from teleview.calibrate.live import LiveCameras
from teleview.calibrate.recorder import CaptureError, ViewRecorder
from teleview.calibrate.stereo_live import LiveStereo
from teleview.common.board import Board
from teleview.common.cli import UsageError, network, wait_for_signal
from teleview.common.logs import setup_logging
from teleview.common.rig import RigConfig
from teleview.common.session import EndpointError

#: How often the newest frames are looked at (a board search costs tens of ms at 1080p).
LOOK_PERIOD_S = 0.2
#: How often the coverage is published for the page (and when it changes).
PUBLISH_PERIOD_S = 1.0
NOTE_PERIOD_S = 2.0
CAMERAS = {"ptz": ("ptz",), "omni": ("omni",), "rig": ("ptz", "omni")}


@dataclass
class Terminal:
    """The coverage on the terminal when it changes, and what to do next (at most every ``NOTE_PERIOD_S``,
    so a note that flickers while the gimbal moves does not flood it)."""

    state: list[str] = field(default_factory=list)
    note: str = ""
    noted: float = -math.inf

    def show(self, recorder: Capturing) -> None:
        state, note, now = recorder.lines(), recorder.note, time.monotonic()
        if state != self.state:
            print("\n".join(state), file=sys.stderr, flush=True)
            self.state = state
        if note and note != self.note and now - self.noted >= NOTE_PERIOD_S:
            print(note, file=sys.stderr, flush=True)
            self.note, self.noted = note, now


class Capturing(Protocol):
    """What the loop drives: a recorder's state and the view it saved from the newest frames, if any."""

    note: str

    @property
    def entries(self) -> Sequence[object]: ...
    @property
    def complete(self) -> bool: ...
    def lines(self) -> list[str]: ...
    def message(self) -> dict[str, Any]: ...


def _loop(
    recorder: Capturing, look: Callable[[], str | None], publish: Callable[[bytes], None], timeout: float
) -> None:
    """``look`` at the newest frames every ``LOOK_PERIOD_S`` until the recorder is complete, ``timeout``
    (0: none) passes or a signal stops it; what was saved, the state and what to do next on the terminal,
    the state published for the page."""
    stop = wait_for_signal()
    deadline = time.monotonic() + timeout if timeout else math.inf
    terminal = Terminal()
    published = 0.0
    while not stop.is_set() and not recorder.complete and time.monotonic() < deadline:
        saved = look()
        if saved:
            print(f"calibrate capture: {saved}", file=sys.stderr, flush=True)
        terminal.show(recorder)
        if saved or time.monotonic() - published > PUBLISH_PERIOD_S:
            publish(json.dumps(recorder.message()).encode())
            published = time.monotonic()
        stop.wait(LOOK_PERIOD_S)
    publish(json.dumps(recorder.message()).encode())


def _drive(
    live: LiveCameras | LiveStereo, recorder: Capturing, look: Callable[[], str | None], timeout: float
) -> None:
    """Start ``live``, run the loop, and close ``live`` however it ends (a failed start too: its threads
    would otherwise keep the process alive)."""
    try:
        live.start()
        _loop(recorder, look, live.publish_coverage, timeout)
    except (CaptureError, EndpointError) as exc:
        raise UsageError(str(exc)) from None
    finally:
        live.close()


def _ended(recorder: Capturing, board: Board, out: Path) -> int:
    views = len(recorder.entries)
    if recorder.complete:
        print(f"calibrate capture: {views} views of {board.text} in {out}", file=sys.stderr)
        return 0
    kept = f"{views} views kept in {out} (capture.json lists them)" if views else "no view saved"
    print(f"calibrate capture: stopped before complete: {kept}", file=sys.stderr)
    return 1


def capture_live(
    args: argparse.Namespace, rig: RigConfig, board: Board, out: Path, zooms: list[float]
) -> int:
    """Capture until every step has ``--views`` views, ``--timeout`` passes or the user stops it; 0 when
    complete, 1 when stopped before (what was saved stays, with its ``capture.json``)."""
    setup_logging(verbose=args.verbose)
    if args.camera == "stereo":
        return _capture_stereo(args, rig, board, out)
    recorder = ViewRecorder(out, rig, board, args.camera, args.views, tuple(zooms or [rig.onboard.zoom_mm]),
                        args.lens, args.tilt_deg)  # fmt: skip
    live = LiveCameras(rig, CAMERAS[args.camera], **network(args))

    def look() -> str | None:
        ptz, omni = live.newest("ptz"), live.newest("omni")
        attitude = live.attitude_at(ptz.capture_ns) if ptz is not None else None
        return recorder.offer(ptz, omni, attitude)

    _drive(live, recorder, look, args.timeout)
    return _ended(recorder, board, out)


def _capture_stereo(args: argparse.Namespace, rig: RigConfig, board: Board, out: Path) -> int:
    """The servo cell's pair (``--id`` or the rig's ``stereo_source.cell``)."""
    from teleview.calibrate.stereo_live import StereoRecorder  # noqa: PLC0415

    recorder = StereoRecorder(out, board, args.views, args.tilt_deg)
    live = LiveStereo(args.id or rig.stereo_source.cell, **network(args))
    seen = -1

    def look() -> str | None:
        nonlocal seen
        newest = live.newest()
        if newest is None or newest[1] == seen:
            return None
        seen = newest[1]
        return recorder.offer(newest[0])

    _drive(live, recorder, look, args.timeout)
    return _ended(recorder, board, out)
