"""The simulated servo cell's stereo pair: two rectified pinhole cameras (6 mm lens, 3.75 µm pixels, as
seed 001's Fig. 3.9) eye-in-hand on the simulated arm, looking at a coloured target in a lit scene; and
a plain textured plane for testing the stereo code alone."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.cell.optics import FOCAL_PX
from teleview.cell.pose import pose_matrix


def texture(size: int = 1024, seed: int = 5) -> NDArray[np.uint8]:
    """A deterministic random-dot texture with structure at several scales (block matching needs it)."""
    rng = np.random.default_rng(seed)
    out = np.zeros((size, size), np.float32)
    for cells in (8, 32, 128, 512):
        layer = rng.uniform(0, 1, (cells, cells)).astype(np.float32)
        out += cv2.resize(layer, (size, size), interpolation=cv2.INTER_CUBIC)
    out -= out.min()
    return np.asarray(np.clip(out / out.max() * 255, 0, 255), np.uint8)


def render_pair(
    tex: NDArray[np.uint8],
    *,
    depth_m: float,
    baseline_m: float,
    size: tuple[int, int] = (640, 480),
    focal_px: float = FOCAL_PX,
    texel_m: float = 0.0002,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Left and right images of a fronto-parallel textured plane ``depth_m`` ahead; the right camera sits
    ``baseline_m`` to the left camera's right, rows aligned (a rectified pair)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    cx, cy = (w - 1) / 2, (h - 1) / 2
    images = []
    for offset in (0.0, baseline_m):
        x = (u - cx) * depth_m / focal_px + offset  # the plane point each pixel sees, metres
        y = (v - cy) * depth_m / focal_px
        map_x = (x / texel_m + tex.shape[1] / 2).astype(np.float32)
        map_y = (y / texel_m + tex.shape[0] / 2).astype(np.float32)
        images.append(
            np.asarray(
                cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT), np.uint8
            )
        )
    return images[0], images[1]


@dataclass
class SimCell:
    """The simulated servo cell: two pinhole cameras (left, and right ``baseline_m`` along the left's x)
    eye-in-hand on the arm at ``mount`` (the left camera's pose on the TCP; OpenCV axes: x right, y down,
    z along the view), looking at a panel at height ``panel_z`` facing down, with a coloured, patterned
    ``target_mm`` rectangle on it centred at ``target_xy``. ``brightness`` scales the light (1 = as
    taught); ``noise`` is the sensor's noise, grey levels (sigma).

    With the default goal TCP pose (0.3, 0.1, 0.4, 0, 0, 0) the cameras look straight up at the target
    from 400 mm, seed 001's working distance."""

    size: tuple[int, int] = (1280, 960)  # a 1/3" sensor of 3.75 µm pixels
    focal_px: float = FOCAL_PX
    baseline_m: float = 0.03
    mount: NDArray[np.float64] = field(default_factory=lambda: pose_matrix(np.array([0, 0, 0.05, 0, 0, 0])))
    panel_z: float = 0.85
    target_xy: tuple[float, float] = (0.3, 0.1)
    target_mm: tuple[float, float] = (60.0, 36.0)
    brightness: float = 1.0
    noise: float = 1.5
    texel_m: float = 0.0004
    panel_m: float = 0.8
    seed: int = 3

    def __post_init__(self) -> None:
        if self.baseline_m <= 0:
            raise ValueError(f"baseline must be positive, got {self.baseline_m} m")
        self._panel = self._paint_panel()
        # Sensor noise: a few frames of it drawn here and taken in turn (drawing 3.7 M normal samples per
        # view would cost more than the rendering). Here, not at the first render: that took 0.4 s, on a
        # busy machine over a second, a gap in the pairs the servo's vision watchdog took for a silence.
        rng = np.random.default_rng(self.seed)
        shape = (self.size[1], self.size[0], 3)
        self._noise_bank = (
            [np.round(rng.normal(0.0, self.noise, shape)).astype(np.int16) for _ in range(5)]
            if self.noise > 0
            else []
        )
        self._noise_next = 0

    def _noise(self) -> NDArray[np.int16]:
        self._noise_next = (self._noise_next + 1) % len(self._noise_bank)
        return self._noise_bank[self._noise_next]

    @property
    def principal_point(self) -> tuple[float, float]:
        return (self.size[0] - 1) / 2, (self.size[1] - 1) / 2

    def _paint_panel(self) -> NDArray[np.uint8]:
        """A grey panel with soft shading (no edges) and the target: orange-red with a fine grain (texture
        for block matching, too weak for edges) and yellow dots inside a margin."""
        rng = np.random.default_rng(self.seed)
        n = round(self.panel_m / self.texel_m)
        shade = np.zeros((n, n), np.float32)
        for cells in (4, 16, 64):
            layer = rng.uniform(0, 1, (cells, cells)).astype(np.float32)
            shade += cv2.resize(layer, (n, n), interpolation=cv2.INTER_CUBIC)
        panel = np.repeat((90 + shade / shade.max() * 50)[:, :, None], 3, axis=2)
        tw, th = (round(v / 1000 / self.texel_m) for v in self.target_mm)
        grain = cv2.resize(
            rng.uniform(-1, 1, (th // 3, tw // 3)).astype(np.float32),
            (tw, th),
            interpolation=cv2.INTER_LINEAR,
        )
        patch = np.array([40, 90, 200], np.float32) + grain[:, :, None] * np.array([5, 8, 10], np.float32)
        margin = round(0.004 / self.texel_m)
        for _ in range(40):
            x, y = rng.integers(margin, tw - margin), rng.integers(margin, th - margin)
            cv2.circle(patch, (int(x), int(y)), int(rng.integers(2, 5)), (30, 160, 230), -1)
        x0, y0 = n // 2 - tw // 2, n // 2 - th // 2
        panel[y0 : y0 + th, x0 : x0 + tw] = patch
        return np.asarray(np.clip(panel, 0, 255), np.uint8)

    def camera_poses(self, tcp: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The left and right cameras' poses in the base frame for a TCP pose vector."""
        left = pose_matrix(tcp) @ self.mount
        right = left.copy()
        right[:3, 3] += left[:3, :3] @ np.array([self.baseline_m, 0.0, 0.0])
        return left, right

    def render(self, tcp: NDArray[np.float64]) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """The pair (BGR) the cameras see with the TCP at ``tcp``: the panel is a plane, so each view is
        a homography of its painting."""
        w, h = self.size
        n = self._panel.shape[0]
        cx, cy = self.principal_point
        k = np.array([[self.focal_px, 0, cx], [0, self.focal_px, cy], [0, 0, 1]])
        x0, y0 = self.target_xy
        # Panel pixel (i, j) -> base-frame point (homogeneous).
        to_base = np.array(
            [
                [self.texel_m, 0, x0 - n / 2 * self.texel_m],
                [0, self.texel_m, y0 - n / 2 * self.texel_m],
                [0, 0, self.panel_z],
                [0, 0, 1],
            ]
        )
        out = []
        for cam in self.camera_poses(tcp):
            homography = k @ np.linalg.inv(cam)[:3, :] @ to_base
            view = cv2.warpPerspective(self._panel, homography, (w, h), flags=cv2.INTER_LINEAR)
            lit = cv2.convertScaleAbs(view, alpha=self.brightness)  # saturates at 255
            if self._noise_bank:
                lit = cv2.add(lit, self._noise(), dtype=cv2.CV_8U)
            out.append(np.asarray(lit, np.uint8))
        return out[0], out[1]
