"""The window's rollout (kincontact.rollout): forward sensitivities == central differences, compiled == numpy
reference, the value path == the library's own measure and contact equations.

Random scenes: every contact type, every surface kind (sphere, ellipsoid, capsule with and without a
cylinder, an implicit surface through the reference), masks and robust weights, curvatures from 0 (the
rank-1 pseudo-inverse of a capsule's straight side on a flat object) to a tight sphere.
"""

import numpy as np
import pytest

from kincontact import kernels
from kincontact.contact import rolling_rates
from kincontact.measure import Problem, evaluate, retract
from kincontact.rollout import RolloutData, _dpinv2, _pinv2, rollout, rollout_numpy
from kincontact.scene import Scene
from kincontact.surfaces import Capsule, Ellipsoid, ImplicitSurface, Sphere, tangent_basis
from kincontact.synthetic import synthetic_log

TYPES = ["sliding", "rolling", "rolling_twist", ("rolling", "rolling_twist", "sliding", "rolling")]
BUILTIN = [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.011, 0.012), Capsule(0.009, 0.0)]
FIELDS = ("residual", "s", "V", "Hf", "gf", "cf", "ds", "dresidual")


def implicit_ellipsoid(axes):
    e = Ellipsoid(axes)
    return ImplicitSurface(e.phi, e.grad, e.hess, size=e.size, name="user-ellipsoid")


def case(types, seed, m=8, n=4, surfaces=BUILTIN):
    """A random scene and log in the rollout's layout, with fingers left out and robust weights."""
    rng = np.random.default_rng(seed)
    surfs = [surfaces[k] for k in rng.choice(len(surfaces), size=n)]
    sc = Scene(tuple(f"f{i}" for i in range(n)), surfs, types)
    log, tr = synthetic_log(sc, m=m, rng=seed, noise=0.01)
    data = RolloutData.from_problem(Problem.from_log(log, sc), log.t, log.twists)
    # one finger left out at a time, so that the object twist stays determined (three sliding fingers alone
    # leave it, and the residual's dependence on the contacts, to round-off: no fingers left out there)
    off = np.flatnonzero(rng.random(m) < (0.0 if types == "sliding" else 0.3))
    data.mask[off, rng.integers(0, n, off.size)] = 0.0
    data.weight[:] = rng.uniform(0.3, 1.0, (m, n))
    s_ref = retract(tr["s"], rng.normal(scale=0.2, size=(n, 2)))
    kappa = rng.uniform(5.0, 60.0, n)
    if seed % 2:
        kappa[:2] = 0.0  # a flat object: with a capsule's straight side, the rank-1 pseudo-inverse
    return data, s_ref, kappa, rng


def start(s_ref, kappa, theta):
    """Contacts and curvatures at parameters ``theta = (tangent steps (2n), curvature offsets (n))`` and their
    derivatives (as the window's fitter builds them)."""
    n = s_ref.shape[0]
    D = theta.size
    E = tangent_basis(s_ref)
    x = s_ref + np.einsum("fia,fa->fi", E, theta[: 2 * n].reshape(n, 2))
    xn = np.linalg.norm(x, axis=-1)
    s0 = x / xn[:, None]
    ds0 = np.zeros((n, 3, D))
    for i in range(n):
        ds0[i, :, 2 * i : 2 * i + 2] = (np.eye(3) - np.outer(s0[i], s0[i])) @ E[i] / xn[i]
    dk = np.zeros((n, D))
    dk[np.arange(n), 2 * n + np.arange(n)] = 1.0
    return s0, kappa + theta[2 * n :], ds0, dk


@pytest.mark.parametrize("types", TYPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_sensitivities_equal_central_differences(types, seed):
    surfaces = BUILTIN + [implicit_ellipsoid([0.012, 0.009, 0.010])] if seed else BUILTIN
    data, s_ref, kappa, rng = case(types, seed, surfaces=surfaces)
    n = data.n
    idx = np.arange(data.t.size)
    theta = np.r_[rng.normal(scale=0.01, size=2 * n), np.zeros(n)]
    tr = rollout_numpy(data, idx, *start(s_ref, kappa, theta))
    assert np.abs(tr.ds).max() > 0 and np.abs(tr.dresidual).max() > 0
    for k in range(theta.size):
        if k >= 2 * n and kappa[k - 2 * n] == 0.0:  # at the bound (curvature >= 0): no central difference
            continue
        # steps large enough that round-off (amplified where a sample's object twist is poorly determined)
        # stays below the truncation error
        h = 1e-4 if k < 2 * n else 1e-4 * kappa[k - 2 * n]
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] -= h
        a = rollout_numpy(data, idx, *start(s_ref, kappa, tp)[:2])
        b = rollout_numpy(data, idx, *start(s_ref, kappa, tm)[:2])
        for name, fd in (("s", (a.s - b.s) / (2 * h)), ("residual", (a.residual - b.residual) / (2 * h))):
            an = tr.ds[..., k] if name == "s" else tr.dresidual[..., k]
            scale = max(np.abs(fd).max(), 1e-12)
            assert np.abs(an - fd).max() <= 1e-4 * scale, (name, k, np.abs(an - fd).max() / scale)


def test_pseudo_inverse_derivative_both_branches():
    """The closed-form 2x2 pseudo-inverse of the relative curvature and its derivative, full rank and rank 1."""
    rng = np.random.default_rng(3)
    for a, b, d in ((30.0, 4.0, 50.0), (80.0, 1e-9, 1e-6)):  # the second keeps only the larger eigenvalue
        kind, Kp, aux = _pinv2(a, b, d, 1e-6)
        assert kind == (2 if d > 1 else 1)
        dK = rng.normal(size=(3, 1)) * np.array([[1.0], [1e-9], [1e-7]])
        an = _dpinv2(kind, Kp, aux, a, b, d, dK[0], dK[1], dK[2])[..., 0]
        h = 1e-3
        up = _pinv2(a + h * dK[0, 0], b + h * dK[1, 0], d + h * dK[2, 0], 1e-6)[1]
        down = _pinv2(a - h * dK[0, 0], b - h * dK[1, 0], d - h * dK[2, 0], 1e-6)[1]
        fd = (up - down) / (2 * h)
        assert np.abs(an - fd).max() <= 1e-6 * np.abs(fd).max()


@pytest.mark.parametrize("types", TYPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_equals_reference(monkeypatch, types, seed):
    data, s_ref, kappa, rng = case(types, seed, m=20)
    idx = np.arange(2, data.t.size, 2)  # decimated, as the fits use it
    theta = np.r_[rng.normal(scale=0.01, size=2 * data.n), np.zeros(data.n)]
    args = start(s_ref, kappa, theta)
    monkeypatch.setenv(kernels.ENV, "numba")
    for with_d in (True, False):
        a = rollout(data, idx, *(args if with_d else args[:2]))
        b = rollout_numpy(data, idx, *(args if with_d else args[:2]))
        for f in FIELDS:
            x, y = getattr(a, f), getattr(b, f)
            if not with_d and f in ("ds", "dresidual"):
                assert x is None and y is None
                continue
            assert x.shape == y.shape, f
            assert np.abs(x - y).max() <= 1e-9 * max(np.abs(y).max(), 1e-300), (f, np.abs(x - y).max() / np.abs(y).max())


def test_implicit_surfaces_and_the_numpy_setting_run_the_reference(monkeypatch):
    data, s_ref, kappa, _ = case("rolling_twist", 0, m=6, surfaces=[implicit_ellipsoid([0.012, 0.009, 0.010]), Sphere(0.01)])
    idx = np.arange(6)
    ref = rollout_numpy(data, idx, s_ref, kappa)
    for env in ("numba", "numpy"):
        monkeypatch.setenv(kernels.ENV, env)
        np.testing.assert_array_equal(rollout(data, idx, s_ref, kappa).s, ref.s)


def test_one_step_is_the_measure_and_montanas_equations():
    """The value path, independently: sample 0's residual and object twist are measure.evaluate's on the
    weighted, masked problem; the step to sample 1 is an Euler step of contact.rolling_rates."""
    data, s_ref, kappa, _ = case(("rolling", "rolling_twist", "sliding", "rolling"), 1, m=3)
    sc = Scene(tuple(f"f{i}" for i in range(data.n)), data.surfaces, data.contact_types)
    tr = rollout_numpy(data, np.arange(2), s_ref, kappa)
    sw = np.sqrt(data.weight[:1])
    pb = Problem(sc, data.R[:1], data.p[:1] - data.centroid[:1, None], data.centroid[:1], data.z[:1] * sw[..., None],
                 data.W[:1] * sw[..., None, None], data.A[:1] * sw[..., None, None], 1.0, data.mask[:1])
    ev = evaluate(pb, s_ref[None], jacobian=False)
    np.testing.assert_allclose(tr.residual[0], ev.residual[0, 0], atol=1e-12 * np.abs(ev.residual).max())
    np.testing.assert_allclose(tr.V[0], ev.V[0, 0], rtol=1e-9, atol=1e-12)
    # relative twist object - tip at the contact, tip axes; the object's shape operator kappa (I - n n^T)
    R, p, tw, V = data.R[0], data.p[0], data.twists[0], ev.V[0, 0]
    c = np.stack([sf.point(s) for sf, s in zip(data.surfaces, s_ref)])
    nrm = np.stack([sf.normal(ci) for sf, ci in zip(data.surfaces, c)])
    S_f = np.stack([sf.shape_operator(ci) for sf, ci in zip(data.surfaces, c)])
    cw = p + np.einsum("fij,fj->fi", R, c)
    w_o, v_o = V[3:], V[:3] + np.cross(V[3:], cw - data.centroid[0])
    w_rel = np.einsum("fji,fj->fi", R, w_o - tw[:, 3:])
    v_rel = np.einsum("fji,fj->fi", R, v_o - tw[:, :3] - np.cross(tw[:, 3:], cw - p)) * data.sliding[:, None]
    S_o = kappa[:, None, None] * (np.eye(3) - nrm[:, :, None] * nrm[:, None, :])
    cdot, _ = rolling_rates(S_f, S_o, nrm, v_rel, w_rel)
    x = c + cdot * (data.t[1] - data.t[0])
    np.testing.assert_allclose(tr.s[1], x / np.linalg.norm(x, axis=-1, keepdims=True), atol=1e-12)
