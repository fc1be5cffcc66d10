"""The scenario matrix's instrument: metrics on synthetic results with known errors, covariances and
detection events, and one tiny real cell through the user's path."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.sim.matrix import (
    CHI2_2_95,
    LIFT_HOLD,
    UNOBSERVABLE,
    Cell,
    detection_metrics,
    finger_events,
    format_table,
    joint_log_for,
    point_metrics,
    summarize,
    targets,
)


def _tangent_frames(rng, m):
    """Random points on a 12 mm tip sphere and two tangent directions at each."""
    p = rng.normal(size=(m, 3))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    a = np.cross(p, rng.normal(size=(m, 3)))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = np.cross(p, a)
    return 0.012 * p, a, b


def test_coverage_of_a_calibrated_gaussian_is_95_percent():
    rng = np.random.default_rng(0)
    m = 40000
    true, a, b = _tangent_frames(rng, m)
    s1, s2 = rng.uniform(2e-4, 2e-3, size=(2, m))
    cov = s1[:, None, None] ** 2 * np.einsum("mi,mj->mij", a, a) + s2[:, None, None] ** 2 * np.einsum("mi,mj->mij", b, b)
    est = true + (s1 * rng.normal(size=m))[:, None] * a + (s2 * rng.normal(size=m))[:, None] * b
    pm = point_metrics(est[:, None], cov[:, None], true[:, None], np.ones((m, 1), bool))
    assert pm["covered"].mean() == pytest.approx(0.95, abs=0.005)
    # the squared Mahalanobis distance of a rank-2 Gaussian is chi-square(2): mean 2
    assert pm["d2"].mean() == pytest.approx(2.0, rel=0.03)
    # a rounding-level variance along the normal (and a 1 um normal error) changes nothing
    nrm = true / np.linalg.norm(true, axis=-1, keepdims=True)
    noisy = point_metrics(
        (est + 1e-6 * nrm)[:, None], (cov + 1e-18 * np.einsum("mi,mj->mij", nrm, nrm))[:, None], true[:, None], np.ones((m, 1), bool)
    )
    assert noisy["covered"].mean() == pytest.approx(pm["covered"].mean(), abs=1e-3)
    # a calibrated estimate is rarely confidently wrong (isotropic: P(|e| > 3 sigma) = exp(-4.5) = 1.1 %, less
    # with the 3 mm floor); the same errors with 1/4 of the claimed std are often
    over = point_metrics(est[:, None], cov[:, None] / 16, true[:, None], np.ones((m, 1), bool))
    assert pm["confident_wrong"].mean() < np.exp(-4.5)
    assert over["covered"].mean() < 0.5
    assert over["confident_wrong"].mean() > 10 * pm["confident_wrong"].mean()
    iso = 2e-3 * (rng.normal(size=(m, 1)) * a + rng.normal(size=(m, 1)) * b)
    cov_iso = 4e-6 * (np.einsum("mi,mj->mij", a, a) + np.einsum("mi,mj->mij", b, b))
    pi = point_metrics((true + iso)[:, None], cov_iso[:, None], true[:, None], np.ones((m, 1), bool))
    assert pi["confident_wrong"].mean() == pytest.approx(np.exp(-4.5), abs=0.0015)  # |e| > 6 mm


def test_confidently_wrong_counted_exactly():
    rng = np.random.default_rng(1)
    true, a, b = _tangent_frames(rng, 5)
    stds = np.array([0.5e-3, 3e-3, 0.1e-3, 0.5e-3, 0.5e-3])
    offs = np.array([5e-3, 5e-3, 2e-3, 5e-3, 5e-3])
    cov = stds[:, None, None] ** 2 * (np.einsum("mi,mj->mij", a, a) + np.einsum("mi,mj->mij", b, b))
    cov[3] = np.nan  # no finite covariance: a point claimed without uncertainty
    est = true + offs[:, None] * a
    mask = np.ones(5, bool)
    mask[4] = False  # not judged
    pm = point_metrics(est[:, None], cov[:, None], true[:, None], mask[:, None])
    # 5 mm off at 0.5 mm std: wrong; 5 mm at 3 mm std: honest (5 < 9); 2 mm: below 3 mm; no covariance: wrong
    assert pm["confident_wrong"][:, 0].tolist() == [True, False, False, True, False]
    assert pm["covered"][:, 0].tolist() == [False, True, False, False, False]
    assert np.allclose(pm["err"][:4, 0], offs[:4]) and np.isnan(pm["err"][4, 0])
    assert np.allclose(pm["sigma"][[0, 1, 2], 0], stds[[0, 1, 2]])
    # a missing estimate is counted as such, not as an error
    est[0] = np.nan
    pm = point_metrics(est[:, None], cov[:, None], true[:, None], mask[:, None])
    assert not pm["has_estimate"][0, 0] and not pm["confident_wrong"][0, 0] and not pm["covered"][0, 0]


def _t(rate=200.0, T=4.0):
    return np.arange(int(T * rate)) / rate


def test_detection_delays_and_false_alarms():
    t = _t()
    truth = ~((t >= 1.0) & (t < 2.0))  # lift-off at 1.0 s, renewed contact at 2.0 s
    truth[(t >= 3.0) & (t < 3.01)] = False  # 10 ms of chatter: not an event
    rep = truth.copy()
    rep[(t >= 3.0) & (t < 3.01)] = True  # the estimator does not see the chatter
    rep[(t >= 1.0) & (t < 1.05)] = True  # lift-off seen 50 ms late
    rep[(t >= 1.01) & (t < 1.015)] = False  # a 5 ms flicker before: does not hold, not the detection
    rep[(t >= 2.0) & (t < 2.12)] = False  # renewed contact seen 120 ms late: inside the 0.2 s allowance, no false alarms
    rep[(t >= 3.5) & (t < 3.52)] = False  # 4 false-alarm samples
    d = detection_metrics(t, truth, rep, settle=0.5)
    assert not d["never"]
    assert d["liftoff"] == [pytest.approx(0.05)]
    assert d["regain"] == [pytest.approx(0.12)]
    assert d["false_alarm"] == 4
    late = rep.copy()
    late[(t >= 2.15) & (t < 2.16)] = False  # the renewed contact's detection must hold 100 ms: counted from 2.16 s
    assert detection_metrics(t, truth, late, settle=0.5)["regain"] == [pytest.approx(0.16)]
    judged = (t >= 0.5) & ~((t >= 1.0) & (t < 2.2))
    assert d["in_samples"] == judged.sum()
    # out of contact 1.0-2.0 s, judged from 1.1 s: all reported out
    assert d["out_samples"] == np.sum((t >= 1.1) & (t < 2.0)) and d["missed_out"] == 0
    # false alarms while the tip slips are counted apart too (the rate over rolling samples is shown beside)
    slip = (t >= 3.51) & (t < 3.6)
    ds = detection_metrics(t, truth, rep, settle=0.5, slipping=slip)
    assert ds["false_alarm"] == 4 and ds["slip_false_alarm"] == 2 and ds["slip_samples"] == slip.sum()
    assert d["slip_false_alarm"] == 0 and d["slip_samples"] == 0


def test_missed_events_and_a_never_touching_finger():
    t = _t()
    truth = t < 1.5
    d = detection_metrics(t, truth, np.ones_like(truth), settle=0.5)
    assert d["liftoff"] == [np.inf]  # never reported out
    assert d["missed_out"] == d["out_samples"] == np.sum(t >= 1.6)
    never = detection_metrics(t, np.zeros_like(truth), t > 1.0, settle=0.5)
    assert never["never"] and never["out_frac"] == pytest.approx(np.mean(t[t >= 0.5] <= 1.0), abs=1e-12)
    assert never["liftoff"] == [] and never["regain"] == []


def _record(cell, seed, err_mm, sigma_mm, t, truth_in, rep_in):
    m, n = err_mm.shape
    true = np.zeros((m, n, 3))
    est = true.copy()
    est[..., 0] = err_mm * 1e-3
    cov = np.zeros((m, n, 3, 3))
    cov[..., 0, 0] = cov[..., 1, 1] = (sigma_mm * 1e-3) ** 2
    mask = truth_in & (t >= 0.5)[:, None]
    pm = point_metrics(est, cov, true, mask)
    det = [detection_metrics(t, truth_in[:, i], rep_in[:, i]) for i in range(n)]
    ref = {"fixed point": np.where(mask, 3e-3, np.nan), "facing grasp centre": np.where(mask, 5e-3, np.nan)}
    return {
        "cell": cell.name,
        "seed": seed,
        "in_contact_source": "in_contact",
        "median_mm": float(np.nanmedian(pm["err"]) * 1e3),
        "detection": det,
        "t": t,
        "err": pm["err"],
        "sigma": pm["sigma"],
        "covered": pm["covered"],
        "confident_wrong": pm["confident_wrong"],
        "has_estimate": pm["has_estimate"],
        "mask": mask,
        "truth_in": truth_in,
        "reported_in": rep_in,
        "ref_err": ref,
        "finger_names": ["a", "b"],
    }


def test_summary_targets_and_table():
    t = _t(T=3.0)
    m = len(t)
    cell = Cell("lift", fingers="liftoff", noise=1e-3)
    assert (
        targets(cell)["median_mm"] == 2.0 and targets(Cell("x"))["median_mm"] == 1.0 and targets(Cell("y", noise=2e-3))["median_mm"] == 3.0
    )
    truth = np.ones((m, 2), bool)
    truth[(t >= 1.0) & (t < 2.0), 1] = False
    rep = truth.copy()
    rep[(t >= 1.0) & (t < 1.3), 1] = True  # lift-off seen 300 ms late
    err = np.full((m, 2), 1.0)
    err[:, 0] = 4.0  # finger a: 4 mm off at 0.5 mm std: confidently wrong throughout
    runs = [_record(cell, s, err, np.full((m, 2), 0.5), t, truth, rep) for s in (5, 6)]
    s = summarize(cell, runs)
    inside = truth & (t >= 0.5)[:, None]
    assert s["runs"] == 2 and s["in_contact_samples"] == 2 * inside.sum()
    assert s["confident_wrong"] == pytest.approx(inside[:, 0].sum() / inside.sum())
    assert s["liftoff_s"][0] == pytest.approx(0.3) and s["liftoff_s"][2] == 2
    assert s["ref_fixed_mm"] == pytest.approx(3.0)
    text = "\n".join(s["misses"])
    assert "confidently wrong" in text and "lift-off delay max 300 ms > 100 ms" in text
    assert "median" in text  # 4 mm (the median over both fingers' samples) > 2 mm and not below the 3 mm reference
    table = format_table([cell], {cell.name: s}, "test")
    assert "lift" in table and "✗" in table and "misses:" in table


def test_joint_log_variants():
    from kincontact.logs import JointLog

    t = np.arange(400) / 200.0
    q = np.column_stack([np.sin(t), np.cos(2 * t)])
    log = JointLog(t, ("a", "b"), q, np.column_stack([np.cos(t), -2 * np.sin(2 * t)]), {"x": t})
    clean = joint_log_for(Cell("c"), log, 0)
    assert np.array_equal(clean.q, q) and np.allclose(clean.qd, np.gradient(q, t, axis=0)) and clean.truth == {}
    noisy = joint_log_for(Cell("n", noise=1e-3), log, 0)
    assert np.std(noisy.q - q) == pytest.approx(1e-3, rel=0.1)
    assert np.allclose(noisy.qd, np.gradient(noisy.q, t, axis=0))
    assert not np.allclose(joint_log_for(Cell("n", noise=1e-3), log, 1).q, noisy.q)  # per-seed noise
    assert joint_log_for(Cell("n", noise=1e-3, qd="none"), log, 0).qd is None
    assert np.array_equal(joint_log_for(Cell("s", qd="sensor"), log, 0).qd, log.qd)


def test_finger_events():
    speeds = [finger_events(Cell("l", fingers="liftoff"), s)[1]["speed"] for s in range(10)]
    assert min(speeds) >= 3e-3 and max(speeds) <= 30e-3 and len(set(speeds)) == 10
    sched, _ev = finger_events(Cell("l", fingers="liftoff", lift_speed=1e-3), 0)
    bp = np.array(sched["finger_gap"][2])
    assert np.allclose(np.diff(bp[:2, 1]) / np.diff(bp[:2, 0]), 1e-3)  # lifts at the cell's speed
    # idle (target fixed) exactly while the lifted finger holds its height, then it returns
    ((a, b),) = sched["finger_idle"][2]
    assert (a, b) == pytest.approx((bp[1, 0], bp[2, 0])) and b - a == pytest.approx(LIFT_HOLD) and bp[1, 1] == bp[2, 1] > 0
    assert bp[-1, 1] == 0.0
    # a never-touching finger idles for the whole log; the shadowing one follows (no idle) and is unobservable
    never, _ = finger_events(Cell("n", fingers="never"), 0)
    assert never["finger_idle"] == {2: [(0.0, np.inf)]} and never["finger_gap"][2][0][1] > 0
    shadow, ev = finger_events(Cell("s", fingers="never_shadow"), 0)
    assert "finger_idle" not in shadow and shadow["finger_gap"] == never["finger_gap"] and ev["kind"] == "never_shadow"
    late, _ = finger_events(Cell("late", fingers="late"), 0)
    assert late["finger_idle"][0][0][1] == late["finger_gap"][0][0][0]  # idle until the approach starts
    assert finger_events(Cell("b"), 0) == ({}, {})
    with pytest.raises(InputError):
        finger_events(Cell("x", fingers="sometimes"), 0)
    assert CHI2_2_95 == pytest.approx(-2 * np.log(0.05))


def test_a_shadowing_finger_is_not_judged():
    """The same record (the ring finger never touches and is never reported out): a miss for the idle
    finger, unjudged ("u", no miss, labelled unobservable) for the one shadowing the object."""
    t = _t(T=2.0)
    m = len(t)
    truth = np.ones((m, 2), bool)
    truth[:, 1] = False
    rep = np.ones((m, 2), bool)
    err, sig = np.full((m, 2), 0.3), np.full((m, 2), 0.3)
    idle, shadow = Cell("idle", fingers="never"), Cell("shadow", fingers="never_shadow")
    s_idle = summarize(idle, [_record(idle, 0, err, sig, t, truth, rep)])
    s_shadow = summarize(shadow, [_record(shadow, 0, err, sig, t, truth, rep)])
    assert s_idle["never_out"] == s_shadow["never_out"] == 0.0
    assert any("never-touching" in x for x in s_idle["misses"]) and not any("never-touching" in x for x in s_shadow["misses"])
    assert s_shadow["unobservable"] == UNOBSERVABLE["never_shadow"] and s_idle["unobservable"] is None
    assert "never_out" in targets(idle) and "never_out" not in targets(shadow)
    table = format_table([idle, shadow], {"idle": s_idle, "shadow": s_shadow}, "test")
    row = {ln.split()[0]: ln for ln in table.splitlines() if ln.split() and ln.split()[0] in ("idle", "shadow")}
    assert "0.0✗" in row["idle"] and "0.0u" in row["shadow"] and "parallel surface" in table


def test_a_tiny_real_cell():
    """A short MuJoCo run (40 Hz, 1 s of log, the ring finger held off) through the user's path: the record's
    figures agree with the per-sample arrays, and the never-touching finger is never in contact; it is idle:
    its tip stays put after the settle while the object moves."""
    pytest.importorskip("mujoco")
    from kincontact.sim import matrix

    seen = {}
    simulate = matrix.simulate_cell

    def keep(*a, **k):
        log, truth = simulate(*a, **k)
        seen["truth"] = truth
        return log, truth

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(matrix, "simulate_cell", keep)
        (rec,) = matrix.run_cell_group([Cell("tiny", rate=40.0, fingers="never")], seed=0, duration=1.0)
    assert rec["samples"] == rec["t"].size and rec["err"].shape == (rec["t"].size, 4)
    assert not rec["truth_in"][:, 2].any() and rec["truth_in"][:, [0, 1, 3]].mean() > 0.95
    assert rec["detection"][2]["never"] and not rec["mask"][:, 2].any()
    assert np.isfinite(rec["median_mm"]) and rec["median_mm"] == pytest.approx(np.nanmedian(rec["err"]) * 1e3)
    assert np.isfinite(rec["ref_err"]["fixed point"][rec["mask"]]).all()
    assert not rec["scene_glitch"] and rec["omega_max"] < 3.0
    tr = seen["truth"]
    tip = np.linalg.norm(tr["tip_pos"][:, 2] - tr["tip_pos"][0, 2], axis=-1).max()
    obj = np.linalg.norm(tr["object_pos"] - tr["object_pos"][0], axis=-1).max()
    assert tr["idle"][:, 2].all() and not tr["idle"][:, [0, 1, 3]].any()
    assert tip < 1e-5 and obj > 100 * tip and obj > 1e-3, (tip, obj)


def test_cli_matrix_bad_arguments(tmp_path, capsys):
    """validate --matrix: unknown cells, bad seeds and --noise are one-line errors (exit 2), nothing written."""
    from kincontact.app.cli import main

    for extra in (["--cells", "no such cell"], ["--seeds", "1,x"], ["--seeds", "-1"], ["--noise", "0.001"]):
        out = tmp_path / "m"
        assert main(["validate", "--matrix", "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("kincontact: error:"), err
        assert not out.exists()
    assert main(["validate", "--seeds", "1", "--out", str(tmp_path / "v")]) == 2
    assert "--matrix" in capsys.readouterr().err


def test_cells_of_the_second_hand_and_the_unobservable_case():
    """The matrix has the DLR-like hand's cells and the shadowing cell; a finger event on the DLR hand and an
    unknown hand are clear errors (before any simulation)."""
    from kincontact.sim.matrix import HAND_MODELS, default_cells, simulate_cell

    cells = {c.name: c for c in default_cells()}
    assert cells["DLR hand"].hand == "dlr" and cells["DLR hand + noise 1e-3"].noise == 1e-3
    assert cells["never touches (shadowing, unobservable)"].fingers in UNOBSERVABLE
    assert cells["never touches"].fingers == "never" and "never" not in UNOBSERVABLE
    assert HAND_MODELS == {"allegro": "allegro_right", "dlr": "dlr_hand_ii"}
    with pytest.raises(InputError, match="only with the Allegro"):
        simulate_cell(Cell("x", hand="dlr", fingers="never"), 0, 1.0)
    with pytest.raises(InputError, match="hand"):
        simulate_cell(Cell("x", hand="shadow"), 0, 1.0)
