"""Property-based fuzzing of every decoder the subscribers run: whatever arrives, a decoder returns a
valid message or raises :class:`MessageError` with a reason; the attitude history and the clock estimator
refuse bad samples with a counted reason and stay consistent."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleview.common import messages
from teleview.common.clock import ClockOffsetEstimator
from teleview.ground.history import AttitudeHistory, HistoryError

KINDS = [
    messages.FrameHeader,
    messages.AttitudeSample,
    messages.GimbalCommand,
    messages.CompositeHeader,
    messages.ClockRequest,
    messages.ClockReply,
    messages.Health,
]
REASONS = {"malformed", "schema", "too_large"}
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
floats = st.floats(allow_nan=True, allow_infinity=True)
stamps = st.integers(min_value=-(2**63), max_value=2**63 - 1)


def decodes_or_refuses(payload: bytes, kind: type[messages.Message]) -> messages.Message | None:
    try:
        msg = messages.decode(payload, kind)
    except messages.MessageError as exc:
        assert exc.reason in REASONS, exc
        return None
    assert isinstance(msg, kind)
    return msg


@FUZZ
@given(payload=st.binary(max_size=512), kind=st.sampled_from(KINDS))
def test_random_bytes_decode_or_are_refused_with_a_reason(
    payload: bytes, kind: type[messages.Message]
) -> None:
    decodes_or_refuses(payload, kind)


@FUZZ
@given(
    fields=st.dictionaries(
        st.sampled_from(
            ["schema", "seq", "camera", "capture_ns", "q", "rate", "sent_ns", "mode", "yaw", "width"]
        ),
        st.one_of(stamps, floats, st.text(max_size=8), st.lists(floats, max_size=5), st.none()),
    ),
    kind=st.sampled_from(KINDS),
)
def test_msgpack_maps_of_any_shape_decode_or_are_refused(
    fields: dict[str, object], kind: type[messages.Message]
) -> None:
    decodes_or_refuses(msgspec.msgpack.encode(fields), kind)


@FUZZ
@given(
    cut=st.integers(min_value=0, max_value=200),
    kind=st.sampled_from([messages.AttitudeSample, messages.FrameHeader]),
)
def test_truncated_messages_are_refused(cut: int, kind: type[messages.Message]) -> None:
    full = (
        messages.encode(messages.AttitudeSample(capture_ns=123, q=(1.0, 0.0, 0.0, 0.0)))
        if kind is messages.AttitudeSample
        else messages.encode(
            messages.FrameHeader(camera="ptz", capture_ns=1, publish_ns=2, width=3, height=4)
        )
    )
    got = decodes_or_refuses(full[: min(cut, len(full))], kind)
    assert got is None or cut >= len(full)


@FUZZ
@given(major=st.integers(min_value=0, max_value=255), minor=st.integers(min_value=0, max_value=255))
def test_other_schema_majors_are_refused_as_schema(major: int, minor: int) -> None:
    msg = messages.ClockRequest(sent_ns=1)
    payload = msgspec.msgpack.encode({**msgspec.structs.asdict(msg), "schema": [major, minor]})
    if major == messages.SCHEMA[0]:
        assert isinstance(messages.decode(payload, messages.ClockRequest), messages.ClockRequest)
    else:
        with pytest.raises(messages.MessageError) as info:
            messages.decode(payload, messages.ClockRequest)
        assert info.value.reason == "schema"


def test_oversized_payloads_are_refused_before_decoding() -> None:
    with pytest.raises(messages.MessageError) as info:
        messages.decode(b"\x00" * (messages.MAX_MESSAGE_BYTES + 1), messages.AttitudeSample)
    assert info.value.reason == "too_large"


@FUZZ
@given(
    samples=st.lists(
        st.tuples(
            st.integers(min_value=0, max_value=30 * 10**9),
            st.tuples(floats, floats, floats, floats),
            st.one_of(st.none(), st.tuples(floats, floats, floats)),
        ),
        max_size=40,
    ),
    query=st.integers(min_value=-(10**10), max_value=40 * 10**9),
)
def test_the_history_absorbs_any_order_duplicates_and_bad_values(
    samples: list[tuple[int, tuple[float, ...], tuple[float, ...] | None]], query: int
) -> None:
    history = AttitudeHistory(duration_s=5.0)
    stored = 0
    for t, q, rate in samples:
        stored += history.add(t, q, rate)
    refused = sum(history.rejected.values())
    assert stored + refused == len(samples)
    assert set(history.rejected) <= {"nan", "zero", "non_unit", "shape", "bad_rate", "duplicate", "too_old"}
    times = history._t  # the invariant under test
    assert times == sorted(times) and len(set(times)) == len(times)
    assert not times or times[-1] - times[0] <= history.duration_ns
    try:
        q = history.at(query)
    except HistoryError:
        return
    assert np.all(np.isfinite(q)) and math.isclose(float(np.linalg.norm(q)), 1.0, rel_tol=1e-6)


@FUZZ
@given(exchanges=st.lists(st.tuples(stamps, stamps, stamps, stamps), max_size=30))
def test_the_clock_estimator_refuses_inconsistent_exchanges(
    exchanges: list[tuple[int, int, int, int]],
) -> None:
    clock = ClockOffsetEstimator()
    for t0, t1, t2, t3 in exchanges:
        clock.add(t0, t1, t2, t3)
    assert len(clock) + clock.rejected == len(exchanges)
    if clock.offset_ns is not None:
        assert math.isfinite(clock.offset_ns) and clock.rtt_ns is not None and clock.rtt_ns >= 0


def test_huge_components_are_non_unit_without_overflow() -> None:
    history = AttitudeHistory()
    with np.errstate(over="raise"):
        assert not history.add(1, (1e308, 1e308, 0.0, 0.0))
    assert history.rejected == {"non_unit": 1}
