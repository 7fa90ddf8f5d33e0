"""Each service's section of the configuration file (``--config``), beside the rig's own: ``ground``,
``operator``, ``servo`` and ``stereo_source`` (``onboard``: :class:`teleview.common.devices.OnboardConfig`).

A field is named after the flag that overrides it (``rate`` ↔ ``--rate``): the file sets what the flags
leave out (:func:`teleview.common.config.overlay`), the defaults here are the flags' defaults.
"""

from __future__ import annotations

from typing import Annotated, Literal, get_args

import msgspec

from teleview.common.cell_devices import RobotConfig, SimRobotConfig, SimStereoConfig, StereoCameraConfig

Positive = Annotated[float, msgspec.Meta(gt=0)]
Side = Annotated[int, msgspec.Meta(ge=16, le=8192)]
#: A pose as the flags and the file spell it: x, y, z in metres, then a rotation vector in degrees.
Pose = tuple[float, float, float, float, float, float]
#: What the ground composes: the prediction, seed 000's own steps, the PTZ warp alone, or the late picture.
DisplayMode = Literal["predictive", "paper", "warp-only", "delayed"]
DISPLAY_MODES: tuple[str, ...] = get_args(DisplayMode)


class GroundConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The live predictive display (``teleview ground``)."""

    #: Display delay: frames are held until they are this old (seed 000's condition), s.
    delay: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.0
    rate: Annotated[float, msgspec.Meta(ge=1, le=240)] = 60.0
    size: tuple[Side, Side] = (1280, 720)
    mode: DisplayMode = "predictive"
    #: Predict the gimbal this far past the time a composite is made: the time until the operator sees it.
    look_ahead: Annotated[float, msgspec.Meta(ge=0, le=0.2)] = 0.03
    #: Predict from the gimbal commands the ground hears as well as from the attitude samples.
    feed_forward: bool = True
    #: Start a render just after an attitude sample arrives (by up to 5 ms), and at once on a command.
    attitude_trigger: bool = True
    #: The inspection plane's distance ahead (north of the vehicle, m) that the view is moved through
    #: when the vehicle moves (``body/pose``); a rangefinder's reading replaces it. None: no plane but
    #: the rangefinder's (without one, the prediction is rotation-only).
    plane_m: Annotated[float, msgspec.Meta(gt=0, le=200)] | None = None


class PageTls(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """``operator.tls``: the PEM files of the page's HTTPS."""

    cert: str
    key: str


class OperatorConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The operator page: where it is served, and the gimbal rate a full stick (or a held arrow key)
    commands, within the onboard service's rate limits."""

    http: str = "127.0.0.1:8080"
    full_stick_deg_s: Positive = 60.0
    #: More vehicles a page may pick, beside the rig's own (``--id``), which a new page shows.
    vehicles: tuple[Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_-]{1,64}$")], ...] = ()
    #: Files holding each role's token (``pilot``, ``viewer``); a role without one gets a new token at
    #: each start, shown only in the URL the operator prints.
    tokens: dict[Literal["pilot", "viewer"], str] = msgspec.field(default_factory=dict)
    #: Serve HTTPS with this certificate and key (the station's, from ``teleview deploy certs``).
    tls: PageTls | None = None
    #: Names the page is reached by (besides IP addresses and ``localhost``): other ``Host``s get 403.
    hostnames: tuple[str, ...] = ()
    #: Who composes the view: ``auto``, the page where it can (WebGL2 and WebCodecs, a codec it decodes)
    #: unless its URL asks ``?compose=server``; ``on``, the page where it can, whatever the URL says;
    #: ``off``, the ground, always (its JPEG composites).
    page_compose: Literal["auto", "on", "off"] = "auto"


class ServoConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The servo loop as a service (``teleview servo``): the cell, its arm, where the poses come from, the
    controller and its tuning (the cascaded Smith predictor of seed 001)."""

    cell: str = "cell1"
    robot: RobotConfig = SimRobotConfig()
    #: ``stereo``: measure the pose here from the pairs (needs ``teach``); ``pose``: take another's.
    vision: Literal["stereo", "pose"] = "stereo"
    teach: str | None = None
    calib: str | None = None
    #: The (rectified) left camera's pose on the TCP (OpenCV axes, z along the view).
    camera_mount: Pose = (0.0, 0.0, 0.05, 0.0, 0.0, 0.0)
    #: The desired TCP pose (none: the teach file's, else the simulated cell's goal).
    goal: Pose | None = None
    controller: Literal["smith", "p"] = "smith"
    lam: Positive = 2.0
    t_d: Annotated[float, msgspec.Meta(ge=0)] = 2.5
    #: The predictor model's dead time: ``auto`` (each pose's measured age) or seconds.
    dead_time: Annotated[float, msgspec.Meta(ge=0)] | Literal["auto"] = "auto"
    vision_timeout: Positive = 0.5
    #: A pose older than this stops the arm (none: twice t_d); so does one stamped at or before the last.
    max_pose_age: Positive | None = None
    #: Start on vision's first pose without a start command: a simulated cell only (the demo's). A real
    #: arm starts stopped, and a restarted servo waits for a (signed) start.
    start_running: bool = False
    #: The box the TCP must stay in (m, the base frame): leaving it stops the arm; a goal outside is refused.
    workspace_min: tuple[float, float, float] = (-0.8, -0.8, 0.0)
    workspace_max: tuple[float, float, float] = (0.8, 0.8, 0.9)
    #: Take start and stop commands only from these senders (certificate common names), signed (none:
    #: from anyone); their CA (default: the --zenoh-config's root_ca_certificate).
    command_senders: tuple[str, ...] = ()
    command_ca: str | None = None


class StereoSourceConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A stereo camera as a service (``teleview stereo source``)."""

    cell: str = "cell1"
    camera: StereoCameraConfig = SimStereoConfig()
    #: The vision dead time: each pair is published this long after its capture, s.
    vision_delay: Annotated[float, msgspec.Meta(ge=0, le=60)] = 0.0
    quality: Annotated[int, msgspec.Meta(ge=1, le=100)] = 90
