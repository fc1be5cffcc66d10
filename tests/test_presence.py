"""Contact presence: the joining statistic against a brute-force recomputation, the pooled test's false
alarms and detection, and end to end: a listed finger that never touches, a finger that lifts off and
touches again (detection delays), and the pieces of the window estimator that make its answer honest."""

import numpy as np
import pytest
from scipy.stats import chi2

from kincontact.logs import FingertipLog
from kincontact.measure import Problem, evaluate
from kincontact.presence import Presence, join_statistics
from kincontact.scene import Scene
from kincontact.sim.simulate import paper_scenario
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log
from kincontact.window import WindowOptions, correlation_time, estimate_window, smooth_twists


def test_join_statistic_is_the_cost_increase_when_the_finger_joins():
    sc = Scene.uniform([Sphere(0.012)] * 4, "rolling_twist")
    log, tr = synthetic_log(sc, m=1, noise=0.05, rng=4)
    pb = Problem.from_log(log, sc)
    s = tr["s"] + 0.05 * np.random.default_rng(0).standard_normal((4, 3))
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    ev = evaluate(pb, s[None], jacobian=False)
    members = np.array([True, True, True, False])
    stat, dof = join_statistics(ev.Hf[0, 0], ev.gf[0, 0], ev.cf[0, 0], members, np.full(4, 3), 2.0)

    def cost(keep):
        return evaluate(pb.weighted(mask=keep.astype(float)[None]), s[None], jacobian=False).cost[0]

    for i in range(4):
        base = members.copy()
        base[i] = False
        with_i = base.copy()
        with_i[i] = True
        np.testing.assert_allclose(stat[i], (cost(with_i) - cost(base)) / 2.0, rtol=1e-8, atol=1e-12)
    assert list(dof) == [2, 2, 2, 3]  # two fingers leave the rotation about their line free


def test_pooled_test_rarely_fires_on_noise_and_fires_on_a_persistent_mismatch():
    rng = np.random.default_rng(0)
    n, dt = 2, 0.005
    p = Presence(n, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
    out = []
    for j in range(4000):
        stat = np.array([chi2.rvs(3, random_state=rng), 10.0 * chi2.rvs(3, random_state=rng)])  # finger 1: 10x the noise
        out.append(~p.update(j * dt, stat, np.array([3, 3]), 1.0, np.array([1.0, 1.0]), 1.0))
    out = np.array(out)
    assert out[:, 0].mean() < 1e-3
    assert out[20:, 1].mean() > 0.99
    # a significant mismatch at the level the consistent fingers show (a model error all share) does not
    # count; the same against consistent fingers at the noise level does
    for scale, expect_in in ((10.0, True), (1.0, False)):
        p = Presence(1, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
        for j in range(100):
            inc = p.update(j * dt, np.array([30.0]), np.array([3]), 1.0, np.array([1.0]), scale)
        assert inc[0] == expect_in
    # without a scale of its own a sample takes the previous one's
    p = Presence(1, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
    p.update(0.0, np.array([30.0]), np.array([3]), 1.0, np.array([1.0]), 10.0)
    assert p.update(dt, np.array([30.0]), np.array([3]), 1.0, np.array([1.0]), float("nan"))[0]
    # a big mismatch but a tiny part of the finger's own motion (its own model error) does not count
    p = Presence(1, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
    for j in range(100):
        inc = p.update(j * dt, np.array([30.0]), np.array([3]), 1e-6, np.array([1.0]), 1.0)
    assert inc[0]
    # reinstated, a finger's old evidence is dropped: it stays in until new evidence says otherwise
    p = Presence(2, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
    for j in range(20):
        inc = p.update(j * dt, np.array([3.0, 300.0]), np.array([3, 3]), 1.0, np.array([1.0, 1.0]), 1.0)
    assert not inc[1]
    p.reinstate(1)
    assert p.update(20 * dt, np.array([3.0, 3.0]), np.array([3, 3]), 1.0, np.array([1.0, 1.0]), 1.0).all()


def _reentry_sequence():
    """One finger's pooled-test inputs (time s, statistic, energy): out on a clear mismatch of a moving
    finger, then consistent but still (its energy what 6 noise components give), then consistent and moving."""
    dt = 0.005
    seq = [(j * dt, 1000.0, 100.0) for j in range(40)]
    seq += [(j * dt, 0.0, 6.0) for j in range(40, 100)]
    seq += [(j * dt, 0.0, 100.0) for j in range(100, 140)]
    return seq


def test_a_finger_out_comes_back_only_on_evidence_of_contact():
    """Out of contact, a finger that is consistent but still (any contact explains no motion: an object at rest,
    or a finger that is idle) stays out; consistent and moving more than the noise explains, it is back in; the
    compiled pooled test agrees sample by sample."""
    from kincontact.presence_kernels import pooled_presence_kernel

    p = Presence(1, span=0.1, false_alarm=1e-4, ratio=5.0, min_inconsistency=0.05)
    chi_tab = chi2.ppf(1 - 1e-4, np.maximum(np.arange(6 * 30), 1))
    cap = 30
    ring_t, ring_f = np.zeros((cap, 3)), np.zeros((cap, 1, 3))
    ring_dof, ring_i = np.zeros((cap, 1), dtype=np.int64), np.zeros(2, dtype=np.int64)
    pin = np.ones(1)
    ref, cmp = [], []
    for t, a, e in _reentry_sequence():
        ref.append(bool(p.update(t, np.array([a]), np.array([3]), 1.0, np.array([e]), 1.0)[0]))
        pooled_presence_kernel(t, np.array([a]), np.array([3]), 1.0, np.array([e]), 1.0, 0.1, 0.05, 5.0, chi_tab, pin, ring_t,
                               ring_f, ring_dof, ring_i)
        cmp.append(bool(pin[0]))
    ref = np.array(ref)
    assert not ref[30:40].any()  # out on the mismatch
    assert not ref[40:100].any()  # consistent but still: no evidence of contact
    assert ref[125:].all()  # consistent and moving: back in once the span holds only such samples
    assert list(cmp) == list(ref)


@pytest.fixture(scope="module")
def sphere_run():
    sim = paper_scenario(t_end=6.0, progress=False)
    return sim.fingertip_log, sim.scene(), sim.truth


def _with_idle_finger(log, sc):
    """The log with a fourth listed finger that never touches: a tip held still beside the thumb."""
    p4 = log.tip_pos[:, :1] + np.array([0.0, 0.03, 0.0])
    R4 = log.tip_rot[:, :1]
    z = np.zeros_like(p4)
    big = FingertipLog(
        log.t,
        np.concatenate([log.tip_pos, p4], axis=1),
        np.concatenate([log.tip_rot, R4], axis=1),
        np.concatenate([log.tip_lin_vel, z], axis=1),
        np.concatenate([log.tip_ang_vel, z], axis=1),
        tuple(log.finger_names) + ("idle",),
    )
    return big, Scene(tuple(sc.finger_names) + ("idle",), tuple(sc.surfaces) + (sc.surfaces[0],), "rolling_twist")


def test_a_listed_finger_that_never_touches_is_out_and_does_not_drag_the_others(sphere_run):
    """Started with every finger in contact, the idle finger drags the others until it is out (the first
    0.3 s): a touching finger flagged out then is refitted as touching and taken back in (re-acquisition);
    without that it stays out for good, its contact where the idle finger dragged it."""
    log, sc, tr = sphere_run
    big, sc4 = _with_idle_finger(log, sc)
    u0 = np.concatenate([tr["u"][0], tr["u"][0][:1]])
    res = estimate_window(big, sc4, u0=u0)
    after = log.t - log.t[0] >= 0.5
    assert (~res.in_contact[after, 3]).mean() >= 0.95
    assert res.in_contact[after, :3].mean() > 0.97  # measured 0.977: the start's transient (docs/derivations.md §8)
    assert res.in_contact[log.t - log.t[0] >= 1.0, :3].all()
    locked = estimate_window(big, sc4, u0=u0, options=WindowOptions(reacquire_every=0.0))
    assert locked.in_contact[after, 0].mean() < 0.5
    e = np.linalg.norm(res.contact_point_tip[:, :3] - tr["contact_point_tip"], axis=-1) * 1e3
    assert np.median(e[after]) < 0.3
    # the idle finger's reported uncertainty says it is not located: the prior's, not a contact's
    sd = np.sqrt(np.trace(res.point_cov_tip[after, 3], axis1=-2, axis2=-1)) * 1e3
    assert np.median(sd) > 2.0


@pytest.mark.parametrize("speed", [0.003, 0.03, -0.003])
def test_lift_off_and_renewed_contact_are_detected_in_time(sphere_run, speed):
    """The middle finger moves along its outward tip normal at ``speed`` m/s for 1 s, then touches again
    (positive: into the object, negative: away from it; with three fingers the others leave the normal free,
    so the slip-or-separation test has nothing to go on and either is out of contact)."""
    log, sc, tr = sphere_run
    t = log.t
    lifted = (t >= 3.5) & (t < 4.5)
    lin = log.tip_lin_vel.copy()
    lin[lifted, 2] += speed * tr["normal_world"][lifted, 2]
    bad = FingertipLog(t, log.tip_pos, log.tip_rot, lin, log.tip_ang_vel, log.finger_names)
    res = estimate_window(bad, sc, u0=tr["u"][0])
    out = ~res.in_contact[:, 2]
    flagged = np.flatnonzero(out & lifted)
    assert flagged.size and t[flagged[0]] - 3.5 <= 0.1  # lift-off flagged within 100 ms
    back = np.flatnonzero(~out & (t >= 4.5))
    assert back.size and t[back[0]] - 4.5 <= 0.2  # renewed contact within 200 ms
    settled = res.init["estimated"] & ~lifted & ((t < 3.5) | (t > 4.7))
    assert out[settled].mean() <= 0.01  # false alarms


def test_smoothing_keeps_a_constant_twist_and_divides_the_covariance(sphere_run):
    log, sc, tr = sphere_run
    m = log.m
    lin = np.broadcast_to(np.array([0.01, -0.02, 0.005]), log.tip_lin_vel.shape).copy()
    flat = FingertipLog(log.t, log.tip_pos, log.tip_rot, lin, lin * 0, log.finger_names, np.eye(6) * 1e-4)
    sm = smooth_twists(flat, 4)
    np.testing.assert_allclose(sm.tip_lin_vel, lin, atol=1e-15)
    np.testing.assert_allclose(sm.twist_cov, np.broadcast_to(np.eye(6) * 1e-4 / 5, (m, 3, 6, 6)))
    assert smooth_twists(flat, 1) is flat


def test_correlation_time_of_white_and_persistent_residuals():
    rng = np.random.default_rng(0)
    white = rng.standard_normal((400, 6))
    assert correlation_time(white) < 1.5
    a = 0.8  # AR(1): integrated correlation time (1 + a) / (1 - a) = 9
    e = np.zeros((4000, 6))
    for j in range(1, 4000):
        e[j] = a * e[j - 1] + rng.standard_normal(6)
    assert 7.0 < correlation_time(e) < 11.0


@pytest.mark.parametrize("contact", ["rolling_twist", "rolling", "sliding"])
def test_compiled_presence_equals_the_reference(monkeypatch, contact):
    """kincontact.presence_kernels (subset costs by pivoted elimination, pooled sums on a ring buffer) against
    the reference (Presence, classify_fingers, subset_cost: eigen-decomposition pseudo-inverses) over a
    sequence in which one finger's contact is wrong for a while (it goes out, then back in) and another is
    wrong on single samples (left out by the per-sample test only)."""
    from kincontact.presence import classify_fingers, subset_cost
    from kincontact.presence_kernels import CompiledPresence, max_pooled_samples, subset_cost_kernel
    from kincontact.surfaces import Capsule, Ellipsoid

    monkeypatch.setenv("KINCONTACT_KERNELS", "numpy")
    sc = Scene.uniform([Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Capsule(0.008, 0.01), Sphere(0.013)], contact)
    m = 80
    log, tr = synthetic_log(sc, m=m, rng=5, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = np.repeat(tr["s"][None], m, axis=0)  # fixed contacts
    s[25:45, 1] += 0.5
    s[[10, 60], 2] += 0.5
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    nf = np.array([ct.n_free for ct in sc.contact_types])
    span = 6.5 * float(np.median(np.diff(log.t)))
    chi_tab = [chi2.ppf(1 - 1e-4, k) for k in range(1, 28)]
    rho = 1e-5  # the mismatches are small against these fingers' motion
    ratio = 5.0
    ref = Presence(4, span, 1e-4, ratio, rho)
    cmp = CompiledPresence(4, span, 1e-4, rho, nf, max_pooled_samples(log.t, span), ratio)
    seen_out = seen_bad = 0
    for j in range(m):
        ev = evaluate(pb.subset(slice(j, j + 1)), s[j][None], jacobian=False)
        Hf, gf, cf = (np.ascontiguousarray(x[0, 0]) for x in (ev.Hf, ev.gf, ev.cf))  # pyright: ignore[reportOptionalSubscript]
        energy = np.sum(pb.z[j] ** 2, axis=-1)
        sigma2 = 1e-4 * (1.0 + 0.5 * np.sin(j))
        b_ref, st_ref = classify_fingers(log.t[j], Hf, gf, cf, ref, nf, sigma2, energy, chi_tab, rho)
        c_ref, r_ref = subset_cost(Hf, gf, cf, ~b_ref)
        bad, stat, cost, rank = cmp.step(log.t[j], Hf, gf, cf, sigma2, energy)
        assert np.array_equal(bad, b_ref) and np.array_equal(cmp.in_contact, ref.in_contact), j
        tol = 1e-9 * cf.sum()
        np.testing.assert_allclose(stat, st_ref, rtol=1e-9, atol=tol / sigma2)
        np.testing.assert_allclose(cost, c_ref, rtol=1e-9, atol=tol)
        assert rank == r_ref
        keep = np.array([True, False, True, True])
        np.testing.assert_allclose(subset_cost_kernel(Hf, gf, cf, keep, 1e-11)[0], subset_cost(Hf, gf, cf, keep)[0], rtol=1e-9, atol=tol)
        if j == 50:  # reinstating drops the same evidence in both
            ref.reinstate(1)
            cmp.reinstate(1)
        seen_out += int(not ref.in_contact.all())
        seen_bad += int((b_ref & ref.in_contact).any())
    assert seen_out >= 5 and seen_bad >= 1  # the sequence exercises both verdicts
