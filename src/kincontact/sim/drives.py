"""How the validation's scene (:mod:`kincontact.sim.mujoco_scene`) moves: the servo targets (and mocap pose)
over time of the two drives of :func:`kincontact.sim.mujoco_sim.simulate_allegro`.

* **Follow drive** (``drive="follow"``, the default, :data:`FOLLOW_DRIVE_SCENE`, :func:`follow_trajectory`):
  the object is moved through space by a soft 6-D weld (``solref = 0.01 s``) to a mocap body, and the hand
  follows it by rolling. After ``settle`` s (fingers closing, not logged) the motion ramps in over ``ramp``
  s; the object turns by the rotation vector ``theta(t) = A1 sin(2 pi f t + a) e1 + A2 sin(4 pi f t + 2 a) e2``
  (a figure eight in the grasp's tangent plane, ``e1`` ~ about world y, ``e2`` ~ about world x; ``f`` =
  0.5 Hz ± 5 %, random phase; ``A1, A2`` = 0.15, 0.35 rad for the sphere, 0.12, 0.28 rad for the box,
  :data:`FOLLOW_DRIVE_MOTION`) about its centre, which also moves by 2-3 mm (sinusoids at 0.29-0.53 Hz
  along ``e1``, ``e2`` and the grasp axis). A figure eight encloses two lobes of opposite sense, so the
  fingers' configuration does not drift cycle after cycle (rolling is non-holonomic: an ellipse walks the
  thumb into its joint limits), and any 1 s window rolls the contacts about clearly different axes. The
  servo targets follow a joint trajectory integrated every step that rolls each tip on the moving object
  without slip: ``J_i qd_i = v_c + omega x (p_i - c)`` at the contact point ``p_i`` (damped pseudo-inverse
  of the 3x4 translational Jacobian, plus a correction keeping the tip on the object's surface), with the
  grip offset recomputed at the target along the moved object's normals and a damping feed-forward
  ``(kv / kp) qd``. Measured (8 s, seed 0, all four tips, sphere / box): contact 100 % of the samples;
  rolling span per 1.5 s segment 5.4-6.8 / 5.3-7.5 mm (median per tip; the smallest segment 4.1 mm);
  slip median 0.08-0.12 / 0.10-0.41 mm/s, 90th percentile <= 0.23 / 0.82 mm/s, max 0.3 / 1.5 mm/s;
  penetration 0.05-0.17 mm (median per tip; max 0.17 mm); in every 1 s window the rolling directions
  over each tip span >= 31 degrees (median 43-73); the object centre moves within 3-6 mm. About 6 s wall
  time per 8 s run. Seeds 1-3: the same within ~1 mm and ~1 mm/s (box slip p90 up to 1.3 mm/s).
  **Finger events** (``simulate_allegro(finger_gap=..., finger_idle=...)``): a desired gap per tip over
  time, tracked by the fingers' targets with the grip force faded out, and intervals in which a finger is
  idle (its servo target held fixed): a finger that never touches (closes to its gap, then idle), lifts
  off and touches again (lifts, idles, returns), or touches late.
* **Hand drive** (``drive="hand"``, :data:`HAND_DRIVE_SCENE`, :func:`hand_trajectory`): the object is held
  in place by a weld to a fixed mocap body on its *position only* (``weld_torquescale = 0``, ``solref =
  0.02 s``: against drift and gravity), and is free to turn. The hand rolls it: after ``settle`` s
  (fingers closing, not logged) and ``ramp`` s still, each 1.5 s segment turns a rotation ``theta(t) =
  roll_angle sin²(pi s)`` (out and back, smooth at both ends; 0.2 rad ± 20 %) about an axis in the grasp's
  tangent plane that changes between segments; the servo targets track, by one damped Gauss-Newton step
  per time step, the tip poses that carry each tip centre with the object rotated by ``theta`` while the
  tip turns by ``-counter theta`` (the fingers have 4 joints for a 6-D tip pose: orientation weighted by
  ``rot_weight``), plus the grip offset recomputed at the target pose along the rotated object's normals.
  The contacts roll over the tips by about 2-4 mm per segment, in a direction that changes between
  segments, with slip below ~1 mm/s (sphere) and short bursts up to ~8 mm/s (box): the rolling is small,
  and on it the observer stays near its initial guess (worse than the fixed-point reference, which is
  only ~1 mm off when the contacts roll this little).

The follow drive runs on either hand of the scene (the Allegro, the DLR-like hand: per-finger joint index
lists ``info["finger_joints"]``, coupled joints through :func:`kincontact.sim.mujoco_scene.hand_coordinates`);
the hand drive on the Allegro only.

(A third drive, the object dragged along segments of rotations by a stiff weld, was removed: the fingers
could not follow it — slip bursts of 20-86 mm/s and lost contacts — and nothing used it.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..rotations import exp_so3, matrix_to_quat_wxyz
from .mujoco_scene import ALLEGRO_GRASP, TIP_RADIUS, grip_torque, hand_coordinates, set_hand_q, surface_gap

__all__ = [
    "FOLLOW_DRIVE_HANDS",
    "FOLLOW_DRIVE_HAND_MOTION",
    "FOLLOW_DRIVE_MOTION",
    "FOLLOW_DRIVE_SCENE",
    "HAND_DRIVE_SCENE",
    "follow_trajectory",
    "hand_trajectory",
]

#: scene options of the follow drive (``simulate_allegro(drive="follow")``)
FOLLOW_DRIVE_SCENE = dict(
    weld_timeconst=0.01,
    weld_torquescale=1.0,
    grip_force=(3.0, 3.0, 3.0, 9.0),
    kp=3.0,
    kv=0.1,
    friction=3.0,
    torsion=0.005,
    rolling=1e-5,
    box_half=(0.045, 0.045, 0.026),
)
#: per hand, scene options of the follow drive that differ from FOLLOW_DRIVE_SCENE: the DLR-like hand's thumb
#: (its first tip) opposes two fingers, so it pushes with 6 N against their 3 N each
FOLLOW_DRIVE_HANDS: dict[str, dict[str, Any]] = dict(dlr=dict(grip_force=(6.0, 3.0, 3.0)))
#: per hand, motion defaults of the follow drive that differ from FOLLOW_DRIVE_MOTION: the DLR-like hand's
#: fingers, curled towards the palm normal, follow a turn about it by their abduction on a short lever (at
#: 0.15 rad the index and middle abductions reached their +-0.75 rad limits on seeds 1 and 2): 0.10 rad
FOLLOW_DRIVE_HAND_MOTION: dict[str, dict[str, Any]] = dict(dlr=dict(amplitude=(0.10, 0.35)))
#: motion defaults of the follow drive per object: rotation amplitudes (rad) about e1 / e2 of the figure eight, and
#: translation amplitudes (m) along e1, e2 and the grasp axis (the box rolls more per radian: smaller angles)
FOLLOW_DRIVE_MOTION: dict[str, dict[str, Any]] = dict(
    sphere=dict(amplitude=(0.15, 0.35), shift=(0.002, 0.003, 0.0015)),
    box=dict(amplitude=(0.12, 0.28), shift=(0.002, 0.003, 0.0015)),
    cylinder=dict(amplitude=(0.15, 0.35), shift=(0.002, 0.003, 0.0015)),
    ellipsoid=dict(amplitude=(0.15, 0.35), shift=(0.002, 0.003, 0.0015)),
)
#: scene options of the hand-driven motion (``simulate_allegro(drive="hand")``)
HAND_DRIVE_SCENE = dict(
    weld_timeconst=0.02, weld_torquescale=0.0, grip_force=(3.0, 3.0, 3.0, 9.0), kp=3.0, kv=0.1, friction=3.0, box_half=(0.045, 0.045, 0.026)
)


def hand_trajectory(
    m,
    info,
    duration: float,
    rng: np.random.Generator,
    settle: float,
    segment: float = 1.5,
    angle: float = 0.25,
    ramp: float = 0.5,
    counter: float = 1.0,
    rot_weight: float = 0.01,
    grip=None,
    kp: float = 1.0,
):
    """Servo targets over time for the hand-driven motion: the fingers roll the object between the tips.

    Each segment picks a rotation axis ``w`` (about the grasp's tangent directions, as :func:`_trajectory`)
    and an angle (``angle`` rad ± 20 %, sign alternating), ``theta(t) = angle sin²(pi s)`` (out and back).
    At every step the target joint angles ``q_d(t)`` track, by one damped Gauss-Newton step from the
    previous ones (MuJoCo kinematics), the tip poses that carry each contact point ``p_i`` with the
    object's surface rotated by ``theta w`` about its centre (rigidly consistent: the tips do not fight
    each other) while the tips turn by ``-counter theta w`` (so the contact rolls over each tip by both
    rotations; orientation weighted by ``rot_weight`` m/rad, the fingers have 4 joints for 6 pose
    coordinates). The servo targets are ``q_d + tau_grip(q_d) / kp`` with the grip torque
    (:func:`grip_torque`, ``grip`` N per tip) along the normals of the *rotated* object at ``q_d``, so the
    grasp force follows the motion instead of fading. The first ``ramp`` s after ``settle`` are still."""
    import mujoco

    dk = mujoco.MjData(m)
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]])
    dk.qpos[jq] = ALLEGRO_GRASP
    mujoco.mj_kinematics(m, dk)
    c = info["object_pos"]
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    bodies = [m.geom_bodyid[g] for g in tips]
    p0, off, R0 = [], [], []
    for g, b in zip(tips, bodies):
        x = dk.geom_xpos[g].copy()
        Rb = dk.xmat[b].reshape(3, 3).copy()
        p0.append(x)
        off.append(Rb.T @ (x - dk.xpos[b]))  # the tip sphere's centre in the tip body frame
        R0.append(Rb)
    axes = [np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.7071, 0.7071, 0.0]), np.array([0.7071, -0.7071, 0.0])]
    nseg = int(np.ceil(max(duration - settle - ramp, 1e-9) / segment))
    segs = []
    for k in range(nseg):
        ax = axes[k % len(axes)] + 0.15 * rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        a = angle * (0.8 + 0.4 * rng.random()) * (1.0 if k % 2 == 0 else -1.0)
        segs.append((ax, float(a), np.zeros(3)))
    base = np.asarray(info["ctrl"], float)
    state = dict(q=ALLEGRO_GRASP.copy())
    lo, hi = m.jnt_range[[m.joint(n).id for n in info["joints"]]].T
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))

    def theta(t):
        tau = t - settle - ramp
        k = int(tau // segment) if tau > 0 else -1
        if k < 0 or k >= nseg:
            return np.zeros(3)
        s = (tau - k * segment) / segment
        return segs[k][1] * np.sin(np.pi * s) ** 2 * segs[k][0]

    def ctrl(t):
        th = theta(t)
        if not np.any(th):
            state["q"] = ALLEGRO_GRASP.copy()
            return base
        Ro = exp_so3(th)
        Rt = exp_so3(-counter * th)
        q = state["q"]
        dk.qpos[jq] = q
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        dq = np.zeros(16)
        for i, b in enumerate(bodies):
            Rb = dk.xmat[b].reshape(3, 3)
            p = dk.xpos[b] + Rb @ off[i]
            ep = c + Ro @ (p0[i] - c) - p
            E = (Rt @ R0[i]) @ Rb.T
            er = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
            mujoco.mj_jac(m, dk, jp, jr, p, b)
            idx = np.arange(4 * i, 4 * i + 4)
            J = np.vstack([jp[:, jv[idx]], rot_weight * jr[:, jv[idx]]])
            e = np.r_[ep, rot_weight * er]
            dq[idx] = np.linalg.solve(J.T @ J + 1e-5 * np.eye(4), J.T @ e)
        q = np.clip(q + np.clip(dq, -0.01, 0.01), lo, hi)
        state["q"] = q
        if grip is None:
            return base + (q - ALLEGRO_GRASP)
        dk.qpos[jq] = q
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        return q + grip_torque(m, dk, tips, info["shape"], c, Ro, grip)[jv] / kp

    return ctrl, segs


def follow_trajectory(
    m,
    info,
    duration: float,
    rng: np.random.Generator,
    settle: float,
    amplitude=0.5,
    freqs=(0.5, 1.0),
    shift: float = 0.003,
    null_roll: float = 0.3,
    null_freq: float = 0.7,
    ramp: float = 0.5,
    grip=None,
    kp: float = 1.0,
    kv: float = 0.0,
    gap_gain: float = 20.0,
    posture: float = 0.0,
    pivot: float = 0.0,
    gaps=None,
    idle=None,
):
    """Mocap pose and servo targets over time for the follow drive.

    The object (held by the soft 6-D weld to the mocap) turns by the rotation vector
    ``theta(t) = env(t) (A1 sin(2 pi f1 (t + t0)) e1 + A2 sin(2 pi f2 (t + t0)) e2)`` (``amplitude = (A1, A2)``;
    a Lissajous path in the grasp's tangent plane ``e1, e2``, perpendicular to the grasp axis from the three
    fingers to the thumb; ``f2 = 2 f1``: a figure eight, whose lobes of opposite sense keep the
    non-holonomic drift of the fingers from accumulating) about a pivot (``pivot``: 0 the centre, 1 the
    thumb's contact), while the centre also moves by ``shift`` m along ``e1, e2`` and the grasp axis
    (sinusoids at 0.37, 0.53, 0.29 Hz); ``env`` ramps in over ``ramp`` s; ``t0`` and a ±5 % frequency
    scale are random. The servo targets follow a joint trajectory that rolls each tip on the moving object
    without slip: ``J_i(q) qd_i = v_c + omega x (p_i - c) + gap correction`` (``J_i``: translational
    Jacobian of tip ``i`` at its contact point ``p_i``, damped pseudo-inverse) plus a motion in the null
    space of ``J_i`` (a rotation of the tip about an axis through the contact point: extra pure rolling),
    ``null_roll`` rad of tip rotation at ``null_freq`` Hz (phase per finger), and a pull of gain
    ``posture`` towards :data:`ALLEGRO_GRASP` in the same null space. Integrated every step (kinematic
    copy, joint limits clipped; the gap to the surface corrected at ``gap_gain`` 1/s); targets ``q_d + (kv / kp) qd_d + tau_grip(q_d) / kp``
    (damping feed-forward and
    the grip torque along the moved object's normals, :func:`grip_torque`).

    ``gaps``: optional ``t -> (gap (n,), rate (n,))`` or ``(gap, rate, force (n,))``, a desired gap (m)
    between each tip and the object, its rate (m/s) and the fraction of the grip force at simulation time
    ``t``: a tip with a positive gap is held off the surface (the gap correction tracks it, with the rate as
    feed-forward, also during the settle); without ``force`` its grip force fades out over the first 0.5 mm
    of gap (lift-off, renewed contact, late contact, a finger that never touches).

    ``idle``: optional ``t -> bool (n,)``: a tip that is idle at ``t`` keeps its servo target fixed (no
    following, no grip force): a finger that is not touching and stays put, not moving with the object. (A
    finger held at a constant gap *while following* the object moves exactly as if it rolled on a parallel
    surface of the object: from joint angles alone that cannot be told from contact.) Meanwhile its
    following trajectory (at the desired gap) keeps being integrated; after the spell the target blends
    from the held one to it in proportion to how much of the desired gap has been closed (``1 - gap_d /
    gap_d(end of spell)``), so the finger lands where and when the schedule says, on a trajectory in step
    with the object (a finger that simply resumed following from where it idled is out of step with the
    object's figure eight and ran into a joint limit on the way back).

    Known limit: on some seeds the thumb's base joint (joint_12.0) runs into its limit (sphere, seeds 5 and
    7, ~0.75 s into the log): the target is clipped, the thumb loses the object for ~0.1 s and the object
    spins at ~5 rad/s (a null-space push away from the limit does not help: the motion needs that joint)."""
    import mujoco

    dk = mujoco.MjData(m)
    hc = hand_coordinates(m, info)
    T = hc["T"]
    rt = float(info.get("tip_radius", TIP_RADIUS))
    grasp = np.asarray(info["grasp"], float)
    set_hand_q(dk, hc, grasp)
    mujoco.mj_kinematics(m, dk)
    c0 = np.asarray(info["object_pos"], float)
    shape = info["shape"]
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    bodies = [m.geom_bodyid[g] for g in tips]
    X = np.array([dk.geom_xpos[g] for g in tips])
    th = int(info.get("thumb", len(tips) - 1))  # the tip opposing the others
    ax = X[th] - np.delete(X, th, axis=0).mean(axis=0)
    ax /= np.linalg.norm(ax)
    e1 = np.cross(ax, [1.0, 0.0, 0.0]) if abs(ax[0]) < 0.9 else np.cross(ax, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ax, e1)
    amp = np.broadcast_to(np.asarray(amplitude, float), (2,))
    sh = np.broadcast_to(np.asarray(shift, float), (3,))  # translation amplitudes along e1, e2 and the grasp axis
    fscale = 0.95 + 0.1 * rng.random()
    f1, f2 = freqs[0] * fscale, freqs[1] * fscale
    t0 = rng.uniform(0, 1.0 / min(f1, f2))  # a common time offset: keeps the shape (f2 = 2 f1: a figure eight)
    ph = 2 * np.pi * np.array([f1, f2]) * t0
    fs = (0.37, 0.53, 0.29)
    phs = rng.uniform(0, 2 * np.pi, size=3)
    nph = rng.uniform(0, 2 * np.pi) + np.arange(len(tips)) * np.pi / 2
    start = settle

    def env(t):
        s = np.clip((t - start) / ramp, 0.0, 1.0) if ramp > 0 else float(t >= start)
        return s * s * (3 - 2 * s)

    def rotvec(t):
        tau = t - start
        return env(t) * (amp[0] * np.sin(2 * np.pi * f1 * tau + ph[0]) * e1 + amp[1] * np.sin(2 * np.pi * f2 * tau + ph[1]) * e2)

    # the rotation is about a pivot on the line from the centre to the thumb's contact (``pivot`` = 0: the
    # centre, 1: the thumb's contact), which shares the tip translations between the thumb and the fingers
    o = c0 + pivot * (X[th] - c0) * (1.0 - rt / np.linalg.norm(X[th] - c0))

    def centre(t):
        tau = t - start
        s = np.array([np.sin(2 * np.pi * f * tau + p) for f, p in zip(fs, phs)])
        return c0 + (np.eye(3) - exp_so3(rotvec(t))) @ (o - c0) + env(t) * np.column_stack([e1, e2, ax]) @ (sh * s)

    def beta(t):
        return env(t) * null_roll * np.sin(2 * np.pi * null_freq * (t - start) + nph)

    def pose(t):
        return centre(t), matrix_to_quat_wxyz(exp_so3(rotvec(t)))

    lo, hi = m.jnt_range[[m.joint(n).id for n in info["joints"]]].T
    nj = len(info["joints"])
    fj = [np.asarray(ix, int) for ix in info["finger_joints"]]  # per tip: its joints' indices in info["joints"]
    state = dict(q=grasp.copy())
    zs = [np.ones(len(ix)) for ix in fj]
    held = np.zeros(len(tips), bool)  # fingers with a gap schedule: tracked from the start
    # idle fingers: the target held at the spell's start (``hold``); after the spell the target blends from it to
    # the following trajectory, which kept integrating meanwhile (``w_end``: the desired gap when the blend began)
    hold: list = [None] * len(tips)
    w_end = np.zeros(len(tips))
    if gaps is not None:
        ts = np.linspace(0.0, duration, 200)
        held = np.array([gaps(tt)[0] for tt in ts]).max(axis=0) > 0
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    dt = m.opt.timestep
    h = 1e-4

    def ctrl(t):
        q = state["q"]
        set_hand_q(dk, hc, q)
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        c, Ro = centre(t), exp_so3(rotvec(t))
        vc = (centre(t + h) - centre(t - h)) / (2 * h)
        E = exp_so3(rotvec(t + h)) @ exp_so3(rotvec(t - h)).T
        w = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / (2 * h)
        db = (beta(t + h) - beta(t - h)) / (2 * h)
        qd = np.zeros(nj)
        sched = gaps(t) if gaps is not None else (np.zeros(len(tips)), np.zeros(len(tips)))
        want, rate = np.asarray(sched[0], float), np.asarray(sched[1], float)
        force = np.asarray(sched[2], float) if len(sched) > 2 else np.clip(1.0 - want / 0.5e-3, 0.0, 1.0)
        still = np.asarray(idle(t), bool) if idle is not None else np.zeros(len(tips), bool)
        for i, (g, b) in enumerate(zip(tips, bodies)):
            if t < start and not held[i]:
                continue
            x = dk.geom_xpos[g]
            nrm, gap = surface_gap(shape, c, Ro, x, rt)
            p = x + rt * nrm
            mujoco.mj_jac(m, dk, jp, jr, p, b)
            J, Jr = (jp @ T)[:, fj[i]], (jr @ T)[:, fj[i]]
            u = vc + np.cross(w, p - c) + gap_gain * (gap - want[i]) * nrm - rate[i] * nrm
            dqi = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), u)
            k = fj[i]
            qd[k] = dqi
            if J.shape[1] <= 3:  # no null space (a 3-joint finger)
                continue
            z = np.linalg.svd(J)[2][-1]
            z = z / max(np.linalg.norm(Jr @ z), 1e-9)  # unit tip angular speed
            if z @ zs[i] < 0:  # continuous sign
                z = -z
            zs[i] = z
            g = posture * (grasp[k] - q[k]) / (hi - lo)[k] ** 2
            dqi = dqi + db[i] * z + z * (z @ g) / (z @ z)
            qd[k] = dqi
        q = np.clip(q + qd * dt, lo, hi)
        state["q"] = q
        set_hand_q(dk, hc, q)
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        scale = np.where(still, 0.0, force)
        tau = T.T @ grip_torque(m, dk, tips, shape, c, Ro, grip, scale, rt) if grip is not None else 0.0
        cmd, vcmd = q.copy(), qd.copy()
        for i, k in enumerate(fj):
            if still[i]:
                if hold[i] is None:
                    hold[i] = q[k].copy()
                w_end[i] = want[i]
                cmd[k], vcmd[k] = hold[i], 0.0
            elif hold[i] is not None:
                s = float(np.clip(1.0 - want[i] / w_end[i], 0.0, 1.0)) if w_end[i] > 0 else 1.0
                cmd[k] = hold[i] + s * (q[k] - hold[i])
                vcmd[k] = s * qd[k]
                if s >= 1.0:
                    hold[i] = None
        return cmd + (kv / kp) * vcmd + tau / kp

    ctrl.state = state  # the desired joint angles q_d (inspection)
    return (
        pose,
        ctrl,
        dict(e1=e1, e2=e2, freqs=(f1, f2), phases=ph, amplitude=amplitude, shift=shift, null_roll=null_roll, null_freq=null_freq),
    )
