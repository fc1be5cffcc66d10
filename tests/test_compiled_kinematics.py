"""Compiled tree kinematics (kincontact.hands.compiled) against the backends they are read from: poses,
LOCAL_WORLD_ALIGNED Jacobians and the twist derivative K equal to Pinocchio's (Allegro, a URDF with revolute,
continuous, mimic-coupled and prismatic joints under a base pose, the built-in chain hand through its URDF) and to
the chain hand's own kinematics, on random angles; a tracker's per-sample twists and covariance; the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from urdf_models import two_fingers

import kincontact as kc
from kincontact.hands.base import Hand
from kincontact.hands.chain import dlr_hand_ii
from kincontact.hands.compiled import CHECK_RTOL, TreeModel, matches, tree_model_of
from kincontact.rotations import rpy_to_matrix
from kincontact.surfaces import Sphere

# two fingers; the mimic-coupled joint on an unaligned axis
URDF = two_fingers("0 0.6 0.8")


def _samples(nq: int, m: int, seed: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (m, nq)), rng.normal(size=(m, nq))


def _assert_equal(got, ref, rtol=CHECK_RTOL, k_rtol=CHECK_RTOL):
    for name, a, b, tol in zip("RpJK", got, ref, (rtol, rtol, rtol, k_rtol)):
        assert a.shape == b.shape, name
        err = float(np.abs(a - b).max() / np.abs(b).max())
        assert err <= tol, (name, err)


def _pinocchio_hands():
    pytest.importorskip("pinocchio")
    from kincontact.hands.adapters.pinocchio_hand import PinocchioHand

    hands = []
    try:
        hands.append(kc.load_hand("allegro_right"))
    except kc.KinContactError:  # example-robot-data not installed
        pass
    Rb = rpy_to_matrix(np.array([0.3, -0.2, 0.5]))
    hands.append(PinocchioHand(URDF, ["l3", "m2"], base_pose=(Rb, np.array([0.1, -0.05, 0.2]))))
    hands.append(PinocchioHand(dlr_hand_ii().to_urdf(), list(dlr_hand_ii().finger_names)))
    return hands


def test_compiled_kinematics_equal_pinocchio_on_random_angles():
    for hand in _pinocchio_hands():
        ck = hand.compiled_kinematics()
        assert ck is not None, hand
        q, qd = _samples(hand.nq, 25, hand.nq)
        _assert_equal(ck.kinematics_with_derivatives(q, qd), hand.kinematics_with_derivatives(q, qd))
        # one sample, no leading axis
        _assert_equal(ck.kinematics_with_derivatives(q[3], qd[3]), hand.kinematics_with_derivatives(q[3], qd[3]))


def test_compiled_kinematics_equal_the_chain_hand():
    hand = dlr_hand_ii()
    ck = hand.compiled_kinematics()
    assert ck is not None
    q, qd = _samples(hand.nq, 25, 1)
    # the chain hand's K is by central differences (error ~1e-10 relative); poses and J are exact
    _assert_equal(ck.kinematics_with_derivatives(q, qd), hand.kinematics_with_derivatives(q, qd), k_rtol=1e-7)
    # K itself is the derivative of the twist: a central difference of J qd, minus ω × δp in the linear rows
    R, p, J, K = ck.kinematics_with_derivatives(q[0], qd[0])
    h = 1e-6
    for k in range(hand.nq):
        e = np.zeros(hand.nq)
        e[k] = h
        _, pp, Jp, _ = ck.kinematics_with_derivatives(q[0] + e, qd[0])
        _, pm, Jm, _ = ck.kinematics_with_derivatives(q[0] - e, qd[0])
        dV = (Jp @ qd[0] - Jm @ qd[0]) / (2 * h)
        dp = (pp - pm) / (2 * h)
        w = (J @ qd[0])[:, 3:]
        dV[:, :3] -= np.cross(w, dp)
        np.testing.assert_allclose(K[..., k], dV, rtol=0, atol=1e-7 * np.abs(K).max())


def test_a_tracker_sample_is_the_fingertip_log_row():
    hand = dlr_hand_ii()
    ck = hand.compiled_kinematics()
    assert ck is not None
    q, qd = _samples(hand.nq, 1, 2)
    q, qd = q[0], qd[0]
    qv = np.linspace(1e-6, 3e-6, hand.nq)
    qdv = np.linspace(1e-4, 2e-4, hand.nq)
    _, _, J, K = ck.kinematics_with_derivatives(q, qd)
    for q_var in (qv, None):
        out = ck.sample(q, qd, qdv, q_var)
        assert out is not None
        R, p, V, C = out
        ref = hand.kinematics_with_derivatives(q, qd)
        np.testing.assert_allclose(R, ref[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(V, J @ qd, rtol=1e-12, atol=1e-14)
        C_ref = (J * qdv) @ np.swapaxes(J, -1, -2) + (0 if q_var is None else (K * q_var) @ np.swapaxes(K, -1, -2))
        np.testing.assert_allclose(C, C_ref, rtol=1e-12, atol=1e-15 * np.abs(C_ref).max())
    # into given arrays (a tracker's reused buffers): the same numbers, in those arrays
    bufs = (np.empty((hand.n, 3, 3)), np.empty((hand.n, 3)), np.empty((hand.n, 6)), np.empty((hand.n, 6, 6)))
    got = ck.sample(q, qd, qdv, qv, bufs)
    assert got is not None and all(a is b for a, b in zip(got, bufs))
    for a, b in zip(got, ck.sample(q, qd, qdv, qv)):  # pyright: ignore[reportArgumentType]
        np.testing.assert_array_equal(a, b)
    # a selection of fingertips gives those rows
    sub = ck.select([2, 0])
    np.testing.assert_allclose(sub.kinematics_with_derivatives(q, qd)[3], K[[2, 0]], rtol=0, atol=0)
    # values a tracker must refuse: nothing computed, None (the caller's checks say why)
    for bad in (np.nan, np.inf, 1e31):
        qb = q.copy()
        qb[1] = bad
        assert ck.sample(qb, qd, qdv, qv) is None
        assert ck.sample(q, qb, qdv, qv) is None


def test_no_compiled_kinematics_for_other_backends_or_a_wrong_tree():
    class Fixed(Hand):  # a backend the compiled kinematics do not read
        joint_names = ("a",)
        finger_names = ("tip",)
        surfaces = (Sphere(0.01),)

        def tip_poses(self, q):
            q = np.asarray(q, dtype=float)
            return np.broadcast_to(np.eye(3), q.shape[:-1] + (1, 3, 3)), np.zeros(q.shape[:-1] + (1, 3))

        def tip_jacobians(self, q):
            return np.zeros(np.shape(q)[:-1] + (1, 6, 1))

    assert Fixed().compiled_kinematics() is None
    hand = dlr_hand_ii()
    model = tree_model_of(hand)
    assert model is not None and matches(hand, model)
    axis = model.axis.copy()
    axis[2] = -axis[2]  # one joint turning the other way: caught by the check against the backend
    wrong = TreeModel(model.parent, model.kind, model.R0, model.p0, axis, model.C, model.c0, model.tip_joint, model.tip_R, model.tip_p)
    assert not matches(hand, wrong)


def test_the_numpy_kernels_keep_the_hands_own_kinematics(monkeypatch):
    hand = dlr_hand_ii()
    u0 = np.zeros((hand.n, 2))
    assert kc.Tracker(hand, u0=u0).kinematics_compiled
    monkeypatch.setenv("KINCONTACT_KERNELS", "numpy")
    assert not kc.Tracker(hand, u0=u0).kinematics_compiled
