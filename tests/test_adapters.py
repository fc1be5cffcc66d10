"""Pinocchio and MuJoCo adapters, models.load_hand: agreement, conversions, geometry, errors."""

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
mujoco = pytest.importorskip("mujoco")

from kincontact.errors import InputError, MissingDependencyError, ModelError  # noqa: E402
from kincontact.hands.adapters import (  # noqa: E402
    Coupling,
    example_robot_data_dir,
    require,
)
from kincontact.hands.adapters.mujoco_hand import MujocoHand  # noqa: E402
from kincontact.hands.adapters.pinocchio_hand import PinocchioHand  # noqa: E402
from kincontact.hands.models import available_hands, load_hand  # noqa: E402
from kincontact.rotations import quat_wxyz_to_matrix, quat_xyzw_to_matrix  # noqa: E402
from kincontact.surfaces import Capsule, Ellipsoid, Sphere  # noqa: E402

ALLEGRO_TIPS = ["link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip"]
TOL = 1e-9


def _rand_q(hand, m, seed, lo=-1.0, hi=1.0):
    return np.random.default_rng(seed).uniform(lo, hi, (m, hand.nq))


def _agree(a, b, q, qd=None, tol=TOL):
    Ra, pa, Ja = a.kinematics(q)
    Rb, pb, Jb = b.kinematics(q)
    assert np.abs(Ra - Rb).max() < tol
    assert np.abs(pa - pb).max() < tol
    assert np.abs(Ja - Jb).max() < tol
    if qd is not None:
        assert np.abs(a.tip_twists(q, qd) - b.tip_twists(q, qd)).max() < tol


def _fd_check(hand, q0, h=1e-6, tol=1e-7):
    """Linear rows = d p_tip / dq (velocity of the tip ORIGIN), angular rows = world-axes ω."""
    J = hand.tip_jacobians(q0)
    R = hand.tip_poses(q0)[0]
    for j in range(hand.nq):
        dq = np.zeros(hand.nq)
        dq[j] = h
        R1, p1 = hand.tip_poses(q0 + dq)
        R0, p0 = hand.tip_poses(q0 - dq)
        assert np.abs((p1 - p0) / (2 * h) - J[:, :3, j]).max() < tol
        W = np.einsum("fij,fkj->fik", (R1 - R0) / (2 * h), R)  # dR R^T = [ω]x (world axes)
        w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
        assert np.abs(w - J[:, 3:, j]).max() < tol


@pytest.fixture(scope="module")
def allegro_path():
    return example_robot_data_dir() / "allegro_hand_description/urdf/allegro_right_hand.urdf"


@pytest.fixture(scope="module")
def allegro(allegro_path):
    return PinocchioHand(allegro_path, ALLEGRO_TIPS), MujocoHand(allegro_path, ALLEGRO_TIPS)


# ---- Allegro ---------------------------------------------------------------------------------------
def test_allegro_backends_agree(allegro):
    a, b = allegro
    assert a.joint_names == b.joint_names == tuple(f"joint_{i}.0" for i in range(16))
    assert a.finger_names == b.finger_names == tuple(ALLEGRO_TIPS)
    q = _rand_q(a, 40, 0)
    qd = np.random.default_rng(1).normal(size=q.shape)
    _agree(a, b, q, qd)
    # leading axes are kept
    assert a.tip_jacobians(q.reshape(4, 10, 16)).shape == (4, 10, 4, 6, 16)


def test_allegro_tip_surfaces_from_geometry(allegro):
    for hand in allegro:
        assert all(isinstance(s, Sphere) and s.radius == pytest.approx(0.012) for s in hand.surfaces)
        for R, p in hand.tip_offsets:  # spheres centred at the tip link origins
            assert np.allclose(R, np.eye(3)) and np.allclose(p, 0)


def test_jacobian_reference_point_is_tip_origin_world_axes(allegro):
    for hand in allegro:
        _fd_check(hand, _rand_q(hand, 1, 3)[0])


def test_load_hand_allegro():
    assert {"allegro_right", "allegro_left", "dlr_hand_ii"} <= set(available_hands())
    for name in ("allegro_right", "allegro_left"):
        h = load_hand(name)
        assert isinstance(h, PinocchioHand) and h.finger_names == tuple(ALLEGRO_TIPS) and h.nq == 16
        hm = load_hand(name, backend="mujoco")
        assert isinstance(hm, MujocoHand)
        _agree(h, hm, _rand_q(h, 5, 7))


# ---- conversions pinned ----------------------------------------------------------------------------
def test_quaternion_orders():
    rng = np.random.default_rng(2)
    for _ in range(5):
        w, x, y, z = rng.normal(size=4) / 1.0
        n = np.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        M = np.zeros(9)
        mujoco.mju_quat2Mat(M, np.array([w, x, y, z]))
        assert np.allclose(quat_wxyz_to_matrix([w, x, y, z]), M.reshape(3, 3), atol=1e-12)
        Rp = pin.XYZQUATToSE3(np.array([0, 0, 0, x, y, z, w])).rotation
        assert np.allclose(quat_xyzw_to_matrix([x, y, z, w]), Rp, atol=1e-12)


SITE_MJCF = """<mujoco model="t"><worldbody>
<body name="base"><geom type="box" size=".02 .02 .02"/>
 <body name="l1" pos="0 0.02 0.01" euler="10 0 5"><joint name="j1" axis="0 0 1" range="-2 2"/><geom type="box" size=".01 .01 .01"/>
  <body name="l2" pos="0 0 0.04"><joint name="j2" axis="0 1 0"/><geom type="box" size=".01 .01 .01"/>
   <body name="l3" pos="0 0 0.03"><joint name="j3" axis="0 1 0" range="-2 2"/>
    <geom type="capsule" size="0.008 0.01" pos="0.001 0 0.02" euler="10 20 0"/>
    <site name="tip3" pos="0 0.001 0.02" quat="0.9 0.1 0.2 0.3"/></body></body></body>
 <body name="m1" pos="0 -0.02 0.01"><joint name="k1" type="slide" axis="1 0 0" range="-1 1"/><geom type="box" size=".01 .01 .01"/>
  <body name="m2" pos="0 0 0.03" quat="0.8 0 0.6 0"><joint name="k2" axis="1 0 0" range="-2 2"/>
   <geom type="ellipsoid" size="0.01 0.008 0.012" pos="0 0 0.02"/></body></body>
</body></worldbody>
<equality><joint joint1="j3" joint2="j2" polycoef="0.1 0.7 0 0 0"/></equality></mujoco>"""


def test_mujoco_site_frame_and_jacobian_match_mj_jacsite():
    hand = MujocoHand(SITE_MJCF, ["tip3", "m2"], surfaces=[Sphere(0.01), None])
    m, d = hand.model, mujoco.MjData(hand.model)
    q = np.array([0.3, -0.4, 0.01, 0.5])
    d.qpos[:] = hand.qpos(q)
    mujoco.mj_forward(m, d)
    R, p, J = hand.kinematics(q)
    sid = m.site("tip3").id
    assert np.allclose(R[0], d.site_xmat[sid].reshape(3, 3), atol=1e-12)
    assert np.allclose(p[0], d.site_xpos[sid], atol=1e-12)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, sid)
    # coupling j3 = 0.1 + 0.7 j2 folded into column j2
    assert np.allclose(J[0, :3], jp[:, [0, 1, 3, 4]] + np.outer(jp[:, 2], [0, 0.7, 0, 0]), atol=1e-12)
    assert np.allclose(J[0, 3:], jr[:, [0, 1, 3, 4]] + np.outer(jr[:, 2], [0, 0.7, 0, 0]), atol=1e-12)
    assert d.qpos[2] == pytest.approx(0.1 + 0.7 * -0.4)


def test_mjcf_capsule_ellipsoid_sites_couplings_both_backends():
    a = PinocchioHand(SITE_MJCF, ["tip3", "m2"])
    b = MujocoHand(SITE_MJCF, ["tip3", "m2"])
    assert a.joint_names == b.joint_names == ("j1", "j2", "k1", "k2")  # j3 is coupled
    for h in (a, b):
        assert isinstance(h.surfaces[0], Capsule) and h.surfaces[0].radius == pytest.approx(0.008)
        assert h.surfaces[0].half_length == pytest.approx(0.01)
        assert isinstance(h.surfaces[1], Ellipsoid) and np.allclose(h.surfaces[1].semi_axes, [0.01, 0.008, 0.012])
        assert np.allclose(h.tip_offsets[1][1], [0, 0, 0.02])  # tip moved to the ellipsoid centre
    for (Ra, pa), (Rb, pb) in zip(a.tip_offsets, b.tip_offsets):
        assert np.allclose(Ra, Rb, atol=1e-12) and np.allclose(pa, pb, atol=1e-12)
    q = _rand_q(a, 10, 4)
    _agree(a, b, q, np.random.default_rng(5).normal(size=q.shape))
    _fd_check(b, q[0])


INERTIAL = '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
URDF = f"""<robot name="t">
<link name="base">{INERTIAL}</link><link name="l1">{INERTIAL}</link><link name="l2">{INERTIAL}</link>
<link name="l3">{INERTIAL}<collision><origin xyz="0.001 0.002 0.03" rpy="0.1 0.2 0.3"/><geometry><sphere radius="0.01"/></geometry></collision></link>
<link name="m1">{INERTIAL}</link><link name="m2">{INERTIAL}<collision><origin xyz="0 0 0.02"/><geometry><sphere radius="0.008"/></geometry></collision></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0.02 0.01" rpy="0.3 0 0.1"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.04"/><axis xyz="0 1 0"/></joint>
<joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.03"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/><mimic joint="j2" multiplier="0.7" offset="0.1"/></joint>
<joint name="k1" type="prismatic"><parent link="base"/><child link="m1"/><origin xyz="0 -0.02 0.01"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="k2" type="revolute"><parent link="m1"/><child link="m2"/><origin xyz="0 0 0.03"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"""


def test_urdf_mimic_continuous_offset_geometry():
    a = PinocchioHand(URDF, ["l3", "m2"])
    b = MujocoHand(URDF, ["l3", "m2"])
    assert a.joint_names == b.joint_names == ("j1", "j2", "k1", "k2")
    assert a.model.nq == 6 and a.model.nv == 5  # continuous j2 stored as (cos, sin) in Pinocchio
    assert np.allclose(a.tip_offsets[0][1], [0.001, 0.002, 0.03]) and np.allclose(a.tip_offsets[0][0], np.eye(3))
    q = _rand_q(a, 10, 6, -3, 3)  # beyond ±π/2 for the continuous joint
    _agree(a, b, q, np.random.default_rng(7).normal(size=q.shape))
    _fd_check(a, q[0])
    # the mimic coupling really drives j3: tip l3 moves as if j3 = 0.1 + 0.7 j2
    free = PinocchioHand(URDF.replace('<mimic joint="j2" multiplier="0.7" offset="0.1"/>', ""), ["l3", "m2"])
    qf = np.array([0.2, 0.5, 0.1 + 0.7 * 0.5, 0.0, 0.3])
    assert np.allclose(a.tip_poses(np.array([0.2, 0.5, 0.0, 0.3]))[1], free.tip_poses(qf)[1], atol=1e-12)


def test_extra_coupling_and_joint_order_and_base_pose():
    a = PinocchioHand(URDF, ["l3", "m2"], couplings=[Coupling("k2", "j1", -2.0, 0.05)], joint_order=["k1", "j2", "j1"])
    b = MujocoHand(URDF, ["l3", "m2"], couplings=[Coupling("k2", "j1", -2.0, 0.05)], joint_order=["k1", "j2", "j1"])
    assert a.joint_names == ("k1", "j2", "j1")
    _agree(a, b, _rand_q(a, 5, 8))
    Rb = quat_wxyz_to_matrix([0.8, 0.2, -0.1, 0.4])
    pb = np.array([0.1, -0.2, 0.3])
    c = PinocchioHand(URDF, ["l3", "m2"], base_pose=(Rb, pb))
    h = PinocchioHand(URDF, ["l3", "m2"])
    q = _rand_q(h, 3, 9)
    R0, p0, J0 = h.kinematics(q)
    R1, p1, J1 = c.kinematics(q)
    assert np.allclose(R1, Rb @ R0) and np.allclose(p1, p0 @ Rb.T + pb)
    assert np.allclose(J1[..., :3, :], Rb @ J0[..., :3, :]) and np.allclose(J1[..., 3:, :], Rb @ J0[..., 3:, :])


def test_floating_base_is_frozen():
    fixed = SITE_MJCF.replace('<body name="base">', '<body name="base" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">')
    floating = fixed.replace('<geom type="box" size=".02 .02 .02"/>', '<freejoint name="root"/><geom type="box" size=".02 .02 .02"/>', 1)
    a, b = MujocoHand(fixed, ["tip3", "m2"]), MujocoHand(floating, ["tip3", "m2"])
    assert b.joint_names == a.joint_names and b.model.nq == a.model.nq + 7
    _agree(a, b, _rand_q(a, 5, 10))
    # Pinocchio's MJCF importer drops the pose of top-level bodies; the adapter wraps them (and freezes
    # the free joint at the file's pose by removing it), so both backends agree
    for model in (fixed, floating):
        c = PinocchioHand(model, ["tip3", "m2"])
        assert c.joint_names == a.joint_names and c.model.nq == a.model.nq
        _agree(a, c, _rand_q(a, 5, 10))


# ---- built-in hand ---------------------------------------------------------------------------------
def test_builtin_dlr_hand_ii_all_backends_agree():
    chain = pytest.importorskip("kincontact.hands.chain")
    if not hasattr(chain, "dlr_hand_ii"):
        pytest.skip("kincontact.hands.chain.dlr_hand_ii not available yet")
    h = chain.dlr_hand_ii()
    tips = list(h.finger_names)
    hands = [
        PinocchioHand(h.to_urdf(), tips),
        MujocoHand(h.to_urdf(), tips),
        MujocoHand(h.to_mjcf(), tips),
        PinocchioHand(h.to_mjcf(), tips),
    ]
    hands += [load_hand("dlr_hand_ii", backend="pinocchio"), load_hand("dlr_hand_ii", backend="mujoco")]
    q = np.random.default_rng(11).uniform(-0.3, 1.0, (15, h.nq))
    qd = np.random.default_rng(12).normal(size=q.shape)
    R0, p0 = h.tip_poses(q)
    J0 = h.tip_jacobians(q)
    for a in hands:
        assert a.joint_names == h.joint_names
        R, p, J = a.kinematics(q)
        assert np.abs(R - R0).max() < TOL and np.abs(p - p0).max() < TOL and np.abs(J - J0).max() < TOL
        assert np.abs(a.tip_twists(q, qd) - h.tip_twists(q, qd)).max() < TOL
        for s, s0 in zip(a.surfaces, h.surfaces):
            assert s.describe() == pytest.approx(s0.describe()) if isinstance(s, Sphere) else True
    assert load_hand("dlr_hand_ii") is not None


# ---- errors ----------------------------------------------------------------------------------------
def test_load_hand_errors(tmp_path, allegro_path):
    with pytest.raises(InputError, match="unknown hand"):
        load_hand("shadow_hand")
    with pytest.raises(InputError):
        load_hand()
    with pytest.raises(InputError, match="tips"):
        load_hand(model=allegro_path)
    with pytest.raises(InputError, match="backend"):
        load_hand("allegro_right", backend="bullet")
    with pytest.raises(ModelError, match="no frame named 'link_99_tip'"):
        load_hand(model=allegro_path, tips=["link_99_tip"])
    with pytest.raises(ModelError, match="no site or body named"):
        load_hand(model=allegro_path, tips=["link_99_tip"], backend="mujoco")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    for backend in ("pinocchio", "mujoco"):
        with pytest.raises(ModelError, match="does not parse"):
            load_hand(model=bad, tips=["a"], backend=backend)
    with pytest.raises(ModelError, match="does not exist"):
        load_hand(model=tmp_path / "missing.urdf", tips=["a"])
    toml = tmp_path / "tips.toml"
    toml.write_text("[[finger]]\nframe = 'link_3.0_tip'\ncolour = 'red'\n")
    with pytest.raises(InputError, match="unknown key"):
        load_hand(model=allegro_path, tips=toml)
    toml.write_text("[[finger]\n")
    with pytest.raises(InputError, match="TOML"):
        load_hand(model=allegro_path, tips=toml)
    with pytest.raises(ModelError, match="no sphere, capsule or ellipsoid"):
        load_hand(model=allegro_path, tips=["link_2.0"])  # a box-only link
    with pytest.raises(MissingDependencyError, match=r"kincontact\[pinocchio\]"):
        require("kincontact_no_such_module", "pinocchio")


def test_tips_file_with_surface_and_coupling(tmp_path):
    (tmp_path / "hand.urdf").write_text(URDF)
    toml = tmp_path / "tips.toml"
    toml.write_text(
        'model = "hand.urdf"\n'
        '[[finger]]\nname = "first"\nframe = "l3"\nsurface = { type = "capsule", radius = 0.009, half_length = 0.004 }\n'
        '[[finger]]\nframe = "m2"\n'
        '[[coupling]]\njoint = "k2"\nmimics = "k1"\nmultiplier = 3.0\n'
    )
    for backend in ("pinocchio", "mujoco"):
        h = load_hand(tips=toml, backend=backend)  # the model named in the tips file
        assert h.finger_names == ("first", "m2")
        assert isinstance(h.surfaces[0], Capsule) and h.surfaces[0].radius == 0.009
        assert h.joint_names == ("j1", "j2", "k1")
        assert np.allclose(h.tip_offsets[0][1], 0)  # a given surface keeps the frame
