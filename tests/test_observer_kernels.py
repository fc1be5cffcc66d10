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
