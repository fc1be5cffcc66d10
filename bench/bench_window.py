"""Benchmark: one moving-horizon fit, ours against scipy.optimize.least_squares on the same residual.

The same window problem (the paper's scenario, 3 fingers, a 1.5 s horizon of 61 samples, contacts and a
shared curvature as unknowns, the trajectory integrated through the window) is solved from the same start
by the estimator's Levenberg–Marquardt (forward-difference Jacobian from one batched rollout of all
perturbed copies) and by ``least_squares`` (method "lm" and "trf", its own 2-point Jacobian, one rollout
per column), both to the same optimum. Then the whole estimator on the 8 s log: time per log sample.
Medians over repeats. Usage: python bench/bench_window.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header

from kincontact.measure import retract
from kincontact.sim.simulate import paper_scenario
from kincontact.window import WindowOptions, _Data, _Fitter, estimate_window


def _median_time(fn, repeats: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def main() -> int:
    print(header("kincontact moving-horizon benchmark (one window fit; then a whole log)"))
    sim = paper_scenario(t_end=8.0, progress=False)
    log, sc, tr = sim.fingertip_log, sim.scene(), sim.truth
    opt = WindowOptions(max_iter=50, step_tol=1e-9)
    data = _Data(log, sc)
    a, W = 100, 61
    idx = np.arange(a, a + W)
    s_ref = retract(tr["s"][a][None], np.deg2rad(np.full((1, 3, 2), 2.0)))[0]
    D = 2 * sc.n + 1
    Lam = np.diag(np.r_[np.full(2 * sc.n, opt.prior_std**-2), opt.curvature_std**-2])
    fitter = _Fitter(data, opt, s_ref, np.array([20.0]), Lam, 1e-6)

    def ours():
        return fitter.fit(np.zeros(D), idx)

    def fun(theta):
        return fitter.residuals(theta[None], idx)[0][0]

    def scipy_lm():
        return least_squares(fun, np.zeros(D), method="lm", diff_step=1e-6, xtol=1e-10, ftol=1e-12)

    def scipy_trf():
        return least_squares(fun, np.zeros(D), method="trf", diff_step=1e-6, xtol=1e-10, ftol=1e-12)

    t_ours, (th, _, _, iters, cost) = _median_time(ours, 5)
    rows = [("kincontact LM (batched rollouts)", t_ours, cost, th, f"{iters} iterations")]
    for name, fn in (("least_squares method='lm'", scipy_lm), ("least_squares method='trf'", scipy_trf)):
        t, r = _median_time(fn, 3)
        rows.append((name, t, 2 * r.cost, r.x, f"{r.nfev} residual evaluations"))
    print(f"\nwindow: {W} samples ({(W - 1) * 0.025:.1f} s), {D} unknowns (3 contacts x 2, 1 curvature), start 2 deg off")
    print(f"{'solver':<36} {'median ms':>10} {'cost':>12} {'|x - ours|':>11}  notes")
    for name, t, c, x, note in rows:
        print(f"{name:<36} {t * 1e3:>10.1f} {c:>12.6g} {np.abs(x - th).max():>11.2e}  {note}")
    print(f"speed-up of ours over least_squares: lm {rows[1][1] / t_ours:.1f}x, trf {rows[2][1] / t_ours:.1f}x")

    t_run, res = _median_time(lambda: estimate_window(log, sc, u0=tr["u"][0]), 3)
    per = t_run / log.m
    dt = float(np.median(np.diff(log.t)))
    print(
        f"\nwhole estimator, default options, {log.m} samples ({log.t[-1]:.1f} s at {1 / dt:.0f} Hz): {t_run:.2f} s, "
        f"{per * 1e3:.1f} ms per sample = {per / dt:.2f} x real time"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
