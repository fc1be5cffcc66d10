"""``kincontact demo``: the paper's experiment (section 5) reproduced and compared with the paper.

The built-in DLR-Hand-II-like hand holds a sphere with rolling-with-twist contacts at
``u = [0, 60°, 0, 30°, 0, 30°]``; the object moves for 30 s (four 7.5 s sinusoidal segments), sampled every
25 ms; the observer starts with ``u_f2,2 = 33°`` instead of 30°. Outputs (PNG and text) in ``out_dir``:

- ``fig7_landscape.png``: the error landscape for object rotations about the three axes (fig. 7 a–c);
- ``fig8_latitude.png``: true and estimated colatitude ("latitude") of each finger over time (fig. 8);
- ``fig9_errors.png``: colatitude and longitude errors over time (fig. 9);
- the same two figures for the run with joint noise (``*_noise.png``);
- ``summary.txt`` / ``summary.json``: the table printed at the end.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .._linalg import chi2_ppf
from ..errors import InputError

__all__ = ["run_demo", "evaluate_run", "PAPER"]

#: the paper's figures (section 5)
PAPER = {"lat_error_deg": "5-7", "lon_error_deg": "about 20", "cycle_ms": 5.0, "landscape_ms_per_point": 1.0}


def _wrap_deg(x):
    return (x + 180.0) % 360.0 - 180.0


def evaluate_run(res, truth, t, t_from: float) -> dict:
    """Errors of an observer run against the ground truth after ``t_from`` (s): per finger, in degrees and mm."""
    after = t >= t_from
    du = np.rad2deg(res.u - truth["u"])
    du[..., 0] = _wrap_deg(du[..., 0])
    e = res.contact_point_tip - truth["contact_point_tip"]
    en = np.linalg.norm(e, axis=-1)
    # inside the 95 % ellipsoid of the (rank-2, tangent) point covariance
    d2 = np.einsum("mfi,mfij,mfj->mf", e, np.linalg.pinv(res.point_cov_tip, rcond=1e-9, hermitian=True), e)
    inside = d2 <= chi2_ppf(0.95, 2)
    return {
        "lat_median_deg": np.median(np.abs(du[after, :, 1]), axis=0),
        "lat_max_deg": np.abs(du[after, :, 1]).max(axis=0),
        "lon_median_deg": np.median(np.abs(du[after, :, 0]), axis=0),
        "lon_max_deg": np.abs(du[after, :, 0]).max(axis=0),
        "point_median_mm": np.median(en[after], axis=0) * 1e3,
        "point_max_mm": en[after].max(axis=0) * 1e3,
        "coverage95": inside[after].mean(axis=0),
        "cycle_us": float(np.median(res.cycle_time) * 1e6),
        "du": du,
        "point_error": en,
    }


def _table(title, names, ev, t_from) -> str:
    lines = [
        title,
        f"errors after t = {t_from:g} s (after the first segment); paper: latitude 5-7 deg, longitude about 20 deg, 5 ms per cycle",
        f"{'finger':>8} {'lat med':>8} {'lat max':>8} {'lon med':>8} {'lon max':>8} {'pt med mm':>9} {'pt max mm':>9} {'in 95% ell.':>11}",
    ]
    for i, nm in enumerate(names):
        lines.append(
            f"{nm:>8} {ev['lat_median_deg'][i]:8.3f} {ev['lat_max_deg'][i]:8.3f} {ev['lon_median_deg'][i]:8.3f} "
            f"{ev['lon_max_deg'][i]:8.3f} {ev['point_median_mm'][i]:9.4f} {ev['point_max_mm'][i]:9.4f} {100 * ev['coverage95'][i]:10.1f}%"
        )
    lines.append(f"observer cycle: {ev['cycle_us']:.0f} µs median (paper: 5000 µs on a 195 MHz R10K)")
    return "\n".join(lines)


def _landscapes(sim, span=np.deg2rad(30.0), resolution=121):
    """Fig. 7: the landscape for one sample of object rotation at the initial grasp: about x and z (the
    contacts roll), and about the line from the thumb's contact to the fingers' (the contacts twist)."""
    from ..landscape import landscape
    from ..sim.simulate import simulate_grasp

    g = sim.initial
    c = g.p_world_obj
    R0, p0 = sim.hand.tip_poses(g.q)
    cw = p0 + np.einsum("fij,fj->fi", R0, np.stack([sf.point(g.s[i]) for i, sf in enumerate(sim.hand.surfaces)]))
    twist_axis = cw[0] - cw[1:].mean(axis=0)  # thumb contact to the fingers' contacts: twists the contacts
    axes = [np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), twist_axis / np.linalg.norm(twist_axis)]
    out = []
    for k in range(3):
        w = 0.2 * axes[k]

        def twist(_t, w=w):
            return np.concatenate([np.cross(c, w), w])

        short = simulate_grasp(
            sim.hand, sim.obj, g.q, (g.R_world_obj, g.p_world_obj), twist, 0.025, 0.025,
            contact=sim.contact, contacts0=g.s, progress=False,
        )
        log = short.fingertip_log.slice(slice(0, 1))
        log = type(log)(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names)
        out.append(landscape(log, sim.scene(), g.u, span=span, resolution=resolution))
    return out


def run_demo(out_dir="out/demo", noise: float = 1e-3, overwrite: bool = False, quick: bool = False, progress: bool = True) -> str:
    """Run the paper's scenario noise-free and with joint noise ``noise`` (rad; 0 to skip); write figures and
    a summary into ``out_dir``; return the summary text. ``quick``: an 8 s run for smoke tests."""
    from ..observer import ObserverOptions, observe
    from ..sim.simulate import paper_scenario
    from .plots import check_writable, plot_landscape, plot_series

    out = Path(out_dir)
    if noise < 0 or not np.isfinite(noise):
        raise InputError(f"noise: expected a number >= 0, got {noise!r}")
    names_out = ["fig7_landscape.png", "fig8_latitude.png", "fig9_errors.png", "summary.txt", "summary.json"]
    if noise > 0:
        names_out += ["fig8_latitude_noise.png", "fig9_errors_noise.png"]
    for nm in names_out:
        check_writable(out / nm, overwrite)
    t_end = 8.0 if quick else 30.0
    t_from = 4.0 if quick else 7.5
    texts, js = [], {"paper": PAPER, "runs": {}}

    runs = [("noise-free", 0.0)] + ([(f"joint noise {noise:g} rad", noise)] if noise > 0 else [])
    for label, nz in runs:
        t0 = time.perf_counter()
        sim = paper_scenario(noise=nz, seed=1, t_end=t_end, progress=progress)
        t_sim = time.perf_counter() - t0
        log, sc, tr = sim.fingertip_log, sim.scene(), sim.truth
        u0 = tr["u"][0].copy()
        u0[1, 1] = np.deg2rad(33.0)  # the paper's initial error
        names = [n.replace("_tip", "") for n in sc.finger_names]
        variants = [("kincontact (object curvature estimated)", ObserverOptions())]
        if nz == 0:
            variants.append(
                ("paper's model (object locally a plane)", ObserverOptions(estimate_curvature=False, rolling_rate_uncertainty=0.3))
            )
        for vlabel, opts in variants:
            res = observe(log, sc, u0=u0, options=opts, progress=progress)
            ev = evaluate_run(res, tr, log.t, t_from)
            texts.append(_table(f"== {label}, {vlabel}", names, ev, t_from))
            js["runs"][f"{label} / {vlabel}"] = {
                k: (v.tolist() if isinstance(v, np.ndarray) and v.ndim == 1 else v) for k, v in ev.items() if k not in ("du", "point_error")
            }
            if vlabel.startswith("kincontact"):
                suffix = "" if nz == 0 else "_noise"
                series = {}
                styles = {}
                colors = ["C0", "C1", "C2", "C3", "C4"]
                for i, nm in enumerate(names):
                    series[f"{nm} true"] = np.rad2deg(tr["u"][:, i, 1])
                    series[f"{nm} estimated"] = np.rad2deg(res.u[:, i, 1])
                    styles[f"{nm} true"] = {"color": colors[i], "lw": 2.5, "alpha": 0.5}
                    styles[f"{nm} estimated"] = {"color": colors[i], "lw": 1.0, "ls": "--"}
                plot_series(log.t, series, out / f"fig8_latitude{suffix}.png", "colatitude u2 [deg]",
                            f"fig. 8: true and estimated latitude ({label})", overwrite=overwrite, styles=styles)
                err = {}
                for i, nm in enumerate(names):
                    err[f"{nm} latitude"] = ev["du"][:, i, 1]
                    err[f"{nm} longitude"] = ev["du"][:, i, 0]
                    styles[f"{nm} latitude"] = {"color": colors[i]}
                    styles[f"{nm} longitude"] = {"color": colors[i], "ls": ":"}
                plot_series(log.t, err, out / f"fig9_errors{suffix}.png", "estimate - truth [deg]",
                            f"fig. 9: contact parameter errors ({label})", overwrite=overwrite, styles=styles)
        texts.append(f"(simulation of {t_end:g} s: {t_sim:.1f} s; max gap {sim.info.get('max_gap', float('nan')):.1e} m)")
        if nz == 0:
            t0 = time.perf_counter()
            lss = _landscapes(sim, resolution=61 if quick else 121)
            dt = time.perf_counter() - t0
            plot_landscape(
                lss,
                out / "fig7_landscape.png",
                titles=["(a) rotation about x (rolling)", "(b) rotation about z (rolling)", "(c) about the thumb-fingers line (twist)"],
                overwrite=overwrite,
            )
            npts = sum(ls.L.size for ls in lss)
            texts.append(f"fig. 7 landscapes: {npts} points in {dt:.2f} s including three one-sample simulations")
    text = "\n\n".join(texts) + f"\n\nfigures in {out}"
    (out / "summary.txt").write_text(text + "\n")
    (out / "summary.json").write_text(json.dumps(js, indent=2, default=float))
    return text
