"""Validation in MuJoCo: an Allegro hand holds a rolling object; joint logs with contact ground truth.

The scene (built as an MJCF string at run time, from example-robot-data's Allegro URDF through
MuJoCo's URDF importer; nothing is downloaded):

* **Hand**: fixed palm; the URDF's joint damping / friction loss (3-10 N m s/rad, 5-12 N m: values for a
  geared real hand) are replaced by light damping 0.02 N m s/rad and armature 1e-3 kg m²; every joint has
  a compliant position servo with gravity compensation of the hand's links (``gravcomp``, as the
  Allegro's own PD + gravity-compensation controller; without it the thumb, below the object, sags off).
  Follow drive (``drive="follow"``, the default, :data:`FOLLOW_DRIVE_SCENE`) and hand drive (``drive="hand"``,
  :data:`HAND_DRIVE_SCENE`): ``kp`` = 3 N m/rad, ``kv`` = 0.1 N m s/rad, and the servo targets are offset so
  that each tip pushes along its contact normal (``grip_force`` = 3 N per finger, 9 N for the thumb, which
  opposes the three fingers: the normal forces roughly balance along the grasp axis; the rest loads the
  weld). Object drive (``drive="object"``): ``kp`` = 0.6, ``kv`` = 0.03, targets closed by ``squeeze`` rad
  along the flexion joints.
* **Contacts**: only the four fingertip spheres (r = 12 mm) collide, and only with the object (the
  phalanx boxes do not collide), so every contact is a fingertip contact. ``condim = 6`` with sliding
  friction 3 (follow and hand drives; 1.5 for the object drive), torsional friction 5 mm and rolling friction 1e-5 m
  (nearly free rolling: the tips are meant to roll), elliptic cones and ``impratio = 10``.
* **Object**: a free sphere (r = 35 mm) or box (half extents 45 x 45 x 26 mm with the follow and hand
  drives, so the tips sit on the two large faces, away from the edges; 26 x 45 x 26 mm, contacts at an
  edge, with the object drive), 50 g. Also (``build_scene(size=...)``, for the scenario matrix,
  :mod:`kincontact.matrix`): spheres of other radii, boxes of other half extents, a cylinder (r = 35 mm, axis
  along the finger row: the tips on its curved side) and an ellipsoid (48 x 36 x 30 mm); these get a grasp
  solved so that every tip touches at rest (:func:`_solve_grasp`).
* **Finger events** (follow drive, ``simulate_allegro(finger_gap=...)``): a desired gap per tip over time,
  tracked by the fingers' targets with the grip force faded out: a finger that never touches, lifts off and
  touches again, or touches late.
* **Motion, follow drive (``drive="follow"``, the default)**: the object is moved through space by a soft 6-D
  weld (``solref = 0.01 s``) to a mocap body, and the hand follows it by rolling (:func:`_follow_trajectory`).
  After ``settle`` s (fingers closing, not logged) the motion ramps in over ``ramp`` s; the object turns by
  the rotation vector ``theta(t) = A1 sin(2 pi f t + a) e1 + A2 sin(4 pi f t + 2 a) e2`` (a figure eight in
  the grasp's tangent plane, ``e1`` ~ about world y, ``e2`` ~ about world x; ``f`` = 0.5 Hz ± 5 %, random
  phase; ``A1, A2`` = 0.15, 0.35 rad for the sphere, 0.12, 0.28 rad for the box, :data:`FOLLOW_DRIVE_MOTION`)
  about its centre, which also moves by 2-3 mm (sinusoids at 0.29-0.53 Hz along ``e1``, ``e2`` and the grasp
  axis). A figure eight encloses two lobes of opposite sense, so the fingers' configuration does not drift
  cycle after cycle (rolling is non-holonomic: an ellipse walks the thumb into its joint limits), and any
  1 s window rolls the contacts about clearly different axes. The servo targets follow a joint
  trajectory integrated every step that rolls each tip on the moving object without slip:
  ``J_i qd_i = v_c + omega x (p_i - c)`` at the contact point ``p_i`` (damped pseudo-inverse of the 3x4
  translational Jacobian, plus a correction keeping the tip on the object's surface), with the grip
  offset recomputed at the target along the moved object's normals and a damping feed-forward
  ``(kv / kp) qd``. Measured (8 s, seed 0, all four tips, sphere / box): contact 100 % of the samples;
  rolling span per 1.5 s segment 5.4-6.8 / 5.3-7.5 mm (median per tip; the smallest segment 4.1 mm);
  slip median 0.08-0.12 / 0.10-0.41 mm/s, 90th percentile <= 0.23 / 0.82 mm/s, max 0.3 / 1.5 mm/s;
  penetration 0.05-0.17 mm (median per tip; max 0.17 mm); in every 1 s window the rolling directions
  over each tip span >= 31 degrees (median 43-73); the object centre moves within 3-6 mm. About 6 s wall
  time per 8 s run. Seeds 1-3: the same within ~1 mm and ~1 mm/s (box slip p90 up to 1.3 mm/s).
* **Motion, hand-driven (``drive="hand"``)**: the object is held in place by a weld to a fixed mocap body on its
  *position only* (``weld_torquescale = 0``, ``solref = 0.02 s``: against drift and gravity), and is free
  to turn. The hand rolls it: after ``settle`` s (fingers closing, not logged) and ``ramp`` s still, each
  1.5 s segment turns a rotation ``theta(t) = roll_angle sin²(pi s)`` (out and back, smooth at both
  ends; 0.2 rad ± 20 %) about an axis in the grasp's tangent plane that changes between segments; the
  servo targets track, by one damped Gauss-Newton step per time step, the tip poses that carry each tip
  centre with the object rotated by ``theta`` while the tip turns by ``-counter theta`` (the fingers have
  4 joints for a 6-D tip pose: orientation weighted by ``rot_weight``), plus the grip offset recomputed
  at the target pose along the rotated object's normals (:func:`_hand_trajectory`). The contacts roll
  over the tips by about 2-4 mm per segment, in a direction that changes between segments, with
  slip below ~1 mm/s (sphere) and short bursts up to ~8 mm/s (box): the rolling is small, and on it the
  observer stays near its initial guess (worse than the fixed-point reference, which is only ~1 mm off
  when the contacts roll this little).
* **Motion, object-driven (``drive="object"``)**: the mocap follows segments of smooth
  rotations about changing axes through the object centre (``amplitude`` 0.7 rad, plus small ``shift``
  translations) and drags the object by a soft 6-D weld (``solref = 0.005 s``); the contacts roll 6-11
  mm per segment but the fingers cannot follow some phases: slip bursts of 20-86 mm/s and lost contacts.
  MuJoCo's ``noslip_iterations`` removes creep at rest but increased slip under this motion; off.
* **Logs**: joint position / velocity sensors at ``rate`` Hz (``JointLog``); ground truth from
  ``d.contact``: the contact point (MuJoCo's midpoint moved by half the penetration to the tip
  surface) in tip coordinates and world, the tip's outward normal, penetration ``-dist``, the
  tangential slip velocity of the object relative to the tip at the contact, and an in-contact mask.

Validation (:func:`validate`, :func:`run_validation`, ``bench/bench_validate.py``): the moving-horizon
estimator (:func:`kincontact.window.estimate_window`) and, for comparison, the streaming observer see the
joint log only (MuJoCo kinematic adapter; twist covariance from a joint-velocity model-error floor
``VELOCITY_FLOOR`` plus, with encoder noise, the filtered velocity noise and the joint-angle noise through
``Hand.fingertip_log(joint_cov=..., q_cov=...)``), ``rolling_twist`` on all four tips, started from the
velocity-free guess :func:`facing_guess` (tips facing the centroid of the tip origins; no ground truth).
Compared against the fixed-point and facing references (:func:`_references`).

Needs ``kincontact[mujoco]``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .logs import JointLog

__all__ = [
    "ALLEGRO_GRASP",
    "DEFAULT_SIZE",
    "OBJECTS",
    "build_scene",
    "facing_guess",
    "observer_options",
    "references",
    "rolling_distance",
    "run_validation",
    "simulate_allegro",
    "surface_gap",
    "validate",
    "window_options",
]

TIP_LINKS = ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")
TIP_RADIUS = 0.012
OBJECT_RADIUS = 0.035
#: the object kinds of the scene (:func:`build_scene`)
OBJECTS = ("sphere", "box", "cylinder", "ellipsoid")
#: default sizes (m) of the objects other than the legacy sphere / box: cylinder (radius, half length; axis along
#: the grasp's finger row, world y: the tips touch its curved side), ellipsoid semi-axes (ratio 1.6)
DEFAULT_SIZE = dict(cylinder=(0.035, 0.06), ellipsoid=(0.048, 0.036, 0.030))
#: a precision grasp of a sphere of radius 35 mm centred at ALLEGRO_OBJECT_POS (palm frame): contacts at
#: 45° from the tip apex towards the palm side, joints well inside their limits (found by least squares)
ALLEGRO_GRASP = np.array(
    [-0.284, 1.086, 0.451, 0.226, 0.002, 0.982, 0.521, 0.344, 0.287, 1.089, 0.449, 0.223, 1.246, 0.729, 0.412, 0.371]
)
ALLEGRO_OBJECT_POS = np.array([0.1321, 0.0002, 0.0015])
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


def _allegro_path() -> Path:
    from .adapters import example_robot_data_dir

    return example_robot_data_dir() / "allegro_hand_description/urdf/allegro_right_hand.urdf"


def build_scene(
    object: str = "sphere",
    kp: float = 0.6,
    kv: float = 0.03,
    squeeze: float = 0.25,
    timestep: float = 0.001,
    noslip: int = 0,
    friction: float = 1.5,
    weld_timeconst: float = 0.005,
    mass: float = 0.05,
    gravcomp: bool = True,
    grip_force=None,
    torsion: float = 0.005,
    rolling: float = 1e-5,
    condim: int = 6,
    impratio: float = 10.0,
    contact_solref: float = 0.004,
    weld_torquescale: float = 1.0,
    box_half=(0.026, 0.045, 0.026),
    size=None,
):
    """The MJCF text of the scene and a dict of facts (object geometry, grasp, servo targets).

    ``grip_force`` (N): if given, the servo targets push each tip along its contact normal with this force
    at the grasp (:func:`_normal_targets`) instead of closing the flexion joints by ``squeeze`` (which
    loads the tips at the friction limit already at rest). ``torsion`` / ``rolling``: torsional and
    rolling friction (m), ``condim``, ``impratio`` and ``contact_solref`` (s) of the tip-object contacts.
    ``grip_force`` may be one value per tip (index, middle, ring, thumb). ``weld_torquescale``: the
    rotational part of the object-mocap weld (0: the weld holds the position only). ``box_half``: the
    box's half extents (m). ``object`` is one of :data:`OBJECTS`; ``size`` (m): the sphere's radius (default
    :data:`OBJECT_RADIUS`), the box's half extents (default ``box_half``), the cylinder's (radius, half
    length) or the ellipsoid's semi-axes (defaults :data:`DEFAULT_SIZE`); an object other than the legacy
    sphere / box (``size`` given, or a cylinder / ellipsoid) gets a grasp solved to touch it at rest
    (``info["grasp"]``, :func:`_solve_grasp`) instead of :data:`ALLEGRO_GRASP`. :func:`simulate_allegro` overrides the defaults with
    :data:`FOLLOW_DRIVE_SCENE`
    (``drive="follow"``, its default) or :data:`HAND_DRIVE_SCENE` (``drive="hand"``)."""
    from .adapters import read_model, require
    from .adapters.mujoco_hand import urdf_for_mujoco

    mujoco = require("mujoco", "mujoco")
    if object not in OBJECTS:
        raise InputError(f"object: expected one of {', '.join(OBJECTS)}, got {object!r}")
    legacy = size is None and object in ("sphere", "box")
    if size is None:
        size = (OBJECT_RADIUS,) if object == "sphere" else box_half if object == "box" else DEFAULT_SIZE[object]
    size = tuple(float(v) for v in np.atleast_1d(np.asarray(size, float)))
    if len(size) != {"sphere": 1, "box": 3, "cylinder": 2, "ellipsoid": 3}[object] or min(size) <= 0:
        raise InputError(f"size: bad size {size} for a {object}")
    src = read_model(_allegro_path())
    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(src))
    spec.compile()
    root = ET.fromstring(spec.to_xml())
    comp = root.find("compiler")
    if comp is None:
        comp = ET.SubElement(root, "compiler")
    comp.set("balanceinertia", "true")
    ET.SubElement(
        root,
        "option",
        timestep=f"{timestep}",
        cone="elliptic",
        impratio=f"{impratio}",
        integrator="implicitfast",
        noslip_iterations=f"{int(noslip)}",
    )
    for j in root.iter("joint"):
        for k in ("damping", "frictionloss", "actuatorfrcrange"):
            j.attrib.pop(k, None)
        j.set("damping", "0.02")
        j.set("armature", "0.001")
    if gravcomp:
        for body in root.find("worldbody").iter("body"):  # pyright: ignore[reportOptionalMemberAccess]  # the model has one
            body.set("gravcomp", "1")
    tip_geoms = []
    for body in root.iter("body"):
        for g in body.findall("geom"):
            if body.get("name") in TIP_LINKS and g.get("type", "sphere") == "sphere":
                name = f"{body.get('name')}_geom"
                g.set("name", name)
                g.set("contype", "2")
                g.set("conaffinity", "1")
                g.set("condim", f"{condim}")
                g.set("friction", f"{friction} {torsion} {rolling}")
                tip_geoms.append(name)
            else:
                g.set("contype", "0")
                g.set("conaffinity", "0")
    wb: Any = root.find("worldbody")  # the model has one
    c = ALLEGRO_OBJECT_POS
    obj = ET.SubElement(wb, "body", name="object", pos=" ".join(map(str, c)))
    ET.SubElement(obj, "freejoint", name="object_free")
    geom_kw: dict[str, Any] = dict(
        name="object_geom",
        contype="1",
        conaffinity="2",
        condim=f"{condim}",
        friction=f"{friction} {torsion} {rolling}",
        mass=f"{mass}",
        rgba="0.8 0.3 0.2 0.6",
    )
    if object == "sphere":
        ET.SubElement(obj, "geom", type="sphere", size=f"{size[0]}", **geom_kw)
        half = np.full(3, size[0])
    elif object == "box":
        # the fingers on the +z face, the thumb on the -z face (contacts at x ~ -24 / -11 mm, y within +-37 mm)
        half = np.asarray(size, float)
        ET.SubElement(obj, "geom", type="box", size=" ".join(map(str, half)), **geom_kw)
    elif object == "cylinder":  # MuJoCo's cylinder axis is the geom's z: turned onto the body's y
        half = np.array([size[0], size[1], size[0]])
        ET.SubElement(
            obj, "geom", type="cylinder", size=f"{size[0]} {size[1]}", quat="0.7071067811865476 -0.7071067811865476 0 0", **geom_kw
        )
    else:
        half = np.asarray(size, float)
        ET.SubElement(obj, "geom", type="ellipsoid", size=" ".join(map(str, half)), **geom_kw)
    tgt = ET.SubElement(wb, "body", name="target", mocap="true", pos=" ".join(map(str, c)))
    ET.SubElement(tgt, "site", name="target_site", size="0.004")
    eq = ET.SubElement(root, "equality")
    ET.SubElement(
        eq, "weld", body1="object", body2="target", solref=f"{weld_timeconst} 1", solimp="0.9 0.95 0.001", torquescale=f"{weld_torquescale}"
    )
    for g in root.iter("geom"):
        if g.get("contype") != "0":
            g.set("solref", f"{contact_solref} 1")
            g.set("solimp", "0.95 0.99 0.0005")
    act = ET.SubElement(root, "actuator")
    sens = ET.SubElement(root, "sensor")
    joints = [f"joint_{i}.0" for i in range(16)]
    for jn in joints:
        ET.SubElement(act, "position", name=f"servo_{jn}", joint=jn, kp=f"{kp}", kv=f"{kv}")
        ET.SubElement(sens, "jointpos", name=f"q_{jn}", joint=jn)
    for jn in joints:
        ET.SubElement(sens, "jointvel", name=f"qd_{jn}", joint=jn)
    # servo targets: the grasp closed by `squeeze` along the flexion joints (not the abductions)
    target = ALLEGRO_GRASP.copy()
    flex = [i for i in range(16) if i not in (0, 4, 8, 12)]
    target[flex] += squeeze
    info: dict[str, Any] = dict(
        object=object,
        half_extents=half,
        shape=(object, size),
        object_pos=c.copy(),
        joints=joints,
        tip_geoms=tip_geoms,
        ctrl=target,
        kp=kp,
        kv=kv,
        grasp=ALLEGRO_GRASP.copy(),
    )
    xml = ET.tostring(root, encoding="unicode")
    if not legacy:
        info["grasp"] = _solve_grasp(mujoco.MjModel.from_xml_string(xml), info)
        info["ctrl"] = info["grasp"] + (target - ALLEGRO_GRASP)
    info["grip_force"] = grip_force
    if grip_force is not None:
        info["ctrl"] = _normal_targets(mujoco.MjModel.from_xml_string(xml), info, grip_force, kp)
    return xml, info


def _normal_targets(m, info, force: float, kp: float) -> np.ndarray:
    """Servo targets that make each tip push on the object along the contact normal with ``force`` N at the
    grasp configuration: ``ctrl = q + J^T (force n) / kp`` (``J``: the tip's translational Jacobian at the
    contact point facing the object, ``n``: the unit normal from the tip into the object). Closing along
    the flexion joints instead pushes the tips mostly tangentially (tangential / normal force at the
    friction limit already at rest), so they creep and slip as soon as the object moves."""
    import mujoco

    d = mujoco.MjData(m)
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]])
    d.qpos[jq] = info["grasp"]
    mujoco.mj_forward(m, d)
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    return info["grasp"] + _grip_torque(m, d, tips, info["shape"], info["object_pos"], np.eye(3), force)[jv] / kp


def _grip_torque(m, d, tip_geoms, shape, c, R, force, scale=None) -> np.ndarray:
    """Joint torques ``(nv,)`` pushing every tip along the normal into the object (``shape`` = (kind,
    size), centre ``c``, rotation ``R``) with ``force`` N: ``sum_i J_i^T (force n_i)`` at the tip point
    facing the object; ``scale (n,)`` optional factors per tip (0: the tip does not push)."""
    import mujoco

    tau = np.zeros(m.nv)
    jp = np.zeros((3, m.nv))
    forces = np.broadcast_to(np.asarray(force, float), (len(tip_geoms),))
    if scale is not None:
        forces = forces * np.asarray(scale, float)
    for g, f in zip(tip_geoms, forces):
        x = d.geom_xpos[g]
        nrm, _ = surface_gap(shape, c, R, x)
        mujoco.mj_jac(m, d, jp, None, x + TIP_RADIUS * nrm, m.geom_bodyid[g])
        tau += jp.T @ (f * nrm)
    return tau


def _ellipsoid_closest(a: np.ndarray, y: np.ndarray):
    """Closest point ``p`` on the ellipsoid ``sum (p_i / a_i)^2 = 1`` to ``y`` (body frame) and the signed
    distance (> 0 outside): ``p_i = a_i^2 y_i / (a_i^2 + t)`` with ``t`` the root of
    ``sum (a_i y_i / (a_i^2 + t))^2 = 1``, by Newton's method from a start left of the root (the function
    is convex and decreasing there, so the iterates rise monotonically to it)."""
    a2 = a * a
    k = int(np.argmin(a))
    t = max(-a2[k] + a[k] * max(abs(y[k]), 1e-9), float(np.max(-a2 + a * np.abs(y))))
    for _ in range(50):
        r = a * y / (a2 + t)
        f = r @ r - 1.0
        df = -2.0 * np.sum(r * r / (a2 + t))
        step = f / df
        t -= step
        if abs(step) < 1e-14:
            break
    p = a2 * y / (a2 + t)
    return p, float(np.sign(t) * np.linalg.norm(y - p))


def surface_gap(shape, c, R, x):
    """Unit normal ``(3,)`` from a tip-sphere centre ``x`` (world) into the object, and the gap (m) between
    the tip surface and the object surface (< 0: penetration). ``shape = (kind, size)``: ``("sphere", (r,))``,
    ``("box", half extents)``, ``("cylinder", (r, half length))`` (axis along the object's y) or
    ``("ellipsoid", semi-axes)``; the object at centre ``c`` with rotation ``R`` (world)."""
    kind, size = shape
    size = np.asarray(size, float)
    if kind == "sphere":
        nrm = c - x
        gap = np.linalg.norm(nrm) - (size[0] + TIP_RADIUS)
    elif kind == "box":
        xl = R.T @ (x - c)
        nrm = R @ (np.clip(xl, -size, size) - xl)
        gap = np.linalg.norm(nrm) - TIP_RADIUS
        if np.linalg.norm(nrm) < 1e-9:  # the centre inside the box: the nearest face
            k = int(np.argmin(size - np.abs(xl)))
            nrm = -R[:, k] * np.sign(xl[k])
            gap = -(size[k] - abs(xl[k])) - TIP_RADIUS
    elif kind == "cylinder":
        xl = R.T @ (x - c)
        rad = np.array([xl[0], 0.0, xl[2]])
        nrm = -(R @ rad)
        gap = np.linalg.norm(rad) - size[0] - TIP_RADIUS
    elif kind == "ellipsoid":
        xl = R.T @ (x - c)
        p, sd = _ellipsoid_closest(size, xl)
        nrm = -(R @ (p / size**2))  # minus the outward normal at the closest point
        gap = sd - TIP_RADIUS
    else:
        raise InputError(f"object: expected one of {', '.join(OBJECTS)}, got {kind!r}")
    return nrm / np.linalg.norm(nrm), float(gap)


def _solve_grasp(m, info, iterations: int = 40, reg: float = 1e-3) -> np.ndarray:
    """Joint angles near :data:`ALLEGRO_GRASP` at which every tip touches the object at rest (gap 0), by
    damped Gauss-Newton per finger on ``gap_i(q)^2 + reg |q_i - q0_i|^2`` (MuJoCo kinematics; joint limits
    kept). Used for objects other than the legacy sphere / box, whose grasps :data:`ALLEGRO_GRASP` is."""
    import mujoco

    d = mujoco.MjData(m)
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]])
    lo, hi = m.jnt_range[[m.joint(n).id for n in info["joints"]]].T
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    q = ALLEGRO_GRASP.copy()
    jp = np.zeros((3, m.nv))
    c, R = np.asarray(info["object_pos"], float), np.eye(3)
    for _ in range(iterations):
        d.qpos[jq] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        worst = 0.0
        for i, g in enumerate(tips):
            x = d.geom_xpos[g]
            nrm, gap = surface_gap(info["shape"], c, R, x)
            worst = max(worst, abs(gap))
            mujoco.mj_jac(m, d, jp, None, x, m.geom_bodyid[g])
            idx = np.arange(4 * i, 4 * i + 4)
            Jg = -(nrm @ jp[:, jv[idx]])  # d gap / d q_i: moving the centre along nrm closes the gap
            A = np.outer(Jg, Jg) + reg * np.eye(4)
            q[idx] = np.clip(q[idx] - np.linalg.solve(A, Jg * gap + reg * (q[idx] - ALLEGRO_GRASP[idx])), lo[idx], hi[idx])
        if worst < 2e-5:
            break
    return q


def _restore_precision(m) -> None:
    """MjSpec.to_xml writes 6 significant digits (~1e-8 m here); copy the hand's body / joint placements
    from the URDF compiled directly, so the scene's kinematics equal the adapter's to rounding."""
    from .adapters import read_model
    from .adapters.mujoco_hand import compile_model

    ref = compile_model(read_model(_allegro_path()))
    for b in range(1, ref.nbody):
        i = m.body(ref.body(b).name).id
        m.body_pos[i] = ref.body_pos[b]
        m.body_quat[i] = ref.body_quat[b]
    for j in range(ref.njnt):
        i = m.joint(ref.joint(j).name).id
        m.jnt_pos[i] = ref.jnt_pos[j]
        m.jnt_axis[i] = ref.jnt_axis[j]


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _trajectory(
    duration: float,
    rng: np.random.Generator,
    settle: float,
    segment: float = 1.5,
    amplitude: float = 0.7,
    shift: float = 0.004,
    profile: str = "return",
):
    """Mocap pose over time: segments of smooth rotations (rotation vector) about changing axes.

    ``profile = "return"``: each segment rotates out and back (``sin²`` profile), so the grasp stays near
    its start and the rolling direction reverses within a segment and changes with the axis between
    segments; ``"hold"``: each segment's rotation is kept (they accumulate)."""
    # the grasp axis (contact normals) is about world z: rotations about x / y make the contacts roll
    axes = [np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.7071, 0.7071, 0.0]), np.array([0.7071, -0.7071, 0.0])]
    nseg = int(np.ceil(max(duration - settle, 1e-9) / segment))
    segs = []
    for k in range(nseg):
        ax = axes[k % len(axes)] + 0.15 * rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        sign = 1.0 if k % 2 == 0 else -1.0
        sh = shift * rng.normal(size=3)
        segs.append((ax, sign * amplitude * (0.8 + 0.4 * rng.random()), sh))

    def pose(t):
        q = np.array([1.0, 0, 0, 0])
        p = ALLEGRO_OBJECT_POS.copy()
        if t <= settle:
            return p, q
        tau = t - settle
        for k, (ax, ang, sh) in enumerate(segs):
            s = np.clip((tau - k * segment) / segment, 0.0, 1.0)
            if s <= 0:
                break
            if profile == "return":
                if s >= 1.0:
                    continue
                sm = np.sin(np.pi * s) ** 2
            else:
                sm = 0.5 - 0.5 * np.cos(np.pi * s)
            a = ang * sm
            dq = np.r_[np.cos(a / 2), np.sin(a / 2) * ax]
            q = _quat_mul(dq, q)
            p = p + sh * sm
        return p, q / np.linalg.norm(q)

    return pose, segs


def _rotvec(v) -> np.ndarray:
    """Rotation matrix of the rotation vector ``v`` (Rodrigues)."""
    a = float(np.linalg.norm(v))
    if a < 1e-12:
        return np.eye(3)
    k = np.asarray(v, float) / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _hand_trajectory(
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
    (:func:`_grip_torque`, ``grip`` N per tip) along the normals of the *rotated* object at ``q_d``, so the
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
        Ro = _rotvec(th)
        Rt = _rotvec(-counter * th)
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
        return q + _grip_torque(m, dk, tips, info["shape"], c, Ro, grip)[jv] / kp

    return ctrl, segs


def _follow_trajectory(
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
    the grip torque along the moved object's normals, :func:`_grip_torque`).

    ``gaps``: optional ``t -> (gap (n,), rate (n,))``, a desired gap (m) between each tip and the object and
    its rate (m/s) at simulation time ``t``: a tip with a positive gap is held off the surface (the gap
    correction tracks it, with the rate as feed-forward, also during the settle) and its grip force fades
    out over the first 0.5 mm of gap (lift-off, renewed contact, late contact, a finger that never
    touches).

    Known limit: on some seeds the thumb's base joint (joint_12.0) runs into its limit (sphere, seeds 5 and
    7, ~0.75 s into the log): the target is clipped, the thumb loses the object for ~0.1 s and the object
    spins at ~5 rad/s (a null-space push away from the limit does not help: the motion needs that joint)."""
    import mujoco

    dk = mujoco.MjData(m)
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]])
    grasp = np.asarray(info["grasp"], float)
    dk.qpos[jq] = grasp
    mujoco.mj_kinematics(m, dk)
    c0 = np.asarray(info["object_pos"], float)
    shape = info["shape"]
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    bodies = [m.geom_bodyid[g] for g in tips]
    X = np.array([dk.geom_xpos[g] for g in tips])
    ax = X[3] - X[:3].mean(axis=0)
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
    nph = rng.uniform(0, 2 * np.pi) + np.arange(4) * np.pi / 2
    start = settle

    def env(t):
        s = np.clip((t - start) / ramp, 0.0, 1.0) if ramp > 0 else float(t >= start)
        return s * s * (3 - 2 * s)

    def rotvec(t):
        tau = t - start
        return env(t) * (amp[0] * np.sin(2 * np.pi * f1 * tau + ph[0]) * e1 + amp[1] * np.sin(2 * np.pi * f2 * tau + ph[1]) * e2)

    # the rotation is about a pivot on the line from the centre to the thumb's contact (``pivot`` = 0: the
    # centre, 1: the thumb's contact), which shares the tip translations between the thumb and the fingers
    o = c0 + pivot * (X[3] - c0) * (1.0 - TIP_RADIUS / np.linalg.norm(X[3] - c0))

    def centre(t):
        tau = t - start
        s = np.array([np.sin(2 * np.pi * f * tau + p) for f, p in zip(fs, phs)])
        return c0 + (np.eye(3) - _rotvec(rotvec(t))) @ (o - c0) + env(t) * np.column_stack([e1, e2, ax]) @ (sh * s)

    def beta(t):
        return env(t) * null_roll * np.sin(2 * np.pi * null_freq * (t - start) + nph)

    def pose(t):
        v = rotvec(t)
        a = np.linalg.norm(v)
        q = np.array([1.0, 0, 0, 0]) if a < 1e-12 else np.r_[np.cos(a / 2), np.sin(a / 2) * v / a]
        return centre(t), q

    lo, hi = m.jnt_range[[m.joint(n).id for n in info["joints"]]].T
    state = dict(q=grasp.copy())
    zs = [np.ones(4) for _ in tips]
    held = np.zeros(len(tips), bool)  # fingers with a gap schedule: tracked from the start
    if gaps is not None:
        ts = np.linspace(0.0, duration, 200)
        held = np.array([gaps(tt)[0] for tt in ts]).max(axis=0) > 0
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    dt = m.opt.timestep
    h = 1e-4

    def ctrl(t):
        q = state["q"]
        dk.qpos[jq] = q
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        c, Ro = centre(t), _rotvec(rotvec(t))
        vc = (centre(t + h) - centre(t - h)) / (2 * h)
        E = _rotvec(rotvec(t + h)) @ _rotvec(rotvec(t - h)).T
        w = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / (2 * h)
        db = (beta(t + h) - beta(t - h)) / (2 * h)
        qd = np.zeros(16)
        want, rate = gaps(t) if gaps is not None else (np.zeros(len(tips)), np.zeros(len(tips)))
        for i, (g, b) in enumerate(zip(tips, bodies)):
            if t < start and not held[i]:
                continue
            x = dk.geom_xpos[g]
            nrm, gap = surface_gap(shape, c, Ro, x)
            p = x + TIP_RADIUS * nrm
            mujoco.mj_jac(m, dk, jp, jr, p, b)
            idx = jv[4 * i : 4 * i + 4]
            J, Jr = jp[:, idx], jr[:, idx]
            u = vc + np.cross(w, p - c) + gap_gain * (gap - want[i]) * nrm - rate[i] * nrm
            dqi = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), u)
            z = np.linalg.svd(J)[2][-1]
            z = z / max(np.linalg.norm(Jr @ z), 1e-9)  # unit tip angular speed
            if z @ zs[i] < 0:  # continuous sign
                z = -z
            zs[i] = z
            g = posture * (grasp[4 * i : 4 * i + 4] - q[4 * i : 4 * i + 4]) / (hi - lo)[4 * i : 4 * i + 4] ** 2
            dqi = dqi + db[i] * z + z * (z @ g) / (z @ z)
            qd[4 * i : 4 * i + 4] = dqi
        q = np.clip(q + qd * dt, lo, hi)
        state["q"] = q
        dk.qpos[jq] = q
        mujoco.mj_kinematics(m, dk)
        mujoco.mj_comPos(m, dk)
        scale = np.clip(1.0 - want / 0.5e-3, 0.0, 1.0)
        tau = _grip_torque(m, dk, tips, shape, c, Ro, grip, scale)[jv] if grip is not None else 0.0
        return q + (kv / kp) * qd + tau / kp

    ctrl.state = state  # the desired joint angles q_d (inspection)
    return (
        pose,
        ctrl,
        dict(e1=e1, e2=e2, freqs=(f1, f2), phases=ph, amplitude=amplitude, shift=shift, null_roll=null_roll, null_freq=null_freq),
    )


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
    profile: str = "return",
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
    rotation, the servo targets following by rolling without slip (:func:`_follow_trajectory`:
    ``amplitude`` = rotation amplitudes (rad) about ``e1, e2``, ``freqs`` (Hz, the second twice the first:
    a figure eight), ``shift`` = translation amplitudes (m) along ``e1, e2`` and the grasp axis, defaults per
    object :data:`FOLLOW_DRIVE_MOTION`; ``ramp`` s ramp-in; ``null_roll`` rad of extra tip rolling in the
    fingers' null space at ``null_freq`` Hz, off by default: it costs large joint motions; scene options
    :data:`FOLLOW_DRIVE_SCENE`, overridable by keywords).
    ``drive="hand"``: the fingers roll the free object between the tips (:func:`_hand_trajectory`:
    ``roll_angle`` rad per segment, tip counter-rotation ``counter``, orientation weight ``rot_weight`` m/rad,
    ``ramp`` s still after the settle; scene options :data:`HAND_DRIVE_SCENE`, overridable by keywords).
    ``drive="object"``: the object dragged by a weld to a mocap body along
    :func:`_trajectory` (``amplitude`` default 0.7, ``shift`` default 0.004, ``profile``) with
    :func:`build_scene`'s defaults.
    ``segment_index`` counts ``segment``-s segments from the start of the motion (``settle`` for the object
    and follow drives, ``settle + ramp`` for the hand drive).
    The first ``settle`` s (fingers closing onto the held object) are simulated but not logged.
    ``encoder_noise`` (rad, std) is added to the logged angles; with noise the logged velocities are
    derived from the noisy angles as from encoders (:func:`kincontact.io.joint_velocities`, zero-phase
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
    from .adapters import require

    mujoco = require("mujoco", "mujoco")
    if drive not in ("follow", "hand", "object"):
        raise InputError(f"drive: expected 'follow', 'hand' or 'object', got {drive!r}")
    if drive == "hand":
        scene_kw = {**HAND_DRIVE_SCENE, **scene_kw}
    elif drive == "follow":
        scene_kw = {**FOLLOW_DRIVE_SCENE, **scene_kw}
        amplitude = FOLLOW_DRIVE_MOTION.get(object, {}).get("amplitude", 0.3) if amplitude is None else amplitude
        shift = FOLLOW_DRIVE_MOTION.get(object, {}).get("shift", 0.0) if shift is None else shift
    amplitude = 0.7 if amplitude is None else amplitude
    shift = 0.004 if shift is None else shift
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
    _restore_precision(m)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    ctrl_fn = None
    if drive == "object":
        pose, segs = _trajectory(duration, rng, settle, segment, amplitude, shift, profile)
        seg_start = settle
    elif drive == "follow":
        pose, ctrl_fn, motion = _follow_trajectory(
            m,
            info,
            duration,
            rng,
            settle,
            amplitude,
            freqs,
            shift,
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
        segs = [(motion["e1"], float(np.max(amplitude)), np.zeros(3)) for _ in range(nseg)]
    else:
        ctrl_fn, segs = _hand_trajectory(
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
        if ctrl_fn is not None:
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
        from .io import joint_velocities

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


def rolling_distance(truth: dict) -> np.ndarray:
    """Per finger and segment: how far (m) the true contact moved over the tip, as the span (max distance
    from the segment's first in-contact point) ``(n_segments, n)``; NaN where never in contact."""
    pt, inc, seg = truth["contact_point_tip"], truth["in_contact"], truth["segment_index"]
    nseg = int(seg.max()) + 1
    out = np.full((nseg, pt.shape[1]), np.nan)
    for k in range(nseg):
        for i in range(pt.shape[1]):
            sel = (seg == k) & inc[:, i]
            if sel.sum() < 2:
                continue
            P = pt[sel, i]
            out[k, i] = np.max(np.linalg.norm(P - P[0], axis=-1))
    return out


def _angle_deg(a, b):
    c = np.einsum("...i,...i->...", a, b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def references(truth, surfaces, tip_rot, tip_pos):
    """Velocity-free references (tip coordinates, and world normals).

    * ``fixed point``: the run's mean true contact point (tip frame), projected onto the tip surface;
    * ``facing object centre``: the tip point whose normal faces the *true* object centre (an oracle: for a
      sphere this is the exact contact up to the penetration);
    * ``facing grasp centre``: the tip point facing the centroid of the tip origins (joint angles only; the
      observer's initial guess).
    """
    pt, inc = truth["contact_point_tip"], truth["in_contact"]
    c = truth["object_pos"]
    R, P = tip_rot, tip_pos
    m, n = inc.shape
    out = {
        k: (np.full((m, n, 3), np.nan), np.full((m, n, 3), np.nan)) for k in ("fixed point", "facing object centre", "facing grasp centre")
    }
    g = P.mean(axis=1)
    for i, s in enumerate(surfaces):
        mean = np.nanmean(pt[inc[:, i], i], axis=0) if inc[:, i].any() else np.array([0, 0, 1.0])
        fp = s.project(mean)
        out["fixed point"][0][:, i] = fp
        out["fixed point"][1][:, i] = np.einsum("mij,j->mi", R[:, i], s.normal(fp))
        for key, centre in (("facing object centre", c), ("facing grasp centre", g)):
            d = np.einsum("mji,mj->mi", R[:, i], centre - P[:, i])
            sp = s.point(s.support_direction(d))
            out[key][0][:, i] = sp
            out[key][1][:, i] = np.einsum("mij,mj->mi", R[:, i], s.normal(sp))
    return out


#: model-error floor of the joint velocities (rad/s, std) in the measurement covariance: MuJoCo's soft
#: contacts creep (~0.2-1 mm/s at the contact, i.e. ~0.01 rad/s at the joints) and change their depth
VELOCITY_FLOOR = 0.01


def observer_options():
    """The :class:`~kincontact.observer.ObserverOptions` of the validation (see :func:`validate`)."""
    from .observer import ObserverOptions

    # the object curvature is not estimated: on this data the online estimate wanders (box: up to the
    # 500/m bound, contacts lost) while the fixed plane of the paper keeps the box runs below both
    # references; every other setting is the observer's default
    return ObserverOptions(estimate_curvature=False, object_curvature=0.0)


def facing_guess(flog, surfaces, j: int = 0) -> np.ndarray:
    """Velocity-free initial guess ``u0 (n, 2)``: each tip's surface point facing the centroid of the tip
    origins at sample ``j`` (joint angles only, no ground truth)."""
    from .surfaces import params_from_direction

    R, P = flog.tip_rot[j], flog.tip_pos[j]
    d = np.einsum("fji,fj->fi", R, P.mean(axis=0) - P)
    s = np.array([surf.support_direction(d[i]) for i, surf in enumerate(surfaces)])
    return params_from_direction(s / np.linalg.norm(s, axis=-1, keepdims=True))


def window_options():
    """The :class:`~kincontact.window.WindowOptions` of the validation: the estimator's defaults (a 1.5 s
    horizon at 50 Hz, one curvature shared by the contacts, estimated, robust sample weights)."""
    from .window import WindowOptions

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
    encoder noise's velocity std, :func:`kincontact.io.velocity_noise_std`) and the joint-angle noise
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
    from .io import velocity_noise_std
    from .models import load_hand
    from .observer import observe
    from .scene import Scene

    log, truth = simulate_allegro(object, duration=duration, seed=seed, encoder_noise=noise, progress=progress, **(sim_kw or {}))
    hand = load_hand("allegro_right", backend="mujoco")
    vel_std = VELOCITY_FLOOR
    if noise > 0:
        vel_std = float(np.hypot(vel_std, velocity_noise_std(log.t, noise, truth["cutoff_hz"])))
    flog = hand.fingertip_log(log, joint_cov=vel_std**2, q_cov=noise**2 if noise > 0 else None)
    scene = Scene(hand.finger_names, hand.surfaces, "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    import time

    from .window import estimate_window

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
        en = _angle_deg(N, nw)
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
