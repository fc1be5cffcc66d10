"""Serial-chain hands: forward kinematics, Jacobians, couplings, the built-in hand, URDF/MJCF export."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact.errors import InputError, ModelError
from kincontact.hands.chain import (
    ChainHand,
    Coupling,
    Finger,
    Joint,
    dlr_hand_ii,
)
from kincontact.surfaces import Sphere


@pytest.fixture(scope="module")
def hand():
    return dlr_hand_ii()


def random_q(hand, shape, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(hand.lower + 0.1, hand.upper - 0.1, size=shape + (hand.nq,))


def test_dlr_hand_layout(hand):
    assert hand.joint_names == tuple(
        f"{f}_{j}" for f in ("thumb", "index", "middle") for j in ("abd", "flex1", "flex2")
    )
    assert hand.finger_names == ("thumb_tip", "index_tip", "middle_tip")
    assert hand.all_joint_names[3] == "thumb_flex3"
    assert all(isinstance(s, Sphere) and s.radius == 0.01 for s in hand.surfaces)
    R, p = hand.tip_poses(np.zeros(hand.nq))
    # straight fingers: tips 105 mm from the bases along the pointing direction, +z out of the tip, +x palm side
    for i, f in enumerate(hand.fingers):
        out = f.base_rot[:, 2]
        assert np.allclose(p[i], f.base_pos + 0.105 * out, atol=1e-15)
        assert np.allclose(R[i][:, 2], out) and np.allclose(R[i][:, 0], [0, 0, 1])
    assert np.linalg.norm(hand.fingers[1].base_pos - hand.fingers[2].base_pos) == pytest.approx(0.03)
    # positive flexion curls towards the front of the palm (+z)
    q = np.zeros(hand.nq)
    q[hand.joint_names.index("index_flex1")] = 0.3
    assert hand.tip_poses(q)[1][1, 2] > 0


def test_jacobian_matches_finite_differences(hand):
    q = random_q(hand, (2, 3))
    R, p, J = hand.kinematics(q)
    assert R.shape == (2, 3, 3, 3, 3) and p.shape == (2, 3, 3, 3) and J.shape == (2, 3, 3, 6, 9)
    h = 1e-6
    for k in range(hand.nq):
        dq = np.zeros(hand.nq)
        dq[k] = h
        Rp, pp = hand.tip_poses(q + dq)
        Rm, pm = hand.tip_poses(q - dq)
        v = (pp - pm) / (2 * h)
        rel = np.einsum("...ij,...kj->...ik", Rp, Rm).reshape(-1, 3, 3)  # R(q+h) R(q-h)^T
        w = Rotation.from_matrix(rel).as_rotvec().reshape(v.shape) / (2 * h)
        assert np.max(np.abs(J[..., :3, k] - v)) < 1e-8
        assert np.max(np.abs(J[..., 3:, k] - w)) < 1e-7


def test_vectorised_equals_single(hand):
    q = random_q(hand, (5,), seed=1)
    R, p, J = hand.kinematics(q)
    for m in range(5):
        R1, p1, J1 = hand.kinematics(q[m])
        assert np.allclose(R1, R[m], atol=1e-15) and np.allclose(p1, p[m], atol=1e-15) and np.allclose(J1, J[m], atol=1e-15)
    V = hand.tip_twists(q, np.ones_like(q))
    assert np.allclose(V, J.sum(axis=-1))


def test_coupled_joints_equal_uncoupled_chain(hand):
    free = ChainHand([Finger(f.name, f.joints, f.surface, f.base_rot, f.base_pos, f.tip_rot, f.tip_pos) for f in hand.fingers])
    assert free.nq == 12 and hand.nq == 9
    q = random_q(hand, (4,), seed=2)
    qa = hand.full_q(q)
    assert np.allclose(qa[:, 3], qa[:, 2]) and np.allclose(qa[:, 7], qa[:, 6])
    R, p, J = hand.kinematics(q)
    R2, p2, J2 = free.kinematics(qa)
    assert np.allclose(R, R2, atol=1e-15) and np.allclose(p, p2, atol=1e-15)
    assert np.allclose(J, J2 @ hand.coupling_matrix, atol=1e-15)
    assert hand.finger_joints("index") == [3, 4, 5]


def test_coupling_ratio_and_offset():
    j = [Joint("a", [0, 1, 0]), Joint("b", [0, 1, 0], origin_pos=[0, 0, 0.05])]
    f = Finger("f", j, Sphere(0.01), tip_pos=[0, 0, 0.03], couplings=(Coupling("b", "a", 0.5, 0.1),))
    h = ChainHand([f])
    assert h.joint_names == ("a",)
    assert np.allclose(h.full_q(np.array([0.4])), [0.4, 0.3])
    qa = 0.4
    _, p = h.tip_poses(np.array([qa]))
    # planar 2-link: angles 0.4 and 0.4 + 0.3 about +y (z towards x)
    expect = 0.05 * np.array([np.sin(qa), 0, np.cos(qa)]) + 0.03 * np.array([np.sin(0.7), 0, np.cos(0.7)])
    assert np.allclose(p[0], expect, atol=1e-15)
    h1 = 1e-6
    fd = (h.tip_poses(np.array([qa + h1]))[1] - h.tip_poses(np.array([qa - h1]))[1]) / (2 * h1)
    assert np.allclose(h.tip_jacobians(np.array([qa]))[0, :3, 0], fd[0], atol=1e-9)


def test_inverse_kinematics(hand):
    q_true = np.deg2rad([5, 60, 40, -10, 55, 50, 12, 50, 60])
    _, p = hand.tip_poses(q_true)
    q = hand.inverse_kinematics(p, q_true + 0.05)
    assert np.max(np.abs(hand.tip_poses(q)[1] - p)) < 1e-12


def test_bad_input():
    hand = dlr_hand_ii()
    with pytest.raises(InputError, match="last axis of length 9"):
        hand.tip_poses(np.zeros(8))
    with pytest.raises(InputError, match="non-finite"):
        hand.tip_poses(np.full(9, np.nan))
    with pytest.raises(InputError, match="unit vector"):
        Joint("j", [0, 2, 0])
    with pytest.raises(InputError, match="not a rotation"):
        Joint("j", [0, 1, 0], origin_rot=np.ones((3, 3)))
    with pytest.raises(InputError, match="limits"):
        Joint("j", [0, 1, 0], lower=1.0, upper=0.0)
    j = [Joint("a", [0, 1, 0]), Joint("b", [0, 1, 0])]
    with pytest.raises(ModelError, match="unknown master"):
        ChainHand([Finger("f", j, Sphere(0.01), couplings=(Coupling("b", "zz"),))])
    with pytest.raises(ModelError, match="unique"):
        ChainHand([Finger("f", j, Sphere(0.01)), Finger("g", j, Sphere(0.01))])


# ---- export ----------------------------------------------------------------------------------------
def _q_all(hand, q):
    return dict(zip(hand.all_joint_names, hand.full_q(q)))


def test_urdf_export_matches_pinocchio(hand):
    pin = pytest.importorskip("pinocchio")
    urdf = hand.to_urdf()
    assert urdf.count("<mimic") == 3 and '<link name="thumb_tip">' in urdf
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    for q in random_q(hand, (3,), seed=5):
        qa = _q_all(hand, q)
        qp = np.zeros(model.nq)
        for name, v in qa.items():
            qp[model.idx_qs[model.getJointId(name)]] = v
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, qp)
        R, p, J = hand.kinematics(q)
        for i, tip in enumerate(hand.finger_names):
            fid = model.getFrameId(tip)
            M = data.oMf[fid]
            assert np.max(np.abs(M.rotation - R[i])) < 1e-12 and np.max(np.abs(M.translation - p[i])) < 1e-12
            Jf = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            Jall = np.stack([Jf[:, model.idx_vs[model.getJointId(n)]] for n in hand.all_joint_names], axis=1)
            assert np.max(np.abs(Jall @ hand.coupling_matrix - J[i])) < 1e-12


def test_mjcf_export_matches_mujoco(hand):
    mujoco = pytest.importorskip("mujoco")
    xml = hand.to_mjcf()
    assert "<equality>" in xml and 'site name="index_tip"' in xml
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for q in random_q(hand, (3,), seed=6):
        for name, v in _q_all(hand, q).items():
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = v
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R, p, J = hand.kinematics(q)
        for i, tip in enumerate(hand.finger_names):
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tip)
            assert np.max(np.abs(d.site_xpos[sid] - p[i])) < 1e-12
            assert np.max(np.abs(d.site_xmat[sid].reshape(3, 3) - R[i])) < 1e-12
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            dofs = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in hand.all_joint_names]
            Jall = np.concatenate([jp[:, dofs], jr[:, dofs]], axis=0)
            assert np.max(np.abs(Jall @ hand.coupling_matrix - J[i])) < 1e-12
