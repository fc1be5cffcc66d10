"""kincontact.rotations against scipy's Rotation (and each other): conversions, orders, batches, edge cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact.rotations import (
    exp_so3,
    matrix_to_quat_wxyz,
    matrix_to_rpy,
    min_rotation,
    quat_wxyz_to_matrix,
    quat_xyzw_to_matrix,
    rotation_about,
    rpy_to_matrix,
)

RNG = np.random.default_rng(11)
MATS = list(Rotation.random(20, random_state=4).as_matrix()) + [
    Rotation.from_euler("xyz", [0.3, np.pi / 2, -0.2]).as_matrix(),  # gimbal lock, both signs
    Rotation.from_euler("xyz", [0.3, -np.pi / 2, 1.0]).as_matrix(),
    np.eye(3),
    np.diag([1.0, -1, -1]),  # half turns: w = 0
    np.diag([-1.0, 1, -1]),
]


def test_exp_so3_matches_scipy_and_is_batched():
    w = np.concatenate([RNG.normal(size=(50, 3)) * 2.0, RNG.normal(size=(5, 3)) * 1e-8, np.zeros((1, 3))])
    R = exp_so3(w)
    assert R.shape == (56, 3, 3)
    assert np.max(np.abs(R - Rotation.from_rotvec(w).as_matrix())) < 1e-14
    assert np.max(np.abs(exp_so3(w[3]) - R[3])) == 0.0  # one vector: the same numbers as in a batch
    # across the switch to the series (1e-6 rad) the two branches agree to rounding
    u = np.array([0.6, -0.8, 0.0])
    for th in (0.999e-6, 1.001e-6):
        assert np.max(np.abs(exp_so3(th * u) - Rotation.from_rotvec(th * u).as_matrix())) < 1e-15


def test_rotation_about_matches_scipy():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    th = RNG.uniform(-4, 4, size=(4, 7))
    R = rotation_about(axis, th)
    assert R.shape == (4, 7, 3, 3)
    assert np.max(np.abs(R - Rotation.from_rotvec(th[..., None] * axis).as_matrix())) < 1e-14


def test_rpy_is_urdf_and_round_trips_exactly():
    r, p, y = 0.3, -0.7, 2.1
    Rx, Ry, Rz = (Rotation.from_rotvec(a * e).as_matrix() for a, e in zip((r, p, y), np.eye(3)))
    assert np.max(np.abs(rpy_to_matrix([r, p, y]) - Rz @ Ry @ Rx)) < 1e-15  # URDF: fixed axes x, then y, then z
    for R in MATS:
        assert np.max(np.abs(rpy_to_matrix(matrix_to_rpy(R)) - R)) < 1e-14


def test_quaternion_orders_and_sign():
    for R in MATS:
        q = matrix_to_quat_wxyz(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
        assert np.max(np.abs(quat_wxyz_to_matrix(q) - R)) < 1e-14
        assert np.max(np.abs(quat_xyzw_to_matrix(q[[1, 2, 3, 0]]) - R)) < 1e-14
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        assert np.allclose(np.abs(q), np.abs([w, x, y, z]), atol=1e-15)
    # a quarter turn about z: w = cos 45°, z = sin 45° in either order
    c = np.sqrt(0.5)
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.allclose(matrix_to_quat_wxyz(Rz), [c, 0, 0, c], atol=1e-15)
    assert np.allclose(quat_wxyz_to_matrix([c, 0, 0, c]), Rz, atol=1e-15)
    assert np.allclose(quat_xyzw_to_matrix([0, 0, c, c]), Rz, atol=1e-15)
    # batches
    Q = np.array([matrix_to_quat_wxyz(R) for R in MATS])
    assert np.allclose(matrix_to_quat_wxyz(np.array(MATS)), Q, atol=1e-15)
    assert np.allclose(quat_wxyz_to_matrix(Q), np.array(MATS), atol=1e-14)


@pytest.mark.parametrize("kind", ["random", "parallel", "antiparallel"])
def test_min_rotation_takes_a_to_b_with_the_least_angle(kind):
    a = RNG.normal(size=(30, 3))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = {"random": RNG.normal(size=(30, 3)), "parallel": a.copy(), "antiparallel": -a}[kind]
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    R = min_rotation(a, b)
    assert np.max(np.abs(np.einsum("nij,nj->ni", R, a) - b)) < 1e-12
    assert np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3))) < 1e-12 and np.all(np.linalg.det(R) > 0)
    angle = np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=-1)
    least = np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1))
    assert np.max(np.abs(angle - least)) < 1e-7
