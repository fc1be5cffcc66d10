"""Hands from model files written as third parties write them (tests/data/hands): Menagerie-style MJCF
(include, default classes, root away from the origin or on a free joint, sites and bodies as tips, capsule
tips, tendon couplings) and dex-urdf-style URDF (relative mesh paths, mimic joints), with either backend,
from any working directory; the tips file's surface pose; coupling violations; the command line."""

import dataclasses
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")
mujoco = pytest.importorskip("mujoco")

from kincontact.app.cli import main  # noqa: E402
from kincontact.errors import InputError, ModelError  # noqa: E402
from kincontact.hands.adapters.mujoco_hand import MujocoHand  # noqa: E402
from kincontact.hands.adapters.pinocchio_hand import PinocchioHand  # noqa: E402
from kincontact.hands.chain import ChainHand, dlr_hand_ii  # noqa: E402
from kincontact.hands.models import load_hand, read_tips, resolve_fingers  # noqa: E402
from kincontact.logs import JointLog  # noqa: E402
from kincontact.rotations import quat_wxyz_to_matrix  # noqa: E402
from kincontact.surfaces import Capsule, Ellipsoid, Sphere  # noqa: E402

HANDS = Path(__file__).parent / "data" / "hands"
TIPS = {
    "capsule_hand": HANDS / "capsule_hand/tips.toml",  # MJCF: include, classes, offset root, capsules, sites + bodies
    "floating_hand": HANDS / "floating_hand/tips.toml",  # MJCF: free joint, tendon J1 = J2, surfaces placed by the tips file
    "mimic_hand": HANDS / "mimic_hand/tips.toml",  # URDF: mimic joints, relative STL / OBJ meshes
    "dlr_mjcf": HANDS / "dlr_mjcf/tips.toml",  # the built-in hand as Menagerie-style MJCF
    "dlr_mjcf_capsule": HANDS / "dlr_mjcf/tips_capsule.toml",
    "dlr_urdf": HANDS / "dlr_urdf/tips.toml",  # the built-in hand as dex-urdf-style URDF
}
# pose of the dlr_mjcf palm (its free joint's qpos0) in the world
DLR_MJCF_BASE = (quat_wxyz_to_matrix(np.array([0.8, 0.2, -0.3, 0.4]) / np.linalg.norm([0.8, 0.2, -0.3, 0.4])), np.array([0.25, -0.1, 0.4]))


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """Run from a working directory that is not the model's folder."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _smooth_q(hand, m=60, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, m)
    a, w, ph = rng.uniform(0.1, 0.4, hand.nq), rng.uniform(1.0, 3.0, hand.nq), rng.uniform(0, 6, hand.nq)
    return t, 0.3 + a * np.sin(w * t[:, None] + ph), a * w * np.cos(w * t[:, None] + ph)


# ---- loading: both backends agree, and agree with finite differences ----------------------------------
@pytest.mark.parametrize("key", sorted(TIPS))
def test_hand_files_load_with_both_backends_from_anywhere(key, elsewhere):
    a = load_hand(tips=TIPS[key], backend="pinocchio")
    b = load_hand(tips=TIPS[key], backend="mujoco")
    assert isinstance(a, PinocchioHand) and isinstance(b, MujocoHand)
    assert a.joint_names == b.joint_names and a.finger_names == b.finger_names
    assert a.finger_aliases == b.finger_aliases and a.finger_aliases
    for sa, sb in zip(a.surfaces, b.surfaces):
        da, db = sa.describe(), sb.describe()
        assert da.keys() == db.keys() and all(da[k] == db[k] if isinstance(da[k], str) else np.allclose(da[k], db[k]) for k in da)
    for (Ra, pa), (Rb, pb) in zip(a.tip_offsets, b.tip_offsets):
        assert np.allclose(Ra, Rb, atol=1e-12) and np.allclose(pa, pb, atol=1e-12)
    t, q, qd = _smooth_q(a)
    Ra, pa, Ja = a.kinematics(q)
    Rb, pb, Jb = b.kinematics(q)
    assert np.abs(Ra - Rb).max() < 1e-9 and np.abs(pa - pb).max() < 1e-9 and np.abs(Ja - Jb).max() < 1e-9
    # the fingertip log's twists are the time derivatives of its poses (central differences, O(dt²))
    fa, fb = a.fingertip_log(JointLog(t, a.joint_names, q, qd)), b.fingertip_log(JointLog(t, b.joint_names, q, qd))
    assert np.abs(fa.twists - fb.twists).max() < 1e-9
    dt = t[1] - t[0]
    v_fd = (fa.tip_pos[2:] - fa.tip_pos[:-2]) / (2 * dt)
    W = np.einsum("mfij,mfkj->mfik", (fa.tip_rot[2:] - fa.tip_rot[:-2]) / (2 * dt), fa.tip_rot[1:-1])
    w_fd = np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)
    scale = np.abs(fa.twists).max()
    assert np.abs(v_fd - fa.twists[1:-1, :, :3]).max() < 2e-3 * scale
    assert np.abs(w_fd - fa.twists[1:-1, :, 3:]).max() < 2e-3 * scale


def test_auto_backend_by_format_and_explicit_errors(elsewhere):
    assert isinstance(load_hand(tips=TIPS["capsule_hand"]), MujocoHand)  # MJCF -> MuJoCo
    assert isinstance(load_hand(tips=TIPS["mimic_hand"], backend="auto"), PinocchioHand)  # URDF -> Pinocchio
    with pytest.raises(InputError, match="--backend"):
        load_hand(tips=TIPS["mimic_hand"], backend="bullet")


@pytest.mark.parametrize("backend", ["pinocchio", "mujoco"])
@pytest.mark.parametrize("key", ["dlr_mjcf", "dlr_mjcf_capsule", "dlr_urdf"])
def test_hand_files_are_the_builtin_hand(key, backend, elsewhere):
    """The Menagerie / dex-urdf versions of the built-in hand give its tip poses and Jacobians (the MJCF
    palm sits at its free joint's pose in the file: the hand's frame is moved by that pose)."""
    h0 = dlr_hand_ii()
    h = load_hand(tips=TIPS[key], backend=backend)
    assert h.joint_names == h0.joint_names  # flex3 coupled (tendon equality / mimic); the free joint is not a joint of the hand
    q = np.random.default_rng(1).uniform(-0.3, 1.0, (8, h0.nq))
    R0, p0 = h0.tip_poses(q)
    J0 = h0.tip_jacobians(q)
    Rb, pb = DLR_MJCF_BASE if "mjcf" in key else (np.eye(3), np.zeros(3))
    R, p, J = h.kinematics(q)
    assert np.abs(R - Rb @ R0).max() < 1e-8
    assert np.abs(p - (p0 @ Rb.T + pb)).max() < 1e-8
    assert np.abs(J[..., :3, :] - Rb @ J0[..., :3, :]).max() < 1e-8 and np.abs(J[..., 3:, :] - Rb @ J0[..., 3:, :]).max() < 1e-8
    want = Capsule if "capsule" in key else Sphere
    assert all(isinstance(s, want) and s.radius == pytest.approx(0.01) for s in h.surfaces)


# ---- MJCF features ---------------------------------------------------------------------------------
def test_include_gives_the_same_hand_as_the_included_file(elsewhere):
    tips = list(read_tips(TIPS["capsule_hand"])["fingers"])
    q = _smooth_q(load_hand(tips=TIPS["capsule_hand"]), 5)[1]
    for cls in (PinocchioHand, MujocoHand):
        via = cls(HANDS / "capsule_hand/scene.xml", tips)
        direct = cls(HANDS / "capsule_hand/right_hand.xml", tips)
        for x, y in zip(via.kinematics(q), direct.kinematics(q)):
            assert np.abs(x - y).max() < 1e-12


def test_capsule_tips_from_default_classes_fromto_sites_and_bodies():
    h = load_hand(tips=TIPS["capsule_hand"], backend="pinocchio")
    m = load_hand(tips=TIPS["capsule_hand"], backend="mujoco")
    assert all(isinstance(s, Capsule) and s.radius == pytest.approx(0.012) for s in h.surfaces)
    assert h.surfaces[0].half_length == pytest.approx(0.008)  # size from the "fingertip" class
    assert h.surfaces[3].half_length == pytest.approx(np.linalg.norm([0, 0.004, 0.02]) / 2)  # fromto
    # a body tip moves to its capsule's centre (pos from the class); a site tip stays at the site
    assert np.allclose(h.tip_offsets[2][1], [0, 0, 0.016]) and np.allclose(h.tip_offsets[0][1], 0)
    # the fromto capsule's axis is MuJoCo's (z along from - to) in both backends
    z = np.array([0, -0.004, -0.02]) / np.linalg.norm([0, 0.004, 0.02])
    assert np.allclose(h.tip_offsets[3][0][:, 2], z) and np.allclose(m.tip_offsets[3][0][:, 2], z)
    # the site turned about the capsule axis: the tip stays at the site but takes the capsule's axes
    # (surfaces are described along their own axes), in both backends
    assert np.allclose(m.tip_offsets[1][1], 0) and np.allclose(h.tip_offsets[1][0], m.tip_offsets[1][0])
    mm, d = m.model, mujoco.MjData(m.model)
    d.qpos[:] = m.qpos(np.full(m.nq, 0.3))
    mujoco.mj_kinematics(mm, d)
    R, p = m.tip_poses(np.full(m.nq, 0.3))
    g = [k for k in range(mm.ngeom) if mm.geom_bodyid[k] == mm.body("mf_distal").id][0]
    assert np.allclose(R[1], d.geom_xmat[g].reshape(3, 3)) and np.allclose(p[1], d.site_xpos[mm.site("mf_tip").id])
    assert abs(R[1][:, 0] @ d.site_xmat[mm.site("mf_tip").id].reshape(3, 3)[:, 0] - np.cos(np.pi / 4)) < 1e-6


def test_free_root_is_frozen_at_its_pose_in_the_file():
    for backend in ("pinocchio", "mujoco"):
        h = load_hand(tips=TIPS["floating_hand"], backend=backend)
        assert "rh_root" not in h.joint_names and len(h.joint_names) == 10
    m = load_hand(tips=TIPS["floating_hand"], backend="mujoco")
    assert m.model.nq == 19 and m.model.nv == 18  # 7 qpos / 6 dofs of the free joint, frozen
    d = mujoco.MjData(m.model)
    mujoco.mj_kinematics(m.model, d)  # qpos0: the free joint at the body's pose in the file
    assert np.allclose(d.xpos[m.model.body("rh_forearm").id], [0.3, -0.1, 0.25])
    assert np.allclose(m.qpos(np.zeros(m.nq))[:7], m.model.qpos0[:7])


def test_tendon_equality_couples_j1_to_j2():
    for backend in ("pinocchio", "mujoco"):
        h = load_hand(tips=TIPS["floating_hand"], backend=backend)
        assert "rh_FFJ1" not in h.joint_names and "rh_MFJ1" not in h.joint_names and "rh_THJ1" in h.joint_names
    m = load_hand(tips=TIPS["floating_hand"], backend="mujoco")
    q = np.linspace(0.1, 0.6, m.nq)
    qp = m.qpos(q)
    adr = {n: m.model.jnt_qposadr[m.model.joint(n).id] for n in ("rh_FFJ1", "rh_FFJ2", "rh_MFJ1", "rh_MFJ2")}
    assert qp[adr["rh_FFJ1"]] == pytest.approx(qp[adr["rh_FFJ2"]]) and qp[adr["rh_MFJ1"]] == pytest.approx(qp[adr["rh_MFJ2"]])
    # the actuation tendon rh_FFJ0 (a sum, no equality) couples nothing; J1 moves the tip: its Jacobian column is J1's + J2's
    d = mujoco.MjData(m.model)
    d.qpos[:] = qp
    mujoco.mj_kinematics(m.model, d)
    mujoco.mj_comPos(m.model, d)
    jp, jr = np.zeros((3, m.model.nv)), np.zeros((3, m.model.nv))
    p = m.tip_poses(q)[1][0]
    mujoco.mj_jac(m.model, d, jp, jr, p, m.model.body("rh_ffdistal").id)
    dof = {n: m.model.jnt_dofadr[m.model.joint(n).id] for n in ("rh_FFJ1", "rh_FFJ2")}
    J = m.tip_jacobians(q)[0]
    k = m.joint_names.index("rh_FFJ2")
    assert np.allclose(J[:3, k], jp[:, dof["rh_FFJ1"]] + jp[:, dof["rh_FFJ2"]], atol=1e-12)


def test_surface_pose_in_the_tip_frame_from_the_tips_file():
    """origin / rpy / quat place the surface in the named frame: tip = frame * (R, origin)."""
    m = load_hand(tips=TIPS["floating_hand"], backend="mujoco")
    assert isinstance(m.surfaces[0], Sphere) and isinstance(m.surfaces[1], Ellipsoid) and isinstance(m.surfaces[2], Capsule)
    q = np.full(m.nq, 0.2)
    R, p = m.tip_poses(q)
    d = mujoco.MjData(m.model)
    d.qpos[:] = m.qpos(q)
    mujoco.mj_kinematics(m.model, d)
    from scipy.spatial.transform import Rotation

    offsets = [
        (np.eye(3), [0.0, -0.002, 0.018]),
        (Rotation.from_euler("xyz", [0.1, 0.0, 0.3]).as_matrix(), [0.0, -0.002, 0.018]),  # rpy, URDF convention
        (quat_wxyz_to_matrix([0.9659258, 0.0, 0.258819, 0.0]), [0.0, 0.0, 0.02]),  # quat (w, x, y, z)
    ]
    for i, (body, (Ro, po)) in enumerate(zip(("rh_ffdistal", "rh_mfdistal", "rh_thdistal"), offsets)):
        b = m.model.body(body).id
        Xb = d.xmat[b].reshape(3, 3)
        assert np.allclose(R[i], Xb @ Ro, atol=1e-7) and np.allclose(p[i], d.xpos[b] + Xb @ np.array(po), atol=1e-12)
    assert np.allclose(load_hand(tips=TIPS["floating_hand"], backend="pinocchio").tip_poses(q)[1], p, atol=1e-12)


# ---- URDF features ---------------------------------------------------------------------------------
def test_urdf_relative_meshes_load_from_any_directory(elsewhere):
    p = load_hand(tips=TIPS["mimic_hand"], backend="pinocchio")
    assert p.geom is not None and any("BVH" in type(g.geometry).__name__ for g in p.geom.geometryObjects)  # the OBJ was read
    m = load_hand(tips=TIPS["mimic_hand"], backend="mujoco")  # compiled from a string: meshes found anyway
    assert m.model.nmesh >= 1
    assert (
        p.joint_names
        == m.joint_names
        == ("index_proximal_joint", "middle_proximal_joint", "thumb_proximal_yaw_joint", "thumb_proximal_pitch_joint")
    )
    # the thumb tip has only a mesh: its sphere is given by the tips file, 1 mm along z
    assert isinstance(p.surfaces[2], Sphere) and np.allclose(p.tip_offsets[2][1], [0, 0, 0.001])


def test_mimic_joints_follow_their_masters():
    h = load_hand(tips=TIPS["mimic_hand"])
    jm = h.joint_map
    i = jm.all_names.index("index_intermediate_joint")
    q = np.array([[0.5, 0.2, 0.1, 0.3]])
    assert jm.full(q)[0, i] == pytest.approx(1.06 * 0.5 - 0.04)
    assert jm.full(q)[0, jm.all_names.index("thumb_distal_joint")] == pytest.approx(2.4 * 0.3)


# ---- couplings the log breaks ----------------------------------------------------------------------
def _full_log(h, q, extra=None):
    full = h.joint_map.full(q)
    if extra is not None:
        full = full + extra
    t = np.arange(len(q)) * 0.01
    return JointLog(t, tuple(h.joint_map.all_names), full, np.gradient(full, t, axis=0))


@pytest.mark.parametrize("key,joint", [("mimic_hand", "index_intermediate_joint"), ("floating_hand", "rh_FFJ1")])
def test_a_log_breaking_a_coupling_warns_with_its_size(key, joint):
    h = load_hand(tips=TIPS[key])
    q = _smooth_q(h, 40)[1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a log that follows the couplings: no warning
        h.fingertip_log(_full_log(h, q))
    extra = np.zeros((len(q), len(h.joint_map.all_names)))
    extra[:, h.joint_map.all_names.index(joint)] = 0.05 * np.sin(np.linspace(0, 3, len(q)))
    with pytest.warns(UserWarning, match=rf"{joint} = .* off by up to 0\.05 \(rms 0\.0[2-4]"):
        flog = h.fingertip_log(_full_log(h, q, extra))
    ref = h.fingertip_log(_full_log(h, q))
    assert np.allclose(flog.tip_pos, ref.tip_pos)  # the coupling is used, the logged value ignored


# ---- tips file -------------------------------------------------------------------------------------
def test_tips_file_errors(tmp_path):
    (tmp_path / "hand.urdf").write_text((HANDS / "mimic_hand/mimic_hand.urdf").read_text())
    cases = {
        'origin = [0, 0, 0.01]\n': "add 'surface'",
        'surface = { type = "sphere", radius = 0.01 }\nrpy = [0, 0, 0]\nquat = [1, 0, 0, 0]\n': "not both",
        'surface = { type = "sphere", radius = 0.01 }\nquat = [1, 0, 0.3, 0]\n': "unit quaternion",
        'surface = { type = "sphere", radius = 0.01 }\norigin = [0, 0]\n': "origin",
        'aliases = "index"\n': "aliases must be a list",
        'aliases = ["middle_tip"]\n': "also finger names",
        'colour = "red"\n': "expected name, frame, surface, origin, rpy, quat, aliases",
    }
    for extra, msg in cases.items():
        f = tmp_path / "tips.toml"
        f.write_text(f'model = "hand.urdf"\n[[finger]]\nframe = "index_tip"\n{extra}[[finger]]\nframe = "middle_tip"\n')
        with pytest.raises(InputError, match=msg):
            load_hand(tips=f)
    f.write_text(
        'model = "hand.urdf"\n[[finger]]\nframe = "index_tip"\naliases = ["a"]\n[[finger]]\nframe = "middle_tip"\naliases = ["a"]\n'
    )
    with pytest.raises(InputError, match="names two fingers"):
        load_hand(tips=f)


def test_model_option_wins_over_the_tips_files_model(tmp_path):
    tips = tmp_path / "tips.toml"
    tips.write_text(
        'model = "not_here.urdf"\n[[finger]]\nframe = "index_tip"\n'
        '[[finger]]\nframe = "thumb_tip"\nsurface = { type = "sphere", radius = 0.008 }\n'
    )
    h = load_hand(model=HANDS / "mimic_hand/mimic_hand.urdf", tips=tips)  # the file's model is not even looked up
    assert h.finger_names == ("index_tip", "thumb_tip")
    with pytest.raises(ModelError, match="not_here.urdf.*not found"):
        load_hand(tips=tips)
    with pytest.raises(InputError, match="--model"):
        load_hand(model=HANDS / "mimic_hand/mimic_hand.urdf")  # a model needs tips


def test_finger_aliases_of_known_and_file_hands():
    assert resolve_fingers(load_hand("allegro_right"), ["thumb", "index", "link_7.0_tip"]) == [
        "link_15.0_tip",
        "link_3.0_tip",
        "link_7.0_tip",
    ]
    assert resolve_fingers(load_hand("dlr_hand_ii"), ["middle", "thumb"]) == ["middle_tip", "thumb_tip"]
    assert resolve_fingers(load_hand("dlr_hand_ii", backend="mujoco"), ["index"]) == ["index_tip"]
    with pytest.raises(InputError, match="--fingers: 'pinky'.*aliases: index = link_3.0_tip"):
        resolve_fingers(load_hand("allegro_right"), ["pinky"])


# ---- command line ----------------------------------------------------------------------------------
def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_hand_list(capsys):
    for argv in (["observe", "--hand"], ["observe", "x.npz", "--hand", "list", "--out", "r.npz"], ["view", "r.npz", "--hand"]):
        code, out, err = run(capsys, *argv)
        assert code == 0 and err == ""
        assert "allegro_right" in out and "dlr_hand_ii" in out and "(thumb)" in out


def test_cli_hand_option_errors(capsys, tmp_path):
    log = tmp_path / "log.npz"
    np.savez(log, t=np.arange(3.0), q=np.zeros((3, 9)), joint_names=np.array(dlr_hand_ii().joint_names))
    out = tmp_path / "r.npz"
    for argv, needles in (
        (["--hand", "shadow"], ("--hand", "dlr_hand_ii", "--hand list")),
        (["--hand", "dlr_hand_ii", "--tips", TIPS["dlr_urdf"]], ("--tips", "--model")),
        (["--model", HANDS / "dlr_urdf/dlr_hand.urdf"], ("--tips",)),
        ([], ("--hand", "--model", "--tips")),
        (["--tips", TIPS["dlr_urdf"], "--backend", "bullet"], ("--backend",)),
    ):
        code, stdout, err = run(capsys, "observe", log, "--out", out, *argv)
        lines = err.strip().splitlines()
        assert code == 2 and lines[-1].startswith("kincontact: error:"), err
        assert all(n in lines[-1] for n in needles), lines[-1]


@pytest.fixture(scope="module")
def grasp_logs(tmp_path_factory):
    """Short simulated grasps with ground truth (built-in hand, sphere object): sphere tips, capsule tips."""
    from kincontact.io import save_joint_log
    from kincontact.sim.objects import SphereObject
    from kincontact.sim.simulate import paper_motion, paper_scenario, simulate_grasp, solve_grasp

    d = tmp_path_factory.mktemp("grasps")
    sim = paper_scenario(noise=1e-4, t_end=2.0, substeps=2, progress=False)
    save_joint_log(d / "sphere.npz", sim.joint_log)
    h0 = dlr_hand_ii()
    hc = ChainHand([dataclasses.replace(f, surface=Capsule(0.01, 0.004)) for f in h0.fingers], name="dlr_capsule")
    obj = SphereObject(0.035)
    g = solve_grasp(hc, obj, sim.initial.s, sim.joint_log.q[0], (np.eye(3), np.array([0.0, 0.0, 0.05])))
    simc = simulate_grasp(hc, obj, g.q, (g.R_world_obj, g.p_world_obj), paper_motion(g.p_world_obj), 2.0, 0.025,
                          contacts0=g.s, substeps=2, progress=False, rng=0)
    save_joint_log(d / "capsule.npz", simc.joint_log)
    return d, sim.joint_log.truth, simc.joint_log.truth


def _observe(capsys, log, out, *hand_args):
    code, stdout, err = run(capsys, "observe", log, *hand_args, "--out", out, "--method", "observer", "--velocity-noise", "1e-3")
    assert code == 0, err
    return dict(np.load(out))


def test_cli_observe_menagerie_and_dex_urdf_hands_match_the_builtin_hand(capsys, grasp_logs, elsewhere):
    """The same joint log through the built-in hand and its MJCF (include, free-floating / offset root,
    tendon couplings) and URDF (relative meshes, mimic) versions, either backend, from another
    directory: the same contacts in the tip frames (the estimate does not depend on the world frame)."""
    d, truth, _ = grasp_logs
    ref = _observe(capsys, d / "sphere.npz", elsewhere / "ref.npz", "--hand", "dlr_hand_ii")
    later = ref["t"] > 0.5
    err = np.linalg.norm(ref["contact_point_tip"] - truth["contact_point_tip"], axis=-1)
    assert err[later].mean() < 8e-3  # on the 10 mm tips (a 2 s log: a sanity bound, the equality below is the test)
    fixed_root = elsewhere / "fixed_root"  # the same MJCF with the palm fixed (no free joint) away from the origin
    fixed_root.mkdir()
    for f in ("scene.xml", "tips.toml"):
        shutil.copy(HANDS / "dlr_mjcf" / f, fixed_root / f)
    (fixed_root / "dlr_hand.xml").write_text((HANDS / "dlr_mjcf/dlr_hand.xml").read_text().replace('<freejoint name="palm_root"/>', ""))
    runs = [
        ("--tips", TIPS["dlr_mjcf"]),  # auto: MuJoCo; --model from the tips file
        ("--model", HANDS / "dlr_mjcf/scene.xml", "--tips", TIPS["dlr_mjcf"], "--backend", "pinocchio"),
        ("--model", fixed_root / "scene.xml", "--tips", fixed_root / "tips.toml"),
        ("--tips", TIPS["dlr_urdf"]),  # auto: Pinocchio
        ("--model", HANDS / "dlr_urdf/dlr_hand.urdf", "--tips", TIPS["dlr_urdf"], "--backend", "mujoco"),
    ]
    for k, hand_args in enumerate(runs):
        res = _observe(capsys, d / "sphere.npz", elsewhere / f"r{k}.npz", *hand_args)
        assert list(res["finger_names"]) == list(ref["finger_names"])
        assert np.abs(res["contact_point_tip"] - ref["contact_point_tip"]).max() < 1e-5, hand_args


def test_cli_observe_capsule_tips_and_finger_aliases(capsys, grasp_logs, elsewhere):
    d, _, truth = grasp_logs
    res = _observe(capsys, d / "capsule.npz", elsewhere / "c.npz", "--tips", TIPS["dlr_mjcf_capsule"])
    later = res["t"] > 0.5
    err = np.linalg.norm(res["contact_point_tip"] - truth["contact_point_tip"], axis=-1)
    assert np.isfinite(res["contact_point_tip"]).all() and err[later].mean() < 8e-3  # a 2 s log: a sanity bound
    sub = _observe(capsys, d / "capsule.npz", elsewhere / "c2.npz", "--tips", TIPS["dlr_mjcf_capsule"], "--fingers", "thumb,index,middle")
    assert list(sub["finger_names"]) == ["thumb_tip", "index_tip", "middle_tip"]


def test_cli_warns_in_one_line_when_the_log_breaks_a_coupling(capsys, tmp_path):
    h = load_hand(tips=TIPS["dlr_urdf"])
    q = _smooth_q(h, 50)[1]
    extra = np.zeros((len(q), len(h.joint_map.all_names)))
    extra[:, h.joint_map.all_names.index("index_flex3")] = 0.1
    log = _full_log(h, q, extra)
    path = tmp_path / "log.npz"
    np.savez(path, t=log.t, q=log.q, joint_names=np.array(log.joint_names))
    code, out, err = run(capsys, "observe", path, "--tips", TIPS["dlr_urdf"], "--out", tmp_path / "r.npz", "--method", "observer")
    warn = [line for line in err.splitlines() if line.startswith("kincontact: warning:")]
    assert len(warn) == 1 and "index_flex3 = 1 index_flex2 + 0 is off by up to 0.1" in warn[0], err
