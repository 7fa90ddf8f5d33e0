"""Configuration of the onboard devices: which driver each camera and the gimbal use, and their settings.

Plain data, tagged by ``type``; the onboard factories import only the driver a configuration names.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

Rate = Annotated[float, msgspec.Meta(gt=0, le=240)]
Seconds = Annotated[float, msgspec.Meta(ge=0, le=3600)]


Codec = Literal["jpeg", "h264", "hevc"]
Preset = Literal["ultrafast", "superfast", "veryfast", "faster", "fast", "medium"]


class CameraBase(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag_field="type"):
    """Settings every camera driver shares: how its frames are coded, and an optional downscale first.

    ``encoding``: ``h264`` or ``hevc`` (inter-coded, no B-frames, for a radio link; ``bitrate_mbps`` is
    the most the stream is given, the link controller sets less when the link carries less) or ``jpeg``
    (every frame on its own, at ``jpeg_quality``). A keyframe comes every ``gop_s`` seconds and whenever
    the ground asks for one; ``intra_refresh`` spreads each over a GOP's pictures instead (no spikes).
    ``preset`` is x264's (x265's): a slower one keeps more of a large picture at the same bitrate.
    ``keyframe_bpp``: the least a keyframe may take, in bits per pixel (the VBV sized to the picture).
    ``refine_db``: a still camera's picture is coded again (inter pictures that refine it) until the
    encoder's own PSNR of it reaches this, or for at most a GOP; only then are repeats sent (0: at once).
    """

    encoding: Codec = "h264"
    jpeg_quality: Annotated[int, msgspec.Meta(ge=1, le=100)] = 85
    scale: Annotated[float, msgspec.Meta(gt=0, le=1)] = 1.0
    bitrate_mbps: Annotated[float, msgspec.Meta(ge=0.05, le=100)] = 4.0
    gop_s: Annotated[float, msgspec.Meta(ge=0.1, le=60)] = 2.0
    intra_refresh: bool = False
    preset: Preset = "ultrafast"
    keyframe_bpp: Annotated[float, msgspec.Meta(ge=0, le=4)] = 0.2
    refine_db: Annotated[float, msgspec.Meta(ge=0, le=60)] = 40.0

    @property
    def planned_fps(self) -> float:
        """The frame rate the link controller plans for, frames/s: a camera with a rate setting gives
        it; a pipeline or a recording runs at its own, planned as 30."""
        return 30.0


class SimCamera(CameraBase, frozen=True, tag="sim"):
    """Renders the simulated rig at a set rate; ``delay_s`` holds each frame back (seed 000's Δcomp)."""

    fps: Rate = 30.0
    delay_s: Annotated[float, msgspec.Meta(ge=0, le=5)] = 0.0

    @property
    def planned_fps(self) -> float:
        return self.fps


class V4l2Camera(CameraBase, frozen=True, tag="v4l2"):
    """A V4L2 device through ``cv2.VideoCapture``; MJPEG is passed through without re-encoding."""

    device: str = "/dev/video0"
    width: int = 1920
    height: int = 1080
    fps: Rate = 30.0
    fourcc: str = "MJPG"

    @property
    def planned_fps(self) -> float:
        return self.fps


class GstreamerCamera(CameraBase, frozen=True, tag="gstreamer"):
    """A GStreamer pipeline ending in ``appsink`` (Jetson CSI cameras, hardware JPEG)."""

    pipeline: str = ""


class ReplayCamera(CameraBase, frozen=True, tag="replay"):
    """Frames of one camera from an MCAP recording, with their recorded timing or as fast as possible."""

    path: str = ""
    topic: str = ""
    realtime: bool = True
    loop: bool = False


CameraConfig = SimCamera | V4l2Camera | GstreamerCamera | ReplayCamera


class GimbalLimits(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """What the onboard service accepts in a command; anything beyond is refused and counted."""

    yaw_rate_deg_s: Annotated[float, msgspec.Meta(gt=0)] = 120.0
    pitch_rate_deg_s: Annotated[float, msgspec.Meta(gt=0)] = 120.0
    pitch_min_deg: float = -90.0
    pitch_max_deg: float = 30.0
    yaw_min_deg: float = -180.0
    yaw_max_deg: float = 180.0


class GimbalBase(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag_field="type"):
    pass


class SimGimbal(GimbalBase, frozen=True, tag="sim"):
    """The gimbal dynamics in-process (no MAVLink)."""

    rate_hz: Rate = 100.0
    rate_limit_deg_s: Annotated[float, msgspec.Meta(gt=0)] = 120.0
    lag_s: Seconds = 0.05
    imu_noise_deg: Annotated[float, msgspec.Meta(ge=0)] = 0.02


class MavlinkGimbal(GimbalBase, frozen=True, tag="mavlink"):
    """A MAVLink 2 gimbal over UDP: ``endpoint`` is the device (or autopilot) to talk to."""

    endpoint: str = "udp:127.0.0.1:14560"
    bind: str = "udp:127.0.0.1:0"
    system_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 245
    component_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 191
    signing_key_file: str | None = None
    heartbeat_s: Annotated[float, msgspec.Meta(gt=0, le=10)] = 1.0
    link_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 2.0


GimbalConfig = SimGimbal | MavlinkGimbal


class AutopilotBase(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag_field="type"):
    pass


class SimAutopilot(AutopilotBase, frozen=True, tag="sim"):
    """The vehicle simulated in-process (``teleview.sim.vehicle``): a hover wander of ``spread_m`` (1
    sigma) over ``wander_s``, a commanded ``velocity_m_s`` (NED), and a rangefinder to an inspection
    plane ``range_plane_m`` ahead (north; None: no rangefinder)."""

    rate_hz: Rate = 50.0
    spread_m: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.1
    wander_s: Annotated[float, msgspec.Meta(ge=0.1, le=600)] = 3.0
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range_plane_m: Annotated[float, msgspec.Meta(gt=0, le=200)] | None = None
    seed: int = 0


class MavlinkAutopilot(AutopilotBase, frozen=True, tag="mavlink"):
    """An autopilot over MAVLink 2 on a link of its own (a component apart from the gimbal): its local
    position (``LOCAL_POSITION_NED`` or ``ODOMETRY``), attitude and ``DISTANCE_SENSOR``."""

    endpoint: str = "udp:127.0.0.1:14570"
    bind: str = "udp:127.0.0.1:0"
    system_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 245
    component_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 190
    signing_key_file: str | None = None
    heartbeat_s: Annotated[float, msgspec.Meta(gt=0, le=10)] = 1.0
    link_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 2.0


AutopilotConfig = SimAutopilot | MavlinkAutopilot


class SimBoard(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A calibration board in the simulated scene (for ``teleview calibrate capture`` against the
    simulator): facing the rig ``distance_m`` away, in the direction ``yaw_deg``/``pitch_deg`` of the body."""

    board: str = "charuco:9x6,0.04,0.03"
    distance_m: Annotated[float, msgspec.Meta(gt=0, le=100)] = 1.0
    yaw_deg: Annotated[float, msgspec.Meta(ge=-180, le=180)] = 0.0
    pitch_deg: Annotated[float, msgspec.Meta(ge=-90, le=90)] = 0.0

    def __post_init__(self) -> None:
        from teleview.common.board import Board  # noqa: PLC0415 - OpenCV only for a rig that has a board

        Board.parse(self.board)  # a BoardError (a ValueError) names a bad one


class SimTask(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A usability study's task in the simulated scene (``teleview operator --study`` against the
    simulator): the stepped line or the bullseye, in the default protocol's sizes, ``distance_m`` ahead."""

    task: Literal["tracking", "acquisition"] = "tracking"
    distance_m: Annotated[float, msgspec.Meta(gt=0, le=100)] = 3.0


class OnboardConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The onboard service's devices. The defaults run the simulated rig."""

    ptz: CameraConfig = SimCamera(fps=30.0)
    # The omni's 3008x1504 at half the PTZ's bitrate: superfast keeps 2.5 dB more of it than ultrafast
    # for 40 % more encoding (``teleview bench codec``), and a still body codes it only until refined.
    omni: CameraConfig = SimCamera(fps=15.0, bitrate_mbps=2.0, preset="superfast")
    gimbal: GimbalConfig = SimGimbal()
    #: The vehicle's autopilot, for its position (None: none; the prediction is then rotation-only).
    autopilot: AutopilotConfig | None = None
    limits: GimbalLimits = GimbalLimits()
    command_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 0.5
    zoom_mm: Annotated[float, msgspec.Meta(gt=0)] = 5.0
    health_period_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 1.0
    #: Fit JPEG quality, size and rate to the ground's reception reports (``teleview/{v}/link/feedback``).
    adapt_to_link: bool = True
    #: Niceness added to the camera threads (capture, encode): video yields the CPU to commands and attitude
    #: on a busy onboard computer. 0 where the video is what the machine is for (the one-machine demo).
    video_nice: Annotated[int, msgspec.Meta(ge=0, le=19)] = 10
    #: Take gimbal commands only from these senders (certificate common names), signed (none: from anyone,
    #: as on the loopback demo; the router's access control is then the only guard).
    command_senders: tuple[str, ...] = ()
    #: The CA their certificates are of (default: the --zenoh-config's root_ca_certificate).
    command_ca: str | None = None
    #: A signed command stamped further than this from now (the sender's clock mapped to ours) is refused.
    command_window_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 1.0
    #: Simulated cameras only: a calibration board in the scene.
    sim_board: SimBoard | None = None
    #: Simulated cameras only: a study's task in the scene.
    sim_task: SimTask | None = None
    #: Simulated cameras only: an inspection plane this far north of the vehicle's start (m).
    sim_plane_m: Annotated[float, msgspec.Meta(gt=0, le=200)] | None = None


def parse_udp_endpoint(text: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` as (host, port)."""
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udp" or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"UDP endpoint {text!r} should look like udp:127.0.0.1:14560")
    return host, int(port)
