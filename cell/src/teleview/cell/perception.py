"""Recognising the target (seed 001, chapter 2): edge-based segmentation, the colour-intensity descriptor
with a threshold classifier (2.1-2.2), and the online correction by colour distribution (2.3-2.4) that
keeps the classifier working when the light changes.

Images are BGR uint8 (OpenCV's order); the descriptors are taken over R, G and B alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import msgspec
import numpy as np
import yaml
from numpy.typing import NDArray

from teleview.common.config import load_yaml

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]
NOMINAL_GREY = 110.0  # the scene's median grey level the Canny thresholds are given for
# Spreads (2.3) are compared relative to at least this many grey levels: a channel that barely varies on
# the target (3-4 levels) is changed that much by sensor noise and JPEG alone.
SIGMA_FLOOR = 8.0


@dataclass(frozen=True)
class Descriptor:
    """C (2.1): the mean of R + G + B over the segment; sigma (2.3): the per-channel standard deviation;
    ``saturated``: channels whose mean is at the sensor's floor or ceiling (their spread says nothing)."""

    intensity: float
    sigma: tuple[float, float, float]
    saturated: tuple[bool, bool, bool] = (False, False, False)

    @classmethod
    def of(cls, image: Image, mask: Mask) -> Descriptor:
        px = image[mask].astype(np.float64)  # (n, 3), B G R
        if px.size == 0:
            raise ValueError("empty segment")
        b, g, r = (float(s) for s in px.std(axis=0))
        mb, mg, mr = (bool(m <= 5 or m >= 250) for m in px.mean(axis=0))
        return cls(float(px.sum(axis=1).mean()), (r, g, b), (mr, mg, mb))


def segments(image: Image, *, min_area: int = 400, canny: tuple[int, int] = (40, 120)) -> list[Mask]:
    """Regions closed by edges, largest first: Canny on each colour channel (a colour boundary may have no
    contrast in grey) with thresholds that follow the light, a dilation to close small gaps, then the
    connected regions between the edges that do not touch the image border (the background does), each
    filled to its outer contour (a pattern inside the target stays part of it)."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    blurred = cv2.GaussianBlur(image, (5, 5), 0)
    # Gradients scale with the light: in a scene dimmer than NOMINAL_GREY (its median grey level) the
    # thresholds come down with it, so a dim scene's edges close as a bright one's do. Not up: in bright
    # light colours saturate and their boundaries lose contrast instead of gaining it.
    light = float(np.clip(np.median(grey) / NOMINAL_GREY, 0.25, 1.0))
    low, high = canny[0] * light, canny[1] * light
    per_channel = [np.asarray(cv2.Canny(channel, low, high), np.uint8) for channel in cv2.split(blurred)]
    edges = np.asarray(cv2.dilate(np.maximum.reduce(per_channel), np.ones((3, 3), np.uint8)), np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((edges == 0).astype(np.uint8), connectivity=4)
    h, w = grey.shape
    out: list[tuple[int, Mask]] = []
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if area < min_area or x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue
        region = (labels == i).astype(np.uint8)
        contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        filled = np.zeros_like(region)
        cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
        out.append((int(filled.sum()), filled.astype(bool)))
    # A region filled to its contour contains the smaller ones inside it (the dots of its pattern): keep
    # the outer ones.
    out.sort(key=lambda t: -t[0])
    kept: list[Mask] = []
    for _, mask in out:
        if not any(np.all(k[mask]) for k in kept):
            kept.append(mask)
    return kept


@dataclass
class Recogniser:
    """The taught reference and the two thresholds; ``reference`` follows the light (online correction)."""

    reference: Descriptor
    t_color: float = 0.15
    t_sigma: float = 0.65
    corrections: int = field(default=0)

    def classify(self, d: Descriptor) -> bool:
        """I_c (2.2): the intensity within ``t_color`` of the reference, relatively."""
        return abs(self.reference.intensity - d.intensity) / self.reference.intensity < self.t_color

    def by_distribution(self, d: Descriptor) -> bool:
        """D (2.4): every channel's spread within ``t_sigma`` of the reference's, relatively (to at least
        SIGMA_FLOOR); channels that saturated in this light are left out (at least one must remain)."""
        ref, got = np.array(self.reference.sigma), np.array(d.sigma)
        usable = ~(np.array(d.saturated) | np.array(self.reference.saturated))
        if not usable.any():
            return False
        rel = np.abs(ref - got)[usable] / np.maximum(ref[usable], SIGMA_FLOOR)
        return bool(np.all(rel < self.t_sigma))

    def find(self, image: Image) -> Mask | None:
        """The target's mask, or None. If no segment passes (2.2), one that passes (2.4) is taken and its
        intensity becomes the new reference (the light changed)."""
        candidates = [(m, Descriptor.of(image, m)) for m in segments(image)]
        for mask, d in candidates:
            if self.classify(d):
                return mask
        for mask, d in candidates:
            if self.by_distribution(d):
                self.reference = Descriptor(d.intensity, self.reference.sigma, self.reference.saturated)
                self.corrections += 1
                return mask
        return None

    def save(self, path: str | Path, **extra: object) -> None:
        """The teaching stage's result as YAML (with anything else taught, e.g. desired pose points)."""
        body = {
            "intensity": self.reference.intensity,
            "sigma": list(self.reference.sigma),
            "t_color": self.t_color,
            "t_sigma": self.t_sigma,
            **extra,
        }
        Path(path).write_text(yaml.safe_dump(body, sort_keys=False))

    @classmethod
    def load(cls, path: str | Path) -> Recogniser:
        """The recogniser a teach file describes; :class:`ConfigError` naming the file and key."""
        return cls.of(load_yaml(path, TeachFile))

    @classmethod
    def of(cls, taught: TeachFile) -> Recogniser:
        return cls(Descriptor(taught.intensity, taught.sigma), taught.t_color, taught.t_sigma)


Triple = tuple[float, float, float]


class TeachFile(msgspec.Struct, kw_only=True):
    """What ``teleview servo teach`` writes: the reference descriptors and thresholds, and from a stereo
    pair the desired points (left camera frame, m), the TCP pose they were taught at and the image size."""

    intensity: float
    sigma: Triple
    t_color: float = 0.15
    t_sigma: float = 0.65
    pixels: int | None = None
    image_size: tuple[int, int] = (1280, 960)
    desired_points: tuple[Triple, Triple, Triple] | None = None
    desired_tcp: tuple[float, float, float, float, float, float] | None = None
