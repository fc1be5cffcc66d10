"""Time-series figures of a ``RESULT.npz`` (``kincontact plot``): :func:`load_result`, :func:`plot_result`.

:func:`load_result` reads and checks the arrays of a result file (the layout of ``docs/formats.md``,
``RESULT.npz``); it is shared with :mod:`kincontact.app.view`. :func:`plot_result` writes one PNG per
quantity into a directory (names in :data:`PLOT_FILES`): the contact point on each tip (tip frame, mm,
with its 95 % band), the chart parameters (deg), the standard deviation of the contact point (mm), the
state of each finger over time (in contact / consistent, inconsistency, robust weight), the object
curvature at each contact (1/m) and the object twist (``WORLD``: m/s, rad/s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["load_result", "finger_states", "plot_result", "PLOT_FILES", "STATE_NAMES"]

REQUIRED = ("finger_names", "t", "contact_point_tip", "contact_point_world", "normal_world", "point_cov_tip", "consistent")
"""Arrays a result file must hold (the rest of the layout is optional for the plots and the view)."""

PLOT_FILES = {
    "contact_tip.png": "contact point on each tip, tip frame (mm), 95 % band",
    "contact_chart.png": "chart parameters (longitude, colatitude) of each contact (deg)",
    "contact_std.png": "standard deviation of each contact point: largest and smallest axis (mm)",
    "finger_state.png": "per finger over time: state (colour), inconsistency, robust weight",
    "curvature.png": "object curvature used at each contact (1/m)",
    "object_twist.png": "object twist, WORLD convention: v (m/s) and omega (rad/s)",
}
"""The files :func:`plot_result` writes, with what each shows."""

STATE_NAMES = ("not in contact", "consistent", "inconsistent")
"""Codes of :func:`finger_states`: 0, 1, 2."""

STATE_COLORS = ("#9e9e9e", "#2e9d4a", "#e8822a")
"""Colours of the states (grey, green, orange), the same in the plots and the view."""

Z95_1D = 1.959963984540054  # two-sided 95 % quantile of N(0, 1)


def load_result(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a ``RESULT.npz`` (``kincontact observe``), shapes checked.

    ``m`` samples and ``n`` fingers are taken from ``contact_point_world (m, n, 3)``; every array the
    layout names that is present must match them. Raises :class:`~kincontact.errors.InputError` for a
    missing file, a file that is not a result, or inconsistent shapes.
    """
    from ..io.npz import read_npz

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file (expected a RESULT.npz of kincontact observe)")
    a = read_npz(p)  # the checked reader: regular files of bounded size, any failure as one line
    missing = [k for k in REQUIRED if k not in a]
    if missing:
        raise InputError(f"{p}: not a result file, missing {', '.join(missing)} (has {', '.join(sorted(a)) or 'nothing'})")
    cw = a["contact_point_world"]
    if cw.ndim != 3 or cw.shape[-1] != 3 or cw.shape[0] < 1:
        raise InputError(f"{p}: contact_point_world: expected shape (m, n, 3), got {cw.shape}")
    m, n = cw.shape[:2]
    shapes = {
        "finger_names": (n,), "t": (m,), "s": (m, n, 3), "u": (m, n, 2), "contact_point_tip": (m, n, 3),
        "normal_world": (m, n, 3), "point_cov_tip": (m, n, 3, 3), "object_lin_vel": (m, 3), "object_ang_vel": (m, 3),
        "consistent": (m, n), "in_contact": (m, n), "inconsistency": (m, n), "curvature": (m, n), "robust_weight": (m, n),
    }
    for k, shape in shapes.items():
        if k in a and a[k].shape != shape:
            raise InputError(f"{p}: {k}: expected shape {shape} (m={m} samples, n={n} fingers), got {a[k].shape}")
    for k in ("t", "contact_point_tip", "contact_point_world", "normal_world"):
        if not np.all(np.isfinite(a[k])):
            raise InputError(f"{p}: {k}: not all finite")
    if m > 1 and not np.all(np.diff(a["t"]) > 0):
        raise InputError(f"{p}: t: times must increase")
    a["finger_names"] = np.array([str(x) for x in a["finger_names"]])
    return a


def finger_states(result: dict) -> np.ndarray:
    """State code ``(m, n)`` of each finger per sample: 0 not in contact, 1 consistent, 2 inconsistent.

    Uses ``in_contact`` where the result has it (then "inconsistent" = in contact but left out of the
    estimate), else every finger counts as in contact and the code follows ``consistent``.
    """
    cons = np.asarray(result["consistent"], dtype=bool)
    inc = np.asarray(result["in_contact"], dtype=bool) if "in_contact" in result else np.ones_like(cons)
    return np.where(inc, np.where(cons, 1, 2), 0).astype(np.int8)


def _shade_states(ax, t: np.ndarray, state: np.ndarray) -> None:
    """Grey/orange background where a finger is not in contact / inconsistent."""
    for code in (0, 2):
        mask = state == code
        if mask.any():
            ax.fill_between(t, 0, 1, where=mask, transform=ax.get_xaxis_transform(), color=STATE_COLORS[code], alpha=0.18, lw=0, step="mid")


def plot_result(result: dict, out_dir: str | Path, overwrite: bool = False, dpi: int = 110) -> list[Path]:
    """Write the PNGs of :data:`PLOT_FILES` for ``result`` (from :func:`load_result`) into ``out_dir``.

    Refuses to replace existing files unless ``overwrite``. Returns the paths written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)  # files only: never open a window
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    paths = [out / name for name in PLOT_FILES]
    if not overwrite:
        clash = [str(p) for p in paths if p.exists()]
        if clash:
            raise InputError(f"{clash[0]} exists; pass --overwrite")
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(result["t"], dtype=float)
    names = list(result["finger_names"])
    n = len(names)
    state = finger_states(result)
    cpt = result["contact_point_tip"] * 1e3
    cov = result["point_cov_tip"] * 1e6
    var = np.clip(np.diagonal(cov, axis1=-2, axis2=-1), 0, None)
    written = []

    def save(fig, name):
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        written.append(path)

    def rows(title, ylabel):
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.9 * n + 0.8), sharex=True, squeeze=False)
        fig.suptitle(title)
        for i, ax in enumerate(axes[:, 0]):
            ax.set_ylabel(f"{names[i]}\n{ylabel}", fontsize=8)
            ax.grid(alpha=0.3)
            _shade_states(ax, t, state[:, i])
        axes[-1, 0].set_xlabel("t (s)")
        return fig, axes[:, 0]

    fig, axes = rows("contact point on each tip (tip frame), 95 % band; shaded: inconsistent / not in contact", "mm")
    for i, ax in enumerate(axes):
        for k, (lab, col) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
            sd = np.sqrt(var[:, i, k])
            ax.plot(t, cpt[:, i, k], color=col, lw=1, label=lab)
            ax.fill_between(t, cpt[:, i, k] - Z95_1D * sd, cpt[:, i, k] + Z95_1D * sd, color=col, alpha=0.25, lw=0)
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    save(fig, "contact_tip.png")

    fig, axes = rows("chart parameters of each contact", "deg")
    if "u" in result:
        u = np.degrees(result["u"])
        for i, ax in enumerate(axes):
            ax.plot(t, u[:, i, 0], lw=1, label="longitude")
            ax.plot(t, u[:, i, 1], lw=1, label="colatitude")
        axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    else:
        axes[0].text(0.5, 0.5, "the result has no u", transform=axes[0].transAxes, ha="center")
    save(fig, "contact_chart.png")

    fig, axes = rows("standard deviation of the contact point (axes of its covariance)", "mm")
    ev = np.sqrt(np.clip(np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, -1, -2))), 0, None))
    for i, ax in enumerate(axes):
        ax.semilogy(t, np.maximum(ev[:, i, 2], 1e-6), lw=1, label="largest")
        ax.semilogy(t, np.maximum(ev[:, i, 1], 1e-6), lw=1, label="second")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    save(fig, "contact_std.png")

    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    dt = np.median(np.diff(t)) if len(t) > 1 else 1.0
    axes[0].imshow(state.T, aspect="auto", interpolation="nearest", cmap=ListedColormap(STATE_COLORS), vmin=-0.5, vmax=2.5,
                   extent=(t[0] - dt / 2, t[-1] + dt / 2, n - 0.5, -0.5))
    axes[0].set_yticks(range(n), names, fontsize=8)
    axes[0].set_title("finger state" + ("" if "in_contact" in result else " (no in_contact in the result: from consistent)"))
    axes[0].legend(
        handles=[Patch(color=c, label=s) for c, s in zip(STATE_COLORS, STATE_NAMES, strict=True)], fontsize=7, ncol=3, loc="upper right"
    )
    if "inconsistency" in result:
        for i in range(n):
            axes[1].semilogy(t, np.maximum(result["inconsistency"][:, i], 1e-6), lw=1, label=names[i])
        axes[1].legend(fontsize=7, ncol=n)
    axes[1].set_ylabel("inconsistency\n(σ² units)", fontsize=8)
    if "robust_weight" in result:
        for i in range(n):
            axes[2].plot(t, result["robust_weight"][:, i], lw=1, label=names[i])
        axes[2].set_ylim(-0.05, 1.05)
    else:
        axes[2].text(0.5, 0.5, "no robust_weight (observer result)", transform=axes[2].transAxes, ha="center")
    axes[2].set_ylabel("robust weight", fontsize=8)
    axes[2].set_xlabel("t (s)")
    for ax in axes[1:]:
        ax.grid(alpha=0.3)
    save(fig, "finger_state.png")

    fig, ax = plt.subplots(figsize=(8, 3))
    if "curvature" in result:
        for i in range(n):
            ax.plot(t, result["curvature"][:, i], lw=1, label=names[i])
        ax.legend(fontsize=7, ncol=n)
    else:
        ax.text(0.5, 0.5, "the result has no curvature", transform=ax.transAxes, ha="center")
    ax.set_ylabel("object curvature (1/m)")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)
    save(fig, "curvature.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True)
    for ax, key, lab in ((axes[0], "object_lin_vel", "v (m/s)\nat world origin"), (axes[1], "object_ang_vel", "ω (rad/s)")):
        if key in result:
            for k, c in enumerate("xyz"):
                ax.plot(t, result[key][:, k], lw=1, label=c)
            ax.legend(fontsize=7, ncol=3, loc="upper right")
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title("object twist (WORLD convention)")
    axes[1].set_xlabel("t (s)")
    save(fig, "object_twist.png")
    return written
