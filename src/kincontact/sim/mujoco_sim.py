"""The validation's simulation loop: the Allegro hand of :mod:`kincontact.sim.mujoco_scene` moved by a drive
of :mod:`kincontact.sim.drives`, stepped in MuJoCo, logged as a joint log with contact ground truth.

**Logs**: joint position / velocity sensors at ``rate`` Hz (``JointLog``); ground truth from
``d.contact``: the contact point (MuJoCo's midpoint moved by half the penetration to the tip surface) in
tip coordinates and world, the tip's outward normal, penetration ``-dist``, the tangential slip velocity
of the object relative to the tip at the contact, and an in-contact mask.

Needs ``kincontact[mujoco]``.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..logs import JointLog
from .drives import (
    FOLLOW_DRIVE_HAND_MOTION,
    FOLLOW_DRIVE_HANDS,
    FOLLOW_DRIVE_MOTION,
    FOLLOW_DRIVE_SCENE,
    HAND_DRIVE_SCENE,
    follow_trajectory,
    hand_trajectory,
)
from .mujoco_scene import ALLEGRO_OBJECT_POS, HANDS, build_scene, hand_coordinates, restore_precision, set_hand_q

__all__ = [
    "LAND_RAMP",
    "simulate_allegro",
]

#: after a finger's desired gap reaches 0 on the way in (renewed or late contact), its grip force ramps in over
#: this long (s)
LAND_RAMP = 0.1

def simulate_allegro(
    object: str = "sphere",
    duration: float = 8.0,
    seed: int = 0,
    encoder_noise: float = 0.0,
    progress: bool = True,
    rate: float = 200.0,
    settle: float = 1.0,
    segment: float = 1.5,
    amplitude: float | None = None,
    shift: float | None = None,
    cutoff_hz: float = 10.0,
    drive: str = "follow",
    roll_angle: float = 0.2,
    counter: float = 0.5,
    rot_weight: float = 0.03,
    ramp: float = 0.5,
    freqs=(0.5, 1.0),
    null_roll: float = 0.0,
    null_freq: float = 0.7,
    finger_gap: dict | None = None,
    finger_idle: dict | None = None,
    pivot: float = 0.0,
    hand: str = "allegro",
    **scene_kw,
) -> tuple[JointLog, dict]:
    """Simulate a hand (the Allegro; ``hand="dlr"``: the built-in DLR-Hand-II-like hand, follow drive only, scene
    and motion defaults :data:`FOLLOW_DRIVE_HANDS`, :data:`FOLLOW_DRIVE_HAND_MOTION`) holding a moving object;
    return the joint log and the ground truth.

    ``drive="follow"`` (default): the object moved by a soft weld to a mocap body along a figure-eight
    rotation, the servo targets following by rolling without slip (:func:`follow_trajectory`:
    ``amplitude`` = rotation amplitudes (rad) about ``e1, e2``, ``freqs`` (Hz, the second twice the first:
    a figure eight), ``shift`` = translation amplitudes (m) along ``e1, e2`` and the grasp axis, defaults per
    object :data:`FOLLOW_DRIVE_MOTION`; ``ramp`` s ramp-in; ``null_roll`` rad of extra tip rolling in the
    fingers' null space at ``null_freq`` Hz, off by default: it costs large joint motions; scene options
    :data:`FOLLOW_DRIVE_SCENE`, overridable by keywords).
    ``drive="hand"``: the fingers roll the free object between the tips (:func:`hand_trajectory`:
    ``roll_angle`` rad per segment, tip counter-rotation ``counter``, orientation weight ``rot_weight`` m/rad,
    ``ramp`` s still after the settle; scene options :data:`HAND_DRIVE_SCENE`, overridable by keywords).
    ``segment_index`` counts ``segment``-s segments from the start of the motion (``settle`` for the follow
    drive, ``settle + ramp`` for the hand drive).
    The first ``settle`` s (fingers closing onto the held object) are simulated but not logged.
    ``encoder_noise`` (rad, std) is added to the logged angles; with noise the logged velocities are
    derived from the noisy angles as from encoders (:func:`kincontact.signals.joint_velocities`, zero-phase
    Butterworth low-pass at ``cutoff_hz`` + spline derivative), without noise they are MuJoCo's joint
    velocity sensors. Further keywords go to :func:`build_scene` (e.g. ``size``: the object's size, m).
    ``pivot`` (follow drive): the rotation's centre on the line from the object centre (0) to the thumb's
    contact (1).
    ``finger_gap`` (follow drive): ``{finger index: [(t, gap), ...]}``, breakpoints of a piecewise-linear
    desired gap (m) between that tip and the object over log time ``t`` (s; constant before the first and
    after the last breakpoint, so a breakpoint at ``t <= 0`` holds through the settle): ``[(0, 0.015)]`` a
    finger that never touches; ``[(1.5, 0), (1.8, 0.009), (2.3, 0.009), (2.6, 0)]`` a lift-off at 30 mm/s
    and renewed contact; ``[(1.5, 0.01), (2.5, 0)]`` a late contact at 10 mm/s. The finger's grip force is
    released over the first 0.5 mm of a lift, absent on the way in and ramped in over :data:`LAND_RAMP` s
    after the desired gap reaches 0.
    ``finger_idle`` (follow drive): ``{finger index: [(t0, t1), ...]}``, log-time intervals (s, ``t1`` may be
    inf) in which that finger is idle: its servo target held fixed (no following, no grip force). A finger
    with a gap that keeps following the object moves as if it rolled on a parallel surface of the object
    (unobservable from joint angles); an idle one does not: ``finger_gap={2: [(0, 0.015)]}`` with
    ``finger_idle={2: [(0, inf)]}`` closes to 15 mm during the settle and then stays put.

    Truth (arrays with the logged sample axis first, fingers second, ``n`` = 4 for the Allegro, 3 for the DLR-like hand):
    ``in_contact (m, n)``, ``contact_point_tip (m, n, 3)`` (on the tip surface, tip coordinates, m),
    ``contact_point_world (m, n, 3)``, ``normal_world (m, n, 3)`` (tip's outward normal),
    ``normal_tip (m, n, 3)``, ``penetration (m, n)`` (m), ``slip_velocity (m, n, 3)`` (tangential
    velocity of the object relative to the tip at the contact, world, m/s), ``slip_speed (m, n)``,
    ``object_pos (m, 3)``, ``object_rot (m, 3, 3)``, ``tip_pos``/``tip_rot`` (MuJoCo's), ``q_true``,
    ``qd_true``, ``segment_index (m,)``, ``gap_target (m, n)`` (the desired gaps of ``finger_gap``, m),
    ``idle (m, n)`` (``finger_idle``); and facts: ``finger_names``, ``object``, ``half_extents``, ...
    Missing contacts are NaN.
    """
    from ..hands.adapters import require

    mujoco = require("mujoco", "mujoco")
    if drive not in ("follow", "hand"):
        raise InputError(f"drive: expected 'follow' or 'hand', got {drive!r}")
    if hand not in HANDS:
        raise InputError(f"hand: expected one of {', '.join(HANDS)}, got {hand!r}")
    if drive == "hand" and hand != "allegro":
        raise InputError("drive='hand': only with the Allegro")
    if drive == "hand":
        scene_kw = {**HAND_DRIVE_SCENE, **scene_kw}
    else:
        scene_kw = {**FOLLOW_DRIVE_SCENE, **FOLLOW_DRIVE_HANDS.get(hand, {}), **scene_kw}
    xml, info = build_scene(object, hand=hand, **scene_kw)
    n = len(info["tip_geoms"])
    gaps = None
    if finger_gap:
        if drive != "follow":
            raise InputError("finger_gap: only with drive='follow'")
        bps = {int(i): np.asarray(v, float).reshape(-1, 2) for i, v in finger_gap.items()}

        def _gaps(t):
            # desired gap, its rate, and the grip force fraction: released over the first 0.5 mm of a lift (the
            # tip leaves when the force is gone), none while approaching, then ramped in over LAND_RAMP s after
            # touching (a force already pushing on the way in would throw the tip at the object at ~20x the speed)
            want, rate, force = np.zeros(n), np.zeros(n), np.ones(n)
            for i, bp in bps.items():
                tl = t - settle
                want[i] = np.interp(tl, bp[:, 0], bp[:, 1])
                k = np.searchsorted(bp[:, 0], tl, side="right")
                if 0 < k < len(bp):
                    rate[i] = (bp[k, 1] - bp[k - 1, 1]) / max(bp[k, 0] - bp[k - 1, 0], 1e-9)
                force[i] = np.clip(1.0 - want[i] / 0.5e-3, 0.0, 1.0)
                if rate[i] < 0:
                    force[i] = 0.0
                landed = [j for j in range(1, k) if bp[j, 1] <= 0 < bp[j - 1, 1]]
                if landed and want[i] <= 0:
                    force[i] = min(force[i], float(np.clip((tl - bp[landed[-1], 0]) / LAND_RAMP, 0.0, 1.0)))
            return want, rate, force

        gaps = _gaps
    idle = None
    if finger_idle:
        if drive != "follow":
            raise InputError("finger_idle: only with drive='follow'")
        spans = {int(i): np.asarray(v, float).reshape(-1, 2) for i, v in finger_idle.items()}

        def _idle(t):
            out = np.zeros(n, bool)
            for i, sp in spans.items():
                out[i] = bool(np.any((sp[:, 0] <= t - settle) & (t - settle < sp[:, 1])))
            return out

        idle = _idle
    m = mujoco.MjModel.from_xml_string(xml)
    if hand == "allegro":
        restore_precision(m)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    if drive == "follow":
        motion_kw = {**FOLLOW_DRIVE_MOTION.get(object, {}), **FOLLOW_DRIVE_HAND_MOTION.get(hand, {})}
        amp = motion_kw.get("amplitude", 0.3) if amplitude is None else amplitude
        sh = motion_kw.get("shift", 0.0) if shift is None else shift
        pose, ctrl_fn, motion = follow_trajectory(
            m,
            info,
            duration,
            rng,
            settle,
            amp,
            freqs,
            sh,
            null_roll,
            null_freq,
            ramp,
            info.get("grip_force"),
            info["kp"],
            info["kv"],
            pivot=pivot,
            gaps=gaps,
            idle=idle,
        )
        seg_start = settle
        nseg = int(np.ceil(max(duration - settle, 1e-9) / segment))
        segs = [(motion["e1"], float(np.max(amp)), np.zeros(3)) for _ in range(nseg)]
    else:
        ctrl_fn, segs = hand_trajectory(
            m, info, duration, rng, settle, segment, roll_angle, ramp, counter, rot_weight, info.get("grip_force"), info["kp"]
        )
        seg_start = settle + ramp

        def pose(t):
            return ALLEGRO_OBJECT_POS.copy(), np.array([1.0, 0, 0, 0])
    nj = len(info["joints"])
    hc = hand_coordinates(m, info)
    # start slightly open, servo towards the squeezed grasp
    set_hand_q(d, hc, info["grasp"] - 0.05 * np.asarray(info["flex"], float))
    tip_bodies = [m.body(b).id for b in info["tip_bodies"]]
    d.ctrl[:] = info["ctrl"]
    mujoco.mj_forward(m, d)
    tip_geoms = [m.geom(g).id for g in info["tip_geoms"]]
    obj_geom = m.geom("object_geom").id
    obj_body = m.body("object").id
    mocap = m.body_mocapid[m.body("target").id]
    dt = m.opt.timestep
    every = max(1, int(round(1.0 / (rate * dt))))
    nsteps = int(round(duration / dt))
    rec = {k: [] for k in ("t", "gap", "idle", "cpl", "q", "qd", "pt", "pw", "nw", "pen", "slip", "inc", "op", "oR", "tp", "tR")}
    jp1, jr1, jp2, jr2 = (np.zeros((3, m.nv)) for _ in range(4))
    it = range(nsteps)
    if progress:
        try:
            from tqdm import tqdm

            # disable=None: no bar when stderr is not a terminal
            it = tqdm(it, desc=f"MuJoCo {hand} + {object}", unit="step", mininterval=0.5, disable=None)
        except ImportError:
            pass
    for k in it:
        t = k * dt
        p, q = pose(t)
        d.mocap_pos[mocap] = p
        d.mocap_quat[mocap] = q
        d.ctrl[:] = ctrl_fn(t)
        mujoco.mj_step(m, d)
        t = (k + 1) * dt
        if t < settle - 1e-12 or (k + 1) % every:
            continue
        rec["t"].append(t)
        rec["gap"].append(gaps(t)[0] if gaps is not None else np.zeros(n))
        rec["idle"].append(idle(t) if idle is not None else np.zeros(n, bool))
        qj = d.qpos[hc["jq"]]
        rec["cpl"].append(max([abs(d.qpos[a] - (r * qj[k] + o)) for a, k, r, o in hc["cq"]], default=0.0))
        rec["q"].append(d.sensordata[:nj].copy())
        rec["qd"].append(d.sensordata[nj : 2 * nj].copy())
        rec["op"].append(d.xpos[obj_body].copy())
        rec["oR"].append(d.xmat[obj_body].reshape(3, 3).copy())
        TR = np.array([d.xmat[b].reshape(3, 3) for b in tip_bodies])
        TP = np.array([d.xpos[b] for b in tip_bodies])
        rec["tp"].append(TP)
        rec["tR"].append(TR)
        pt = np.full((n, 3), np.nan)
        pw = np.full((n, 3), np.nan)
        nw = np.full((n, 3), np.nan)
        pen = np.full(n, np.nan)
        slip = np.full((n, 3), np.nan)
        inc = np.zeros(n, bool)
        best = np.full(n, np.inf)
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if obj_geom not in (g1, g2):
                continue
            other = g2 if g1 == obj_geom else g1
            if other not in tip_geoms:
                continue
            i = tip_geoms.index(other)
            if c.dist >= best[i]:
                continue
            best[i] = c.dist
            nrm = np.array(c.frame[:3])  # from geom1 to geom2
            n_tip = nrm if g1 == other else -nrm
            x = np.array(c.pos) + n_tip * (-c.dist) / 2.0  # midpoint -> the tip's surface
            pw[i] = x
            nw[i] = n_tip
            pt[i] = TR[i].T @ (x - TP[i])
            pen[i] = -c.dist
            inc[i] = True
            mujoco.mj_jac(m, d, jp1, jr1, np.array(c.pos), obj_body)
            mujoco.mj_jac(m, d, jp2, jr2, np.array(c.pos), tip_bodies[i])
            v = (jp1 - jp2) @ d.qvel
            slip[i] = v - n_tip * (n_tip @ v)
        rec["pt"].append(pt)
        rec["pw"].append(pw)
        rec["nw"].append(nw)
        rec["pen"].append(pen)
        rec["slip"].append(slip)
        rec["inc"].append(inc)
    A = {k: np.array(v) for k, v in rec.items()}
    t_log = A["t"] - A["t"][0]
    q_true, qd_true = A["q"], A["qd"]
    q_log, qd_log = q_true, qd_true
    if encoder_noise > 0:
        q_log = q_true + rng.normal(scale=encoder_noise, size=q_true.shape)
        from ..signals import joint_velocities

        qd_log = joint_velocities(t_log, q_log, cutoff_hz=cutoff_hz)
    seg_idx = np.clip(((A["t"] - seg_start) // segment).astype(int), 0, max(len(segs) - 1, 0))
    normal_tip = np.einsum("mfji,mfj->mfi", A["tR"], A["nw"])
    truth = dict(
        in_contact=A["inc"],
        contact_point_tip=A["pt"],
        contact_point_world=A["pw"],
        normal_world=A["nw"],
        normal_tip=normal_tip,
        penetration=A["pen"],
        slip_velocity=A["slip"],
        slip_speed=np.linalg.norm(A["slip"], axis=-1),
        object_pos=A["op"],
        object_rot=A["oR"],
        tip_pos=A["tp"],
        tip_rot=A["tR"],
        q_true=q_true,
        qd_true=qd_true,
        segment_index=seg_idx,
        gap_target=A["gap"],
        idle=A["idle"],
    )
    facts = dict(
        finger_names=tuple(info["finger_names"]),
        hand=hand,
        coupling_error_max=float(A["cpl"].max()) if len(A["cpl"]) else 0.0,
        object=object,
        half_extents=info["half_extents"],
        size=info["shape"][1],
        finger_gap={int(k): [tuple(map(float, b)) for b in v] for k, v in (finger_gap or {}).items()},
        finger_idle={int(k): [tuple(map(float, b)) for b in v] for k, v in (finger_idle or {}).items()},
        tip_radius=float(info["tip_radius"]),
        segments=[(a.tolist(), float(g), s.tolist()) for a, g, s in segs],  # pyright: ignore[reportAttributeAccessIssue]  # arrays
        timestep=dt,
        rate=1.0 / (every * dt),
        encoder_noise=float(encoder_noise),
        cutoff_hz=float(cutoff_hz) if encoder_noise > 0 else None,
    )
    log = JointLog(t_log, tuple(info["joints"]), q_log, qd_log, dict(truth))
    return log, {**truth, **facts}
