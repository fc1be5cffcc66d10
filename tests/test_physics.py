"""MuJoCo validation scene: real rolling, low penetration, right truth mapping (short simulations)."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from kincontact.errors import InputError  # noqa: E402
from kincontact.logs import JointLog  # noqa: E402
from kincontact.sim.metrics import rolling_distance  # noqa: E402
from kincontact.sim.mujoco_scene import TIP_RADIUS  # noqa: E402
from kincontact.sim.mujoco_sim import simulate_allegro  # noqa: E402
from kincontact.sim.reports import run_validation  # noqa: E402
from kincontact.sim.validation import validate  # noqa: E402


@pytest.fixture(scope="module", params=["sphere", "box"])
def sim(request):
    return simulate_allegro(request.param, duration=3.0, seed=1, progress=False)


def test_log_shapes(sim):
    log, truth = sim
    assert isinstance(log, JointLog)
    assert log.joint_names == tuple(f"joint_{i}.0" for i in range(16))
    assert log.q.shape == log.qd.shape == (log.m, 16)
    assert np.allclose(np.diff(log.t), 1 / 200, atol=1e-9)
    assert truth["contact_point_tip"].shape == (log.m, 4, 3) and truth["in_contact"].shape == (log.m, 4)


def test_grasp_holds_and_rolls(sim):
    _, truth = sim
    inc = truth["in_contact"]
    assert inc.mean(axis=0).min() > 0.97  # every tip stays on the object
    roll = rolling_distance(truth)
    assert np.all(np.nanmax(roll, axis=0) > 4.0e-3)  # every tip: the contact rolled > 4 mm in a segment
    pen = truth["penetration"][inc]
    assert np.median(pen) < 0.15e-3 and pen.max() < 0.4e-3
    slip = truth["slip_speed"][inc]
    assert np.median(slip) < 0.5e-3 and np.percentile(slip, 90) < 2e-3  # m/s: rolling, little slip


def test_truth_mapping(sim):
    log, truth = sim
    inc = truth["in_contact"]
    pt = truth["contact_point_tip"][inc]
    pen = truth["penetration"][inc]
    # on the tip sphere to within the penetration depth, outward normal = radial direction
    assert np.all(np.abs(np.linalg.norm(pt, axis=-1) - TIP_RADIUS) <= pen + 1e-7)
    assert np.allclose(truth["normal_tip"][inc], pt / np.linalg.norm(pt, axis=-1, keepdims=True), atol=1e-3)
    # world and tip coordinates agree through MuJoCo's tip poses
    R, P = truth["tip_rot"], truth["tip_pos"]
    pw = np.einsum("mfij,mfj->mfi", R, truth["contact_point_tip"]) + P
    assert np.allclose(pw[inc], truth["contact_point_world"][inc], atol=1e-12)
    # the logged joint angles reproduce MuJoCo's tip poses through the kinematic adapter
    from kincontact.hands.models import load_hand

    hand = load_hand("allegro_right", backend="mujoco")
    Rh, Ph = hand.tip_poses(log.q[::20])
    assert np.abs(Ph - P[::20]).max() < 1e-9 and np.abs(Rh - R[::20]).max() < 1e-9
    # normal points from the tip towards the object
    to_obj = truth["object_pos"][:, None, :] - truth["contact_point_world"]
    assert np.all(np.einsum("mfi,mfi->mf", to_obj, truth["normal_world"])[inc] > 0)


def test_encoder_noise(tmp_path):
    log, truth = simulate_allegro("sphere", duration=1.5, seed=2, encoder_noise=1e-4, progress=False)
    assert np.std(log.q - truth["q_true"]) == pytest.approx(1e-4, rel=0.2)
    # velocities from the filtered noisy angles stay close to the velocity sensor
    assert np.median(np.abs(log.qd - truth["qd_true"])) < 0.01


@pytest.mark.parametrize("obj, noise", [("sphere", 0.0), ("box", 1e-3)])
def test_short_validation_beats_the_references(obj, noise):
    """A short run (3 s, seed 0): the estimator (joints only, velocity-free start) meets the done-criteria's
    bars (1.5 mm noise-free, 3 mm with 1e-3 rad encoder noise) and beats the velocity-free references."""
    r = validate(obj, noise, duration=3.0, seed=0)
    est = np.nanmedian(r["err_point_mm"])
    assert est < (1.5 if noise == 0 else 3.0), est
    assert est < np.nanmedian(r["refs"]["fixed point"][0]) and est < np.nanmedian(r["refs"]["facing grasp centre"][0])
    if obj == "box":  # facing the true centre is a reference only off a sphere (on a sphere it is the contact)
        assert est < np.nanmedian(r["refs"]["facing object centre"][0])
    assert np.all(r["roll_mm"] > 3.0)


def test_a_slip_burst_does_not_drag_the_estimate():
    """Box, seed 1: the ring finger slips at up to ~8 mm/s for ~0.15 s at 1.3 s. The robust sample weights
    keep the estimate under the bar; without them the burst drags all four contacts (2.2 mm)."""
    from kincontact.window import WindowOptions

    r = validate("box", 0.0, duration=3.0, seed=1)
    assert np.nanmax(r["truth"]["slip_speed"]) > 4e-3  # the burst is there
    est = np.nanmedian(r["err_point_mm"])
    plain = validate("box", 0.0, duration=3.0, seed=1, window_opt=WindowOptions(robust_scale=None))
    assert est < 1.5 and est < 0.75 * np.nanmedian(plain["err_point_mm"]), (est, np.nanmedian(plain["err_point_mm"]))


def test_run_validation_files(tmp_path):
    text = run_validation(tmp_path / "v", noise=0.0, quick=True, objects=("sphere",))
    assert "sphere" in text and (tmp_path / "v" / "errors_sphere_clean.png").is_file() and (tmp_path / "v" / "summary.txt").is_file()
    with pytest.raises(Exception, match="overwrite"):
        run_validation(tmp_path / "v", noise=0.0, quick=True, objects=("sphere",))


def test_hand_drive_rolls_without_slip():
    """drive="hand": the fingers roll the free sphere; every tip stays on, slip stays small, contacts roll."""
    _, truth = simulate_allegro("sphere", duration=3.0, seed=1, progress=False, drive="hand")
    inc = truth["in_contact"]
    assert inc.mean(axis=0).min() > 0.99
    assert np.nanmax(truth["slip_speed"][inc]) < 5e-3
    assert np.all(np.nanmax(rolling_distance(truth), axis=0) > 2.0e-3)
    assert truth["penetration"][inc].max() < 0.4e-3


def test_ellipsoid_closest_point_against_brute_force():
    """surface_gap on an ellipsoid: the closest point is the minimum distance over the surface (dense sampling)."""
    from kincontact.sim.mujoco_scene import surface_gap

    a = np.array([0.048, 0.036, 0.030])
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 721), np.linspace(0, np.pi, 361))
    S = np.stack([a[0] * np.cos(u) * np.sin(v), a[1] * np.sin(u) * np.sin(v), a[2] * np.cos(v)], -1).reshape(-1, 3)
    rng = np.random.default_rng(3)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.sign(np.linalg.det(np.linalg.qr(rng.normal(size=(3, 3)))[0]))
    c = np.array([0.1, 0.0, 0.02])
    for x_local in ([0.03, 0.01, 0.05], [-0.02, 0.05, -0.01], [0.01, -0.005, 0.02]):  # the last one inside
        x = c + R @ np.asarray(x_local)
        nrm, gap = surface_gap(("ellipsoid", a), c, R, x)
        d = np.linalg.norm(S - np.asarray(x_local), axis=-1)
        inside = np.sum((np.asarray(x_local) / a) ** 2) < 1
        assert gap + TIP_RADIUS == pytest.approx(-d.min() if inside else d.min(), abs=2e-5)
        p = S[np.argmin(d)]
        to_p = R @ (p - np.asarray(x_local))
        assert np.dot(nrm, to_p / np.linalg.norm(to_p)) * (-1 if inside else 1) > 0.999


@pytest.mark.parametrize("obj", ["cylinder", "ellipsoid"])
def test_new_objects_hold_and_roll(obj):
    """A cylinder (curved side) and an ellipsoid: the solved grasp holds every tip on, the contacts roll, the
    truth lies on the tip sphere."""
    _, truth = simulate_allegro(obj, duration=2.5, seed=0, progress=False)
    inc = truth["in_contact"]
    assert inc.mean(axis=0).min() > 0.95
    assert np.all(np.nanmax(rolling_distance(truth), axis=0) > 2.0e-3)
    pt = truth["contact_point_tip"][inc]
    assert np.all(np.abs(np.linalg.norm(pt, axis=-1) - TIP_RADIUS) <= truth["penetration"][inc] + 1e-7)


def test_finger_gap_lifts_off_and_returns():
    """finger_gap: the ring finger held 15 mm off never touches; the index finger's lift-off at 30 mm/s loses
    its contact within ~50 ms of the start and regains it after the return; the others stay on."""
    gaps = {2: [(0.0, 0.015)], 0: [(0.8, 0.0), (1.1, 0.009), (1.3, 0.009), (1.6, 0.0)]}
    log, truth = simulate_allegro("sphere", duration=3.0, seed=0, progress=False, finger_gap=gaps)
    t, inc = log.t, truth["in_contact"]
    assert not inc[:, 2].any() and inc[:, [1, 3]].mean() > 0.97
    assert inc[t < 0.8, 0].all() and not inc[(t > 0.85) & (t < 1.55), 0].any() and inc[t > 1.8, 0].all()
    assert truth["gap_target"][np.argmin(np.abs(t - 1.2)), 0] == pytest.approx(0.009)
    assert truth["gap_target"][:, 2] == pytest.approx(0.015)


def test_dlr_hand_scene_holds_and_rolls():
    """The second hand: the built-in DLR-like hand's MJCF export holding a sphere by its solved grasp. Its log
    has the estimator model's joint and tip names (the coupled distal joints are not logged, and follow their
    masters to within a rounding level), every tip stays on and rolls, and the truth lies on its 10 mm tips."""
    from kincontact.hands.models import load_hand
    from kincontact.sim.mujoco_scene import build_scene

    log, truth = simulate_allegro("sphere", duration=1.5, settle=0.5, seed=0, progress=False, hand="dlr", rate=100.0)
    hand = load_hand("dlr_hand_ii")
    assert log.joint_names == hand.joint_names and truth["finger_names"] == hand.finger_names
    inc = truth["in_contact"]
    assert inc.shape == (log.m, 3) and inc.all()
    assert truth["coupling_error_max"] < 1e-3
    pt = truth["contact_point_tip"][inc]
    assert truth["tip_radius"] == 0.01
    assert np.all(np.abs(np.linalg.norm(pt, axis=-1) - 0.01) <= truth["penetration"][inc] + 1e-7)
    span = np.linalg.norm(truth["contact_point_tip"] - truth["contact_point_tip"][:1], axis=-1).max(axis=0)
    assert np.all(span > 0.5e-3), span  # the contacts roll over the tips
    # the model's tip poses at the logged angles are MuJoCo's tip frames (the truth's frame)
    R, P = hand.tip_poses(log.q)
    assert np.allclose(P, truth["tip_pos"], atol=1e-5) and np.allclose(R, truth["tip_rot"], atol=1e-4)
    with pytest.raises(InputError, match="hand"):
        build_scene("sphere", hand="shadow")
