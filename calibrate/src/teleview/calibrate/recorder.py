"""A live calibration capture's views: each frame offered, the board found, the view saved when it is
steady and adds what the capture lacks (a part of the image, a board pose), ``capture.json`` rewritten
after each save so an interrupted capture keeps what it has; the state for the terminal and the page."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from teleview.calibrate.coverage import Coverage
from teleview.calibrate.views_io import CAPTURE_FILE
from teleview.common.board import Board
from teleview.common.cameras import F64, DualFisheye, KannalaBrandt
from teleview.common.geometry import euler_from_quat
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Frame

#: A view is steady when its corners moved less than this since the frame before (no motion blur).
STEADY_PX = 1.0


class CaptureError(RuntimeError):
    """The capture cannot go on (frames of another size than the rig's, a folder it cannot write)."""


#: A zoom within this fraction of a step's counts as that step.
ZOOM_TOLERANCE = 0.02


def _field(lens: KannalaBrandt | DualFisheye) -> np.ndarray:
    """Which pixels of the lens's (or both lenses') image see anything."""
    if isinstance(lens, DualFisheye):
        return np.hstack([_field(lens.front), _field(lens.back)])
    return lens.field(lens.width, lens.height)


@dataclass
class Found:
    """The board in one frame: the corner ids and their pixels."""

    ids: np.ndarray
    pixels: F64


def steady(before: Found | None, found: Found) -> bool:
    """Whether the board stood still from the frame ``before`` to this one (six corners or more seen in
    both, moved under ``STEADY_PX`` at the median)."""
    if before is None:
        return False
    common, a, b = np.intersect1d(before.ids, found.ids, return_indices=True)
    if len(common) < 6:
        return False
    return float(np.median(np.linalg.norm(before.pixels[a] - found.pixels[b], axis=-1))) < STEADY_PX


@dataclass
class ViewRecorder:
    """``camera`` ``ptz`` (at each of ``zooms``), ``omni`` (the ``lens`` half of the dual image) or ``rig``
    (the PTZ and the omni camera together, with the gimbal's attitude): ``wanted`` views each."""

    out: Path
    rig: RigConfig
    board: Board
    camera: str
    wanted: int
    zooms: tuple[float, ...] = (5.0,)
    lens: str = "front"
    tilt_deg: float = 20.0
    steps: dict[str, Coverage] = field(default_factory=dict)
    entries: list[dict[str, Any]] = field(default_factory=list)
    last: dict[str, Found] = field(default_factory=dict)
    note: str = ""
    looked: int = -1  # the capture time of the last frame looked at

    def __post_init__(self) -> None:
        self.points = self.board.points()
        if self.camera == "ptz":
            size = (self.rig.ptz.width, self.rig.ptz.height)
            self.steps = {f"{z:g} mm": Coverage(size, self.wanted, self.tilt_deg) for z in self.zooms}
        else:
            lens = self._lens()
            size = (lens.width, lens.height)
            self.steps = {self.camera: Coverage(size, self.wanted, self.tilt_deg, _field(lens))}

    def _lens(self) -> KannalaBrandt | DualFisheye:
        omni = self.rig.omni
        if self.camera == "rig":
            return omni.camera()
        return (omni.back or omni.front).model() if self.lens == "back" else omni.front.model()

    # -- what a frame gives ----------------------------------------------------------------------------
    def _find(self, grey: np.ndarray) -> Found | None:
        detected = self.board.detect(grey)
        return None if detected is None else Found(detected[0], detected[1])

    def _steady(self, key: str, found: Found) -> bool:
        before, self.last[key] = self.last.get(key), found
        return steady(before, found)

    def _step(self, frame: Frame) -> str | None:
        if self.camera != "ptz":
            return self.camera
        zoom = frame.focal_mm if frame.focal_mm is not None else self.rig.onboard.zoom_mm
        for z in self.zooms:
            if abs(zoom / z - 1) <= ZOOM_TOLERANCE:
                return f"{z:g} mm"
        todo = [s for s, c in self.steps.items() if not c.complete]
        self.note = f"the zoom is {zoom:g} mm, not a step: set it to {todo[0] if todo else self.zooms[0]:}"
        return None

    def _image(self, frame: Frame) -> np.ndarray:
        grey = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
        if self.camera == "omni" and self.rig.omni.model == "dual_fisheye":
            width = self.rig.omni.front.width
            grey = grey[:, width:] if self.lens == "back" else grey[:, :width]
        return np.ascontiguousarray(grey)

    def _normalised(self, step: str, pixels: F64) -> F64:
        """Pixels as a pinhole camera of unit focal length sees them (for the board's pose)."""
        if self.camera in ("ptz", "rig"):
            zoom = float(step.split(maxsplit=1)[0]) if self.camera == "ptz" else self.zooms[0]
            k = self.rig.ptz.model().intrinsics(zoom)
            return np.asarray((pixels - k[:2, 2]) / np.diag(k)[:2], np.float64)
        rays, _ = self._lens().unproject(pixels)
        return np.asarray(rays[:, :2] / np.maximum(rays[:, 2:], 1e-6), np.float64)

    def _check_size(self, what: str, image: np.ndarray, size: tuple[int, int]) -> None:
        if (image.shape[1], image.shape[0]) != size:
            raise CaptureError(
                f"the {what} frames are {image.shape[1]}x{image.shape[0]}, the rig's {size[0]}x{size[1]}: "
                "a rig file that does not match the cameras (or onboard scales the video: set scale: 1.0)"
            )

    def offer(self, ptz: Frame | None, omni: Frame | None, attitude: np.ndarray | None) -> str | None:
        """Consider the newest frames (and the gimbal's attitude at the PTZ's); what was saved, or None
        (``note`` then says what is missing)."""
        main = omni if self.camera == "omni" else ptz
        if main is None or (self.camera == "rig" and (omni is None or attitude is None)):
            self.note = "waiting for the cameras' pictures"
            return None
        if main.capture_ns == self.looked:  # no new frame since the last look: nothing to judge steadiness by
            return None
        self.looked = main.capture_ns
        step = self._step(main)
        if step is None or self.steps[step].complete:
            return None
        grey = self._image(main)
        size = self.steps[step].size if self.camera != "rig" else (self.rig.ptz.width, self.rig.ptz.height)
        self._check_size("PTZ" if self.camera != "omni" else "omni lens", grey, size)
        found = self._find(grey)
        if found is None:
            self.note = f"the board is not in the {'omni lens' if self.camera == 'omni' else 'PTZ'}'s view"
            return None
        if not self._steady("main", found):
            self.note = "hold the board (and the gimbal) still"
            return None
        pose = self.steps[step].pose(self.points[found.ids], self._normalised(step, found.pixels))
        if self.camera != "rig":
            q = attitude if self.camera == "ptz" else None
            return self._save(step, found.pixels, pose, [grey], main, q=q)
        assert omni is not None and ptz is not None
        omni_grey = cv2.cvtColor(omni.image, cv2.COLOR_BGR2GRAY)
        self._check_size("omni", omni_grey, self.steps[step].size)
        seen = self._find(omni_grey)
        if seen is None:
            self.note = "the board is in the PTZ's view but not in the omni camera's"
            return None
        return self._save(step, seen.pixels, pose, [grey, omni_grey], ptz, q=attitude)

    def _save(
        self,
        step: str,
        pixels: F64,
        pose: str,
        images: list[np.ndarray],
        frame: Frame,
        *,
        q: np.ndarray | None,
    ) -> str | None:
        coverage = self.steps[step]
        why = coverage.worth(pixels, pose)
        if why is None:
            self.note = "move the board (or the gimbal) to what is missing"
            return None
        n = len(self.entries)
        if self.camera == "rig":
            assert q is not None
            entry: dict[str, Any] = {"ptz": f"ptz_{n:03d}.png", "omni": f"omni_{n:03d}.png"}
            entry["attitude_deg"] = [round(math.degrees(a), 6) for a in euler_from_quat(q)]
            entry["zoom_mm"] = frame.focal_mm or self.rig.onboard.zoom_mm
        elif self.camera == "ptz":
            zoom = float(step.split(maxsplit=1)[0])
            entry = {"file": f"ptz_z{zoom:g}_{n:03d}.png", "zoom_mm": zoom}
            if q is not None:  # the gimbal's attitude with each PTZ view, when the gimbal reports it
                entry["attitude_deg"] = [round(math.degrees(a), 6) for a in euler_from_quat(q)]
        else:
            entry = {"file": f"view{n:03d}.png"}
        names = [v for k, v in entry.items() if k in ("file", "ptz", "omni")]
        for image, name in zip(images, names, strict=True):
            if not cv2.imwrite(str(self.out / name), image):
                raise CaptureError(f"cannot write {self.out / name}")
        coverage.add(pixels, pose)
        self.entries.append(entry)
        self._write_meta()
        self.note = ""
        return f"saved {', '.join(names)}: {why}"

    def _write_meta(self) -> None:
        first = next(iter(self.steps.values()))
        camera = f"omni.{self.lens}" if self.camera == "omni" else self.camera
        size = [self.rig.ptz.width, self.rig.ptz.height] if self.camera == "rig" else list(first.size)
        meta = {"board": self.board.text, "camera": camera, "size": size, "live": True, "views": self.entries}
        tmp = self.out / f".{CAPTURE_FILE}.tmp"
        tmp.write_text(json.dumps(meta, indent=2))
        os.replace(tmp, self.out / CAPTURE_FILE)

    @property
    def complete(self) -> bool:
        return all(c.complete for c in self.steps.values())

    def lines(self) -> list[str]:
        """The state for the terminal: per step the views saved, the grid, what is missing (``note`` says
        what to do next)."""
        out = []
        for step, c in self.steps.items():
            out.append(
                f"{step}: {len(c.saved)}/{c.wanted} views"
                + ("" if c.complete else "; missing: " + (", ".join(c.missing()) or "more views"))
            )
            out += [f"  {row}" for row in c.grid_text()]
        return out

    def message(self) -> dict[str, Any]:
        """The state for the operator page: the step being filled (the first not complete)."""
        todo = [(s, c) for s, c in self.steps.items() if not c.complete] or list(self.steps.items())[-1:]
        step, coverage = todo[0]
        return {"camera": self.camera, "step": step, "steps": len(self.steps), "note": self.note,
                "done": self.complete, **coverage.message()}  # fmt: skip
