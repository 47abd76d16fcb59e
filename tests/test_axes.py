"""Rotation algebra, the seed's Euler angles and the axis conventions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap2anim import axes

TOL_DEG = 1e-9


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_euler_round_trip_on_random_rotations(rng):
    q = random_quats(rng, 20000)
    R = axes.matrix_from_quat(q)
    e = axes.euler_seed_from_matrix(R)
    R2 = axes.matrix_from_euler_seed(e)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    assert np.all(np.abs(e[:, 2]) <= 90 + TOL_DEG)


def test_euler_angles_come_back_as_given(rng):
    e = np.column_stack([rng.uniform(-179, 179, 5000), rng.uniform(-179, 179, 5000),
                         rng.uniform(-89, 89, 5000)])
    np.testing.assert_allclose(axes.euler_seed_from_matrix(axes.matrix_from_euler_seed(e)), e, atol=1e-9)


def test_the_seed_product_order_and_single_axes():
    # Each angle alone is a rotation about its own axis.
    R = axes.matrix_from_euler_seed(np.array([30.0, 0, 0]))
    np.testing.assert_allclose(R @ [0, 1, 0], [0, np.cos(np.pi / 6), np.sin(np.pi / 6)], atol=1e-12)
    R = axes.matrix_from_euler_seed(np.array([0, 30.0, 0]))
    np.testing.assert_allclose(R @ [0, 0, 1], [np.sin(np.pi / 6), 0, np.cos(np.pi / 6)], atol=1e-12)
    # R = Rx Rz Ry: the seed's eq. 3.11 entry R01 = -sin(gamma) (not touched by alpha or beta).
    R = axes.matrix_from_euler_seed(np.array([25.0, -40.0, 15.0]))
    assert R[0, 1] == pytest.approx(-np.sin(np.deg2rad(15.0)))


@pytest.mark.parametrize("gamma", [90.0, -90.0])
def test_gimbal_lock_still_round_trips(gamma):
    R = axes.matrix_from_euler_seed(np.array([40.0, 25.0, gamma]))
    e = axes.euler_seed_from_matrix(R)
    assert e[1] == 0.0
    np.testing.assert_allclose(axes.matrix_from_euler_seed(e), R, atol=1e-9)


def test_seed_eq_3_14_as_printed_is_wrong(rng):
    """The printed formulas (one-argument arctangent, a00/a02) do not invert eq. 3.11 in general."""
    e = np.array([150.0, -120.0, 30.0])
    R = axes.matrix_from_euler_seed(e)
    alpha_seed = np.rad2deg(np.arctan(R[2, 1] / R[1, 1]))
    beta_seed = np.rad2deg(np.arctan(R[0, 2] / R[0, 0]))
    assert abs(alpha_seed - e[0]) > 90 and abs(beta_seed - e[1]) > 90
    np.testing.assert_allclose(axes.euler_seed_from_matrix(R), e, atol=1e-9)


def test_quaternion_matrix_round_trip_and_product(rng):
    q = random_quats(rng, 1000)
    q = np.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(axes.quat_from_matrix(axes.matrix_from_quat(q)), q, atol=1e-12)
    a, b = random_quats(rng, 200), random_quats(rng, 200)
    np.testing.assert_allclose(axes.matrix_from_quat(axes.quat_multiply(a, b)),
                               axes.matrix_from_quat(a) @ axes.matrix_from_quat(b), atol=1e-12)
    np.testing.assert_allclose(axes.quat_multiply(a, axes.quat_conjugate(a))[:, 0], 1.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 1), st.integers(0, 2**31 - 1))
def test_slerp_is_on_the_great_circle(u, seed):
    rng = np.random.default_rng(seed)
    a, b = random_quats(rng, 2)
    q = axes.quat_slerp(a, b, u)
    total = axes.quat_angle_between(a, b)
    assert axes.quat_angle_between(a, q) == pytest.approx(u * total, abs=1e-7)
    assert axes.quat_angle_between(q, b) == pytest.approx((1 - u) * total, abs=1e-7)


def test_make_continuous_keeps_rotations_and_removes_sign_jumps(rng):
    q = random_quats(rng, 1)[0]
    steps = axes.quat_from_axis_angle(np.array([0, 0, 1.0]), np.full(100, 0.05))
    seq = [q]
    for s in steps:
        seq.append(axes.quat_multiply(s, seq[-1]))
    seq = np.array(seq)
    flipped = seq * rng.choice([-1, 1], size=(len(seq), 1))
    flipped[10] = np.nan
    fixed = axes.quat_make_continuous(flipped)
    ok = np.isfinite(fixed[:, 0])
    np.testing.assert_allclose(axes.quat_angle_between(fixed[ok], seq[ok]), 0, atol=1e-7)
    good = fixed[ok]
    assert np.all(np.sum(good[1:] * good[:-1], axis=1) > 0)


def test_axis_conventions():
    # Camera "down" is Blender -z and USD -y; camera "forward" is Blender +y and USD -z.
    np.testing.assert_allclose(axes.points_camera_to_blender(np.array([0, 1.0, 0])), [0, 0, -1])
    np.testing.assert_allclose(axes.points_camera_to_blender(np.array([0, 0, 1.0])), [0, 1, 0])
    np.testing.assert_allclose(axes.points_camera_to_usd(np.array([0, 1.0, 0])), [0, -1, 0])
    np.testing.assert_allclose(axes.points_camera_to_usd(np.array([0, 0, 1.0])), [0, 0, -1])
    for C in (axes.CAMERA_TO_BLENDER, axes.CAMERA_TO_USD):
        assert np.linalg.det(C) == pytest.approx(1.0)     # proper rotations: handedness kept
    R = axes.matrix_from_euler_seed(np.array([10.0, 20.0, 30.0]))
    v = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(axes.rotation_camera_to_blender(R) @ axes.points_camera_to_blender(v),
                               axes.points_camera_to_blender(R @ v), atol=1e-12)
