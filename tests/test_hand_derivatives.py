"""Hand.kinematics_with_derivatives: Pinocchio's analytic twist derivative equals the central-difference
default (Allegro from example-robot-data, the built-in chain hand, a URDF with a mimic coupling, a
continuous joint and a base pose), the default itself is the derivative of the twist an object rotating
with the tip shows, and fingertip_log's twist covariance is the one of the former central-difference loop."""

from __future__ import annotations

import numpy as np
import pytest
from urdf_models import two_fingers

import kincontact as kc
from kincontact.errors import InputError
from kincontact.hands.base import Hand
from kincontact.hands.chain import dlr_hand_ii
from kincontact.logs import JointLog
from kincontact.rotations import quat_wxyz_to_matrix

pytest.importorskip("pinocchio")
from kincontact.hands.adapters.pinocchio_hand import PinocchioHand  # noqa: E402

URDF = two_fingers()


def _samples(hand: Hand, m: int, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.maximum(np.asarray(getattr(hand, "lower", -1.0)), -1.0) * np.ones(hand.nq)
    hi = np.minimum(np.asarray(getattr(hand, "upper", 1.0)), 1.0) * np.ones(hand.nq)
    return rng.uniform(lo, hi, (m, hand.nq)), rng.normal(size=(m, hand.nq))


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.fixture(scope="module")
def allegro():
    try:
        return kc.load_hand("allegro_right")
    except Exception as exc:  # noqa: BLE001  # example-robot-data missing: nothing to compare
        pytest.skip(f"allegro_right not available ({exc})")


def _analytic_vs_default(hand: Hand, seed: int):
    q, qd = _samples(hand, 6, seed)
    R, p, J, K = hand.kinematics_with_derivatives(q, qd)
    R0, p0, J0, K0 = Hand.kinematics_with_derivatives(hand, q, qd)  # the base's central differences
    assert K.shape == J.shape == (6, hand.n, 6, hand.nq)
    assert np.allclose(R, R0, rtol=0, atol=1e-12) and np.allclose(p, p0, rtol=0, atol=1e-12)
    assert _rel(J, J0) < 1e-12
    assert _rel(K, K0) < 1e-6
    # not the plain derivative of J qd: the tip-position term is there and is not negligible
    dV = K0.copy()
    w = np.einsum("mfij,mj->mfi", J0[..., 3:, :], qd)
    dV[..., :3, :] += np.cross(w[..., :, None], J0[..., :3, :], axis=-2)
    assert _rel(K, dV) > 1e-3
    # one sample without a leading axis, as the tracker calls it
    R1, p1, J1, K1 = hand.kinematics_with_derivatives(q[2], qd[2])
    assert R1.shape == (hand.n, 3, 3) and np.array_equal(K1, K[2]) and np.array_equal(J1, J[2])


def test_pinocchio_analytic_equals_default_on_the_allegro(allegro):
    assert type(allegro).kinematics_with_derivatives is not Hand.kinematics_with_derivatives
    _analytic_vs_default(allegro, 1)


def test_pinocchio_analytic_equals_default_mimic_continuous_prismatic_base_pose():
    Rb = quat_wxyz_to_matrix([0.8, 0.2, -0.1, 0.4])
    for kw in ({}, {"base_pose": (Rb, np.array([0.1, -0.2, 0.3]))}):
        _analytic_vs_default(PinocchioHand(URDF, ["l3", "m2"], **kw), 2)


def test_builtin_chain_default_equals_pinocchio_on_its_urdf():
    chain = dlr_hand_ii()
    pino = PinocchioHand(chain.to_urdf(), list(chain.finger_names))
    q, qd = _samples(chain, 5, 3)
    Rc, pc, Jc, Kc = chain.kinematics_with_derivatives(q, qd)  # the chain hand: the central-difference default
    Rp, pp, Jp, Kp = pino.kinematics_with_derivatives(q, qd)  # analytic
    assert np.allclose(pc, pp, rtol=0, atol=1e-12) and _rel(Jc, Jp) < 1e-10
    assert _rel(Kc, Kp) < 1e-6


def test_default_is_the_rate_of_the_twist_an_object_rotating_with_the_tip_shows():
    """K δq = (twist of the object at the displaced tip) carried to the undisplaced tip origin, minus V:
    v_obj(p) = v' + ω' × (p − p'), by finite differences of poses and twists alone."""
    hand = dlr_hand_ii()
    q, qd = _samples(hand, 1, 4)
    _, p, J, K = hand.kinematics_with_derivatives(q[0], qd[0])
    V = J @ qd[0]
    h = 1e-6
    for k in range(hand.nq):
        e = np.zeros(hand.nq)
        e[k] = h
        side = []
        for s in (1.0, -1.0):
            _, ps, Js = hand.kinematics(q[0] + s * e)
            Vs = Js @ qd[0]
            v_at_p = Vs[:, :3] + np.cross(Vs[:, 3:], p - ps)
            side.append(np.concatenate([v_at_p, Vs[:, 3:]], axis=-1))
        fd = (side[0] - side[1]) / (2 * h)
        assert np.allclose(K[..., k], fd, rtol=0, atol=1e-6 * np.abs(V).max())


def _old_fingertip_cov(hand: Hand, q, qd, joint_var, q_var):
    """The twist covariance of fingertip_log as it was coded before kinematics_with_derivatives."""
    R, p, J = hand.kinematics(q)
    V = np.einsum("mfij,mj->mfi", J, qd)
    cov = np.einsum("mfij,jk,mflk->mfil", J, np.diag(joint_var), J)
    h = 1e-6
    K = np.empty(J.shape)
    for k in range(hand.nq):
        dq = np.zeros(hand.nq)
        dq[k] = h
        dJ = (hand.tip_jacobians(q + dq) - hand.tip_jacobians(q - dq)) / (2 * h)
        K[..., k] = np.einsum("mfij,mj->mfi", dJ, qd)
    w = V[..., 3:]
    K[..., :3, :] -= np.cross(w[..., :, None], J[..., :3, :], axis=-2)
    return cov + np.einsum("mfij,jk,mflk->mfil", K, np.diag(q_var), K)


@pytest.mark.parametrize("which", ["allegro", "chain"])
def test_fingertip_log_twist_cov_unchanged(which, request):
    hand = request.getfixturevalue("allegro") if which == "allegro" else dlr_hand_ii()
    q, qd = _samples(hand, 40, 5)
    t = np.arange(len(q)) * 0.005
    jv, qv = np.full(hand.nq, 1e-4), np.full(hand.nq, 3e-6)
    fl = hand.fingertip_log(JointLog(t, hand.joint_names, q, qd), joint_cov=jv, q_cov=qv)
    ref = _old_fingertip_cov(hand, q, qd, jv, qv)
    assert fl.twist_cov is not None
    scale = np.sqrt(np.einsum("...ii->...i", ref))
    assert float(np.abs((fl.twist_cov - ref) / np.einsum("...i,...j->...ij", scale, scale)).max()) < 1e-8
    # the angle-noise part is not negligible in this comparison
    jonly = hand.fingertip_log(JointLog(t, hand.joint_names, q, qd), joint_cov=jv)
    assert jonly.twist_cov is not None and np.abs(fl.twist_cov - jonly.twist_cov).max() > 1e-3 * np.abs(ref).max()


def test_bad_velocities_are_refused(allegro):
    for hand in (allegro, dlr_hand_ii()):
        q, qd = _samples(hand, 2, 6)
        with pytest.raises(InputError, match="qd"):
            hand.kinematics_with_derivatives(q, qd[:1])
        with pytest.raises(InputError, match="qd"):
            hand.kinematics_with_derivatives(q, np.where(qd > 0, np.nan, qd))
