"""Real log formats end to end: the same joint log as .npz, CSV and ROS 2 bag gives the same estimates,
and `kincontact observe` runs on the shipped Allegro model."""

import numpy as np
import pytest

from kincontact import io
from kincontact.app.cli import main
from kincontact.logs import JointLog
from kincontact.sim.simulate import paper_scenario

pytest.importorskip("rosbags")


@pytest.fixture(scope="module")
def joint_log():
    sim = paper_scenario(t_end=2.0, progress=False)
    jl = sim.joint_log
    rng = np.random.default_rng(0)
    t = jl.t + rng.uniform(-2e-3, 2e-3, jl.m) * (np.arange(jl.m) > 0)  # irregular stamps
    t = np.round(t * 1e9) / 1e9  # on the nanosecond grid of ROS stamps, so every format carries the same times
    return JointLog(t, jl.joint_names, jl.q, jl.qd)


def _observe(capsys, path, out, *extra):
    code = main(["observe", str(path), "--hand", "dlr_hand_ii", "--out", str(out), *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return dict(np.load(out))


@pytest.mark.parametrize("method", ["window", "observer"])
def test_bag_csv_and_npz_give_the_same_estimates(tmp_path, capsys, joint_log, method):
    io.save_joint_log(tmp_path / "log.npz", joint_log)
    io.save_joint_log(tmp_path / "log.csv", joint_log)
    io.write_joint_state_bag(tmp_path / "bag", joint_log)
    u0 = ["--u0", "0,60,0,30,0,30", "--method", method]
    a = _observe(capsys, tmp_path / "log.npz", tmp_path / "a.npz", *u0)
    b = _observe(capsys, tmp_path / "bag", tmp_path / "b.npz", *u0)
    c = _observe(capsys, tmp_path / "log.csv", tmp_path / "c.npz", *u0)
    for key in ("contact_point_tip", "normal_world", "object_ang_vel", "consistent", "u"):
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9, err_msg=key)
        np.testing.assert_allclose(c[key], a[key], rtol=0, atol=1e-9, err_msg=key)
    assert list(a["finger_names"]) == ["thumb_tip", "index_tip", "middle_tip"]


def test_observe_runs_on_the_shipped_allegro_model(tmp_path, capsys):
    from kincontact.hands.models import load_hand

    hand = load_hand("allegro_right")
    m = 40
    t = np.arange(m) * 0.01
    q = 0.3 + 0.1 * np.sin(t[:, None] * (1 + np.arange(hand.nq)))
    log = JointLog(t, hand.joint_names, q, None)
    io.save_joint_log(tmp_path / "allegro.npz", log)
    code = main(["observe", str(tmp_path / "allegro.npz"), "--hand", "allegro_right", "--out", str(tmp_path / "r.npz")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    r = dict(np.load(tmp_path / "r.npz"))
    assert list(r["finger_names"]) == ["link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip"]
    assert r["contact_point_tip"].shape == (m, 4, 3)
    w = r["robust_weight"]  # the default window estimator writes its sample weights
    assert w.shape == (m, 4) and np.all((w > 0) & (w <= 1))
    # fingers that move independently of any common object are not consistent with one grasp
    assert not r["consistent"].all()
