"""Slip or separation: the normal-velocity statistic is one component of the consistency residual (against a
brute-force recomputation), the compiled statistic equals the reference, and a finger whose tip slips along
the surface stays in contact (left out of the object-motion estimate) while one whose tip moves off the
surface is out of contact."""

import numpy as np
import pytest
from scipy.stats import chi2

from kincontact.contact import free_basis
from kincontact.logs import FingertipLog
from kincontact.measure import Problem, evaluate
from kincontact.presence import Presence, Separation, classify_fingers, separation_rows, separation_statistics, subset_cost
from kincontact.presence_kernels import separation_kernel
from kincontact.scene import Scene
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log


def _geometry(pb, sc, s, j):
    """Contact point minus tip origin and outward tip normal (world axes) of sample ``j`` at contacts ``s (n, 3)``."""
    c = np.stack([sf.point(s[i]) for i, sf in enumerate(sc.surfaces)])
    nt = np.stack([sf.normal(c[i]) for i, sf in enumerate(sc.surfaces)])
    return np.einsum("fij,fj->fi", pb.R[j], c), np.einsum("fij,fj->fi", pb.R[j], nt)


def _pieces(pb, s, j):
    ev = evaluate(pb.subset(slice(j, j + 1)), s[None], jacobian=False)
    return tuple(np.ascontiguousarray(x[0, 0]) for x in (ev.Hf, ev.gf, ev.cf))  # pyright: ignore[reportOptionalSubscript]


@pytest.mark.parametrize("contact", ["rolling_twist", "rolling"])
def test_separation_statistic_is_the_normal_part_of_the_joining_cost(contact):
    """The normal row is orthogonal to the contact type's free directions (a part of the residual), its
    statistic is the cost increase of a brute-force least-squares fit with that row alone added, at most the
    full joining statistic, and the compiled statistic equals the reference."""
    sc = Scene.uniform([Sphere(0.012)] * 4, contact)
    log, tr = synthetic_log(sc, m=3, noise=0.05, rng=4)
    pb = Problem.from_log(log, sc)
    s = tr["s"] + 0.08 * np.random.default_rng(1).standard_normal((4, 3))
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    good = np.array([True, True, True, False])
    for j in range(3):
        Hf, gf, cf = _pieces(pb, s, j)
        d, nw = _geometry(pb, sc, s, j)
        a, b = separation_rows(pb.W[j], pb.A[j], pb.z[j], d, nw)
        away, dof = separation_statistics(Hf, gf, cf, good, a, b, 2.0)
        aw_c, dof_c = np.zeros(4), np.zeros(4, dtype=np.int64)
        separation_kernel(Hf, gf, cf, good, a, b, 2.0, 1e-11, aw_c, dof_c)
        np.testing.assert_allclose(aw_c, away, rtol=1e-9, atol=1e-9 * np.sqrt(cf.sum()))
        assert list(dof_c) == list(dof) and dof[3] == 1  # (two rolling-twist fingers leave a rotation free: it may take the row)
        for i in range(4):
            base = good.copy()
            base[i] = False
            c0, _ = subset_cost(Hf, gf, cf, base)
            # brute force: the object twist that fits the others' constraints and finger i's normal row
            H = Hf[base].sum(0) + np.outer(a[i], a[i])
            g = gf[base].sum(0) + a[i] * b[i]
            V = np.linalg.lstsq(H, g, rcond=None)[0]
            c1 = cf[base].sum() + b[i] ** 2 - 2 * g @ V + V @ H @ V
            np.testing.assert_allclose(away[i] ** 2, (c1 - c0) / 2.0, rtol=1e-7, atol=1e-10)
            full, _ = subset_cost(Hf, gf, cf, base | (np.arange(4) == i))
            assert away[i] ** 2 <= (full - c0) / 2.0 + 1e-9
            # its sign: the normal residual at the others' object twist, negative for a tip leaving the object
            V0 = np.linalg.lstsq(Hf[base].sum(0), gf[base].sum(0), rcond=None)[0]
            if dof[i]:
                assert np.sign(away[i]) == -np.sign(b[i] - a[i] @ V0)
        # the normal direction is a constrained one: no free relative twist has a normal contact velocity
        for i in range(4):
            Psi = free_basis(sc.contact_types[i], d[i], nw[i])
            u = np.linalg.solve(pb.W[j, i].T, np.concatenate([nw[i], np.cross(d[i], nw[i])]))
            np.testing.assert_allclose(u @ (pb.W[j, i] @ Psi), 0.0, atol=1e-12 * float(np.linalg.norm(u)))


def _perturbed(log, tr, sc, finger, start, direction, speed):
    """The log with finger ``finger``'s tip moving ``speed`` (m/s) more from sample ``start`` on, along its
    contact normal (``direction`` 'normal': away from the object; 'into': into it, as a soft contact's growing
    penetration) or a tangent ('tangent': a slip)."""
    c = sc.surfaces[finger].point(tr["s"][finger])
    nt = sc.surfaces[finger].normal(c)
    nw = np.einsum("mij,j->mi", log.tip_rot[:, finger], nt)  # outward tip normal: the tip leaves along it
    if direction == "tangent":
        ref = np.cross(nw, np.array([0.3, -0.5, 0.8]))
        dvec = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
    else:
        dvec = -nw  # away from the object: against the tip's outward normal
    if direction == "into":
        dvec = nw
    v = log.tip_lin_vel.copy()
    v[start:, finger] += speed * dvec[start:]
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, v, log.tip_ang_vel, log.finger_names, log.twist_cov)


@pytest.mark.parametrize("direction", ["tangent", "into", "normal"])
def test_a_slipping_finger_stays_in_contact_and_a_separating_one_is_out(direction):
    """Four fingers on a rolling object at their true contacts; from sample 20 on finger 3's tip moves
    20 mm/s more, along the surface (a slip), into the object (pressed into a soft contact: no gap) or away
    from it (a lift-off). Each time the presence test finds it inconsistent and leaves it out of the
    object-motion estimate; the slip is reported in contact throughout, the pressing for the pooling span (a
    soft contact gives a little, not for good), the lift-off out of contact at once. Compiled and reference
    statistics give the same verdicts."""
    sc = Scene.uniform([Sphere(0.012)] * 4, "rolling")
    m = 60
    log, tr = synthetic_log(sc, m=m, noise=0.01, rng=3, rel_scale=0.1)
    log = _perturbed(log, tr, sc, 3, 20, direction, 0.02)
    pb = Problem.from_log(log, sc)
    s = tr["s"]
    nf = np.array([ct.n_free for ct in sc.contact_types])
    span = 0.1
    chi_tab = [chi2.ppf(1 - 1e-4, k) for k in range(1, 28)]
    pres = Presence(4, span, 1e-4, 5.0, 1e-3)
    sep = Separation(4, span, 1e-4, 5.0)
    sep_c = Separation(4, span, 1e-4, 5.0)
    reported, excluded, pres_in = [], [], []
    for j in range(m):
        Hf, gf, cf = _pieces(pb, s, j)
        energy = np.sum(pb.z[j] ** 2, axis=-1)
        bad, _ = classify_fingers(log.t[j], Hf, gf, cf, pres, nf, 1.0, energy, chi_tab, 1e-3)
        d, nw = _geometry(pb, sc, s, j)
        a, b = separation_rows(pb.W[j], pb.A[j], pb.z[j], d, nw)
        st, dof = separation_statistics(Hf, gf, cf, ~bad, a, b, 1.0)
        st_c, dof_c = np.zeros(4), np.zeros(4, dtype=np.int64)
        separation_kernel(Hf, gf, cf, ~bad, a, b, 1.0, 1e-11, st_c, dof_c)
        np.testing.assert_allclose(st_c, st, rtol=1e-9, atol=1e-9 * np.sqrt(cf.sum()))
        inc = sep.update(log.t[j], st, dof, pres.last_scale, pres.in_contact)
        assert np.array_equal(sep_c.update(log.t[j], st_c, dof_c, pres.last_scale, pres.in_contact), inc)
        reported.append(inc.copy())
        excluded.append(bad.copy())
        pres_in.append(bool(pres.in_contact[3]))
    reported, excluded, pres_in = np.array(reported), np.array(excluded), np.array(pres_in)
    assert not excluded[:20].any() and reported[:20].all()  # all consistent before
    assert excluded[30:, 3].all() and not excluded[30:, :3].any()  # then finger 3 is out of the estimate
    t_out = log.t[np.flatnonzero(~pres_in)[0]]  # the presence test's verdict: out, from here on
    assert (log.t[~pres_in] >= t_out).all() and t_out - log.t[20] < 0.05
    if direction == "tangent":
        assert reported[:, 3].all()  # slipping: in contact throughout
    elif direction == "into":
        # pressing in: in contact for the span, then out (an object that moves through where the tip would be)
        assert reported[log.t < t_out + span - 1e-9, 3].all() and not reported[log.t >= t_out + span + 0.02, 3].any()
    else:
        assert not reported[log.t >= t_out + 0.03, 3].any()  # separating: out of contact at once
    assert reported[:, :3].all()
