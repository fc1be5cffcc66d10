"""Signal processing of joint logs: joint velocities from irregularly stamped angles (finite differences, or a
zero-phase low-pass and spline derivative) and the standard deviation of the velocities they give for
white joint-angle noise."""

from __future__ import annotations

import numpy as np

from ._validate import as_array, check_time, positive
from .errors import InputError

__all__ = ["joint_velocities", "running_median", "velocity_noise_std"]


def _uniform_grid(t: np.ndarray) -> np.ndarray:
    dt = float(np.median(np.diff(t)))
    N = int(round((t[-1] - t[0]) / dt)) + 1
    if N > 20 * len(t) + 1000:
        raise InputError(f"t: the time stamps have gaps too long to resample ({N} grid points for {len(t)} samples); split the log")
    return np.linspace(t[0], t[-1], max(N, 2))


def _butter(cutoff_hz: float, fs: float, order: int, span: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import butter

    if cutoff_hz * span < 1.0:  # below that the filter's response is longer than the log (and singular)
        raise InputError(f"cutoff_hz: {cutoff_hz:g} Hz is below 1 / (the log's duration {span:g} s); a low-pass this slow leaves no motion")
    if cutoff_hz >= 0.5 * fs:
        raise InputError(f"cutoff_hz: {cutoff_hz:g} Hz must be below the Nyquist frequency {0.5 * fs:g} Hz of the median sample spacing")
    return butter(order, cutoff_hz, btype="low", fs=fs)  # pyright: ignore[reportReturnType]  # output="ba": (b, a)


def joint_velocities(t, q, cutoff_hz: float | None = None, *, order: int = 2) -> np.ndarray:
    """Velocities ``qd`` (same shape as ``q``) of samples ``q (m,)`` or ``(m, nq)`` at stamps ``t (m,)`` s.

    Without ``cutoff_hz``: three-point finite differences that are exact for quadratics on *irregular*
    stamps (``numpy.gradient`` with the stamps as coordinates; second order inside, one-sided
    second-order differences at the ends), error ``O(h²)``.

    With ``cutoff_hz``: the samples are resampled by a cubic spline onto a uniform grid of the median
    spacing, low-passed with a Butterworth filter of ``order`` run forwards and backwards
    (``scipy.signal.filtfilt``: zero phase, so **no delay**; magnitude response ``|H|²``, −6 dB at the
    cutoff), and differentiated by the cubic spline through the filtered grid, evaluated at the original
    stamps. A causal (real-time) version of the same filter would delay the velocities by its group
    delay, ``√2 / (2π f_c) ≈ 0.225 / f_c`` at low frequencies for ``order = 2``, plus half a sample for a
    backward difference (``docs/formats.md``).
    """
    from scipy.interpolate import CubicSpline
    from scipy.signal import filtfilt

    t = check_time(t)
    m = t.shape[0]
    if m < 2:
        raise InputError(f"t: at least 2 samples are needed to differentiate, got {m}")
    qa = as_array(q, "q")
    if qa.ndim not in (1, 2) or qa.shape[0] != m:
        raise InputError(f"q: expected shape ({m},) or ({m}, nq), got {qa.shape}")
    if cutoff_hz is None:
        return np.gradient(qa, t, axis=0, edge_order=2 if m >= 3 else 1)
    fc = positive(cutoff_hz, "cutoff_hz")
    if int(order) != order or order < 1:
        raise InputError(f"order: expected a positive integer, got {order!r}")
    grid = _uniform_grid(t)
    fs = (len(grid) - 1) / (grid[-1] - grid[0])
    b, a = _butter(fc, fs, int(order), float(t[-1] - t[0]))
    qg = CubicSpline(t, qa, axis=0)(grid)
    padlen = min(3 * max(len(a), len(b)), len(grid) - 1)
    qf = filtfilt(b, a, qg, axis=0, padlen=padlen)
    return CubicSpline(grid, qf, axis=0)(t, 1)


def velocity_noise_std(t, sigma_q: float, cutoff_hz: float | None = None, *, order: int = 2) -> float:
    """Standard deviation (rad/s) of the velocities :func:`joint_velocities` returns for white joint-angle
    noise of standard deviation ``sigma_q`` (rad), at the median sample spacing of ``t``, away from the ends.

    Central differences: ``σ_q / (√2 Δt)``. With the filter: ``σ_q · √(Σ h_k²)`` with ``h`` the impulse
    response of filter + differentiation on the uniform grid.
    """
    t = check_time(t)
    if t.shape[0] < 2:
        raise InputError("t: at least 2 samples are needed")
    s = float(sigma_q)
    if not np.isfinite(s) or s < 0:
        raise InputError(f"sigma_q: expected a number >= 0, got {sigma_q!r}")
    dt = float(np.median(np.diff(t)))
    if cutoff_hz is None:
        return s / (np.sqrt(2.0) * dt)
    from scipy.signal import filtfilt

    fc = positive(cutoff_hz, "cutoff_hz")
    b, a = _butter(fc, 1.0 / dt, int(order), float(t[-1] - t[0]))
    L = int(20.0 / (fc * dt)) + 50
    x = np.zeros(2 * L + 1)
    x[L] = 1.0
    y = np.gradient(filtfilt(b, a, x, padlen=0), dt)
    return s * float(np.sqrt(np.sum(y**2)))


def running_median(x: np.ndarray, k: int, points: int = 50) -> np.ndarray:
    """Median of the finite values of ``x (m,)`` in a centred window of ``k`` samples (NaN where none), for
    series sampled uniformly (the window in samples).

    Evaluated exactly at every ``k // points``-th sample and linearly interpolated between (a 1 s median
    moves little within 1/50 s; at 1 kHz this is 20 times less work)."""
    from numpy.lib.stride_tricks import sliding_window_view

    m = len(x)
    k = max(1, int(k)) | 1
    out = np.full(m, np.nan)
    fin = np.isfinite(x)
    # finite values per window, exactly, from a running count
    c = np.concatenate([[0], np.cumsum(fin)])
    lo = np.clip(np.arange(m) - k // 2, 0, m)
    hi = np.clip(np.arange(m) + k // 2 + 1, 0, m)
    has = c[hi] - c[lo] > 0
    if not has.any():
        return out
    pad = np.pad(x, (k // 2, k // 2), constant_values=np.nan)
    stride = max(1, k // max(int(points), 1))
    at = np.unique(np.r_[np.arange(0, m, stride), m - 1])
    at = at[has[at]]
    med = np.nanmedian(sliding_window_view(pad, k)[at], axis=-1)
    out[has] = np.interp(np.flatnonzero(has), at, med)
    return out
