"""Hand.fingertip_log: joint noise propagated into twist covariances agrees with Monte Carlo."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.hands.chain import dlr_hand_ii
from kincontact.logs import JointLog


def test_joint_noise_propagation_matches_monte_carlo():
    hand = dlr_hand_ii()
    rng = np.random.default_rng(0)
    q0 = np.deg2rad([0.0, 66.0, 48.0, -18.0, 58.0, 59.0, 18.0, 58.0, 59.0])
    qd0 = rng.normal(scale=1.0, size=hand.nq)
    sq = 1e-4  # angle noise only (velocity noise through J is the trivial part); first order is exact to O(sq²)
    K = 4000
    q = q0 + rng.normal(scale=sq, size=(K, hand.nq))
    qd = np.broadcast_to(qd0, (K, hand.nq))
    log = JointLog(np.arange(K) * 0.01, hand.joint_names, q, qd)
    flog = hand.fingertip_log(JointLog(np.zeros(1), hand.joint_names, q0[None], qd0[None]), q_cov=sq**2)
    C = flog.twist_cov[0]  # (n, 6, 6) predicted
    # what the estimator sees: the measured tip twist; and the tip position error enters as the object
    # (rotating with the tip) seen from a shifted reference point: v_equiv = v_meas - ω × (p_meas - p_true)
    meas = hand.fingertip_log(log)
    R0, p0 = hand.tip_poses(q0)
    V = meas.twists.copy()
    V[..., :3] -= np.cross(V[..., 3:], meas.tip_pos - p0[None])
    E = V - V.mean(axis=0)
    emp = np.einsum("kfi,kfj->fij", E, E) / (K - 1)
    for f in range(hand.n):
        scale = np.sqrt(np.outer(np.diag(C[f]), np.diag(C[f])))
        np.testing.assert_allclose(emp[f], C[f], atol=0.08 * scale.max())
        np.testing.assert_allclose(np.diag(emp[f]), np.diag(C[f]), rtol=0.1, atol=1e-3 * np.diag(C[f]).max())


def test_fingertip_log_bad_input():
    hand = dlr_hand_ii()
    q = np.zeros((3, hand.nq))
    with pytest.raises(InputError, match="no joint velocities"):
        hand.fingertip_log(JointLog(np.arange(3.0), hand.joint_names, q))
    with pytest.raises(InputError, match="missing"):
        hand.fingertip_log(JointLog(np.arange(3.0), tuple(f"j{i}" for i in range(hand.nq)), q, q))
    with pytest.raises(InputError, match="joint_cov"):
        hand.fingertip_log(JointLog(np.arange(3.0), hand.joint_names, q, q), joint_cov=np.ones(2))


def test_kinematics_is_poses_and_jacobians_for_every_backend():
    """Hand.kinematics (one pass where the backend can) equals tip_poses and tip_jacobians, and the default
    implementation of the base class gives a backend without one the same method."""
    from kincontact.hands.base import Hand

    chain = dlr_hand_ii()
    hands = [chain]
    try:
        from kincontact.hands.adapters.mujoco_hand import MujocoHand
        from kincontact.hands.adapters.pinocchio_hand import PinocchioHand
        from kincontact.hands.models import load_hand

        hands += [load_hand("allegro_right", backend="pinocchio"), load_hand("allegro_right", backend="mujoco")]
        assert isinstance(hands[1], PinocchioHand) and isinstance(hands[2], MujocoHand)
    except ImportError:
        pass

    class PosesOnly(Hand):  # a backend with only the two abstract methods
        joint_names, finger_names, surfaces = chain.joint_names, chain.finger_names, chain.surfaces

        def tip_poses(self, q):
            return chain.tip_poses(q)

        def tip_jacobians(self, q):
            return chain.tip_jacobians(q)

    hands.append(PosesOnly())
    rng = np.random.default_rng(3)
    for hand in hands:
        q = rng.uniform(-0.3, 0.3, size=(4, hand.nq)) + 0.4
        R, p, J = hand.kinematics(q)
        R2, p2 = hand.tip_poses(q)
        np.testing.assert_allclose(R, R2, atol=1e-14)
        np.testing.assert_allclose(p, p2, atol=1e-14)
        np.testing.assert_allclose(J, hand.tip_jacobians(q), atol=1e-14)
        assert J.shape == (4, hand.n, 6, hand.nq)
