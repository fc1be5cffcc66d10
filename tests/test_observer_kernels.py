"""Pieces of the compiled observer cycle (kincontact.observer_kernels) against numpy: the largest eigenvalue that
scales the whitening's floor (Householder reduction and bisection), on spectra that are hard for it."""

import numpy as np

from kincontact.observer_kernels import top_eig_kernel


def test_top_eigenvalue_equals_eigvalsh_on_hard_spectra():
    rng = np.random.default_rng(0)
    spectra = [
        lambda: rng.uniform(0, 1, 6),
        lambda: np.array([1.0, 1.0 - 1e-9, 0.3, 1e-8, 0.0, 0.0]),  # nearly double top, rank-deficient
        lambda: np.ones(6),  # one sixfold eigenvalue
        lambda: 10.0 ** rng.uniform(-18, 0, 6),  # joint-noise covariances: decades of spread
        lambda: np.array([1.0, 1.0 - 1e-4, 1.0 - 2e-4, 0.5, 0.0, -1e-3]),  # a cluster at the top, slightly indefinite
        lambda: -rng.uniform(0, 1, 6),  # negative definite
    ]
    worst = 0.0
    for trial in range(600):
        lam = spectra[trial % len(spectra)]()
        Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        A = (Q * lam) @ Q.T if trial % 7 else np.diag(lam)  # some already diagonal (nothing to reduce)
        A = 0.5 * (A + A.T)
        A /= np.abs(A).max()
        ref = np.linalg.eigvalsh(A).max()
        worst = max(worst, abs(top_eig_kernel(A.copy()) - ref) / np.abs(A).max())
    assert worst < 1e-14, worst


def test_presence_ring_buffer_wraps_around_as_the_reference(monkeypatch):
    """The compiled cycle's presence test pools over a ring buffer (64 samples, here ~11 in the span): after it
    wraps around, the verdicts are still the numpy reference's (kincontact.presence)."""
    from kincontact.observer import Observer
    from kincontact.scene import Scene
    from kincontact.surfaces import Ellipsoid, Sphere
    from kincontact.synthetic import synthetic_log

    sc = Scene.uniform([Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Sphere(0.012)], "rolling_twist")
    log, tr = synthetic_log(sc, m=150, rng=5, noise=0.01)
    runs = {}
    for backend in ("numba", "numpy"):
        monkeypatch.setenv("KINCONTACT_KERNELS", backend)
        ob = Observer(sc, tr["u"])
        assert ob.is_compiled == (backend == "numba")
        out = []
        for j in range(log.m):
            V = log.twists[j].copy()
            if 40 <= j < 110:
                V[0, :3] += 0.02  # finger 0 leaves its contact for 0.7 s: the pooled test turns it out, then in
            e = ob.update(log.t[j], log.tip_rot[j], log.tip_pos[j], V, log.twist_cov[j])
            out.append((e.in_contact.copy(), e.consistent.copy()))
        runs[backend] = out
    # the verdicts agree sample by sample (the estimates themselves drift apart by ~1e-5 while a finger is left
    # out -- its unobserved contact amplifies round-off -- as between the reference and itself with the compiled
    # evaluations; tests/test_observer.py compares the numbers over short lifts)
    flips = 0
    for (ia, ca), (ib, cb) in zip(runs["numba"], runs["numpy"]):
        assert np.array_equal(ia, ib) and np.array_equal(ca, cb)
        flips += int(not ia[0])
    assert 0 < flips < log.m  # finger 0 was judged out of contact for a while, not throughout
    # (log.m - 1) * dt = 1.49 s: the 64-sample buffer holding ~11 samples has wrapped around
    assert log.t[-1] - log.t[0] > 64 * (log.t[1] - log.t[0])


def test_presence_ring_buffer_grows_as_the_reference(monkeypatch):
    """More samples in the presence span than the ring buffer holds (64): the compiled cycle says so when the
    buffer is full and the observer grows it before the next cycle, keeping its contents; the verdicts and the
    estimates stay the numpy reference's."""
    from kincontact.observer import Observer, ObserverOptions
    from kincontact.scene import Scene
    from kincontact.surfaces import Ellipsoid, Sphere
    from kincontact.synthetic import synthetic_log

    sc = Scene.uniform([Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Sphere(0.012)], "rolling_twist")
    log, tr = synthetic_log(sc, m=160, rng=6, noise=0.01)
    opt = ObserverOptions(presence_span=200 * float(log.t[1] - log.t[0]))  # every sample of the log within the span
    runs = {}
    for backend in ("numba", "numpy"):
        monkeypatch.setenv("KINCONTACT_KERNELS", backend)
        ob = Observer(sc, tr["u"], options=opt)
        out = []
        for j in range(log.m):
            V = log.twists[j].copy()
            if 100 <= j < 140:
                V[0, :3] += 0.02  # finger 0 leaves its contact after the buffer has grown
            e = ob.update(log.t[j], log.tip_rot[j], log.tip_pos[j], V, log.twist_cov[j])
            out.append((e.in_contact.copy(), e.consistent.copy(), e.s.copy()))
        runs[backend] = out
        if backend == "numba":
            assert ob._kernel is not None and ob._kernel["ring_t"].shape[0] >= log.m  # noqa: SLF001  # grown twice
    flips = 0
    for j, ((ia, ca, sa), (ib, cb, sb)) in enumerate(zip(runs["numba"], runs["numpy"])):
        assert np.array_equal(ia, ib) and np.array_equal(ca, cb), j
        if j < 100:  # while every finger is in (see the test above for why not after)
            np.testing.assert_allclose(sa, sb, atol=1e-9)
        flips += int(not ca[0])
    assert flips > 0
