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
from .drives import FOLLOW_DRIVE_MOTION, FOLLOW_DRIVE_SCENE, HAND_DRIVE_SCENE, follow_trajectory, hand_trajectory
from .mujoco_scene import ALLEGRO_OBJECT_POS, TIP_LINKS, TIP_RADIUS, build_scene, restore_precision

__all__ = [
    "simulate_allegro",
]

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
    pivot: float = 0.0,
    **scene_kw,
) -> tuple[JointLog, dict]:
    """Simulate the Allegro hand holding a moving object; return the joint log and the ground truth.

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
    and renewed contact; ``[(1.5, 0.01), (2.5, 0)]`` a late contact at 10 mm/s.

    Truth (arrays with the logged sample axis first, fingers second, ``n = 4``):
    ``in_contact (m, n)``, ``contact_point_tip (m, n, 3)`` (on the tip surface, tip coordinates, m),
    ``contact_point_world (m, n, 3)``, ``normal_world (m, n, 3)`` (tip's outward normal),
    ``normal_tip (m, n, 3)``, ``penetration (m, n)`` (m), ``slip_velocity (m, n, 3)`` (tangential
    velocity of the object relative to the tip at the contact, world, m/s), ``slip_speed (m, n)``,
    ``object_pos (m, 3)``, ``object_rot (m, 3, 3)``, ``tip_pos``/``tip_rot`` (MuJoCo's), ``q_true``,
    ``qd_true``, ``segment_index (m,)``, ``gap_target (m, n)`` (the desired gaps of ``finger_gap``, m); and facts: ``finger_names``,
    ``object``, ``half_extents``, ...
    Missing contacts are NaN.
    """
    from ..hands.adapters import require

    mujoco = require("mujoco", "mujoco")
    if drive not in ("follow", "hand"):
        raise InputError(f"drive: expected 'follow' or 'hand', got {drive!r}")
    if drive == "hand":
        scene_kw = {**HAND_DRIVE_SCENE, **scene_kw}
    else:
        scene_kw = {**FOLLOW_DRIVE_SCENE, **scene_kw}
    xml, info = build_scene(object, **scene_kw)
    gaps = None
    if finger_gap:
        if drive != "follow":
            raise InputError("finger_gap: only with drive='follow'")
        bps = {int(i): np.asarray(v, float).reshape(-1, 2) for i, v in finger_gap.items()}

        def _gaps(t):
            want, rate = np.zeros(len(TIP_LINKS)), np.zeros(len(TIP_LINKS))
            for i, bp in bps.items():
                tl = t - settle
                want[i] = np.interp(tl, bp[:, 0], bp[:, 1])
                k = np.searchsorted(bp[:, 0], tl, side="right")
                if 0 < k < len(bp):
                    rate[i] = (bp[k, 1] - bp[k - 1, 1]) / max(bp[k, 0] - bp[k - 1, 0], 1e-9)
            return want, rate

        gaps = _gaps
    m = mujoco.MjModel.from_xml_string(xml)
    restore_precision(m)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    if drive == "follow":
        amp = FOLLOW_DRIVE_MOTION.get(object, {}).get("amplitude", 0.3) if amplitude is None else amplitude
        sh = FOLLOW_DRIVE_MOTION.get(object, {}).get("shift", 0.0) if shift is None else shift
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
    nj = 16
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    # start slightly open, servo towards the squeezed grasp
    d.qpos[jq] = info["grasp"] - 0.05 * (np.arange(16) % 4 != 0)
    tip_bodies = [m.body(b).id for b in TIP_LINKS]
    d.ctrl[:] = info["ctrl"]
    mujoco.mj_forward(m, d)
    tip_geoms = [m.geom(g).id for g in info["tip_geoms"]]
    obj_geom = m.geom("object_geom").id
    obj_body = m.body("object").id
    mocap = m.body_mocapid[m.body("target").id]
    dt = m.opt.timestep
    every = max(1, int(round(1.0 / (rate * dt))))
    nsteps = int(round(duration / dt))
    n = len(TIP_LINKS)
    rec = {k: [] for k in ("t", "gap", "q", "qd", "pt", "pw", "nw", "pen", "slip", "inc", "op", "oR", "tp", "tR")}
    jp1, jr1, jp2, jr2 = (np.zeros((3, m.nv)) for _ in range(4))
    it = range(nsteps)
    if progress:
        try:
            from tqdm import tqdm

            # disable=None: no bar when stderr is not a terminal
            it = tqdm(it, desc=f"MuJoCo Allegro + {object}", unit="step", mininterval=0.5, disable=None)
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
        rec["gap"].append(gaps(t)[0] if gaps is not None else np.zeros(len(TIP_LINKS)))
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
    )
    facts = dict(
        finger_names=TIP_LINKS,
        object=object,
        half_extents=info["half_extents"],
        size=info["shape"][1],
        finger_gap={int(k): [tuple(map(float, b)) for b in v] for k, v in (finger_gap or {}).items()},
        tip_radius=TIP_RADIUS,
        segments=[(a.tolist(), float(g), s.tolist()) for a, g, s in segs],  # pyright: ignore[reportAttributeAccessIssue]  # arrays
        timestep=dt,
        rate=1.0 / (every * dt),
        encoder_noise=float(encoder_noise),
        cutoff_hz=float(cutoff_hz) if encoder_noise > 0 else None,
    )
    log = JointLog(t_log, tuple(info["joints"]), q_log, qd_log, dict(truth))
    return log, {**truth, **facts}
