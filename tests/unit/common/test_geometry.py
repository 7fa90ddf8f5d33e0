from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.common import geometry as g


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quaternion_matrix_round_trip() -> None:
    for q in random_quats(200):
        r = g.quat_to_matrix(q)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(r), 1.0)
        back = g.matrix_to_quat(r)
        assert np.allclose(back, q if q[0] >= 0 else -q, atol=1e-10)


def test_product_matches_matrix_product() -> None:
    a, b = random_quats(2, seed=3)
    assert np.allclose(g.quat_to_matrix(g.quat_multiply(a, b)), g.quat_to_matrix(a) @ g.quat_to_matrix(b))


def test_euler_round_trip_and_convention() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        yaw, pitch, roll = (
            rng.uniform(-math.pi, math.pi),
            rng.uniform(-1.5, 1.5),
            rng.uniform(-math.pi, math.pi),
        )
        assert np.allclose(
            g.euler_from_quat(g.quat_from_euler(yaw, pitch, roll)), (yaw, pitch, roll), atol=1e-9
        )
    # Yaw +90°: forward (north) turns to east. Pitch +30°: forward tilts up (negative down component).
    fwd = np.array([1.0, 0.0, 0.0])
    assert np.allclose(g.quat_to_matrix(g.quat_from_euler(math.pi / 2, 0.0)) @ fwd, [0, 1, 0], atol=1e-12)
    up = g.quat_to_matrix(g.quat_from_euler(0.0, math.radians(30))) @ fwd
    assert up[2] == pytest.approx(-0.5)
    # The optical z axis of a camera on a level gimbal looks forward; optical y looks down.
    r = g.optical_rotation(g.IDENTITY_QUAT)
    assert np.allclose(r @ [0, 0, 1], fwd) and np.allclose(r @ [0, 1, 0], [0, 0, 1])


def test_slerp_properties() -> None:
    q0, q1 = random_quats(2, seed=5)
    assert np.allclose(g.slerp(q0, q1, 0.0), q0)
    assert np.allclose(abs(np.dot(g.slerp(q0, q1, 1.0), q1)), 1.0)
    total = g.rotation_angle(q0, q1)
    for s in np.linspace(0, 1, 11):
        q = g.slerp(q0, q1, s)
        assert np.isclose(np.linalg.norm(q), 1.0)
        assert g.rotation_angle(q0, q) == pytest.approx(s * total, abs=1e-9)  # constant angular speed
    # q and -q are the same rotation: slerp takes the shorter arc either way.
    assert g.rotation_angle(g.slerp(q0, -q1, 0.5), g.slerp(q0, q1, 0.5)) < 1e-9
    # Nearly equal quaternions fall back to normalised lerp without losing unit length.
    q2 = g.extrapolate(q0, [1e-5, 0, 0], 1.0)
    assert np.isclose(np.linalg.norm(g.slerp(q0, q2, 0.3)), 1.0)


def test_rotation_vectors_and_extrapolation() -> None:
    q = g.quat_from_euler(0.3, -0.2, 0.1)
    rate = np.array([0.2, -0.5, 1.0])
    q_later = g.extrapolate(q, rate, 0.4)
    assert np.allclose(g.rate_between(q, q_later, 0.4), rate, atol=1e-12)
    assert g.rotation_angle(q, q_later) == pytest.approx(np.linalg.norm(rate) * 0.4)
    assert np.allclose(g.rotvec_from_quat(g.quat_from_rotvec([0.0, 0.0, 0.0])), 0.0)


@pytest.mark.parametrize(
    ("value", "reason"),
    [
        ([float("nan"), 0, 0, 0], "nan"),
        ([0, 0, 0, 0], "zero"),
        ([2, 0, 0, 0], "non_unit"),
        ([1, 0, 0], "shape"),
    ],
)
def test_invalid_quaternions_name_the_reason(value: list[float], reason: str) -> None:
    with pytest.raises(g.InvalidQuaternion, match=reason) as info:
        g.as_quat(value)
    assert info.value.reason == reason


def test_nearly_unit_quaternions_are_renormalised() -> None:
    q = g.as_quat([1.0005, 0, 0, 0])
    assert np.isclose(np.linalg.norm(q), 1.0)
