"""Validation in MuJoCo: an Allegro hand holds a rolling object; joint logs with contact ground truth.

The scene (built as an MJCF string at run time, from example-robot-data's Allegro URDF through
MuJoCo's URDF importer; nothing is downloaded):

* **Hand**: fixed palm; the URDF's joint damping / friction loss (3-10 N m s/rad, 5-12 N m: values for a
  geared real hand) are replaced by light damping 0.02 N m s/rad and armature 1e-3 kg m²; every joint has
  a compliant position servo (``kp`` = 0.6 N m/rad, ``kv`` = 0.03 N m s/rad: soft, so the fingers are
  pushed around by the object). The servo targets are the grasp configuration closed by ``squeeze``
  rad, which gives a grasp force of roughly 1-2 N per finger.
* **Contacts**: only the four fingertip spheres (r = 12 mm) collide, and only with the object (the
  phalanx boxes do not collide), so every contact is a fingertip contact. ``condim = 6`` with sliding
  friction 1.5 (high, little slip), torsional friction 5 mm (resists spinning about the normal, like a
  soft pad) and rolling friction 1e-5 m (nearly free rolling: the tips are meant to roll), elliptic
  cones and ``impratio = 10`` (stiffer friction relative to the normal, less creep).
* **Object**: a free sphere (r = 35 mm) or box, 50 g, moved through space by a mocap body attached to it
  with a soft weld (``solref = 0.02 s, damping ratio 1``): the hand is not what holds it up, and it
  yields to the contact forces. The mocap follows segments of smooth rotations about changing axes
  through the object centre (plus small translations), so the contacts roll over the tips.
* **Logs**: joint position / velocity sensors at ``rate`` Hz (``JointLog``); ground truth from
  ``d.contact``: the contact point (MuJoCo's midpoint moved by half the penetration to the tip
  surface) in tip coordinates and world, the tip's outward normal, penetration ``-dist``, the
  tangential slip velocity of the object relative to the tip at the contact, and an in-contact mask.

Functions: :func:`simulate_allegro`, :func:`run_validation`. Needs ``kincontact[mujoco]``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .errors import InputError
from .logs import JointLog

__all__ = ["ALLEGRO_GRASP", "build_scene", "simulate_allegro", "run_validation", "rolling_distance"]

TIP_LINKS = ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")
TIP_RADIUS = 0.012
OBJECT_RADIUS = 0.035
#: a precision grasp of a sphere of radius 35 mm centred at ALLEGRO_OBJECT_POS (palm frame): contacts at
#: 45° from the tip apex towards the palm side, joints well inside their limits (found by least squares)
ALLEGRO_GRASP = np.array(
    [-0.284, 1.086, 0.451, 0.226, 0.002, 0.982, 0.521, 0.344, 0.287, 1.089, 0.449, 0.223, 1.246, 0.729, 0.412, 0.371]
)
ALLEGRO_OBJECT_POS = np.array([0.1321, 0.0002, 0.0015])


def _allegro_path() -> Path:
    from .adapters import example_robot_data_dir

    return example_robot_data_dir() / "allegro_hand_description/urdf/allegro_right_hand.urdf"


def build_scene(object: str = "sphere", kp: float = 0.6, kv: float = 0.03, squeeze: float = 0.25, timestep: float = 0.001, noslip: int = 0, friction: float = 1.5, weld_timeconst: float = 0.02, mass: float = 0.05, gravcomp: bool = False):
    """The MJCF text of the scene and a dict of facts (object geometry, grasp, servo targets)."""
    from .adapters import read_model, require
    from .adapters.mujoco_hand import urdf_for_mujoco

    mujoco = require("mujoco", "mujoco")
    if object not in ("sphere", "box"):
        raise InputError(f"object: expected 'sphere' or 'box', got {object!r}")
    src = read_model(_allegro_path())
    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(src))
    spec.compile()
    root = ET.fromstring(spec.to_xml())
    comp = root.find("compiler")
    if comp is None:
        comp = ET.SubElement(root, "compiler")
    comp.set("balanceinertia", "true")
    ET.SubElement(root, "option", timestep=f"{timestep}", cone="elliptic", impratio="10", integrator="implicitfast", noslip_iterations=f"{int(noslip)}")
    for j in root.iter("joint"):
        for k in ("damping", "frictionloss", "actuatorfrcrange"):
            j.attrib.pop(k, None)
        j.set("damping", "0.02")
        j.set("armature", "0.001")
    if gravcomp:
        for body in root.find("worldbody").iter("body"):
            body.set("gravcomp", "1")
    tip_geoms = []
    for body in root.iter("body"):
        for g in body.findall("geom"):
            if body.get("name") in TIP_LINKS and g.get("type", "sphere") == "sphere":
                name = f"{body.get('name')}_geom"
                g.set("name", name)
                g.set("contype", "2")
                g.set("conaffinity", "1")
                g.set("condim", "6")
                g.set("friction", f"{friction} 0.005 0.00001")
                tip_geoms.append(name)
            else:
                g.set("contype", "0")
                g.set("conaffinity", "0")
    wb = root.find("worldbody")
    c = ALLEGRO_OBJECT_POS
    obj = ET.SubElement(wb, "body", name="object", pos=" ".join(map(str, c)))
    ET.SubElement(obj, "freejoint", name="object_free")
    geom_kw = dict(name="object_geom", contype="1", conaffinity="2", condim="6", friction=f"{friction} 0.005 0.00001", mass=f"{mass}", rgba="0.8 0.3 0.2 0.6")
    if object == "sphere":
        ET.SubElement(obj, "geom", type="sphere", size=f"{OBJECT_RADIUS}", **geom_kw)
        half = np.full(3, OBJECT_RADIUS)
    else:
        # faces along world x (fingers on the -x side, thumb... all contacts roughly along ±x / ±z)
        half = np.array([0.026, 0.045, 0.026])
        ET.SubElement(obj, "geom", type="box", size=" ".join(map(str, half)), **geom_kw)
    tgt = ET.SubElement(wb, "body", name="target", mocap="true", pos=" ".join(map(str, c)))
    ET.SubElement(tgt, "site", name="target_site", size="0.004")
    eq = ET.SubElement(root, "equality")
    ET.SubElement(eq, "weld", body1="object", body2="target", solref=f"{weld_timeconst} 1", solimp="0.9 0.95 0.001")
    for g in root.iter("geom"):
        if g.get("contype") != "0":
            g.set("solref", "0.004 1")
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
    info = dict(object=object, half_extents=half, object_pos=c.copy(), joints=joints, tip_geoms=tip_geoms, ctrl=target)
    return ET.tostring(root, encoding="unicode"), info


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
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _trajectory(duration: float, rng: np.random.Generator, settle: float, segment: float = 1.5, amplitude: float = 0.7, shift: float = 0.004, profile: str = "return"):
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


def _press_targets(m, d, mujoco, jq, jv, tip_bodies, press: float) -> np.ndarray:
    """Servo targets: the grasp with every tip centre moved ``press`` m towards the object centre (least-norm
    joint change per finger through the tip's position Jacobian), so each compliant finger presses on the
    object with about its Cartesian stiffness times ``press``."""
    d.qpos[jq] = ALLEGRO_GRASP
    mujoco.mj_forward(m, d)
    target = ALLEGRO_GRASP.copy()
    jp = np.zeros((3, m.nv))
    for f, b in enumerate(tip_bodies):
        mujoco.mj_jacBody(m, d, jp, None, b)
        cols = jv[4 * f : 4 * f + 4]
        u = ALLEGRO_OBJECT_POS - d.xpos[b]
        u /= np.linalg.norm(u)
        target[4 * f : 4 * f + 4] += np.linalg.pinv(jp[:, cols]) @ (press * u)
    return target


def simulate_allegro(
    object: str = "sphere",
    duration: float = 8.0,
    seed: int = 0,
    encoder_noise: float = 0.0,
    progress: bool = True,
    rate: float = 200.0,
    settle: float = 0.6,
    segment: float = 1.5,
    amplitude: float = 0.7,
    shift: float = 0.004,
    profile: str = "return",
    press: float | None = None,
    **scene_kw,
) -> tuple[JointLog, dict]:
    """Simulate the Allegro hand holding a moving object; return the joint log and the ground truth.

    The first ``settle`` s (fingers closing onto the held object) are simulated but not logged.
    ``encoder_noise`` (rad, std) is added to the logged angles; with noise the logged velocities are the
    central differences of the noisy angles (as from encoders), without noise the velocity sensors.

    Truth (arrays with the logged sample axis first, fingers second, ``n = 4``):
    ``in_contact (m, n)``, ``contact_point_tip (m, n, 3)`` (on the tip surface, tip coordinates, m),
    ``contact_point_world (m, n, 3)``, ``normal_world (m, n, 3)`` (tip's outward normal),
    ``normal_tip (m, n, 3)``, ``penetration (m, n)`` (m), ``slip_velocity (m, n, 3)`` (tangential
    velocity of the object relative to the tip at the contact, world, m/s), ``slip_speed (m, n)``,
    ``object_pos (m, 3)``, ``object_rot (m, 3, 3)``, ``tip_pos``/``tip_rot`` (MuJoCo's), ``q_true``,
    ``qd_true``, ``segment_index (m,)``; and facts: ``finger_names``, ``object``, ``half_extents``, ...
    Missing contacts are NaN.
    """
    from .adapters import require

    mujoco = require("mujoco", "mujoco")
    xml, info = build_scene(object, **scene_kw)
    m = mujoco.MjModel.from_xml_string(xml)
    _restore_precision(m)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    pose, segs = _trajectory(duration, rng, settle, segment, amplitude, shift, profile)
    nj = 16
    jq = np.array([m.jnt_qposadr[m.joint(n).id] for n in info["joints"]])
    jv = np.array([m.jnt_dofadr[m.joint(n).id] for n in info["joints"]])
    # start slightly open, servo towards the squeezed grasp
    d.qpos[jq] = ALLEGRO_GRASP - 0.05 * (np.arange(16) % 4 != 0)
    tip_bodies = [m.body(b).id for b in TIP_LINKS]
    if press is not None:
        d.ctrl[:] = _press_targets(m, d, mujoco, jq, jv, tip_bodies, press)
    else:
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
    rec = {k: [] for k in ("t", "q", "qd", "pt", "pw", "nw", "pen", "slip", "inc", "op", "oR", "tp", "tR")}
    jp1, jr1, jp2, jr2 = (np.zeros((3, m.nv)) for _ in range(4))
    it = range(nsteps)
    if progress:
        try:
            from tqdm import tqdm

            it = tqdm(it, desc=f"MuJoCo Allegro + {object}", unit="step", mininterval=0.5)
        except ImportError:
            pass
    for k in it:
        t = k * dt
        p, q = pose(t)
        d.mocap_pos[mocap] = p
        d.mocap_quat[mocap] = q
        mujoco.mj_step(m, d)
        t = (k + 1) * dt
        if t < settle - 1e-12 or (k + 1) % every:
            continue
        rec["t"].append(t)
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
        qd_log = np.gradient(q_log, t_log, axis=0)
    seg_idx = np.clip(((A["t"] - settle) // segment).astype(int), 0, max(len(segs) - 1, 0))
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
    )
    facts = dict(
        finger_names=TIP_LINKS,
        object=object,
        half_extents=info["half_extents"],
        tip_radius=TIP_RADIUS,
        segments=[(a.tolist(), float(g), s.tolist()) for a, g, s in segs],
        timestep=dt,
        rate=1.0 / (every * dt),
        encoder_noise=float(encoder_noise),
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


def _references(truth, surfaces):
    """Velocity-free references: the run's mean contact point, and the tip point facing the object centre."""
    pt, inc = truth["contact_point_tip"], truth["in_contact"]
    R, P, c = truth["tip_rot"], truth["tip_pos"], truth["object_pos"]
    m, n = inc.shape
    fixed = np.full((m, n, 3), np.nan)
    facing = np.full((m, n, 3), np.nan)
    fixed_n = np.full((m, n, 3), np.nan)
    facing_n = np.full((m, n, 3), np.nan)
    for i, s in enumerate(surfaces):
        mean = np.nanmean(pt[inc[:, i], i], axis=0) if inc[:, i].any() else np.array([0, 0, 1.0])
        fp = s.project(mean)
        fixed[:, i] = fp
        fixed_n[:, i] = np.einsum("mij,j->mi", R[:, i], s.normal(fp))
        d = np.einsum("mji,mj->mi", R[:, i], c - P[:, i])
        sp = s.point(s.support_direction(d))
        facing[:, i] = sp
        facing_n[:, i] = np.einsum("mij,mj->mi", R[:, i], s.normal(sp))
    return {"fixed point": (fixed, fixed_n), "facing object centre": (facing, facing_n)}


def run_validation(out_dir, noise: float = 0.0, overwrite: bool = False, quick: bool = False, objects=("sphere", "box"), seed: int = 0) -> str:
    """Simulate, run the observer (when ``kincontact.observer`` is available), compare with the truth.

    Writes ``errors_<object>.png`` (contact point / normal errors over time per finger) and
    ``rolling_<object>.png`` into ``out_dir`` and returns a summary table (text; also written to
    ``summary.txt``). ``quick`` simulates 3 s instead of 8 s.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .contact import ContactType
    from .models import load_hand
    from .scene import Scene

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise InputError(f"run_validation: {str(out)!r} exists and is not empty (pass overwrite=True)")
    out.mkdir(parents=True, exist_ok=True)
    try:
        from .observer import observe
    except ImportError:
        observe = None
    hand = load_hand("allegro_right", backend="mujoco")
    lines = [f"kincontact MuJoCo validation (Allegro hand; encoder noise {noise:g} rad; observer {'on' if observe else 'not available'})", ""]
    header = f"{'object':7s} {'finger':14s} {'roll/seg mm':>12s} {'contact %':>9s} {'slip mm/s':>9s} {'pen mm':>7s} " + " ".join(
        f"{k:>22s}" for k in ("observer pt mm / n deg", "fixed pt mm / n deg", "facing pt mm / n deg")
    )
    lines.append(header)
    for obj in objects:
        log, truth = simulate_allegro(obj, duration=3.0 if quick else 8.0, seed=seed, encoder_noise=noise, progress=False)
        flog = hand.fingertip_log(log)
        scene = Scene(hand.finger_names, hand.surfaces, (ContactType.ROLLING,) * hand.n)
        est = {}
        if observe is not None:
            try:
                res = observe(flog, scene)
                est["observer"] = (np.asarray(res.contact_point_tip), np.asarray(res.normal_world))
            except Exception as exc:  # noqa: BLE001 - report, keep the rest of the validation
                lines.append(f"  observer failed on {obj}: {type(exc).__name__}: {exc}")
        refs = _references(truth, hand.surfaces)
        inc = truth["in_contact"]
        roll = rolling_distance(truth)
        fig, axs = plt.subplots(2, hand.n, figsize=(4 * hand.n, 6), sharex=True, squeeze=False)
        for i, f in enumerate(hand.finger_names):
            cols = []
            for name, (P, N) in {**est, **refs}.items():
                e_p = np.linalg.norm(P[:, i] - truth["contact_point_tip"][:, i], axis=-1) * 1e3
                e_n = _angle_deg(N[:, i], truth["normal_world"][:, i])
                e_p[~inc[:, i]] = np.nan
                e_n[~inc[:, i]] = np.nan
                axs[0, i].plot(log.t, e_p, label=name, lw=1)
                axs[1, i].plot(log.t, e_n, label=name, lw=1)
                cols.append(f"{np.nanmedian(e_p):9.2f} / {np.nanmedian(e_n):7.2f}   " if inc[:, i].any() else f"{'-':>22s}")
            if "observer" not in est:
                cols.insert(0, f"{'-':>22s}")
            axs[0, i].set_title(f)
            axs[1, i].set_xlabel("t [s]")
            slip = np.nanmedian(truth["slip_speed"][inc[:, i], i]) * 1e3 if inc[:, i].any() else np.nan
            pen = np.nanmedian(truth["penetration"][inc[:, i], i]) * 1e3 if inc[:, i].any() else np.nan
            lines.append(
                f"{obj:7s} {f:14s} {np.nanmedian(roll[:, i]) * 1e3 if np.isfinite(roll[:, i]).any() else np.nan:12.2f} "
                f"{100 * inc[:, i].mean():9.1f} {slip:9.2f} {pen:7.3f} " + " ".join(cols)
            )
        axs[0, 0].set_ylabel("contact point error [mm]")
        axs[1, 0].set_ylabel("normal error [deg]")
        axs[0, 0].legend(fontsize=7)
        fig.suptitle(f"Allegro + {obj}: errors over time (in-contact samples)")
        fig.tight_layout()
        fig.savefig(out / f"errors_{obj}.png", dpi=110)
        plt.close(fig)
        fig, axs = plt.subplots(1, hand.n, figsize=(4 * hand.n, 3.2), squeeze=False)
        for i, f in enumerate(hand.finger_names):
            P = truth["contact_point_tip"][:, i] * 1e3
            axs[0, i].plot(log.t, P, lw=1)
            axs[0, i].set_title(f"{f}: true contact (tip frame)")
            axs[0, i].set_xlabel("t [s]")
        axs[0, 0].set_ylabel("x, y, z [mm]")
        fig.tight_layout()
        fig.savefig(out / f"rolling_{obj}.png", dpi=110)
        plt.close(fig)
    lines += ["", "roll/seg: median over segments of the span of the true contact over the tip; slip: median tangential",
              "relative speed at the contact; pen: median penetration; errors: medians over in-contact samples."]
    text = "\n".join(lines)
    (out / "summary.txt").write_text(text + os.linesep)
    return text
