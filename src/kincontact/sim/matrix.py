"""The scenario matrix: the estimator as a user runs it, judged on MuJoCo logs it was not tuned on.

Each *cell* (:class:`Cell`) is a family of runs: one MuJoCo scene (:func:`kincontact.sim.mujoco_sim.simulate_allegro`:
object, drive, log rate, which fingers touch when) simulated per seed, and one way of logging it (joint-angle
noise, velocities). The matrix varies each factor around a base case (Allegro, sphere r = 35 mm, the follow
drive turning the object about a point halfway to the thumb's contact (:data:`PIVOT`), 200 Hz, no noise, qd = central differences of q, all
four tips touching) and adds hard combinations
(:func:`default_cells`). Seeds 0-4 are for choosing settings, seeds 5-9 are held out (:data:`TUNING_SEEDS`,
:data:`HELD_OUT_SEEDS`); the table reports them apart.

A second hand (``Cell(hand="dlr")``): the built-in DLR-Hand-II-like hand (thumb, index, middle; 3 joints each
and a distal joint coupled 1:1), simulated from its MJCF export holding the sphere (grasp solved, follow drive,
grip 6 N thumb / 3 N fingers), estimated with ``load_hand("dlr_hand_ii")`` (:data:`HAND_MODELS`).

Every run goes through :func:`kincontact.pipeline.estimate_joint_log` with default settings, no noise hint,
every listed tip (the path of ``kincontact observe LOG --hand allegro_right``), on a joint log built here from
the simulation: ``q`` = MuJoCo's joint angles plus Gaussian noise (``noise`` rad, its own random stream per
seed), ``qd`` = ``np.gradient`` of the noisy ``q`` (``qd="diff"``), absent (``"none"``: the tool
differentiates) or MuJoCo's velocity sensor (``"sensor"``, noise-free cells only).

Metrics (:func:`run_metrics`, :func:`summarize`), over the samples after :data:`SETTLE` s of log (the motion
ramps in over the first 0.5 s), pooled over the fingers and seeds of a cell:

* contact-point error (mm, tip frame, over truly in-contact samples with a finite estimate): median, 90th
  percentile; the same for the velocity-free references of :func:`kincontact.sim.metrics.references` (fixed mean
  point, tip facing the grasp centre);
* coverage: the fraction of in-contact samples whose true point lies inside the reported 95 % region, i.e.
  ``e^T C^+ e <= chi2_2(0.95)`` with ``e`` = estimate - truth and ``C`` = ``result.point_cov_tip`` (rank 2 in
  the tip's tangent plane; pseudo-inverse over its two largest eigen-directions); a sample without a finite
  covariance counts as not covered;
* confidently wrong: ``|e| > 3 mm`` and ``|e| > 3 sigma_e`` with ``sigma_e^2 = e^T C e / |e|^2`` (the reported
  std along the error; no finite covariance counts as sigma_e = 0);
* undetermined: the share of in-contact samples the result reports undetermined (``result.init["undetermined"]``,
  :func:`kincontact.convexity.mark_undetermined`: the contact may be anywhere on the tip's side). They count as
  covered and never as confidently wrong: the result claims no point there; the share says how often.
  ``coverage_determined`` is the coverage over the other samples alone (where a point is claimed);
* contact presence, from ``result.in_contact`` (or ``result.consistent`` where a result has none): for a
  finger that never touches, the fraction of its samples reported out of contact; lift-off delay (truth in
  -> out until reported out, held for :data:`HOLD` s or to the end of the episode), contact (re)gain delay
  (truth out -> in until reported in, held likewise); missed events count as an infinite delay; false-alarm
  rate: truly in-contact samples reported out, leaving out the :data:`REGAIN_ALLOWANCE` s after each truth
  out -> in transition (judged by the regain delay), and the same over the samples whose tip does not slip
  (``false_alarm_rolling``, shown beside it, not judged: MuJoCo's tips slip now and then, a slipping tip is in
  contact but not in rolling contact, and the presence test, which asks whether a finger's motion is that of
  rolling contact, cannot tell the two apart). Truth episodes shorter than :data:`MIN_EPISODE` s are
  ignored as contact chatter.

The targets (issue 9, :func:`targets`) are printed next to each figure, with the misses and by how much.

**Fingers that do not touch** (:func:`finger_events`) are idle — their servo targets held fixed — as a real
finger that is not touching: a never-touching finger closes to 15 mm during the settle and then stays put;
a lifting finger lifts at its speed (following the object plus the normal rate: a normal velocity no
rolling contact has), idles :data:`LIFT_HOLD` s, then returns (gap tracking, the rate as feed-forward); a
late finger idles at 10 mm until it approaches. One cell keeps the ring finger *following* the object at a
constant 15 mm gap ("never touches (shadowing, unobservable)", ``fingers="never_shadow"``): that finger moves
exactly as if it rolled on a parallel surface of the object (offset 15 mm along the normal, rigidly
attached to it), so from joint angles alone no method can tell it from contact (a screen found 99.9 % of
its samples explained by contact). It is shown as a documented unobservable case (:data:`UNOBSERVABLE`):
its presence figure is not judged against the target (marked "u" in the table).

Outputs of :func:`run_matrix` (``kincontact validate --matrix``, ``bench/bench_matrix.py``) in the output
directory: ``matrix.txt`` (the tables), ``matrix.json`` with ``cells`` (the :class:`Cell` fields), ``seeds``,
``duration`` (s of log per run), ``settle``, ``complete`` (False while running or if interrupted),
``summaries[split][cell]`` (split "tuning" / "held out"; the figures of :func:`summarize`: ``median_mm``,
``p90_mm``, ``coverage``, ``confident_wrong``, ``no_estimate`` fractions, ``ref_fixed_mm``, ``ref_facing_mm``,
``never_out``, ``liftoff_s`` / ``regain_s`` as [median, max, events] in s (null: missed or none), ``false_alarm``,
``false_alarm_rolling`` (over the in-contact samples whose tip does not slip faster than :data:`SLIP_SPEED`; shown, not
judged), ``slipping`` (the share of in-contact samples that slip),
``roll_mm``, ``omega_max``, ``misses``, ``unobservable``) and ``runs`` (per cell and seed: ``median_mm``, the scene's motion
figures, the noise model the pipeline used, the detection events, timings, ``unobservable``: why the
cell's presence is not judged, or null); ``worst_<cell>.png``: error over
time, the reported 2-sigma along the error, the references and the contact flags of the worst cells' worst seed.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._linalg import tangent_mahalanobis2
from ..errors import InputError

__all__ = [
    "HELD_OUT_SEEDS",
    "TUNING_SEEDS",
    "Cell",
    "default_cells",
    "detection_metrics",
    "format_table",
    "joint_log_for",
    "point_metrics",
    "quick_cells",
    "run_cell_group",
    "run_matrix",
    "run_matrix_cli",
    "run_metrics",
    "select_cells",
    "simulate_cell",
    "summarize",
    "targets",
]

TUNING_SEEDS = (0, 1, 2, 3, 4)
HELD_OUT_SEEDS = (5, 6, 7, 8, 9)
#: seconds of log before the metrics count (the motion ramps in over the first 0.5 s)
SETTLE = 0.5
#: chi-square(2) 95 % quantile: the reported 95 % region of a rank-2 covariance
CHI2_2_95 = 5.991464547107979
#: a detection must hold this long (s, or to the end of the truth episode) to count
HOLD = 0.1
#: samples right after a truth out -> in transition left out of the false-alarm rate (s)
REGAIN_ALLOWANCE = 0.2
#: samples right after a truth in -> out transition left out of the missed-out rate (s)
LIFTOFF_ALLOWANCE = 0.1
#: truth episodes (in or out of contact) shorter than this (s) are contact chatter, not events
MIN_EPISODE = 0.05
#: a truly in-contact sample whose tip slips faster than this (m/s, the simulation's tangential slip speed) is
#: not rolling contact: false alarms there are also counted apart (``false_alarm_rolling``, ``slipping``)
SLIP_SPEED = 1e-3
#: "confidently wrong": error above this (m) and above CONF_SIGMAS reported stds along the error
CONF_ERROR = 3e-3
CONF_SIGMAS = 3.0
#: a run's scene "glitched" (counted in the table, not left out) if a finger meant to touch throughout is in
#: contact in fewer than this fraction of the samples after SETTLE, or the object turns faster than GLITCH_OMEGA
#: rad/s (the drives stay below ~2.3): e.g. the thumb's base joint at its limit (sim.drives.follow_trajectory)
GLITCH_CONTACT = 0.98
GLITCH_OMEGA = 3.0
#: the drives turn the object about a point halfway from its centre to the thumb's contact
#: (``simulate_allegro(pivot=...)``): about the centre (the validation's default) the thumb's base joint ran
#: into its limit on seeds 5 and 7 (contacts lost, the object spun at ~5 rad/s; found on the held-out seeds
#: of a first run, then checked on seeds 0-7: no glitch, |omega| <= 2.4 rad/s, rolling 4.5-7.3 mm per 1.5 s)
PIVOT = 0.5
#: fast rolling (``drive="fast"``): the follow drive's figure eight at 0.6 / 1.2 Hz instead of 0.5 / 1.0 Hz (the
#: rolling direction turns within every 0.8 s; |omega| up to ~2 rad/s; the measured rolling span and peak rate
#: are in each run's record: ``roll_mm``, ``omega_max``). Extra rolling in the fingers' null space (``null_roll``)
#: reached 7-11 mm per 1.5 s but with slip bursts to 6 mm/s and contacts lost (seed 0): not used.
FAST_DRIVE = {"freqs": (0.6, 1.2), "amplitude": (0.12, 0.26)}
#: the estimator's hand model (``load_hand`` name) for each simulated hand (``Cell.hand``)
HAND_MODELS = {"allegro": "allegro_right", "dlr": "dlr_hand_ii"}
#: a lifted finger idles (its servo target fixed) this long (s) before it returns (``fingers="liftoff"``)
LIFT_HOLD = 0.3
#: finger schedules (``Cell.fingers``) that no method can judge from joint angles, and why: the table shows
#: their presence figures unjudged (marked "u")
UNOBSERVABLE = {
    "never_shadow": (
        "the finger follows the object at a constant gap: kinematically the same as rolling on a parallel surface "
        "of the object, so joint angles alone cannot tell it from contact"
    )
}
#: the box with the three fingers' contacts within ~5 mm of the face's -x edge (half extents, m)
EDGE_BOX = (0.0285, 0.045, 0.026)


@dataclass(frozen=True)
class Cell:
    """One cell of the matrix: a scene family and a way of logging it (every field has the base case's
    value by default)."""

    name: str
    """Short unique name (the table's row label)."""
    object: str = "sphere"
    """Object kind: sphere, box, cylinder, ellipsoid (:data:`kincontact.sim.mujoco_scene.OBJECTS`)."""
    size: tuple | None = None
    """Object size (m), see :func:`kincontact.sim.mujoco_scene.build_scene`; None: the default of the kind."""
    drive: str = "follow"
    """"follow" (the validation's drive) or "fast" (:data:`FAST_DRIVE`)."""
    rate: float = 200.0
    """Log rate (Hz)."""
    noise: float = 0.0
    """Joint-angle noise std (rad) added to the logged angles."""
    qd: str = "diff"
    """Logged velocities: "diff" (np.gradient of the noisy q), "none" (absent), "sensor" (MuJoCo's)."""
    fingers: str = "all"
    """"all" touching; "never": the ring finger never touches (closes to 15 mm during the settle, then idle:
    its servo target fixed); "never_shadow": the same but following the object at the constant gap (a
    documented unobservable case, :data:`UNOBSERVABLE`); "liftoff": the ring finger lifts off and
    touches again; "late": the index finger touches late."""
    lift_speed: float | None = None
    """Lift-off / return speed (m/s) for fingers="liftoff"; None: log-uniform in 3-30 mm/s per seed."""
    hand: str = "allegro"
    """The hand: "allegro", or "dlr" (the built-in DLR-Hand-II-like hand in MuJoCo, its model for the estimator
    ``load_hand("dlr_hand_ii")``; all fingers touching only), :data:`HAND_MODELS`."""

    def sim_key(self) -> tuple:
        """What the simulation depends on (cells with equal keys share one simulation per seed)."""
        return (self.hand, self.object, self.size, self.drive, self.rate, self.fingers, self.lift_speed)


def default_cells() -> list[Cell]:
    """The full matrix: each factor varied around the base case, plus hard combinations."""
    c = [Cell("base")]
    c += [Cell("qd absent", qd="none")]
    c += [Cell(f"noise {nz:g}", noise=nz) for nz in (1e-4, 5e-4, 1e-3, 2e-3)]
    c += [Cell("noise 1e-3 + qd absent", noise=1e-3, qd="none")]
    c += [Cell("sphere r25", size=(0.025,)), Cell("sphere r45", size=(0.045,))]
    c += [
        Cell("box faces", object="box"),
        Cell("box edge", object="box", size=EDGE_BOX),
        Cell("box edge + noise 1e-3", object="box", size=EDGE_BOX, noise=1e-3),
    ]
    c += [Cell("cylinder", object="cylinder"), Cell("ellipsoid", object="ellipsoid")]
    c += [Cell("fast rolling", drive="fast"), Cell("fast + noise 1e-3 + qd absent", drive="fast", noise=1e-3, qd="none")]
    c += [Cell("40 Hz", rate=40.0), Cell("40 Hz + noise 1e-3", rate=40.0, noise=1e-3)]
    c += [Cell("1 kHz", rate=1000.0), Cell("1 kHz + noise 1e-3", rate=1000.0, noise=1e-3)]
    c += [Cell("never touches", fingers="never"), Cell("never touches (shadowing, unobservable)", fingers="never_shadow")]
    c += [Cell("lift-off 3-30 mm/s", fingers="liftoff"), Cell("lift-off + noise 1e-3", fingers="liftoff", noise=1e-3)]
    c += [Cell("lift-off 1 mm/s", fingers="liftoff", lift_speed=1e-3)]
    c += [Cell("late touch", fingers="late")]
    c += [Cell("DLR hand", hand="dlr"), Cell("DLR hand + noise 1e-3", hand="dlr", noise=1e-3)]
    c += [
        Cell("fast + never touches", drive="fast", fingers="never"),
        Cell("fast + never + noise 1e-3 + qd absent", drive="fast", fingers="never", noise=1e-3, qd="none"),
    ]
    return c


def quick_cells() -> list[Cell]:
    """A few cells for iterating (``--quick``)."""
    return [
        Cell("base"),
        Cell("noise 1e-3 + qd absent", noise=1e-3, qd="none"),
        Cell("never touches", fingers="never"),
        Cell("lift-off 3-30 mm/s", fingers="liftoff"),
    ]


def finger_events(cell: Cell, seed: int) -> tuple[dict, dict]:
    """The finger schedule of the cell's scene for ``seed`` (keywords ``finger_gap`` and ``finger_idle`` of
    :func:`kincontact.sim.mujoco_sim.simulate_allegro`, log time) and a description of the events.

    A finger that is not touching is *idle* (its servo target held fixed) except while it lifts off or
    approaches: one that kept following the object at a gap would move as if it rolled on a parallel
    surface of the object, which no method can tell from contact (``"never_shadow"`` keeps that case, as
    the documented unobservable one)."""
    rng = np.random.default_rng([seed, 7])
    if cell.fingers == "all":
        return {}, {}
    if cell.fingers == "never":
        return {"finger_gap": {2: [(0.0, 0.015)]}, "finger_idle": {2: [(0.0, np.inf)]}}, {"finger": 2, "kind": "never"}
    if cell.fingers == "never_shadow":
        return {"finger_gap": {2: [(0.0, 0.015)]}}, {"finger": 2, "kind": "never_shadow"}
    if cell.fingers == "liftoff":
        v = cell.lift_speed if cell.lift_speed is not None else float(np.exp(rng.uniform(np.log(3e-3), np.log(30e-3))))
        t1 = float(rng.uniform(1.0, 1.5))
        up = min(0.4, 0.008 / v)  # lift for at most 0.4 s or 8 mm, hold (idle) 0.3 s, return: back by t1 + 1.1 s
        h = v * up
        sched = {
            "finger_gap": {2: [(t1, 0.0), (t1 + up, h), (t1 + up + LIFT_HOLD, h), (t1 + 2 * up + LIFT_HOLD, 0.0)]},
            "finger_idle": {2: [(t1 + up, t1 + up + LIFT_HOLD)]},
        }
        return sched, {"finger": 2, "kind": "liftoff", "speed": v, "height": h, "t": t1}
    if cell.fingers == "late":
        t1 = float(rng.uniform(1.0, 1.8))
        return {"finger_gap": {0: [(t1, 0.010), (t1 + 1.0, 0.0)]}, "finger_idle": {0: [(0.0, t1)]}}, {"finger": 0, "kind": "late", "t": t1}
    raise InputError(f"fingers: expected all, never, never_shadow, liftoff or late, got {cell.fingers!r}")


def simulate_cell(cell: Cell, seed: int, duration: float = 5.0):
    """The MuJoCo joint log (noise-free) and truth of the cell's scene for ``seed``; ``duration`` s of log
    (after a 1 s settle that is not logged)."""
    from .mujoco_sim import simulate_allegro

    if cell.hand not in HAND_MODELS:
        raise InputError(f"hand: expected one of {', '.join(HAND_MODELS)}, got {cell.hand!r}")
    if cell.hand != "allegro" and cell.fingers != "all":
        raise InputError(f"fingers={cell.fingers!r}: only with the Allegro (its ring / index finger)")
    kw: dict[str, Any] = dict(FAST_DRIVE) if cell.drive == "fast" else {}
    kw["pivot"] = PIVOT
    if cell.drive not in ("follow", "fast"):
        raise InputError(f"drive: expected follow or fast, got {cell.drive!r}")
    if cell.size is not None:
        kw["size"] = cell.size
    sched, events = finger_events(cell, seed)
    log, truth = simulate_allegro(
        cell.object, duration=duration + 1.0, seed=seed, progress=False, rate=cell.rate, hand=cell.hand, **sched, **kw
    )
    truth["events"] = events
    return log, truth


def joint_log_for(cell: Cell, log, seed: int):
    """The joint log the estimator sees: ``q`` + noise (``cell.noise`` rad, stream ``[seed, 11]``), velocities
    per ``cell.qd``; no truth attached."""
    from ..logs import JointLog

    q = log.q
    if cell.noise > 0:
        q = q + np.random.default_rng([seed, 11]).normal(scale=cell.noise, size=q.shape)
    if cell.qd == "diff":
        qd = np.gradient(q, log.t, axis=0)
    elif cell.qd == "none":
        qd = None
    elif cell.qd == "sensor":
        if cell.noise > 0:
            raise InputError("qd='sensor' only without noise")
        qd = log.qd
    else:
        raise InputError(f"qd: expected diff, none or sensor, got {cell.qd!r}")
    return JointLog(log.t, log.joint_names, q, qd)


def point_metrics(est, cov, true, mask, undetermined=None) -> dict:
    """Per-sample point metrics: ``est, true (m, n, 3)`` (m, tip frame), ``cov (m, n, 3, 3)`` (m²), ``mask
    (m, n)`` the samples to judge, ``undetermined (m, n)`` the samples the result reports undetermined
    (``result.init["undetermined"]``: the contact may be anywhere on the tip's side; covered, never confidently
    wrong; None: none). Returns ``err`` (m; NaN outside the mask or without an estimate),
    ``d2`` (squared Mahalanobis distance with the rank-2 pseudo-inverse: the covariance's two largest
    eigen-directions, the tip's tangent plane; inf without a finite covariance),
    ``sigma`` (reported std along the error, m; 0 without a finite covariance), ``covered`` and
    ``confident_wrong`` (bool, False outside the mask), ``has_estimate`` (bool)."""
    est, cov, true = np.asarray(est, float), np.asarray(cov, float), np.asarray(true, float)
    mask = np.asarray(mask, bool)
    e = est - true
    has = mask & np.all(np.isfinite(est), axis=-1)
    err = np.where(has, np.linalg.norm(np.where(has[..., None], e, 0.0), axis=-1), np.nan)
    good_cov = has & np.all(np.isfinite(cov), axis=(-2, -1))
    C = np.where(good_cov[..., None, None], cov, 0.0)
    C = 0.5 * (C + np.swapaxes(C, -1, -2))
    ez = np.where(has[..., None], e, 0.0)
    d2 = np.where(good_cov, tangent_mahalanobis2(C, ez), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = ez / np.where(err > 0, err, 1.0)[..., None]
        sigma = np.where(good_cov, np.sqrt(np.maximum(np.einsum("...i,...ij,...j->...", u, C, u), 0.0)), 0.0)
        und = np.zeros_like(mask) if undetermined is None else np.asarray(undetermined, bool) & mask
        covered = mask & ((d2 <= CHI2_2_95) | und)
        confident = has & (err > CONF_ERROR) & (err > CONF_SIGMAS * sigma) & ~und
    return {"err": err, "d2": d2, "sigma": sigma, "covered": covered, "confident_wrong": confident, "has_estimate": has,
            "undetermined": und}


def _episodes(x: np.ndarray):
    """Runs of equal values: list of (start, stop, value) index ranges."""
    x = np.asarray(x, bool)
    if len(x) == 0:
        return []
    cut = np.flatnonzero(np.diff(x.astype(int))) + 1
    starts = np.r_[0, cut]
    stops = np.r_[cut, len(x)]
    return [(int(a), int(b), bool(x[a])) for a, b in zip(starts, stops)]


def _debounced(t: np.ndarray, x: np.ndarray, min_len: float) -> np.ndarray:
    """``x`` with runs shorter than ``min_len`` s merged into the run before them (contact chatter)."""
    y = np.asarray(x, bool).copy()
    for a, b, v in _episodes(y):
        if a > 0 and t[b - 1] - t[a] < min_len:
            y[a:b] = y[a - 1]
    return y


def _first_held(t, rep, a: int, b: int, value: bool, hold: float) -> float:
    """Time (s) from ``t[a]`` until ``rep`` takes ``value`` and keeps it for ``hold`` s (or past ``b``, the
    end of the truth episode, or to the end of the log); inf if that never starts within ``[a, b)``."""
    k = a
    while k < b:
        if rep[k] != value:
            k += 1
            continue
        j = k
        while j < len(rep) and rep[j] == value:
            j += 1
        if j >= b or t[j - 1] - t[k] >= hold - 1e-9:
            return float(t[k] - t[a])
        k = j
    return float("inf")


def detection_metrics(t, truth_in, reported_in, settle: float = SETTLE, slipping=None) -> dict:
    """Contact-presence metrics of one finger: ``t (m,)`` s, ``truth_in``, ``reported_in (m,)`` bool;
    ``slipping (m,)`` bool (optional): samples whose tip slips (:data:`SLIP_SPEED`), counted apart as well.

    Returns ``never`` (True if the finger is never in contact after ``settle``), ``out_frac`` (fraction of
    samples after ``settle`` reported out; the figure for a never-touching finger), ``liftoff`` and
    ``regain`` (lists of delays, s; inf = missed), ``false_alarm`` (count) and ``in_samples`` (count of
    judged in-contact samples) for the false-alarm rate, ``missed_out`` and ``out_samples`` (truly
    out-of-contact samples reported in, of those judged: after ``settle``, leaving out the
    :data:`LIFTOFF_ALLOWANCE` s after each lift-off) for the rate of contacts claimed that are not there;
    ``slip_false_alarm``, ``slip_samples``: the false alarms and judged samples that are ``slipping``."""
    t = np.asarray(t, float)
    tr = _debounced(t, truth_in, MIN_EPISODE)
    rep = np.asarray(reported_in, bool)
    after = t >= t[0] + settle
    out = {
        "never": not bool(tr[after].any()),
        "out_frac": float(np.mean(~rep[after])) if after.any() else float("nan"),
        "liftoff": [],
        "regain": [],
    }
    judged = after & tr
    judged_out = after & ~tr
    for a, b, v in _episodes(tr):
        if a == 0 or t[a] < t[0] + settle:
            continue
        if v:  # out -> in
            out["regain"].append(_first_held(t, rep, a, b, True, HOLD))
            judged[a:b] &= t[a:b] >= t[a] + REGAIN_ALLOWANCE
        else:
            out["liftoff"].append(_first_held(t, rep, a, b, False, HOLD))
            judged_out[a:b] &= t[a:b] >= t[a] + LIFTOFF_ALLOWANCE
    out["false_alarm"] = int(np.sum(judged & ~rep))
    out["in_samples"] = int(np.sum(judged))
    out["missed_out"] = int(np.sum(judged_out & rep))
    slip = np.zeros_like(rep) if slipping is None else np.asarray(slipping, bool)
    out["slip_false_alarm"] = int(np.sum(judged & slip & ~rep))
    out["slip_samples"] = int(np.sum(judged & slip))
    out["out_samples"] = int(np.sum(judged_out))
    return out


def _result_in_contact(res) -> tuple[np.ndarray, str]:
    v = getattr(res, "in_contact", None)
    if v is not None:
        return np.asarray(v, bool), "in_contact"
    return np.asarray(res.consistent, bool), "consistent"


def run_metrics(cell: Cell, seed: int, res, truth: dict, tip_rot, tip_pos, surfaces, settle: float = SETTLE, keep: bool = True) -> dict:
    """Metrics of one run (one cell, one seed): the result ``res`` against the simulation's ``truth``;
    ``tip_rot, tip_pos`` the tip poses of the logged (noisy) angles and ``surfaces`` the tip surfaces (for
    the references). ``keep``: also keep the per-sample arrays (for pooling and plots)."""
    from .metrics import references

    t = np.asarray(truth["t_log"], float)
    names = list(truth["finger_names"])
    idx = [list(res.finger_names).index(f) for f in names]
    k = np.clip(np.searchsorted(res.t, t - 1e-9), 0, len(res.t) - 1)
    est = np.asarray(res.contact_point_tip)[k][:, idx]
    cov = np.asarray(res.point_cov_tip)[k][:, idx]
    rep, rep_src = _result_in_contact(res)
    rep = rep[k][:, idx]
    inc = np.asarray(truth["in_contact"], bool)
    after = (t >= t[0] + settle)[:, None]
    mask = inc & after
    und = res.init.get("undetermined") if hasattr(res, "init") else None
    und = None if und is None else np.asarray(und, bool)[k][:, idx]
    pm = point_metrics(est, cov, truth["contact_point_tip"], mask, und)
    refs = references(truth, surfaces, tip_rot, tip_pos)
    ref_err = {}
    for key in ("fixed point", "facing grasp centre"):
        P = refs[key][0]
        ref_err[key] = np.where(mask, np.linalg.norm(P - np.nan_to_num(truth["contact_point_tip"]), axis=-1), np.nan)
    slip = np.nan_to_num(np.asarray(truth["slip_speed"], float)) > SLIP_SPEED if "slip_speed" in truth else np.zeros_like(inc)
    det = [detection_metrics(t, inc[:, i], rep[:, i], settle, slip[:, i]) for i in range(len(names))]
    out = {"cell": cell.name, "seed": int(seed), "in_contact_source": rep_src, "events": truth.get("events", {}),
               "median_mm": float(np.nanmedian(pm["err"]) * 1e3) if np.isfinite(pm["err"]).any() else float("nan"),
               "seconds": float(truth.get("estimator_seconds", np.nan))}
    out["detection"] = det
    out["unobservable"] = UNOBSERVABLE.get(cell.fingers)
    if keep:
        out.update(t=t, err=pm["err"], sigma=pm["sigma"], covered=pm["covered"], confident_wrong=pm["confident_wrong"],
                   undetermined=pm["undetermined"],
                   has_estimate=pm["has_estimate"], mask=mask, truth_in=inc, reported_in=rep, ref_err=ref_err, finger_names=names)
    return out


def run_cell_group(cells: list[Cell], seed: int, duration: float = 5.0, method: str = "window") -> list[dict]:
    """Simulate the scene shared by ``cells`` (equal :meth:`Cell.sim_key`) once for ``seed`` and run the
    estimator on each cell's joint log (:func:`kincontact.pipeline.estimate_joint_log`, defaults, every
    listed tip). Returns one :func:`run_metrics` record per cell (with ``sim_seconds``, ``estimator_seconds``)."""
    from ..hands.models import load_hand
    from ..pipeline import estimate_joint_log

    keys = {c.sim_key() for c in cells}
    if len(keys) != 1:
        raise InputError("run_cell_group: the cells must share one scene")
    t0 = time.perf_counter()
    log, truth = simulate_cell(cells[0], seed, duration)
    sim_s = time.perf_counter() - t0
    truth["t_log"] = log.t
    motion = _motion_figures(truth, log.t)
    hand = load_hand(HAND_MODELS[cells[0].hand])
    if tuple(hand.joint_names) != tuple(log.joint_names) or not set(truth["finger_names"]) <= set(hand.finger_names):
        raise InputError(
            f"run_cell_group: the {HAND_MODELS[cells[0].hand]} model's joints {hand.joint_names} / tips {hand.finger_names} do not "
            f"match the simulated log's {log.joint_names} / {truth['finger_names']}"
        )
    out = []
    for cell in cells:
        jlog = joint_log_for(cell, log, seed)
        t0 = time.perf_counter()
        res = estimate_joint_log(hand, jlog, method=method)
        est_s = time.perf_counter() - t0
        R, P = hand.tip_poses(jlog.q)
        rec = run_metrics(cell, seed, res, truth, R, P, hand.surfaces)
        rec.update(motion)
        rec.update(sim_seconds=sim_s, estimator_seconds=est_s, samples=int(log.m), noise_model=res.init.get("noise"))
        out.append(rec)
    return out


def _motion_figures(truth: dict, t: np.ndarray) -> dict:
    """How the scene moved: ``roll_mm`` (median over fingers and 1.5 s segments of the true contact's span
    over the tip), ``omega_max`` (the object's peak angular speed, rad/s, after :data:`SETTLE`), ``slip_p90``
    (90th percentile tangential slip speed, mm/s) and ``contact_frac`` per finger."""
    from .metrics import rolling_distance

    R = np.asarray(truth["object_rot"])
    W = np.einsum("mij,mkj->mik", np.gradient(R, t, axis=0), R)
    w = np.linalg.norm(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1), axis=-1)[t >= t[0] + SETTLE]
    inc = np.asarray(truth["in_contact"], bool)
    roll = rolling_distance(truth)
    slip = np.asarray(truth["slip_speed"])[inc]
    held = set(truth.get("finger_gap", {}))
    free = [i for i in range(inc.shape[1]) if i not in held]
    lost = bool(free) and float(inc[t >= t[0] + SETTLE][:, free].mean(axis=0).min()) < GLITCH_CONTACT
    omax = float(w.max()) if len(w) else float("nan")
    return {"roll_mm": float(np.nanmedian(roll) * 1e3) if np.isfinite(roll).any() else float("nan"), "omega_max": omax,
            "slip_p90": float(np.percentile(slip, 90) * 1e3) if len(slip) else float("nan"), "contact_frac": inc.mean(axis=0).tolist(),
            "scene_glitch": bool(lost or omax > GLITCH_OMEGA)}


# ------------------------------------------------------------------------------------------------
# targets, summaries, table
# ------------------------------------------------------------------------------------------------
def targets(cell: Cell) -> dict:
    """The issue's targets for a cell: ``median_mm`` (1 without noise, 2 up to 1e-3 rad, 3 above), the
    coverage band, the confidently-wrong bound, and the detection targets that apply."""
    med = 1.0 if cell.noise == 0 else 2.0 if cell.noise <= 1e-3 + 1e-12 else 3.0
    t = {"median_mm": med, "coverage": (0.85, 0.99), "confident_wrong": 0.01, "false_alarm": 0.01}
    if cell.fingers == "never":
        t["never_out"] = 0.95
    if cell.fingers == "liftoff":
        if cell.lift_speed is None or cell.lift_speed >= 3e-3:
            t["liftoff_s"] = 0.1
        t["regain_s"] = 0.2
    if cell.fingers == "late":
        t["regain_s"] = 0.2
    return t


def summarize(cell: Cell, runs: list[dict]) -> dict:
    """Pooled figures of a cell over ``runs`` (records of :func:`run_metrics` with the arrays kept)."""
    if not runs:
        return {"cell": cell.name, "runs": 0}

    def cat(key):
        return np.concatenate([np.asarray(r[key]).ravel() for r in runs])

    mask = cat("mask")
    err = cat("err")
    e = err[mask & np.isfinite(err)]
    n_in = int(mask.sum())
    s = {"cell": cell.name, "runs": len(runs), "seeds": [r["seed"] for r in runs], "in_contact_samples": n_in,
             "in_contact_source": sorted({r["in_contact_source"] for r in runs})}
    s["median_mm"] = float(np.median(e) * 1e3) if len(e) else float("nan")
    s["p90_mm"] = float(np.percentile(e, 90) * 1e3) if len(e) else float("nan")
    s["no_estimate"] = float(1.0 - cat("has_estimate")[mask].mean()) if n_in else float("nan")
    s["coverage"] = float(cat("covered")[mask].mean()) if n_in else float("nan")
    s["confident_wrong"] = float(cat("confident_wrong")[mask].mean()) if n_in else float("nan")
    has_und = n_in and all("undetermined" in r for r in runs)
    und = cat("undetermined").astype(bool) if has_und else np.zeros_like(mask)
    s["undetermined"] = float(und[mask].mean()) if has_und else float("nan")
    det = mask & ~und
    s["coverage_determined"] = float(cat("covered")[det].mean()) if det.any() else float("nan")
    for key in ("fixed point", "facing grasp centre"):
        r = np.concatenate([np.asarray(x["ref_err"][key]).ravel() for x in runs])
        r = r[np.isfinite(r)]
        s[f"ref_{key.split()[0]}_mm"] = float(np.median(r) * 1e3) if len(r) else float("nan")
    s["worst_seed_median_mm"] = float(np.nanmax([r["median_mm"] for r in runs]))
    dets = [d for r in runs for d in r["detection"]]
    never = [d["out_frac"] for d in dets if d["never"]]
    s["never_out"] = float(np.mean(never)) if never else None
    lift = [x for d in dets for x in d["liftoff"]]
    regain = [x for d in dets for x in d["regain"]]
    s["liftoff_s"] = (float(np.median(lift)), float(np.max(lift)), len(lift)) if lift else None
    s["regain_s"] = (float(np.median(regain)), float(np.max(regain)), len(regain)) if regain else None
    fa = sum(d["false_alarm"] for d in dets)
    ns = sum(d["in_samples"] for d in dets)
    s["false_alarm"] = float(fa / ns) if ns else float("nan")
    fs = sum(d.get("slip_false_alarm", 0) for d in dets)
    nss = sum(d.get("slip_samples", 0) for d in dets)
    s["false_alarm_rolling"] = float((fa - fs) / (ns - nss)) if ns > nss else float("nan")
    s["slipping"] = float(nss / ns) if ns else float("nan")
    mo = sum(d.get("missed_out", 0) for d in dets)
    no = sum(d.get("out_samples", 0) for d in dets)
    s["out_seen"] = float(1.0 - mo / no) if no else None
    roll = [r["roll_mm"] for r in runs if np.isfinite(r.get("roll_mm", np.nan))]
    omega = [r["omega_max"] for r in runs if np.isfinite(r.get("omega_max", np.nan))]
    s["roll_mm"] = float(np.median(roll)) if roll else float("nan")
    s["scene_glitches"] = int(sum(bool(r.get("scene_glitch", False)) for r in runs))
    s["omega_max"] = float(np.max(omega)) if omega else float("nan")
    s["estimator_seconds"] = float(np.sum([r.get("estimator_seconds", 0.0) for r in runs]))
    s["log_seconds"] = float(np.sum([r["t"][-1] - r["t"][0] for r in runs]))
    s["unobservable"] = UNOBSERVABLE.get(cell.fingers)
    s["misses"] = _misses(cell, s)
    return s


def _misses(cell: Cell, s: dict) -> list[str]:
    """Each target the cell misses, with by how much."""
    t = targets(cell)
    out = []
    med = s["median_mm"]
    if not np.isfinite(med) or med > t["median_mm"]:
        out.append(f"median {med:.2f} mm > {t['median_mm']:g} mm (by {med - t['median_mm']:.2f} mm)")
    for key, name in (("ref_fixed_mm", "fixed point"), ("ref_facing_mm", "facing grasp centre")):
        if np.isfinite(s[key]) and not med < s[key]:
            out.append(f"median {med:.2f} mm not below the {name} reference {s[key]:.2f} mm")
    lo, hi = t["coverage"]
    cv = s["coverage"]
    if not (lo <= cv <= hi):
        out.append(f"coverage {100 * cv:.1f} % outside {100 * lo:.0f}-{100 * hi:.0f} %")
    if not s["confident_wrong"] <= t["confident_wrong"]:
        out.append(f"confidently wrong {100 * s['confident_wrong']:.1f} % > {100 * t['confident_wrong']:.0f} %")
    if not s["false_alarm"] <= t["false_alarm"]:
        out.append(f"false alarms {100 * s['false_alarm']:.1f} % > {100 * t['false_alarm']:.0f} %")
    if "never_out" in t:
        v = s["never_out"]
        if v is None or v < t["never_out"]:
            out.append(f"never-touching finger out {100 * (v or 0):.1f} % < {100 * t['never_out']:.0f} %")
    for key, name in (("liftoff_s", "lift-off delay"), ("regain_s", "contact delay")):
        if key in t:
            v = s[key]
            if v is None:
                out.append(f"{name}: no event in the truth")
            elif v[1] > t[key]:
                out.append(f"{name} max {_ms(v[1])} > {t[key] * 1e3:.0f} ms (median {_ms(v[0])}, {v[2]} events)")
    return out


def _ms(x: float) -> str:
    return "missed" if not np.isfinite(x) else f"{x * 1e3:.0f} ms"


def _delay(s: dict, t: dict, key: str) -> str:
    """A delay figure "median/max" in ms, marked if its max misses the target."""
    v = s[key]
    if v is None:
        return ""
    ok = key not in t or v[1] <= t[key]
    return f"{_ms(v[0]).replace(' ms', '')}/{_ms(v[1]).replace(' ms', '')}" + _mark(ok)


def _mark(ok: bool) -> str:
    return " " if ok else "✗"


def format_table(cells: list[Cell], summaries: dict, title: str) -> str:
    """The matrix as a text table: one row per cell (``summaries[cell.name]``), each figure followed by ✗
    where it misses its target; then the misses with by how much."""
    w = max([36] + [len(c.name) for c in cells])  # the cell column fits the longest name
    head = (
        f"{'cell':{w}s} {'runs':>4s} {'median':>7s} {'p90':>6s} {'fixed':>6s} {'facing':>6s} {'cover':>6s} {'c.wrong':>7s} {'undet':>5s} "
        f"{'n/a':>5s} {'never':>6s} {'lift-off ms':>13s} {'contact ms':>13s} "
        f"{'f.alarm':>7s} {'f.a.rol':>7s} {'slip':>5s} {'out':>5s} {'roll':>5s} {'ω max':>5s} {'glitch':>6s} {'s/s':>5s}"
    )
    unit = (
        f"{'':{w}s} {'':>4s} {'mm':>7s} {'mm':>6s} {'mm':>6s} {'mm':>6s} {'%':>6s} {'%':>7s} {'%':>5s} {'%':>5s} {'%out':>6s} "
        f"{'med / max':>13s} {'med / max':>13s} {'%':>7s} {'%':>7s} {'%':>5s} {'%seen':>5s} {'mm':>5s} {'rad/s':>5s} {'runs':>6s} {'':>5s}"
    )
    lines = [title, head, unit]
    notes = []
    for c in cells:
        s = summaries.get(c.name)
        if not s or not s.get("runs"):
            lines.append(f"{c.name:{w}s}    0  (no runs)")
            continue
        t = targets(c)
        med = s["median_mm"]
        ok_med = np.isfinite(med) and med <= t["median_mm"] and med < s["ref_fixed_mm"] and med < s["ref_facing_mm"]
        cv, cw, fa = s["coverage"], s["confident_wrong"], s["false_alarm"]
        never = (
            ""
            if s["never_out"] is None
            else f"{100 * s['never_out']:5.1f}"
            + ("u" if c.fingers in UNOBSERVABLE else _mark("never_out" not in t or s["never_out"] >= t["never_out"]))
        )

        speed = s["estimator_seconds"] / max(s["log_seconds"], 1e-9)
        out_seen = "" if s.get("out_seen") is None else f"{100 * s['out_seen']:5.1f}"
        lines.append(
            f"{c.name:{w}s} {s['runs']:4d} {med:6.2f}{_mark(ok_med)} {s['p90_mm']:6.2f} {s['ref_fixed_mm']:6.2f} {s['ref_facing_mm']:6.2f} "
            f"{100 * cv:5.1f}{_mark(t['coverage'][0] <= cv <= t['coverage'][1])} {100 * cw:6.1f}{_mark(cw <= t['confident_wrong'])} "
            f"{100 * s.get('undetermined', np.nan):5.1f} "
            f"{100 * s['no_estimate']:5.1f} {never:>6s} {_delay(s, t, 'liftoff_s'):>13s} {_delay(s, t, 'regain_s'):>13s} "
            f"{100 * fa:6.1f}{_mark(fa <= t['false_alarm'])} {100 * s.get('false_alarm_rolling', np.nan):7.1f} "
            f"{100 * s.get('slipping', np.nan):5.1f} {out_seen:>5s} "
            f"{s['roll_mm']:5.1f} {s['omega_max']:5.2f} {s['scene_glitches']:6d} {speed:5.1f}"
        )
        for m in s["misses"]:
            notes.append(f"  {c.name}: {m}")
    src = sorted({x for s in summaries.values() if s.get("runs") for x in s["in_contact_source"]})
    lines += [
        "",
        (
            f"errors over truly in-contact samples after {SETTLE:g} s, pooled over fingers and seeds; fixed / facing: the references "
            "(the run's mean true point; the tip point facing the grasp centre); cover: true point inside the reported 95 % region; "
            f"c.wrong: error > {CONF_ERROR * 1e3:g} mm and > {CONF_SIGMAS:g} reported std; undet: in-contact samples reported "
            "undetermined (may be anywhere on the tip's side: covered, never c.wrong); n/a: in-contact samples without an estimate; "
            "never: a never-touching finger's samples reported out (u: not judged, the case is unobservable: the finger follows "
            "the object at a constant gap, which moves it exactly as rolling on a parallel surface of the object would); "
            f"lift-off / contact: detection delays (held {HOLD * 1e3:.0f} ms); "
            "f.alarm: in-contact samples reported out (judged against the target); f.a.rol: the same over the in-contact samples "
            f"that roll (the tip's true slip speed <= {SLIP_SPEED * 1e3:g} mm/s; not judged), slip: the share of in-contact samples "
            "that slip (a slipping tip is not in rolling contact: its motion is inconsistent with the others'); "
            "out: truly out-of-contact "
            "samples (any finger, after the first 0.1 s of each lift-off) "
            "reported out (no target; a contact claimed that is not there); roll: median "
            "span of the true contact over the tip per 1.5 s; ω max: the object's peak "
            "angular speed; glitch: runs whose scene lost a contact it should "
            f"keep (in contact < {100 * GLITCH_CONTACT:.0f} %) or spun the object "
            f"(> {GLITCH_OMEGA:g} rad/s), counted, not left out; s/s: estimator seconds per second of log (machine-load dependent). "
            f"Contact presence from result.{'/'.join(src) or '?'}. "
            "✗: misses its target (median: <= 1 / 2 / 3 mm at noise 0 / <= 1e-3 / 2e-3 rad and below both references; coverage 85-99 %; "
            "c.wrong <= 1 %; never >= 95 %; lift-off <= 100 ms at >= 3 mm/s; contact <= 200 ms; false alarms <= 1 %)."
        ),
    ]
    if notes:
        lines += ["", "misses:"] + notes
    return "\n".join(lines)


def _plot_worst(cell: Cell, runs: list[dict], out: Path) -> Path:
    """Error over time with the reported 2-sigma band along the error, and the truth / reported contact, for
    the cell's worst seed (highest median error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = max(runs, key=lambda x: np.nan_to_num(x["median_mm"], nan=1e9))
    names, t = r["finger_names"], r["t"]
    n = len(names)
    fig, axs = plt.subplots(2, n, figsize=(3.6 * n, 5.2), sharex=True, squeeze=False, gridspec_kw={"height_ratios": (3, 1)})
    for i, f in enumerate(names):
        ax = axs[0, i]
        err = np.where(r["truth_in"][:, i], r["err"][:, i], np.nan) * 1e3
        ax.plot(t, err, lw=1.0, label="error")
        ax.plot(t, 2 * r["sigma"][:, i] * 1e3, lw=0.8, ls="--", label="2 σ along the error")
        for key, ls in (("fixed point", ":"), ("facing grasp centre", "-.")):
            ax.plot(t, r["ref_err"][key][:, i] * 1e3, lw=0.7, ls=ls, label=key)
        ax.set_title(f, fontsize=9)
        ax.set_ylim(0, max(5.0, float(np.nanpercentile(err, 95)) * 1.3) if np.isfinite(err).any() else 5.0)
        a2 = axs[1, i]
        a2.step(t, r["truth_in"][:, i] + 0.05, where="post", lw=1.0, label="truth in contact")
        a2.step(t, r["reported_in"][:, i] - 0.05, where="post", lw=1.0, label="reported")
        a2.set_yticks([0, 1])
        a2.set_xlabel("t [s]")
    axs[0, 0].set_ylabel("contact point error [mm]")
    axs[0, 0].legend(fontsize=6)
    axs[1, 0].legend(fontsize=6)
    fig.suptitle(f"{cell.name} (seed {r['seed']}: median {r['median_mm']:.2f} mm)", fontsize=10)
    fig.tight_layout()
    path = out / f"worst_{''.join(ch if ch.isalnum() else '_' for ch in cell.name)}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _badness(s: dict) -> float:
    """How badly a cell misses (for choosing which to plot): median over its target, plus the confidently
    wrong fraction."""
    return (
        float(np.nan_to_num(s.get("median_mm", np.nan), nan=1e3))
        + 100 * float(np.nan_to_num(s.get("confident_wrong", 0.0)))
        + 10 * len(s.get("misses", []))
    )


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def run_matrix(out_dir, cells: list[Cell] | None = None, seeds=TUNING_SEEDS + HELD_OUT_SEEDS, duration: float = 5.0, workers: int = 2,
               overwrite: bool = False, plots: int = 4, progress: bool = True, method: str = "window") -> str:
    """Run ``cells`` (default :func:`default_cells`) over ``seeds`` (``workers`` processes, one task per
    scene and seed), and write ``matrix.txt`` (the table, tuning and held-out seeds apart), ``matrix.json``
    (summaries per split and per-run figures) and ``worst_<cell>.png`` (the ``plots`` worst held-out cells, or
    tuning cells if no held-out seed ran) into ``out_dir`` (refused if not empty unless ``overwrite``). The
    table and the JSON are rewritten after every task (marked partial), so an interrupted run leaves what
    it measured. Progress on stderr. Returns the table text."""
    cells = list(cells) if cells is not None else default_cells()
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        raise InputError("run_matrix: cell names must be unique")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise InputError("run_matrix: no seeds")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise InputError(f"run_matrix: {str(out)!r} exists and is not empty (pass overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    groups: dict = {}
    for c in cells:
        groups.setdefault(c.sim_key(), []).append(c)
    tasks = [(g, s) for s in seeds for g in groups.values()]  # seed-major: a partial run has every cell on fewer seeds
    records: list = []
    t0 = time.perf_counter()
    splits = {"tuning": [s for s in seeds if s in TUNING_SEEDS], "held out": [s for s in seeds if s not in TUNING_SEEDS]}

    def write(final: bool) -> str:
        done = sorted({r["seed"] for r in records})
        summaries, texts = {}, []
        for split, ss in splits.items():
            if not ss:
                continue
            summ = {c.name: summarize(c, [r for r in records if r["cell"] == c.name and r["seed"] in ss]) for c in cells}
            summaries[split] = summ
            state = "" if final else f" [partial: {len(records)} of {sum(len(g) for g, _ in tasks)} runs, seeds with runs {done}]"
            texts.append(
                format_table(
                    cells,
                    summ,
                    f"== {split} seeds {ss} ({duration:g} s of log per run, method {method}, default settings, no noise hint){state} ==",
                )
            )
        text = "\n\n".join(texts)
        (out / "matrix.txt").write_text(text + "\n")
        keys = (
            "cell",
            "seed",
            "median_mm",
            "roll_mm",
            "omega_max",
            "scene_glitch",
            "slip_p90",
            "contact_frac",
            "sim_seconds",
            "estimator_seconds",
            "samples",
            "in_contact_source",
            "events",
            "detection",
            "noise_model",
            "unobservable",
        )
        per_run = [{k: v for k, v in r.items() if k in keys} for r in records]
        doc = {
            "cells": [asdict(c) for c in cells],
            "seeds": seeds,
            "duration": duration,
            "method": method,
            "settle": SETTLE,
            "complete": final,
            "summaries": summaries,
            "runs": per_run,
            "wall_seconds": time.perf_counter() - t0,
        }
        (out / "matrix.json").write_text(json.dumps(_jsonable(doc), indent=1) + "\n")
        return text

    def note(done, recs):
        write(False)
        if progress:
            el = time.perf_counter() - t0
            rest = el / done * (len(tasks) - done)
            msg = ", ".join(f"{r['cell']} s{r['seed']} {r['median_mm']:.2f} mm" for r in recs)
            print(f"[{done}/{len(tasks)}] {el:.0f} s elapsed, ~{rest:.0f} s left: {msg}", file=sys.stderr, flush=True)

    if workers > 1 and len(tasks) > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = [ex.submit(run_cell_group, g, s, duration, method) for g, s in tasks]
            for k, f in enumerate(as_completed(futs), 1):
                recs = f.result()
                records += recs
                note(k, recs)
    else:
        for k, (g, s) in enumerate(tasks, 1):
            recs = run_cell_group(g, s, duration, method)
            records += recs
            note(k, recs)
    text = write(True)
    split = "held out" if splits["held out"] else "tuning"
    summ = {c.name: summarize(c, [r for r in records if r["cell"] == c.name and r["seed"] in splits[split]]) for c in cells}
    for c in sorted(cells, key=lambda c: -_badness(summ[c.name]))[:plots]:
        runs = [r for r in records if r["cell"] == c.name and r["seed"] in splits[split]]
        if runs:
            _plot_worst(c, runs, out)
    return text


def select_cells(names: str | None = None, quick: bool = False) -> list[Cell]:
    """Cells by comma-separated names (of :func:`default_cells` and :func:`quick_cells`); None: all of
    :func:`default_cells` (``quick``: :func:`quick_cells`). Raises InputError on unknown names."""
    if not names:
        return quick_cells() if quick else default_cells()
    known = {c.name: c for c in default_cells() + quick_cells()}
    want = [w.strip() for w in names.split(",") if w.strip()]
    bad = [w for w in want if w not in known]
    if bad:
        raise InputError(f"cells: unknown cell(s) {bad}; known: {', '.join(sorted(known))}")
    return [known[w] for w in want]


def run_matrix_cli(out_dir, quick: bool = False, seeds: str | None = None, cells: str | None = None, overwrite: bool = False) -> str:
    """``kincontact validate --matrix``: :func:`run_matrix` with ``seeds`` / ``cells`` as comma-separated
    text (``quick``: :func:`quick_cells`, seeds 0 and 5, 3.5 s runs). Raises InputError on unknown cells or
    bad seeds."""
    chosen = select_cells(cells, quick)
    sd: tuple = (0, 5) if quick else TUNING_SEEDS + HELD_OUT_SEEDS
    if seeds:
        try:
            sd = tuple(int(s) for s in seeds.split(",") if s.strip())
        except ValueError:
            raise InputError(f"--seeds: expected comma-separated integers, got {seeds!r}") from None
        if not sd or min(sd) < 0:
            raise InputError(f"--seeds: expected comma-separated integers >= 0, got {seeds!r}")
    return run_matrix(out_dir, chosen, sd, duration=3.5 if quick else 5.0, overwrite=overwrite, progress=True)
