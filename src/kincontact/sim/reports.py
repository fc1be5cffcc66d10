"""Reports of the MuJoCo validation (:func:`kincontact.sim.validation.validate`): a text table, plots of the
errors and the ground truth over time, and :func:`run_validation` writing both into a folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from .validation import VELOCITY_FLOOR, observer_options, validate, window_options

__all__ = [
    "format_table",
    "run_validation",
]

def format_table(rows) -> str:
    """A text table of :func:`validate` results (one line per object, noise level and finger)."""
    cols = ("estimator", "observer", "fixed point", "facing object centre", "facing grasp centre")
    head = (
        f"{'object':6s} {'noise':>6s} {'finger':13s} {'cont%':>5s} {'roll/seg':>8s} {'slip':>5s} {'slip90':>6s} {'pen':>5s} "
        f"{'estimator':>13s} {'observer':>13s} {'fixed pt':>13s} {'facing ctr*':>13s} {'facing grasp':>13s} {'f.cons':>6s}"
    )
    unit = (
        f"{'':6s} {'rad':>6s} {'':13s} {'':>5s} {'mm':>8s} {'mm/s':>5s} {'mm/s':>6s} {'mm':>5s} "
        + " ".join(f"{'mm / deg':>13s}" for _ in cols)
        + f" {'':>6s}"
    )
    lines = [head, unit]
    for r in rows:
        vals = {"estimator": (r["err_point_mm"], r["err_normal_deg"]), "observer": r["observer"], **r["refs"]}
        for i, f in enumerate(r["finger_names"]):
            cells = [f"{vals[k][0][i]:5.2f} / {vals[k][1][i]:5.1f}" for k in cols]
            fc = r["false_consistent"][i]
            lines.append(
                f"{r['object']:6s} {r['noise']:6.0e} {f:13s} {100 * r['contact_frac'][i]:5.1f} "
                f"{r['roll_mm'][i]:8.2f} {r['slip_mm_s'][i]:5.2f} "
                f"{r['slip_p90_mm_s'][i]:6.2f} {r['pen_mm'][i]:5.3f} " + " ".join(f"{c:>13s}" for c in cells) + f" {fc:6.2f}"
            )
        med = {k: float(np.nanmedian(vals[k][0])) for k in cols}
        lines.append(
            f"{'':6s} {'':6s} {'all fingers':13s} median point error: estimator "
            f"{med['estimator']:.2f} mm, observer {med['observer']:.2f} mm, "
            f"fixed point {med['fixed point']:.2f} mm, facing object centre* {med['facing object centre']:.2f} mm, facing grasp centre "
            f"{med['facing grasp centre']:.2f} mm; estimated curvature {np.median(r['curvature']):.1f} 1/m; max penetration "
            f"{r['pen_max_mm']:.3f} mm; run time estimator {r['estimator_seconds']:.1f} s, observer {r['observer_seconds']:.1f} s "
            f"for {r['duration']:.1f} s of log"
        )
    lines += [
        "",
        "cont%: in-contact samples; roll/seg: median over segments of the span of the true contact over the tip; slip: median",
        "(slip90: 90th percentile) tangential speed of the object relative to the tip at the contact; pen: median penetration;",
        "errors: medians over in-contact samples, point error in the tip frame and normal error; estimator: the moving-horizon",
        "estimator (kincontact.estimate_window, causal); observer: the streaming observer (kincontact.observe); references",
        "(no velocities): fixed pt = the run's mean true contact point, facing ctr* = the tip point facing the TRUE object",
        "centre (an oracle; for a sphere it is the exact contact up to the penetration), facing grasp = the tip point facing",
        "the centroid of the tip origins (joints only; the estimators' initial guess); f.cons: fraction of NOT-touching samples",
        "the estimator still flagged consistent (0 is right; nan: always touching).",
    ]
    return "\n".join(lines)


def _plots(r, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, t = r["finger_names"], r["t"]
    tag = f"{r['object']}_{'noisy' if r['noise'] > 0 else 'clean'}"
    n = len(names)
    fig, axs = plt.subplots(2, n, figsize=(4 * n, 6), sharex=True, squeeze=False)
    for i, f in enumerate(names):
        for k, (ep, en) in r["errors"].items():
            lw = 1.6 if k == "estimator" else 0.8
            axs[0, i].plot(t, ep[:, i], label=k, lw=lw)
            axs[1, i].plot(t, en[:, i], label=k, lw=lw)
        axs[0, i].set_title(f)
        axs[1, i].set_xlabel("t [s]")
        axs[0, i].set_ylim(0, 10)
        axs[1, i].set_ylim(0, 50)
    axs[0, 0].set_ylabel("contact point error [mm]")
    axs[1, 0].set_ylabel("normal error [deg]")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(f"Allegro + {r['object']}, encoder noise {r['noise']:g} rad: errors over time (in-contact samples)")
    fig.tight_layout()
    fig.savefig(out / f"errors_{tag}.png", dpi=110)
    plt.close(fig)
    tr = r["truth"]
    fig, axs = plt.subplots(3, n, figsize=(4 * n, 7.5), sharex=True, squeeze=False)
    for i, f in enumerate(names):
        axs[0, i].plot(t, tr["contact_point_tip"][:, i] * 1e3, lw=1)
        axs[0, i].plot(t, r["result"].contact_point_tip[:, i] * 1e3, lw=0.8, ls="--")
        axs[0, i].set_title(f"{f}: contact (tip frame); -- estimator")
        axs[1, i].plot(t, tr["slip_speed"][:, i] * 1e3, lw=0.8)
        axs[2, i].plot(t, tr["penetration"][:, i] * 1e3, lw=0.8)
        axs[2, i].set_xlabel("t [s]")
    axs[0, 0].set_ylabel("x, y, z [mm]")
    axs[1, 0].set_ylabel("slip [mm/s]")
    axs[2, 0].set_ylabel("penetration [mm]")
    fig.tight_layout()
    fig.savefig(out / f"truth_{tag}.png", dpi=110)
    plt.close(fig)


def run_validation(
    out_dir,
    noise=(0.0, 1e-3),
    overwrite: bool = False,
    quick: bool = False,
    objects=("sphere", "box"),
    seed: int = 0,
    header: str = "",
    sim_kw=None,
    progress: bool = True,
) -> str:
    """:func:`validate` for each object and noise level; writes ``errors_<object>_<clean|noisy>.png``,
    ``truth_<...>.png`` and ``summary.txt`` into ``out_dir`` (refuses a non-empty one unless ``overwrite``)
    and returns the summary table. ``quick`` simulates 3 s instead of 8 s; ``sim_kw`` goes to
    :func:`simulate_allegro` (e.g. ``dict(drive="hand")``); ``progress``: progress bars (stderr)."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise InputError(f"run_validation: {str(out)!r} exists and is not empty (pass overwrite=True)")
    out.mkdir(parents=True, exist_ok=True)
    noises = (noise,) if np.isscalar(noise) else tuple(noise)
    rows = []
    for obj in objects:
        for nz in noises:
            r = validate(obj, float(nz), duration=  # pyright: ignore[reportArgumentType]  # nz: a number
                         3.0 if quick else 8.0, seed=seed, sim_kw=sim_kw, progress=progress)
            _plots(r, out)
            rows.append(r)
    opt, wopt = observer_options(), window_options()
    lines = [header or "kincontact MuJoCo validation (Allegro hand, joints only -> contacts)", ""]
    lines.append(
        f"both estimators: rolling_twist on all 4 tips, u0 = tips facing the grasp centre; velocity floor {VELOCITY_FLOOR} rad/s"
    )
    lines.append(
        f"estimator: moving horizon {wopt.window:g} s at {wopt.fit_rate:g} Hz, a fit every {wopt.stride} fit samples, "
        f"curvature {'estimated (shared)' if wopt.estimate_curvature and wopt.shared_curvature else 'estimated' if wopt.estimate_curvature else wopt.object_curvature}, robust weights {'c = ' + format(wopt.robust_scale, 'g') if wopt.robust_scale is not None else 'off'}; "  # noqa: E501 - f-string fields cannot be split before Python 3.12
        f"observer: estimate_curvature={opt.estimate_curvature}, object_curvature={opt.object_curvature}"
    )
    lines.append(f"scene: drive={(sim_kw or {}).get('drive', 'follow')}")
    lines.append("")
    lines.append(format_table(rows))
    text = "\n".join(lines)
    (out / "summary.txt").write_text(text + os.linesep)
    return text
