"""Wire messages, defined once (design §2). MessagePack maps via msgspec, each with a schema version.

A peer whose major version differs is refused with :class:`SchemaMismatch` before its fields are read,
so a message is never mis-decoded. Times are integer nanoseconds of the capturing host's clock.
Quaternions are (w, x, y, z) and angular rates are rad/s in the quaternion's parent frame.
"""

from __future__ import annotations

from typing import Annotated, Literal, TypeVar

import msgspec

SCHEMA: tuple[int, int] = (1, 9)
MAX_MESSAGE_BYTES = 64 * 1024
#: A number that is one: NaN and the infinities fail the bounds, so a message carrying one is refused as
#: malformed (and counted) before any service acts on it.
Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Pose6 = tuple[Finite, Finite, Finite, Finite, Finite, Finite]


class MessageError(ValueError):
    """A payload that is not a valid message of the expected kind; ``reason`` names why, for counters."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class SchemaMismatch(MessageError):
    """A message from a peer speaking another major schema version."""


class Message(msgspec.Struct, kw_only=True):
    schema: tuple[int, int] = SCHEMA
    seq: int = 0


class _Envelope(msgspec.Struct):
    schema: tuple[int, int]


class FrameHeader(Message, kw_only=True):
    """Travels in the attachment of a camera frame: a JPEG, or one H.264/H.265 access unit (Annex B, the
    parameter sets with every keyframe). ``seq`` counts the stream's coded frames without a gap, so a
    missing one shows; ``crc32`` is the coded bytes' (zlib.crc32), so a damaged one does too."""

    camera: str
    capture_ns: int
    publish_ns: int
    width: int
    height: int
    codec: Literal["jpeg", "h264", "hevc"] = "jpeg"
    keyframe: bool = True  # decodable on its own: every JPEG, an IDR access unit
    crc32: int | None = None
    # The picture of coded frame ``seq`` again, captured anew (a still camera): no payload, not decoded.
    repeat: bool = False
    focal_mm: float | None = None
    # A simulated camera's true pointing for the picture (w, x, y, z): for tests that render the truth.
    sim_q: tuple[float, float, float, float] | None = None
    drops: int = 0
    # What the encoder says of the coded picture: its quantizer and its luma PSNR against the encoder's
    # input (H.264/H.265; None for JPEG, a repeat, or an encoder that does not say).
    qp: float | None = None
    coded_psnr_db: float | None = None
    # A frame sent in pieces (:mod:`teleview.common.chunks`): this is piece ``chunk`` of ``chunks``, of a
    # frame of ``size`` bytes. Whole frames keep the defaults.
    chunk: int = 0
    chunks: int = 1
    size: int = 0


class KeyframeRequest(Message, kw_only=True):
    """The ground asks a camera's encoder for an IDR picture now (a gap, a decode error, a late join)."""

    sent_ns: int
    reason: str = ""


class DisplayDelay(Message, kw_only=True):
    """The ground's display delay from now on (the usability study sets each run's, unseen by the
    participant)."""

    sent_ns: int
    delay_s: Annotated[float, msgspec.Meta(ge=0, le=10)]


class AttitudeSample(Message, kw_only=True):
    """A gimbal or body attitude. ``frame`` says what the quaternion is relative to."""

    capture_ns: int
    q: tuple[Finite, Finite, Finite, Finite]
    rate: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    frame: Literal["earth", "vehicle"] = "earth"
    flags: int = 0


class BodyPose(Message, kw_only=True):
    """The vehicle's local position (NED, m) and velocity (m/s) from its autopilot, its attitude when the
    autopilot gives one, and the rangefinder's newest distance to the inspection surface when there is
    one (m, and when it was measured). ``covariance``: the position's (x, y, z variances, m², as the
    autopilot gives them; None when it does not)."""

    capture_ns: int
    position: tuple[Finite, Finite, Finite]
    velocity: tuple[Finite, Finite, Finite]
    q: tuple[Finite, Finite, Finite, Finite] | None = None
    covariance: tuple[Finite, Finite, Finite] | None = None
    source: Literal["local_position_ned", "odometry", "sim"] = "local_position_ned"
    range_m: Finite | None = None
    range_ns: int | None = None


class GimbalCommand(Message, kw_only=True):
    """A set-point for the gimbal: rates (deg/s) or angles (deg, earth frame), and optionally a zoom."""

    sent_ns: int
    mode: Literal["rate", "angle"] = "rate"
    yaw: Finite = 0.0
    pitch: Finite = 0.0
    zoom_mm: Finite | None = None
    source: str = ""


class CompositeHeader(Message, kw_only=True):
    """Travels in the attachment of a ``view/composite`` or ``view/delayed`` JPEG (ground clock, ns)."""

    view: Literal["composite", "delayed"]
    mode: str
    display_ns: int
    publish_ns: int
    ptz_capture_ns: int
    omni_capture_ns: int | None = None
    content_age_s: float
    rotation_deg: float
    ptz_fraction: float
    omni_fraction: float
    empty_fraction: float
    predicting: bool
    stale: bool = False
    attitude_seq: int = 0
    attitude_arrival_ns: int = 0
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    width: int
    height: int
    # Where the content's age went, stage by stage (ms; see :data:`STAGES`), for the PTZ and omni frames.
    ptz_stages_ms: dict[str, float] = {}
    omni_stages_ms: dict[str, float] = {}
    render_hz: float = 0.0  # the rate the display loop runs at now (it slows down when the CPU is short)
    # What the composite was made of, for a reader that scores it against the truth (``teleview bench
    # fidelity``): the attitude it shows (display time plus ``ahead_ns``) and the PTZ frame's capture
    # attitude, both as the ground's history has them (w, x, y, z), and the zoom shown and captured.
    q_display: tuple[float, float, float, float] | None = None
    q_capture: tuple[float, float, float, float] | None = None
    ahead_ns: int = 0
    zoom_mm: float | None = None
    ptz_seq: int = 0  # the stream's numbers of the pictures shown (FrameHeader.seq)
    omni_seq: int = 0
    # Each stream's coded quality, for the pictures shown: the encoder's ``qp`` and ``psnr_db`` (of
    # the picture against its input) and ``bpp`` (bits per pixel of its access unit).
    quality: dict[str, dict[str, float]] = {}
    # Prediction through the vehicle's motion: its speed (m/s) and the plane's distance (m) the view was
    # moved through, and where that came from ("config", "rangefinder"), or why the view was only
    # turned ("no pose", "refused: jump", ...).
    speed_m_s: float | None = None
    plane_m: float | None = None
    translation: str = ""
    # Where the vehicle was predicted to be at display time (local NED, m), when it was.
    position_m: tuple[float, float, float] | None = None


Mat3Rows = tuple[Finite, Finite, Finite, Finite, Finite, Finite, Finite, Finite, Finite]


class PagePose(Message, kw_only=True):
    """``page/pose``, at the attitude rate: the gimbal's attitude the ground predicts for ``t_ns`` (ground
    clock; its history, clock mapping and feed-forward), its angular rate there (rad/s, world), and the rate
    command its feed-forward follows (yaw, pitch deg/s; None: none). A page composing the view itself goes
    at most one refresh past ``t_ns``, adding its own stick as the same feed-forward would."""

    t_ns: int
    q: tuple[Finite, Finite, Finite, Finite]
    rate: tuple[Finite, Finite, Finite]
    command: tuple[Finite, Finite] | None = None
    command_ns: int = 0  # when the ground heard that command (ground clock)
    extrapolated_s: float = 0.0  # how far past the newest sample ``q`` lies
    clamped: bool = False  # the newest sample is older than the history extrapolates
    delay_s: float = 0.0  # the display delay
    # The vehicle's position at ``t_ns`` (local NED, m) and its velocity (m/s), and the plane's distance
    # from it there (m), when the view moves through the plane; else None, and ``translation`` says why
    # (as CompositeHeader's).
    position: tuple[Finite, Finite, Finite] | None = None
    velocity: tuple[Finite, Finite, Finite] | None = None
    plane_m: Finite | None = None
    translation: str = ""


class PagePicture(Message, kw_only=True):
    """``page/picture``: camera ``camera``'s pictures up to coded frame ``frame_seq`` are due (the display
    delay has passed), the newest captured at ``capture_ns`` (ground clock) with the camera's optical frame
    in the world ``rotation`` (row by row); the PTZ's intrinsics ``k`` at its coded size and zoom, the
    omni's centre from the PTZ's (m, world) and the exposure gain that brings it to the PTZ's (B, G, R:
    measured about once a second, it travels with the omni's pictures, not at the attitude rate)."""

    camera: Literal["ptz", "omni"]
    frame_seq: int
    capture_ns: int
    rotation: Mat3Rows
    width: int
    height: int
    k: Mat3Rows | None = None
    focal_mm: float | None = None
    centre: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    gain: tuple[Finite, Finite, Finite] = (1.0, 1.0, 1.0)
    # Where the vehicle was at ``capture_ns`` (local NED, m; None: no position then).
    position: tuple[Finite, Finite, Finite] | None = None


class PageLens(msgspec.Struct, kw_only=True):
    """One fisheye lens (:class:`~teleview.common.cameras.KannalaBrandt`)."""

    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float]
    width: int
    height: int
    max_theta_deg: float


class PageCameras(Message, kw_only=True):
    """``page/cameras``, every second: what a page needs to compose besides the pictures and attitudes:
    the omni's lenses (and the back lens's frame in the omni's), the inspection plane (None: at infinity),
    the seam's feather width, and the feed-forward (the gimbal's lag and rate limit, a command's hold)."""

    front: PageLens
    back: PageLens | None = None
    r_back: Mat3Rows | None = None
    plane_normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    plane_distance_m: float | None = None
    feather_px: float = 24.0
    feed_forward: bool = True
    lag_s: float = 0.1
    rate_limit_deg_s: float = 90.0
    hold_ns: int = 500_000_000
    mode: str = "predictive"


#: The stages a camera frame goes through from capture to a published composite, in order; their sum is the
#: content's age when the composite is published. ``onboard``: capture, encode and any onboard hold;
#: ``link``: publish to arrival; ``held``: arrival until the decoder takes it (the display delay, or a busy
#: decoder); ``decode``; ``to_compose``: decoded until a composite starts; ``compose``: composing, encoding.
STAGES = ("onboard", "link", "held", "decode", "to_compose", "compose")


class CameraFeedback(msgspec.Struct, kw_only=True):
    """How one camera's frames reached the ground over the last second (ground clock)."""

    fps: float
    age_p50_ms: float
    age_p95_ms: float
    age_min_ms: float  # the least over the last half minute: the link's own latency (and a transfer)
    bytes_per_s: float
    lost: int = 0  # frames missing from the sequence: dropped on the way


class LinkFeedback(Message, kw_only=True):
    """The ground's report to the onboard service, which fits its video to the link with it."""

    stamp_ns: int
    cameras: dict[str, CameraFeedback] = {}


class ClockRequest(Message, kw_only=True):
    sent_ns: int


class ClockReply(Message, kw_only=True):
    """The onboard clock when the request arrived and when the reply left."""

    request_sent_ns: int
    received_ns: int
    replied_ns: int
    boot_id: str = ""  # the answering service's start (a command signed for another is refused)


class ServoPose(Message, kw_only=True):
    """A TCP pose [x, y, z, rx, ry, rz] (m, axis-angle rad), as vision measured it at ``capture_ns``."""

    capture_ns: int
    pose: Pose6


class ServoCommand(Message, kw_only=True):
    """``stop`` (with who and why), or ``start`` (towards ``goal`` when given)."""

    action: Literal["stop", "start"]
    source: str = ""
    reason: str = ""
    goal: Pose6 | None = None


class ServoState(Message, kw_only=True):
    """The servo loop, at 10 Hz: the arm's TCP pose, the distance to the goal, and why it stopped."""

    stamp_ns: int
    tcp: tuple[float, float, float, float, float, float]
    goal: tuple[float, float, float, float, float, float]
    error_mm: float
    error_deg: float
    stopped: str | None = None
    vision_error: str | None = None  # why the newest image gave no pose (None: it gave one)
    vision_age_ms: float | None = None  # the newest pose's age when the loop took it: the dead time
    # The dead time the Smith predictor's model used at its last step: the applied pose's age then
    # (measured), or the fixed t_m; None for the P controller
    model_dead_time_ms: float | None = None


class CommandSignature(Message, kw_only=True):
    """Travels in the attachment of a command: who sent it (their certificate, DER, of the deployment's
    CA) and their ECDSA signature over the key, ``stamp_ns`` and the payload
    (:mod:`teleview.common.command_auth`)."""

    certificate: bytes
    stamp_ns: int  # the receiver's clock, as the sender maps its own to it
    signature: bytes
    boot_id: str = ""  # the receiver's boot the command is for (its clock's answer says it)


class Health(Message, kw_only=True):
    """Periodic statistics of one service; the sections are free-form maps of numbers and strings."""

    service: str
    stamp_ns: int
    cameras: dict[str, dict[str, float | int | str]] = {}
    gimbal: dict[str, float | int | str] = {}
    commands: dict[str, float | int | str] = {}
    stages: dict[str, dict[str, float]] = {}  # per stream, p50/p95 of each stage over the last seconds
    peers: dict[str, float | int | str] = {}  # the --connect endpoints: reached or waited for
    #: This start of the service (as its ``clock`` replies name it): a new one is a restart, and a command
    #: signed for the old one is refused.
    boot_id: str = ""


M = TypeVar("M", bound=Message)
_encoder = msgspec.msgpack.Encoder()


def encode(message: Message) -> bytes:
    return _encoder.encode(message)


def decode(payload: bytes | bytearray | memoryview, kind: type[M]) -> M:
    """``payload`` as a ``kind``, or :class:`MessageError` (reasons: too_large, malformed, schema)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise MessageError("too_large", f"{len(payload)} bytes (limit {MAX_MESSAGE_BYTES})")
    try:
        envelope = msgspec.msgpack.decode(payload, type=_Envelope)
    except msgspec.DecodeError as exc:
        raise MessageError("malformed", f"not a teleview message: {exc}") from exc
    if envelope.schema[0] != SCHEMA[0]:
        raise SchemaMismatch(
            "schema",
            f"peer speaks schema {envelope.schema[0]}.{envelope.schema[1]}, we speak {SCHEMA[0]}.{SCHEMA[1]}",
        )
    try:
        return msgspec.msgpack.decode(payload, type=kind)
    except msgspec.DecodeError as exc:
        raise MessageError("malformed", f"bad {kind.__name__}: {exc}") from exc
