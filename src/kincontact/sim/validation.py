"""Validation in MuJoCo: the estimators run on a simulated joint log only and are compared with MuJoCo's contacts.

The moving-horizon estimator (:func:`kincontact.window.estimate_window`) and, for comparison, the streaming
observer see the joint log only (MuJoCo kinematic adapter; twist covariance from a joint-velocity
model-error floor ``VELOCITY_FLOOR`` plus, with encoder noise, the filtered velocity noise and the
joint-angle noise through ``Hand.fingertip_log(joint_cov=..., q_cov=...)``), ``rolling_twist`` on all four
tips, started from the velocity-free guess :func:`facing_guess` (tips facing the centroid of the tip
origins; no ground truth). Compared against the fixed-point and facing references
(:func:`kincontact.sim.metrics.references`). Reports: :mod:`kincontact.sim.reports`.

Needs ``kincontact[mujoco]``.
"""

from __future__ import annotations

import numpy as np

from .metrics import angle_deg, references, rolling_distance
from .mujoco_sim import simulate_allegro

__all__ = [
    "VELOCITY_FLOOR",
    "facing_guess",
    "observer_options",
    "validate",
    "window_options",
]

#: model-error floor of the joint velocities (rad/s, std) in the measurement covariance: MuJoCo's soft
#: contacts creep (~0.2-1 mm/s at the contact, i.e. ~0.01 rad/s at the joints) and change their depth
VELOCITY_FLOOR = 0.01


def observer_options():
    """The :class:`~kincontact.observer.ObserverOptions` of the validation (see :func:`validate`)."""
    from ..observer import ObserverOptions

    # the object curvature is not estimated: on this data the online estimate wanders (box: up to the
    # 500/m bound, contacts lost) while the fixed plane of the paper keeps the box runs below both
    # references; every other setting is the observer's default
    return ObserverOptions(estimate_curvature=False, object_curvature=0.0)


def facing_guess(flog, surfaces, j: int = 0) -> np.ndarray:
    """Velocity-free initial guess ``u0 (n, 2)``: each tip's surface point facing the centroid of the tip
    origins at sample ``j`` (joint angles only, no ground truth)."""
    from ..surfaces import params_from_direction

    R, P = flog.tip_rot[j], flog.tip_pos[j]
    d = np.einsum("fji,fj->fi", R, P.mean(axis=0) - P)
    s = np.array([surf.support_direction(d[i]) for i, surf in enumerate(surfaces)])
    return params_from_direction(s / np.linalg.norm(s, axis=-1, keepdims=True))


def window_options():
    """The :class:`~kincontact.window.WindowOptions` of the validation: the estimator's defaults (a 1.5 s
    horizon at 50 Hz, one curvature shared by the contacts, estimated, robust sample weights)."""
    from ..window import WindowOptions

    return WindowOptions()


def validate(
    object: str = "sphere",
    noise: float = 0.0,
    duration: float = 8.0,
    seed: int = 0,
    options=None,
    sim_kw=None,
    window_opt=None,
    progress: bool = False,
) -> dict:
    """Simulate, run the estimators on the joint log only, and compare with MuJoCo's contacts.

    The estimators see the joint log only: fingertip log through the MuJoCo kinematic adapter with a
    measurement covariance from the joint velocities (``VELOCITY_FLOOR`` model error, plus the filtered
    encoder noise's velocity std, :func:`kincontact.signals.velocity_noise_std`) and the joint-angle noise
    (``q_cov``); scene ``rolling_twist`` on all four fingertips; initial guess :func:`facing_guess`
    (velocity-free). The estimator is the moving-horizon one (:func:`kincontact.window.estimate_window`,
    ``window_opt``, default :func:`window_options`); the streaming observer (``options``, default
    :func:`observer_options`) runs on the same log for comparison.
    Returns a dict with per-finger medians over the in-contact samples (``err_point_mm``,
    ``err_normal_deg`` of the estimator; ``observer`` and each reference under ``refs`` as
    ``(point mm, normal deg)``), ``contact_frac``, ``slip_mm_s`` (median), ``slip_p90_mm_s``, ``pen_mm``
    (median), ``pen_max_mm``, ``roll_mm`` (median span per segment), ``false_consistent`` (fraction of
    not-touching samples the estimator still used), ``curvature`` (estimated, second half), the run times
    and the arrays for plots.
    """
    from ..hands.models import load_hand
    from ..observer import observe
    from ..scene import Scene
    from ..signals import velocity_noise_std

    log, truth = simulate_allegro(object, duration=duration, seed=seed, encoder_noise=noise, progress=progress, **(sim_kw or {}))
    hand = load_hand("allegro_right", backend="mujoco")
    vel_std = VELOCITY_FLOOR
    if noise > 0:
        vel_std = float(np.hypot(vel_std, velocity_noise_std(log.t, noise, truth["cutoff_hz"])))
    flog = hand.fingertip_log(log, joint_cov=vel_std**2, q_cov=noise**2 if noise > 0 else None)
    scene = Scene(hand.finger_names, hand.surfaces, "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    import time

    from ..window import estimate_window

    u0 = facing_guess(flog, hand.surfaces)
    t0 = time.perf_counter()
    res = estimate_window(flog, scene, u0=u0, options=window_opt if window_opt is not None else window_options(), progress=progress)
    t_est = time.perf_counter() - t0
    t0 = time.perf_counter()
    obs = observe(flog, scene, u0=u0, options=options if options is not None else observer_options())
    t_obs = time.perf_counter() - t0
    inc = truth["in_contact"]
    pt, nw = truth["contact_point_tip"], truth["normal_world"]
    ests = {
        "estimator": (res.contact_point_tip, res.normal_world),
        "observer": (obs.contact_point_tip, obs.normal_world),
        **references(truth, hand.surfaces, flog.tip_rot, flog.tip_pos),
    }
    errs = {}
    for k, (P, N) in ests.items():
        ep = np.linalg.norm(P - pt, axis=-1) * 1e3
        en = angle_deg(N, nw)
        ep[~inc], en[~inc] = np.nan, np.nan
        errs[k] = (ep, en)

    def med(a):
        return np.array([np.nanmedian(a[:, i]) if np.isfinite(a[:, i]).any() else np.nan for i in range(a.shape[1])])

    roll = rolling_distance(truth)
    out = dict(
        object=object,
        noise=float(noise),
        finger_names=hand.finger_names,
        t=log.t,
        duration=float(log.t[-1] - log.t[0]),
        estimator_seconds=t_est,
        observer_seconds=t_obs,
        velocity_std=vel_std,
        err_point_mm=med(errs["estimator"][0]),
        err_normal_deg=med(errs["estimator"][1]),
        observer=(med(errs["observer"][0]), med(errs["observer"][1])),
        refs={k: (med(v[0]), med(v[1])) for k, v in errs.items() if k not in ("estimator", "observer")},
        contact_frac=inc.mean(axis=0),
        slip_mm_s=med(np.where(inc, truth["slip_speed"], np.nan)) * 1e3,
        slip_p90_mm_s=np.array(
            [np.nanpercentile(truth["slip_speed"][inc[:, i], i], 90) * 1e3 if inc[:, i].any() else np.nan for i in range(inc.shape[1])]
        ),
        pen_mm=med(np.where(inc, truth["penetration"], np.nan)) * 1e3,
        pen_max_mm=float(np.nanmax(truth["penetration"]) * 1e3),
        roll_mm=np.nanmedian(roll, axis=0) * 1e3,
        roll_min_mm=np.nanmin(roll, axis=0) * 1e3,
        false_consistent=np.array([res.consistent[~inc[:, i], i].mean() if (~inc[:, i]).any() else np.nan for i in range(inc.shape[1])]),
        curvature=np.median(res.curvature[len(res.t) // 2 :], axis=0),
        errors=errs,
        truth=truth,
        result=res,
        observer_result=obs,
    )
    return out
