"""Compiled kernels (kincontact.kernels) == the numpy reference (kincontact.measure), and their dispatch.

Every field of :class:`kincontact.measure.Evaluation` is compared to 1e-9 of its own scale on random scenes:
all contact types, all surface kinds (the implicit surface through the kernel's given-geometry path),
masks and weights, batches of estimates, rank-deficient object-twist steps.
"""

import numpy as np
import pytest

from kincontact import kernels, measure
from kincontact.errors import InputError
from kincontact.measure import Problem, evaluate, retract
from kincontact.scene import Scene
from kincontact.surfaces import Capsule, Ellipsoid, ImplicitSurface, Sphere
from kincontact.synthetic import synthetic_log

TOL = 1e-9
FIELDS = ("cost", "residual", "V", "d", "normal", "c_tip", "dc_tip", "rank", "Hf", "gf", "cf", "JtJ", "Jte", "J")
TWIST_FREE = ("cost", "residual", "d", "normal", "c_tip", "dc_tip", "Hf", "gf", "cf")  # independent of the object twist's null part


def implicit_ellipsoid(axes):
    e = Ellipsoid(axes)
    return ImplicitSurface(e.phi, e.grad, e.hess, size=e.size, name="user-ellipsoid")


SURFACES = [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.011, 0.012), Capsule(0.009, 0.0), Ellipsoid([0.012, 0.009, 0.010])]


def both(monkeypatch, pb, s, **kw):
    """The evaluation by the compiled kernel and by the numpy reference."""
    monkeypatch.setenv(kernels.ENV, "numba")
    a = evaluate(pb, s, **kw)
    monkeypatch.setenv(kernels.ENV, "numpy")
    b = evaluate(pb, s, **kw)
    monkeypatch.delenv(kernels.ENV)
    return a, b


def assert_same(a, b, fields=FIELDS):
    for f in fields:
        x, y = getattr(a, f), getattr(b, f)
        if y is None:
            assert x is None, f
            continue
        assert x.shape == y.shape, (f, x.shape, y.shape)
        scale = max(np.abs(y).max(), 1e-300) if y.size else 1.0
        assert np.abs(x - y).max() <= TOL * scale, f"{f}: {np.abs(x - y).max() / scale:.2e} of its scale"
    if "V" in fields:
        assert len(a.w) == len(b.w)
        for wa, wb in zip(a.w, b.w):
            assert wa.shape == wb.shape
            assert np.abs(wa - wb).max() <= TOL * np.abs(wb).max()


def random_case(n, types, seed, G=3, m=7, noise=0.01, spread=0.2):
    rng = np.random.default_rng(seed)
    surfs = [SURFACES[k] for k in rng.choice(len(SURFACES), size=n, replace=n > len(SURFACES))]
    sc = Scene(tuple(f"f{i}" for i in range(n)), surfs, types)
    log, tr = synthetic_log(sc, m=m, rng=seed, noise=noise)
    pb = Problem.from_log(log, sc)
    s = retract(np.repeat(tr["s"][None], G, 0), rng.normal(scale=spread, size=(G, n, 2)))
    return sc, pb, s


@pytest.mark.parametrize("types", ["sliding", "rolling", "rolling_twist", ("rolling", "rolling_twist", "sliding", "rolling")])
@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_equals_reference_random_scenes(monkeypatch, types, seed):
    n = 4 if isinstance(types, tuple) else 3 + seed
    _, pb, s = random_case(n, types, seed)
    flat = types == "sliding" and n == 3  # three sliding fingers determine nothing: the cost is flat in s
    for kw in ({}, {"jacobian": False}, {"full_jacobian": True}, {"full_jacobian": True, "exact_rank": True}):
        a, b = both(monkeypatch, pb, s, **kw)
        if not flat:
            assert_same(a, b)
            continue
        # the derivatives are round-off in both (and differ there); everything else agrees
        assert_same(a, b, [f for f in FIELDS if f not in ("JtJ", "Jte", "J")])
        if "full_jacobian" in kw:
            for ev in (a, b):
                assert np.abs(ev.J).max() < 1e-6 * np.sqrt(pb.energy)


def test_compiled_equals_reference_all_surfaces_and_capsule_regions(monkeypatch):
    """Every built-in surface, with contacts on the capsule's cylinder and on its caps, and far from the truth."""
    caps = Capsule(0.010, 0.015)
    sc = Scene(("a", "b", "c", "d"), [caps, Ellipsoid([0.008, 0.010, 0.014]), Sphere(0.012), caps], "rolling")
    log, tr = synthetic_log(sc, m=9, rng=3, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = retract(np.repeat(tr["s"][None], 12, 0), np.random.default_rng(3).normal(scale=0.8, size=(12, 4, 2)))
    c = caps.point(s[:, [0, 3]])
    on_cyl = np.abs(c[..., 2]) < caps.half_length
    assert on_cyl.any() and (~on_cyl).any()  # both pieces of the capsule are exercised
    a, b = both(monkeypatch, pb, s, full_jacobian=True)
    assert_same(a, b)


def test_implicit_surface_goes_through_the_given_geometry_path(monkeypatch):
    """An implicit surface is evaluated by its own methods and handed to the kernel; the result equals the
    reference, and equals the closed-form ellipsoid it describes (which the kernel evaluates itself)."""
    axes = [0.009, 0.011, 0.013]
    kind, par = kernels.surface_codes([implicit_ellipsoid(axes), Ellipsoid(axes), Sphere(0.01), Capsule(0.01, 0.01)])
    assert list(kind) == [kernels.SURF_GIVEN, kernels.SURF_ELLIPSOID, kernels.SURF_SPHERE, kernels.SURF_CAPSULE]
    assert np.allclose(par[1], axes)

    class MySphere(Sphere):  # a subclass may override the closed forms: it takes the given path too
        pass

    assert kernels.surface_codes([MySphere(0.01)])[0][0] == kernels.SURF_GIVEN
    surfs_imp = [implicit_ellipsoid(axes), Sphere(0.012), implicit_ellipsoid([0.012, 0.009, 0.010])]
    surfs_cf = [Ellipsoid(axes), Sphere(0.012), Ellipsoid([0.012, 0.009, 0.010])]
    types = ("rolling", "sliding", "rolling_twist")
    sc_imp, sc_cf = Scene(("a", "b", "c"), surfs_imp, types), Scene(("a", "b", "c"), surfs_cf, types)
    log, tr = synthetic_log(sc_cf, m=6, rng=7, noise=0.01)
    s = retract(np.repeat(tr["s"][None], 2, 0), np.random.default_rng(7).normal(scale=0.3, size=(2, 3, 2)))
    pb_imp = Problem.from_log(log, sc_imp)
    a, b = both(monkeypatch, pb_imp, s, full_jacobian=True)
    assert_same(a, b)
    c, _ = both(monkeypatch, Problem.from_log(log, sc_cf), s, full_jacobian=True)
    for f in ("cost", "residual", "JtJ", "Jte", "c_tip", "dc_tip"):  # the implicit radial map is a Newton solve
        x, y = getattr(a, f), getattr(c, f)
        assert np.abs(x - y).max() <= 1e-7 * np.abs(y).max(), f


def test_compiled_equals_reference_with_mask_and_weights(monkeypatch):
    _, pb, s = random_case(5, ("rolling", "rolling_twist", "sliding", "rolling", "rolling_twist"), 11, m=10)
    rng = np.random.default_rng(11)
    mask = (rng.random((pb.m, pb.n)) > 0.3).astype(float)
    mask[0] = 0.0  # a sample with no finger at all
    mask[1] = [1, 0, 0, 0, 0]  # and one with a single finger
    weight = rng.uniform(0.05, 1.0, (pb.m, pb.n))
    for p in (pb.weighted(mask=mask), pb.weighted(weight=weight), pb.weighted(mask=mask, weight=weight)):
        a, b = both(monkeypatch, p, s, full_jacobian=True, exact_rank=True)
        assert_same(a, b)
        # the shifted inverse: samples with fewer fingers have a rank-deficient object-twist step (see below)
        a, b = both(monkeypatch, p, s, full_jacobian=True)
        assert_same(a, b, TWIST_FREE)
        full = np.all(p.mask == 1, axis=1) if p.mask is not None else np.ones(p.m, bool)
        np.testing.assert_allclose(a.V[:, full], b.V[:, full], rtol=0, atol=TOL * np.abs(b.V).max())
    a, _ = both(monkeypatch, pb.weighted(mask=mask), s, exact_rank=True)
    assert np.all(a.rank[:, 0] == 0)  # nothing constrains the object twist without fingers


def test_rank_deficient_object_twist(monkeypatch):
    """Two fingers rolling with twist cannot see a rotation about the line through the contacts: the normal
    matrix has rank 5. With the rank-revealing step every field agrees (minimum-norm object twist); with the
    shifted inverse the object twist's null component is round-off and differs, everything it does not
    enter agrees."""
    sc = Scene(("a", "b"), [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014])], "rolling_twist")
    log, tr = synthetic_log(sc, m=8, rng=2, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = retract(np.repeat(tr["s"][None], 3, 0), np.random.default_rng(2).normal(scale=0.1, size=(3, 2, 2)))
    a, b = both(monkeypatch, pb, s, full_jacobian=True, exact_rank=True)
    assert np.all(a.rank == 5) and np.all(b.rank == 5)
    assert_same(a, b)
    a, b = both(monkeypatch, pb, s, full_jacobian=True)
    assert_same(a, b, TWIST_FREE)


def test_batch_equals_single_estimates(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "numba")
    _, pb, s = random_case(4, "rolling", 5, G=10, m=4)
    ev = evaluate(pb, s, full_jacobian=True)
    for g in (0, 4, 9):
        one = evaluate(pb, s[g : g + 1], full_jacobian=True)
        for f in ("cost", "residual", "V", "JtJ", "Jte", "J"):
            np.testing.assert_array_equal(getattr(ev, f)[g], getattr(one, f)[0], err_msg=f)


def test_dispatch(monkeypatch):
    """The environment variable selects the path; a bad value is a clear error."""
    _, pb, s = random_case(3, "rolling", 0, G=1, m=2)
    calls = []
    real = measure.evaluate_kernel

    def spy(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(measure, "evaluate_kernel", spy)
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert kernels.backend() == "numpy"
    evaluate(pb, s)
    assert not calls
    monkeypatch.delenv(kernels.ENV)
    assert kernels.backend() == "numba"  # the default
    evaluate(pb, s)
    assert calls
    monkeypatch.setenv(kernels.ENV, "fortran")
    with pytest.raises(InputError, match="KINCONTACT_KERNELS"):
        evaluate(pb, s)


def random_psd(rng, N, k, rank):
    X = rng.normal(size=(N, k, rank))
    return X @ np.swapaxes(X, -1, -2)


@pytest.mark.parametrize("scale", [1.0, 1e-300, 1e300, 1e-310, 1e150])
def test_pinv_sym_any_finite_scale(monkeypatch, scale):
    """The pseudo-inverse never raises on finite input, whatever its scale, and both paths agree."""
    rng = np.random.default_rng(0)
    H = np.concatenate([random_psd(rng, 4, 6, r) for r in (6, 5, 3)]) * scale
    H = np.concatenate([H, np.zeros((1, 6, 6))])
    out = {}
    for be in ("numba", "numpy"):
        monkeypatch.setenv(kernels.ENV, be)
        out[be] = measure._pinv_sym(H)
    (Pa, ra), (Pb, rb) = out["numba"], out["numpy"]
    np.testing.assert_array_equal(ra, [6] * 4 + [5] * 4 + [3] * 4 + [0])
    np.testing.assert_array_equal(ra, rb)
    fin = np.isfinite(Pb)  # the pseudo-inverse of a subnormal matrix overflows (to inf, in both)
    np.testing.assert_array_equal(np.isfinite(Pa), fin)
    Pa, Pb = np.where(fin, Pa, 0.0), np.where(fin, Pb, 0.0)
    big = np.abs(Pb).max(axis=(-2, -1), keepdims=True)
    assert np.all(np.abs(Pa - Pb) <= 1e-9 * np.where(big > 0, big, 1.0))
    if scale >= 1e-300:  # Moore-Penrose: H H^+ H = H (1e-310 is subnormal: only its rank and agreement are checked)
        HPH = H @ Pa @ H
        assert np.all(np.abs(HPH - H) <= 1e-8 * np.abs(H).max(axis=(-2, -1), keepdims=True))
    # a batch of any leading shape, and other sizes than 6
    Ha = random_psd(rng, 6, 3, 2).reshape(2, 3, 3, 3) * scale
    P2, r2 = measure._pinv_sym(Ha)
    assert P2.shape == Ha.shape and r2.shape == (2, 3) and np.all(r2 == 2)


@pytest.mark.parametrize("be", ["numba", "numpy"])
def test_pinv_sym_rejects_non_finite(monkeypatch, be):
    monkeypatch.setenv(kernels.ENV, be)
    H = np.eye(6)[None].repeat(2, 0)
    for bad in (np.nan, np.inf):
        H[1, 2, 3] = bad
        with pytest.raises(InputError, match="non-finite"):
            measure._pinv_sym(H)
