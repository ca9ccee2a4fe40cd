"""FK against the reference vectors, IK round trips, confdata."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smartweldd import kinematics as k
from smartweldd.config import Config, RobotConfig

VECTORS = json.loads((Path(__file__).parent / "data" / "gofa_fk_vectors.json").read_text())["cases"]


def test_fk_reproduces_reference_vectors_to_1e6_mm() -> None:
    q = np.array([c["joints_deg"] for c in VECTORS])
    pos, quat = k.fk_pose(q, Config().robot.model())
    assert np.abs(pos - np.array([c["tcp_pos_mm"] for c in VECTORS])).max() < 1e-6
    ref = np.array([c["tcp_quat_wxyz"] for c in VECTORS])
    # q and -q are the same rotation
    dq = np.minimum(np.abs(quat - ref).max(axis=1), np.abs(quat + ref).max(axis=1))
    assert dq.max() < 1e-8


def test_fk_is_vectorised_and_matches_single_calls() -> None:
    q = np.array([c["joints_deg"] for c in VECTORS])
    batch = k.fk(q)
    for i, qi in enumerate(q):
        assert np.allclose(k.fk(qi), batch[i])


def test_fk_uses_the_configured_tool() -> None:
    m = RobotConfig(tool_mm=(0.0, 0.0, 0.0)).model()
    q = np.zeros(6)
    assert not np.allclose(k.fk(q, m)[:3, 3], k.fk(q)[:3, 3])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-60, 60), min_size=6, max_size=6), st.integers(0, 2**31))
def test_ik_recovers_joints_from_a_nearby_seed(q_list: list[float], seed: int) -> None:
    q = np.array(q_list) + np.array([0, 20, 20, 0, 40, 0])  # stay away from the q5 = 0 singularity
    q[4] = np.clip(q[4], 20, 90)
    T = k.fk(q)
    noise = np.random.default_rng(seed).normal(0, 3, 6)
    r = k.ik(T, q + noise)
    assert r.ok.all()
    assert np.abs(k.fk(r.q_deg) - T).max() < 1e-3


def test_ik_path_stays_on_branch_and_converges() -> None:
    q0 = np.array([11.6, 25.3, 32.4, 5.8, 32.1, -217.6])
    T0 = k.fk(q0)
    n = 400
    T = np.repeat(T0[None], n, axis=0)
    T[:, 0, 3] += np.linspace(0, 80, n)
    T[:, :3, :3] = k.rot_z(np.linspace(0, np.radians(120), n)) @ T0[:3, :3]
    r = k.ik_path(T, q0)
    assert r.ok.all()
    assert np.abs(np.diff(r.q_deg, axis=0)).max() < 2.0  # no branch jump
    # the torch points down, so a heading turn about base +z winds J6 the other way, unwrapped
    assert r.q_deg[-1, 5] == pytest.approx(q0[5] - 120, abs=10)


def test_confdata_quadrants() -> None:
    cf = k.confdata(np.array([[95.0, 10, 10, -10, 30, -181], [-1.0, 10, 10, 270, 30, 0]]))
    assert cf[0, :3].tolist() == [1, -1, -3]
    assert cf[1, :3].tolist() == [-1, 3, 0]


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    assert np.allclose(k.quat_from_matrix(k.matrix_from_quat(q)), q, atol=1e-12)


def test_one_matrix_and_one_quaternion_convert_bit_for_bit_as_a_batch_does() -> None:
    # the single-element fast paths (Python floats) must give exactly the batched result, or a move list
    # built robtarget by robtarget would differ in its last bits from one built in a batch
    rng = np.random.default_rng(7)
    q = rng.normal(size=(20000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:500, 0] = rng.normal(size=500) * 1e-9  # rotations by nearly 180 deg: the other three branches
    q[500:1000] = np.eye(4)[rng.integers(0, 4, 500)] * rng.choice([-1.0, 1.0], (500, 1))
    R = k.matrix_from_quat(q)
    one_R = np.array([k.matrix_from_quat(x) for x in q])
    assert np.array_equal(one_R, R) and np.array_equal(np.signbit(one_R), np.signbit(R))
    R = k.rot_z(rng.uniform(-7.0, 7.0, len(R))) @ R
    one_q = np.array([k.quat_from_matrix(r) for r in R])
    batch_q = k.quat_from_matrix(R)
    assert np.array_equal(one_q, batch_q) and np.array_equal(np.signbit(one_q), np.signbit(batch_q))
    assert np.all(one_q[:, 0] >= 0)
