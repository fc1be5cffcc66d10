"""The MuJoCo scene of the validation: an Allegro hand holding an object (an MJCF string built at run time
from example-robot-data's Allegro URDF through MuJoCo's URDF importer; nothing is downloaded).

* **Hand**: fixed palm; the URDF's joint damping / friction loss (3-10 N m s/rad, 5-12 N m: values for a
  geared real hand) are replaced by light damping 0.02 N m s/rad and armature 1e-3 kg m²; every joint has
  a compliant position servo with gravity compensation of the hand's links (``gravcomp``, as the
  Allegro's own PD + gravity-compensation controller; without it the thumb, below the object, sags off).
  The drives (:mod:`kincontact.sim.drives`) set ``kp`` = 3 N m/rad, ``kv`` = 0.1 N m s/rad, and the servo
  targets are offset so that each tip pushes along its contact normal (``grip_force`` = 3 N per finger,
  9 N for the thumb, which opposes the three fingers: the normal forces roughly balance along the grasp
  axis; the rest loads the weld). Without ``grip_force`` the targets close the grasp by ``squeeze`` rad
  along the flexion joints.
* **Contacts**: only the four fingertip spheres (r = 12 mm) collide, and only with the object (the
  phalanx boxes do not collide), so every contact is a fingertip contact. ``condim = 6`` with sliding
  friction 3 (the drives' setting), torsional friction 5 mm and rolling friction 1e-5 m (nearly free
  rolling: the tips are meant to roll), elliptic cones and ``impratio = 10``.
* **Object**: a free sphere (r = 35 mm) or box (half extents 45 x 45 x 26 mm with the drives' settings, so
  the tips sit on the two large faces, away from the edges), 50 g, welded softly to a mocap body
  (``target``). Also (``build_scene(size=...)``, for the scenario matrix, :mod:`kincontact.sim.matrix`):
  spheres of other radii, boxes of other half extents, a cylinder (r = 35 mm, axis along the finger row:
  the tips on its curved side) and an ellipsoid (48 x 36 x 30 mm); these get a grasp solved so that every
  tip touches at rest (:func:`_solve_grasp`).

* **Second hand** (``build_scene(hand="dlr")``): the built-in DLR-Hand-II-like hand
  (:func:`kincontact.hands.chain.dlr_hand_ii`: thumb, index, middle; abduction, two flexions and a distal
  joint coupled 1:1 per finger; 10 mm tip spheres) from its MJCF export, palm at the origin, holding the
  object 70 mm in front of the palm (:data:`DLR_OBJECT_POS`) by a grasp solved from :data:`DLR_GRASP`. The
  same servos, damping, contacts and weld as the Allegro's; the couplings are stiff joint equalities
  (``solref`` 2 ms: the distal joints follow to ~1e-5 rad); only the 9 independent joints are actuated and
  logged, with the names of ``load_hand("dlr_hand_ii")``. Per-finger joint index lists
  (``info["finger_joints"]``) and :func:`hand_coordinates` (coupled joints) let the drives run on either hand.

Needs ``kincontact[mujoco]``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "ALLEGRO_GRASP",
    "ALLEGRO_OBJECT_POS",
    "DEFAULT_SIZE",
    "DLR_GRASP",
    "DLR_OBJECT_POS",
    "HANDS",
    "OBJECTS",
    "OBJECT_RADIUS",
    "TIP_LINKS",
    "TIP_RADIUS",
    "allegro_path",
    "build_scene",
    "grip_torque",
    "hand_coordinates",
    "restore_precision",
    "set_hand_q",
    "surface_gap",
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
#: the hands of the scene (:func:`build_scene`): the Allegro, and the built-in DLR-Hand-II-like chain
HANDS = ("allegro", "dlr")
#: the DLR-like hand's reference grasp (thumb, index, middle: abduction, flex1, flex2; the distal joints coupled
#: 1:1): a sphere of radius 35 mm centred at DLR_OBJECT_POS touched by each tip 45 degrees from its apex towards
#: the palm side, abductions 0 (found by least squares on the chain's kinematics)
DLR_GRASP = np.array([0.0, 1.055, 0.802, 0.0, 1.111, 0.770, 0.0, 1.111, 0.770])
#: the object's centre for the DLR-like hand: 70 mm in front of the palm centre (hand frame)
DLR_OBJECT_POS = np.array([0.0, 0.0, 0.07])


def allegro_path() -> Path:
    from ..hands.adapters import example_robot_data_dir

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
    hand: str = "allegro",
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
    (``drive="follow"``, its default) or :data:`HAND_DRIVE_SCENE` (``drive="hand"``).

    ``hand``: ``"allegro"`` or ``"dlr"`` (:data:`HANDS`: the built-in DLR-Hand-II-like chain,
    :func:`kincontact.hands.chain.dlr_hand_ii`, from its MJCF export; its coupled distal joints are held by
    stiff joint equalities, its grasp always solved, from :data:`DLR_GRASP`).

    ``info`` (facts of the scene): ``joints`` (the actuated, logged joints), ``finger_joints`` (per tip: the
    indices of its joints in ``joints``), ``coupled`` (``(joint, master index in joints, ratio, offset)`` of
    each coupled joint, set from its master for kinematics), ``tip_geoms``, ``tip_bodies`` (the tip frames),
    ``finger_names``, ``thumb`` (index of the tip opposing the others), ``tip_radius`` (m), ``flex`` (mask of
    the flexion joints), ``object_pos``, ``grasp``, ``ctrl`` (servo targets), ``kp``, ``kv``, ``shape``."""
    from ..hands.adapters import require

    mujoco = require("mujoco", "mujoco")
    if object not in OBJECTS:
        raise InputError(f"object: expected one of {', '.join(OBJECTS)}, got {object!r}")
    if hand not in HANDS:
        raise InputError(f"hand: expected one of {', '.join(HANDS)}, got {hand!r}")
    legacy = size is None and object in ("sphere", "box") and hand == "allegro"
    if size is None:
        size = (OBJECT_RADIUS,) if object == "sphere" else box_half if object == "box" else DEFAULT_SIZE[object]
    size = tuple(float(v) for v in np.atleast_1d(np.asarray(size, float)))
    if len(size) != {"sphere": 1, "box": 3, "cylinder": 2, "ellipsoid": 3}[object] or min(size) <= 0:
        raise InputError(f"size: bad size {size} for a {object}")
    root, hinfo = _allegro_root(mujoco) if hand == "allegro" else _dlr_root()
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
    for j in root.find("worldbody").iter("joint"):  # pyright: ignore[reportOptionalMemberAccess]  # the model has one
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
            if body.get("name") in hinfo["tip_bodies"] and g.get("type", "sphere") == "sphere":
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
    c = np.asarray(hinfo["object_pos"], float)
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
    eq = root.find("equality")
    if eq is None:
        eq = ET.SubElement(root, "equality")
    for e in eq.findall("joint"):  # couplings: a stiff constraint (the default solref 0.02 s lets them give mrads)
        e.set("solref", "0.002 1")
        e.set("solimp", "0.99 0.999 0.0001")
    ET.SubElement(
        eq, "weld", body1="object", body2="target", solref=f"{weld_timeconst} 1", solimp="0.9 0.95 0.001", torquescale=f"{weld_torquescale}"
    )
    for g in root.iter("geom"):
        if g.get("contype") != "0":
            g.set("solref", f"{contact_solref} 1")
            g.set("solimp", "0.95 0.99 0.0005")
    act = ET.SubElement(root, "actuator")
    sens = ET.SubElement(root, "sensor")
    joints = list(hinfo["joints"])
    for jn in joints:
        ET.SubElement(act, "position", name=f"servo_{jn}", joint=jn, kp=f"{kp}", kv=f"{kv}")
        ET.SubElement(sens, "jointpos", name=f"q_{jn}", joint=jn)
    for jn in joints:
        ET.SubElement(sens, "jointvel", name=f"qd_{jn}", joint=jn)
    # servo targets: the grasp closed by `squeeze` along the flexion joints (not the abductions)
    grasp0 = np.asarray(hinfo["grasp"], float)
    target = grasp0.copy()
    target[hinfo["flex"]] += squeeze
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
        grasp=grasp0.copy(),
        grasp0=grasp0.copy(),
        hand=hand,
        **{k: v for k, v in hinfo.items() if k not in ("object_pos", "grasp", "joints")},
    )
    xml = ET.tostring(root, encoding="unicode")
    if not legacy:
        info["grasp"] = _solve_grasp(mujoco.MjModel.from_xml_string(xml), info)
        info["ctrl"] = info["grasp"] + (target - grasp0)
    info["grip_force"] = grip_force
    if grip_force is not None:
        info["ctrl"] = _normal_targets(mujoco.MjModel.from_xml_string(xml), info, grip_force, kp)
    return xml, info


def _allegro_root(mujoco) -> tuple[ET.Element, dict[str, Any]]:
    """The Allegro's MJCF tree (from example-robot-data's URDF through MuJoCo's importer) and its facts."""
    from ..hands.adapters import read_model
    from ..hands.adapters.mujoco_hand import urdf_for_mujoco

    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(read_model(allegro_path())))
    spec.compile()
    return ET.fromstring(spec.to_xml()), dict(
        joints=[f"joint_{i}.0" for i in range(16)],
        finger_joints=[list(range(4 * i, 4 * i + 4)) for i in range(len(TIP_LINKS))],
        coupled=[],
        tip_bodies=list(TIP_LINKS),
        finger_names=tuple(TIP_LINKS),
        thumb=3,
        tip_radius=TIP_RADIUS,
        flex=np.arange(16) % 4 != 0,
        object_pos=ALLEGRO_OBJECT_POS.copy(),
        grasp=ALLEGRO_GRASP.copy(),
    )


def _dlr_root() -> tuple[ET.Element, dict[str, Any]]:
    """The built-in DLR-Hand-II-like hand's MJCF tree (:meth:`kincontact.hands.chain.ChainHand.to_mjcf`) and
    its facts: the independent joints actuated and logged, each coupled joint set from its master."""
    from ..hands.chain import dlr_hand_ii

    ch = dlr_hand_ii()
    joints = list(ch.joint_names)
    fj, coupled = [], []
    for f in ch.fingers:
        fj.append([joints.index(j.name) for j in f.joints if j.name in joints])
        for cp in f.couplings:
            coupled.append((cp.joint, joints.index(cp.master), float(cp.ratio), float(cp.offset)))
    return ET.fromstring(ch.to_mjcf()), dict(
        joints=joints,
        finger_joints=fj,
        coupled=coupled,
        tip_bodies=[f"{f.tip_name}_body" for f in ch.fingers],
        finger_names=tuple(f.tip_name for f in ch.fingers),
        thumb=[f.name for f in ch.fingers].index("thumb"),
        tip_radius=float(ch.fingers[0].surface.radius),  # pyright: ignore[reportAttributeAccessIssue]  # spheres
        flex=np.array(["_abd" not in j for j in joints]),
        object_pos=DLR_OBJECT_POS.copy(),
        grasp=DLR_GRASP.copy(),
    )


def hand_coordinates(m, info) -> dict:
    """How the scene's hand joints (``info["joints"]``, the independent ones) map into the MuJoCo model:
    ``jq`` / ``jv`` their qpos / dof addresses, ``T (nv, nj)`` the map from their velocities to all dof
    velocities (a coupled joint moves with its master: ``ratio`` in the master's column), ``cq`` the
    coupled joints as ``(qpos address, master index, ratio, offset)``. A tip Jacobian over the independent
    joints is ``J_dof @ T``; torques on the dofs act on them as ``T.T @ tau``."""
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]], int)
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]], int)
    T = np.zeros((m.nv, len(jv)))
    T[jv, np.arange(len(jv))] = 1.0
    cq = []
    for name, k, ratio, offset in info.get("coupled", []):
        jid = m.joint(name).id
        T[m.jnt_dofadr[jid], k] += ratio
        cq.append((int(m.jnt_qposadr[jid]), int(k), float(ratio), float(offset)))
    return dict(jq=jq, jv=jv, T=T, cq=cq)


def set_hand_q(d, hc: dict, q) -> None:
    """Set the hand's joint angles ``q (nj,)`` (rad, ``info["joints"]`` order) and the coupled joints from
    them into ``d.qpos`` (``hc``: :func:`hand_coordinates`)."""
    d.qpos[hc["jq"]] = q
    for adr, k, ratio, offset in hc["cq"]:
        d.qpos[adr] = ratio * q[k] + offset


def _normal_targets(m, info, force: float, kp: float) -> np.ndarray:
    """Servo targets that make each tip push on the object along the contact normal with ``force`` N at the
    grasp configuration: ``ctrl = q + J^T (force n) / kp`` (``J``: the tip's translational Jacobian at the
    contact point facing the object, ``n``: the unit normal from the tip into the object). Closing along
    the flexion joints instead pushes the tips mostly tangentially (tangential / normal force at the
    friction limit already at rest), so they creep and slip as soon as the object moves."""
    import mujoco

    d = mujoco.MjData(m)
    hc = hand_coordinates(m, info)
    set_hand_q(d, hc, info["grasp"])
    mujoco.mj_forward(m, d)
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    tau = grip_torque(m, d, tips, info["shape"], info["object_pos"], np.eye(3), force, tip_radius=info["tip_radius"])
    return info["grasp"] + hc["T"].T @ tau / kp


def grip_torque(m, d, tip_geoms, shape, c, R, force, scale=None, tip_radius: float = TIP_RADIUS) -> np.ndarray:
    """Joint torques ``(nv,)`` pushing every tip along the normal into the object (``shape`` = (kind,
    size), centre ``c``, rotation ``R``) with ``force`` N: ``sum_i J_i^T (force n_i)`` at the tip point
    facing the object (tip spheres of ``tip_radius`` m); ``scale (n,)`` optional factors per tip (0: the
    tip does not push)."""
    import mujoco

    tau = np.zeros(m.nv)
    jp = np.zeros((3, m.nv))
    forces = np.broadcast_to(np.asarray(force, float), (len(tip_geoms),))
    if scale is not None:
        forces = forces * np.asarray(scale, float)
    for g, f in zip(tip_geoms, forces):
        x = d.geom_xpos[g]
        nrm, _ = surface_gap(shape, c, R, x, tip_radius)
        mujoco.mj_jac(m, d, jp, None, x + tip_radius * nrm, m.geom_bodyid[g])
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


def surface_gap(shape, c, R, x, tip_radius: float = TIP_RADIUS):
    """Unit normal ``(3,)`` from a tip-sphere centre ``x`` (world) into the object, and the gap (m) between
    the tip surface (a sphere of ``tip_radius`` m) and the object surface (< 0: penetration).
    ``shape = (kind, size)``: ``("sphere", (r,))``,
    ``("box", half extents)``, ``("cylinder", (r, half length))`` (axis along the object's y) or
    ``("ellipsoid", semi-axes)``; the object at centre ``c`` with rotation ``R`` (world)."""
    kind, size = shape
    size = np.asarray(size, float)
    if kind == "sphere":
        nrm = c - x
        gap = np.linalg.norm(nrm) - (size[0] + tip_radius)
    elif kind == "box":
        xl = R.T @ (x - c)
        nrm = R @ (np.clip(xl, -size, size) - xl)
        gap = np.linalg.norm(nrm) - tip_radius
        if np.linalg.norm(nrm) < 1e-9:  # the centre inside the box: the nearest face
            k = int(np.argmin(size - np.abs(xl)))
            nrm = -R[:, k] * np.sign(xl[k])
            gap = -(size[k] - abs(xl[k])) - tip_radius
    elif kind == "cylinder":
        xl = R.T @ (x - c)
        rad = np.array([xl[0], 0.0, xl[2]])
        nrm = -(R @ rad)
        gap = np.linalg.norm(rad) - size[0] - tip_radius
    elif kind == "ellipsoid":
        xl = R.T @ (x - c)
        p, sd = _ellipsoid_closest(size, xl)
        nrm = -(R @ (p / size**2))  # minus the outward normal at the closest point
        gap = sd - tip_radius
    else:
        raise InputError(f"object: expected one of {', '.join(OBJECTS)}, got {kind!r}")
    return nrm / np.linalg.norm(nrm), float(gap)


def _solve_grasp(m, info, iterations: int = 40, reg: float = 1e-3) -> np.ndarray:
    """Joint angles near the hand's reference grasp ``info["grasp0"]`` (:data:`ALLEGRO_GRASP`,
    :data:`DLR_GRASP`) at which every tip touches the object at rest (gap 0), by damped Gauss-Newton per
    finger on ``gap_i(q)^2 + reg |q_i - q0_i|^2`` (MuJoCo kinematics, coupled joints following; joint limits
    kept). Used for every scene but the Allegro's legacy sphere / box, whose grasp :data:`ALLEGRO_GRASP` is."""
    import mujoco

    d = mujoco.MjData(m)
    hc = hand_coordinates(m, info)
    lo, hi = m.jnt_range[[m.joint(n).id for n in info["joints"]]].T
    tips = [m.geom(g).id for g in info["tip_geoms"]]
    q0 = np.asarray(info["grasp0"], float)
    q = q0.copy()
    jp = np.zeros((3, m.nv))
    c, R = np.asarray(info["object_pos"], float), np.eye(3)
    for _ in range(iterations):
        set_hand_q(d, hc, q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        worst = 0.0
        for i, g in enumerate(tips):
            x = d.geom_xpos[g]
            nrm, gap = surface_gap(info["shape"], c, R, x, info["tip_radius"])
            worst = max(worst, abs(gap))
            mujoco.mj_jac(m, d, jp, None, x, m.geom_bodyid[g])
            idx = np.asarray(info["finger_joints"][i], int)
            Jg = -(nrm @ (jp @ hc["T"])[:, idx])  # d gap / d q_i: moving the centre along nrm closes the gap
            A = np.outer(Jg, Jg) + reg * np.eye(len(idx))
            q[idx] = np.clip(q[idx] - np.linalg.solve(A, Jg * gap + reg * (q[idx] - q0[idx])), lo[idx], hi[idx])
        if worst < 2e-5:
            break
    return q


def restore_precision(m) -> None:
    """MjSpec.to_xml writes 6 significant digits (~1e-8 m here); copy the hand's body / joint placements
    from the URDF compiled directly, so the scene's kinematics equal the adapter's to rounding."""
    from ..hands.adapters import read_model
    from ..hands.adapters.mujoco_hand import compile_model

    ref = compile_model(read_model(allegro_path()))
    for b in range(1, ref.nbody):
        i = m.body(ref.body(b).name).id
        m.body_pos[i] = ref.body_pos[b]
        m.body_quat[i] = ref.body_quat[b]
    for j in range(ref.njnt):
        i = m.joint(ref.joint(j).name).id
        m.jnt_pos[i] = ref.jnt_pos[j]
        m.jnt_axis[i] = ref.jnt_axis[j]
