"""Benchmark: the moving-horizon estimator (the default method) on the 4-finger Allegro, compiled against numpy kernels.

Prints, each next to its target (issue 10): one window fit (61 fit samples = 1.5 s, 4 fingers, 9 unknowns,
started 2° off), the whole estimator per log sample on a 200 Hz and a 1 kHz log (MuJoCo simulations of the
validation's base scene, 3 s), and the scaling of the rollout with sensitivities (the fit's cost) in the
number of samples and of fingers; the machine and its load. Medians over repeats, one BLAS thread. The machine
may be shared: timings under load are noisy (the load average is printed), so the process CPU time is printed
beside the wall-clock time (waiting for a core does not count in it); "ok" says "cpu" when only the CPU time
meets the target.

Usage: python bench/bench_window.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header  # noqa: E402

from kincontact import kernels  # noqa: E402
from kincontact.hands.models import load_hand  # noqa: E402
from kincontact.measure import retract  # noqa: E402
from kincontact.pipeline import joint_fingertip_log  # noqa: E402
from kincontact.scene import Scene  # noqa: E402
from kincontact.sim.matrix import Cell, joint_log_for, simulate_cell  # noqa: E402
from kincontact.start import cold_start  # noqa: E402
from kincontact.window import WindowOptions, _Data, _Fitter, estimate_window  # noqa: E402

FIT_TARGET_MS = 5.0
RT_TARGET = {200: 5.0, 1000: 1.0}  # times faster than real time


@contextmanager
def kernels_set(which: str):
    old = os.environ.get(kernels.ENV)
    os.environ[kernels.ENV] = which
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(kernels.ENV, None)
        else:
            os.environ[kernels.ENV] = old


def median_time(fn, repeats: int) -> tuple[float, object]:
    """Median wall-clock time of ``fn()`` over ``repeats`` calls and its last result."""
    t, _, out = median_times(fn, repeats)
    return t, out


def median_times(fn, repeats: int) -> tuple[float, float, object]:
    """Median wall-clock and process CPU times of ``fn()`` over ``repeats`` calls (the CPU time is what a shared,
    loaded machine distorts least: waiting for a core does not count) and its last result."""
    out, ts, cs = None, [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        cs.append(time.process_time() - c0)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), float(np.median(cs)), out


def allegro_log(rate: float, duration: float = 3.0):
    """The validation's base scene at ``rate`` Hz: fingertip log (derived velocities, estimated noise) and scene."""
    hand = load_hand("allegro_right")
    log, _ = simulate_cell(Cell("bench", rate=rate), 0, duration)
    flog, _ = joint_fingertip_log(hand, joint_log_for(Cell("bench", rate=rate), log, 0))
    return flog, Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]


def fitter_for(flog, sc, s_est, a: int, W: int, opt: WindowOptions):
    """A window of ``W`` fit samples from log sample ``a`` (the estimator's grid), its fitter about contacts 2°
    off the estimator's own, and the samples."""
    dt = float(np.median(np.diff(flog.t)))
    dec = max(1, int(round(1.0 / (opt.fit_rate * dt))))
    data = _Data(flog, sc)
    idx = np.arange(a, a + dec * W, dec)
    s_ref = retract(s_est[a][None], np.deg2rad(np.full((1, sc.n, 2), 2.0)))[0]
    D = 2 * sc.n + 1
    Lam = np.diag(np.r_[np.full(2 * sc.n, opt.prior_std**-2), opt.curvature_std**-2])
    return _Fitter(data, opt, s_ref, np.array([20.0]), Lam, 1e-6), idx, D


def main() -> int:
    print(header("kincontact moving-horizon benchmark (window fit, estimator per sample, rollout scaling)"))
    print(f"load average at start: {os.getloadavg()[0]:.1f} (on {os.cpu_count()} cores: timings under load are noisy)")
    opt = WindowOptions()
    logs = {rate: allegro_log(rate) for rate in (200, 1000)}
    flog, sc = logs[200]
    with kernels_set("numba"):
        estimate_window(flog.slice(slice(0, 120)), sc)  # compile / load the cached kernels before timing
    ref = estimate_window(flog, sc)

    # ---- one window fit -----------------------------------------------------------------------------------
    fitter, idx, D = fitter_for(flog, sc, ref.s, 100, 61, opt)
    print(f"\none window fit: {len(idx)} fit samples ({(idx[-1] - idx[0]) / 200:.1f} s), {sc.n} fingers, {D} unknowns, 2 deg off, "
          f"default options (at most {opt.max_iter} iterations, one trial rollout each)")
    print(f"{'kernels':<10} {'median ms':>10} {'cpu ms':>8} {'target':>8}  {'ok':<4} iterations, status")
    for which, reps in (("numba", 21), ("numpy", 3)):
        with kernels_set(which):
            t, c, (_, _, _, lm) = median_times(lambda: fitter.fit(np.zeros(D), idx), reps)
        ok = "yes" if t * 1e3 <= FIT_TARGET_MS else ("cpu" if c * 1e3 <= FIT_TARGET_MS else "no")
        print(f"{which:<10} {t * 1e3:>10.2f} {c * 1e3:>8.2f} {'<= ' + str(FIT_TARGET_MS):>8}  {ok:<4} {lm.iterations}, {lm.status.value}")
    with kernels_set("numba"):
        tr_s, _ = median_time(lambda: fitter.trajectory(np.zeros(D), idx), 21)
        tr_v, _ = median_time(lambda: fitter.data.rollout(idx, fitter.s_ref, np.full(sc.n, 20.0)), 21)
    print(f"one rollout (compiled): {tr_s * 1e3:.2f} ms with sensitivities, {tr_v * 1e3:.2f} ms without")

    # ---- the estimator per log sample ---------------------------------------------------------------------
    # the default path starts with a batch identification of rolling contacts (kincontact.start.cold_start: its
    # fits run the compiled rollout, its seeds the fixed-contact identification); it is also timed alone, and
    # the estimator proper from its result
    print(f"\nwhole estimator (estimate_window, defaults), {sc.n} Allegro fingers, 3 s logs; 'cold start': the default "
          "call (batch identification over the first samples included); 'started': given the cold start's u0; "
          "'start alone': kincontact.start.cold_start")
    print(f"{'rate':>6} {'kernels':<8} {'run':<11} {'s':>7} {'cpu s':>7} {'ms/sample':>10} {'x real time':>12} {'x (cpu)':>8} "
          f"{'target':>8}  ok   fit status")
    for rate, (fl, scene) in logs.items():
        dt = float(np.median(np.diff(fl.t)))
        with kernels_set("numba"):
            t_start, (u0, _, _) = median_time(lambda: cold_start(fl, scene, opt.init_window, opt.prior_std), 3)
        print(f"{rate:>4}Hz {'numba':<8} {'start alone':<11} {t_start:>7.2f}  (fixed cost of the cold start, "
              f"{t_start / (fl.t[-1] - fl.t[0] + dt) * 100:.0f} % of the log's duration)")
        for which in ("numba", "numpy"):
            for run, call in (("cold start", lambda: estimate_window(fl, scene)), ("started", lambda: estimate_window(fl, scene, u0=u0))):
                if which == "numpy" and run == "cold start":
                    continue  # minutes with the numpy rollout; the started run compares the kernels
                with kernels_set(which):
                    t, c, res = median_times(call, 3 if which == "numba" else 1)
                per = t / fl.m
                x, xc = dt / per, dt * fl.m / c
                ok = "yes" if x >= RT_TARGET[rate] else ("cpu" if xc >= RT_TARGET[rate] else "no")
                print(f"{rate:>4}Hz {which:<8} {run:<11} {t:>7.2f} {c:>7.2f} {per * 1e3:>10.3f} {x:>11.1f}x {xc:>7.1f}x "
                      f"{'>= ' + str(RT_TARGET[rate]) + 'x':>8}  {ok:<4} {res.init['fit_status']}")

    # ---- scaling of the rollout with sensitivities --------------------------------------------------------
    print("\nrollout with sensitivities (compiled), the fit's unit of work: time against samples W and fingers n")
    with kernels_set("numba"):
        rows = []
        for W in (31, 61, 121):
            f, ix, Dn = fitter_for(flog, sc, ref.s, 60, W, opt)
            t, _ = median_time(lambda: f.trajectory(np.zeros(Dn), ix), 21)
            rows.append((W, sc.n, Dn, t))
        for n in (2, 3):
            keep = list(range(n))
            f, ix, Dn = fitter_for(flog.select(keep), sc.select(keep), ref.s[:, keep], 100, 61, opt)
            t, _ = median_time(lambda: f.trajectory(np.zeros(Dn), ix), 21)
            rows.append((61, n, Dn, t))
    print(f"{'W':>5} {'n':>3} {'D':>3} {'ms':>8} {'us / (W n)':>11} {'us / (W n D)':>13}")
    for W, n, Dn, t in sorted(rows, key=lambda r: (r[1], r[0])):
        print(f"{W:>5} {n:>3} {Dn:>3} {t * 1e3:>8.3f} {t * 1e6 / (W * n):>11.2f} {t * 1e6 / (W * n * Dn):>13.3f}")
    per = [t * 1e6 / (W * n) for W, n, _, t in rows]
    print(f"time per sample and finger {min(per):.2f}-{max(per):.2f} us over W = 31-121, n = 2-{sc.n} (linear would be one "
          "number; the sensitivities have D = 2n + 1 columns per finger, a term quadratic in n)")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
