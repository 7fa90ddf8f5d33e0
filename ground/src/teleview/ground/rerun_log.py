"""Logging the live display to Rerun: composite, raw frames, attitude and latency series, and the
predicted PTZ footprint drawn on the omni image. JPEGs are logged as they came (no re-encoding); each
stream is throttled so a viewer never slows the display."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import rerun as rr

from teleview.common.geometry import IDENTITY_QUAT, Quat, euler_from_quat, optical_rotation, quat_to_matrix
from teleview.common.rig import RigConfig
from teleview.ground.predict import InspectionPlane, display_rays, project_omni, rays_in_omni

TARGETS = ("spawn", "connect", "save:PATH")


def _border(width: int, height: int, n: int = 16) -> np.ndarray:
    """Pixels along the border of a width x height image, clockwise, closed."""
    xs, ys = np.linspace(0, width - 1, n), np.linspace(0, height - 1, n)
    top = np.stack([xs, np.zeros(n)], 1)
    right = np.stack([np.full(n, width - 1.0), ys], 1)
    bottom = np.stack([xs[::-1], np.full(n, height - 1.0)], 1)
    left = np.stack([np.zeros(n), ys[::-1]], 1)
    return np.concatenate([top, right, bottom, left, top[:1]])


class RerunLogger:
    def __init__(self, target: str, *, rig: RigConfig, plane: InspectionPlane | None = None) -> None:
        self.rig = rig
        self.plane = plane or InspectionPlane()
        self.rec = rr.RecordingStream("teleview")
        if target == "spawn":
            rr.spawn(recording=self.rec)
        elif target.startswith("connect"):
            url = target.partition(":")[2]
            if url:
                self.rec.connect_grpc(url)
            else:
                self.rec.connect_grpc()
        elif target.startswith("save:") and len(target) > 5:
            self.rec.save(target[5:])
        else:
            raise ValueError(f"--rerun {target!r}: use one of {', '.join(TARGETS)}")
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._omni_model = rig.omni.camera()

    def _due(self, stream: str, period_s: float) -> bool:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(stream, 0.0) < period_s:
                return False
            self._last[stream] = now
            return True

    def _at(self, t_ns: int) -> None:
        rr.set_time("time", timestamp=t_ns / 1e9, recording=self.rec)

    def frame(self, camera: str, jpeg: bytes, capture_ns: int) -> None:
        if self._due(f"frame/{camera}", 0.2):
            self._at(capture_ns)
            rr.log(
                f"camera/{camera}",
                rr.EncodedImage(contents=jpeg, media_type="image/jpeg"),
                recording=self.rec,
            )

    def attitude(self, capture_ns: int, q: Quat) -> None:
        if self._due("attitude", 0.05):
            yaw, pitch, _ = (math.degrees(a) for a in euler_from_quat(q))
            self._at(capture_ns)
            rr.log("gimbal/yaw_deg", rr.Scalars(yaw), recording=self.rec)
            rr.log("gimbal/pitch_deg", rr.Scalars(pitch), recording=self.rec)
            w, x, y, z = (float(v) for v in q)
            rr.log(
                "world/gimbal",
                rr.Transform3D(quaternion=rr.Quaternion(xyzw=[x, y, z, w])),
                recording=self.rec,
            )

    def composite(
        self,
        jpeg: bytes,
        *,
        display_ns: int,
        latency_ms: float,
        content_age_s: float,
        q_display: Quat,
        k_out: np.ndarray,
        omni_width: int | None,
    ) -> None:
        if not self._due("composite", 0.1):
            return
        self._at(display_ns)
        rr.log("view/composite", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"), recording=self.rec)
        rr.log("latency/arrival_to_publish_ms", rr.Scalars(latency_ms), recording=self.rec)
        rr.log("latency/content_age_ms", rr.Scalars(content_age_s * 1000), recording=self.rec)
        size = (round(float(k_out[0, 2]) * 2 + 1), round(float(k_out[1, 2]) * 2 + 1))
        rays = display_rays(k_out, optical_rotation(q_display), _border(*size))
        omni = self.rig.omni
        r_wo = quat_to_matrix(IDENTITY_QUAT) @ omni.r_bo()
        uv, ok, lens = project_omni(
            self._omni_model,
            rays_in_omni(rays, centre_p=np.zeros(3), centre_o=omni.t_bo(), r_wo=r_wo, plane=self.plane),
        )
        scale = 1.0 if omni_width is None else omni_width / self._omni_model.width
        strips = []
        current: list[list[float]] = []
        for i in range(len(uv)):  # break the outline where it leaves the lens or jumps to the other lens
            if not ok[i] or (current and lens[i] != lens[i - 1]):
                if len(current) > 1:
                    strips.append(current)
                current = []
            if ok[i]:
                current.append([float(uv[i, 0] * scale), float(uv[i, 1] * scale)])
        if len(current) > 1:
            strips.append(current)
        rr.log("camera/omni/ptz_footprint", rr.LineStrips2D(strips, colors=[255, 0, 0]), recording=self.rec)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
