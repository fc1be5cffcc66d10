"""From a joint log to contact estimates: the path ``kincontact observe`` takes, as one function.

Joint log (angles, optional velocities) → velocities derived where missing → measurement noise (the
user's hint, or estimated from the data: :mod:`kincontact.noise`) → fingertip log with twist covariances
(:meth:`kincontact.hands.base.Hand.fingertip_log`) → estimator (:func:`kincontact.estimate_window` or
:func:`kincontact.observe`). The validation and the command line both call :func:`estimate_joint_log`, so
what is validated is what a user runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._validate import check_instance, check_options
from .errors import InputError
from .hands.base import Hand
from .logs import FingertipLog, JointLog
from .noise import JointNoise, estimate_joint_noise
from .scene import Scene

if TYPE_CHECKING:  # the estimators (and scipy.stats) load only when one runs
    from .observer import ObserverResult

__all__ = ["PipelineOptions", "joint_fingertip_log", "estimate_joint_log", "estimate_fingertip_log"]

METHODS = ("window", "observer")


@dataclass(frozen=True)
class PipelineOptions:
    """How a joint log is turned into a fingertip log (all optional hints; None: from the data)."""

    joint_noise: float | None = None
    """Standard deviation of the joint-angle noise (rad); None: estimated from the log."""
    velocity_noise: float | None = None
    """Standard deviation of measured joint velocities (rad/s); None: estimated from the log."""
    cutoff: float | None = None
    """Low-pass cutoff (Hz) for velocities derived from the angles; None: central differences."""
    cross_check: bool = True
    """Cross-check the run by a second one on the log played backwards (:mod:`kincontact.crosscheck`):
    the covariances are calibrated by, and widened to cover, the two runs' disagreement. Twice the
    computation; off: the estimator's own covariances."""
    parallel: bool = True
    """Run the backward pass in a second process beside the forward one (where the platform forks, the
    machine has two cores or more and no other thread runs): the same numbers in about half the wall-clock time."""

    def __post_init__(self):
        check_options(self)


def joint_fingertip_log(hand: Hand, log: JointLog, options: PipelineOptions | None = None) -> tuple[FingertipLog, JointNoise]:
    """The fingertip log of a joint log with its twist covariance, and the noise model used.

    Velocities missing from the log are derived (:func:`kincontact.signals.joint_velocities`). The joint-angle and
    velocity noise are the hints of ``options`` where given, else estimated from the log
    (:func:`kincontact.noise.estimate_joint_noise`); both are propagated into ``twist_cov``.
    """
    from .signals import joint_velocities

    check_instance(hand, Hand, "hand")
    check_instance(log, JointLog, "joint log")
    opt = PipelineOptions() if options is None else check_instance(options, PipelineOptions, "options")
    for name in ("joint_noise", "velocity_noise", "cutoff"):
        v = getattr(opt, name)
        if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and 0 < v < 1e3):
            raise InputError(f"{name}: expected a positive number, got {v!r}")
    derived = log.qd is None
    if derived:
        if opt.velocity_noise is not None:
            raise InputError("the log has no velocities; give the joint-angle noise (joint_noise, --joint-noise) instead of velocity_noise")
        log = JointLog(log.t, log.joint_names, log.q, joint_velocities(log.t, log.q, opt.cutoff), log.truth)
    elif opt.cutoff is not None:
        raise InputError("the log carries measured velocities; cutoff (--cutoff) applies to derived velocities only")
    idx = [log.joint_names.index(j) if j in log.joint_names else -1 for j in hand.joint_names]
    missing = [j for j, k in zip(hand.joint_names, idx) if k < 0]
    if missing:
        raise InputError(f"joint log: joints of the hand missing from the log: {missing} (log has {list(log.joint_names)})")
    noise = estimate_joint_noise(log.t, log.q[:, idx], log.qd[:, idx], derived=derived, cutoff=opt.cutoff,
                                 joint_noise=opt.joint_noise, velocity_noise=opt.velocity_noise)
    flog = hand.fingertip_log(log, joint_cov=noise.qd_var, q_cov=noise.q_var)
    return flog, noise


def _run(method: str, log: FingertipLog, scene: Scene, guess=None, progress: bool = False) -> "ObserverResult":
    """One estimator run (:func:`estimate_fingertip_log`)."""
    if method == "window":
        from .window import estimate_window

        return estimate_window(log, scene, u0=guess, progress=progress)
    from .observer import observe

    return observe(log, scene, u0=guess, progress=progress)


def _second_process():
    """A one-worker process pool that forks this process, or None where that is not available or not safe: no
    fork, one core, a daemonic worker (which may not have children), or other threads running (a lock one of
    them holds at the fork would stay held in the child: e.g. a ROS node's executor)."""
    import multiprocessing as mp
    import os
    import threading

    if (os.cpu_count() or 1) < 2 or "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
        return None
    if threading.active_count() > 1:
        return None
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(1, mp_context=mp.get_context("fork"))


def estimate_fingertip_log(
    flog: FingertipLog, scene: Scene, method: str = "window", u0=None, progress: bool = False, cross_check: bool = True,
    parallel: bool = True,
) -> "ObserverResult":
    """Run the estimator ``method`` ("window": :func:`kincontact.estimate_window`, "observer":
    :func:`kincontact.observe`) on a fingertip log whose fingers match ``scene``; ``cross_check``: and a
    second run on the log played backwards (:mod:`kincontact.crosscheck`), in a second process when
    ``parallel`` and the machine allows (:attr:`PipelineOptions.parallel`; the same numbers either way)."""
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if not cross_check:
        return _run(method, flog, scene, u0, progress)
    from .crosscheck import cross_check as check
    from .crosscheck import reversed_log, reversed_result

    back = reversed_log(flog)
    pool = _second_process() if parallel else None
    if pool is None:
        fwd = _run(method, flog, scene, u0, progress)
        bwd = _run(method, back, scene)
    else:
        with pool:
            job = pool.submit(_run, method, back, scene)
            fwd = _run(method, flog, scene, u0, progress)
            bwd = job.result()
    return check(fwd, reversed_result(bwd, flog.t), scene)


def estimate_joint_log(
    hand: Hand,
    log: JointLog,
    *,
    fingers: list[str] | None = None,
    method: str = "window",
    options: PipelineOptions | None = None,
    u0=None,
    progress: bool = False,
) -> "ObserverResult":
    """Contact estimates for a joint log on ``hand`` (the default path of ``kincontact observe``).

    ``fingers``: the hand's fingers to estimate (default: every tip the hand lists); ``u0 (n, 2)``: optional
    initial chart parameters (rad). ``result.init["noise"]`` holds the noise model used (what was given,
    what was estimated).
    """
    flog, noise = joint_fingertip_log(hand, log, options)
    scene = Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    if fingers is not None:
        scene = scene.select(fingers)
        flog = flog.select(fingers)
    opt = options or PipelineOptions()
    res = estimate_fingertip_log(flog, scene, method, u0=u0, progress=progress, cross_check=opt.cross_check, parallel=opt.parallel)
    res.init["noise"] = noise.describe()
    return res
