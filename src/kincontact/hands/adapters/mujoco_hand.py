# MuJoCo conventions and how this adapter converts them
# -----------------------------------------------------
# * Jacobians: ``mujoco.mj_jac(m, d, jacp, jacr, point, body)`` (and mj_jacSite / mj_jacBody, which call
#   it at the site / body origin) fill two 3 x nv matrices: ``jacp`` = velocity of the material point
#   ``point`` (world coordinates) fixed to ``body``, world axes; ``jacr`` = angular velocity, world axes.
#   Stacked as [jacp; jacr] evaluated at the tip origin this is the LOCAL_WORLD_ALIGNED (v, ω) Jacobian
#   kincontact uses. They need ``mj_kinematics`` and ``mj_comPos`` (cdof) to have run.
# * Quaternions: MuJoCo stores (w, x, y, z) (body_quat, site_quat, geom_quat, a free joint's qpos[3:7]);
#   converted with kincontact.rotations.quat_wxyz_to_matrix. World poses come from xmat / site_xmat
#   (row-major 3 x 3 in a 9-vector).
# * qpos vs qvel: a joint's configuration starts at ``jnt_qposadr`` and its velocity at ``jnt_dofadr``; they
#   differ as soon as a free or ball joint precedes it. Hinge / slide joints use one of each; a free
#   joint 7 qpos (pos, quat wxyz) and 6 dofs (linear velocity in world axes, then angular velocity in
#   the body frame). Jacobian columns are picked at ``jnt_dofadr``.
# * Body frames: ``xpos`` / ``xmat`` are the body frames (the URDF link frames), not the inertial frames
#   (``xipos``).
# * Couplings: <equality><joint joint1 joint2 polycoef> (and URDF <mimic>, which MuJoCo's URDF importer
#   turns into such an equality) are soft constraints of MuJoCo's *dynamics*; ``mj_kinematics`` does not
#   enforce them. The adapter applies their linear part exactly:
#   q1 = qpos0_1 + a0 + a1 (q2 - qpos0_2). Non-linear polycoef terms are refused.
# * URDF import: MuJoCo fuses links attached by fixed joints ("fusestatic", on by default for URDF),
#   which would remove the fingertip links; the adapter adds <mujoco><compiler fusestatic="false"
#   discardvisual="true" .../></mujoco> to the URDF text it compiles. The text is compiled from a string,
#   for which MuJoCo resolves relative mesh paths against the working directory: every mesh path is made
#   absolute first (package:// URIs resolved, relative paths taken relative to the URDF's folder).
# * MJCF: compiled from its path, so <include>, meshdir and default classes are MuJoCo's own business.
# * Tendon couplings: <equality><tendon tendon1= [tendon2=]> on fixed tendons (sums of joint angles, as
#   the Shadow hand's J1/J2 pairs) are applied like joint equalities (kincontact.hands.adapters.tendon_equality);
#   the reference lengths are ``tendon_length0`` (at qpos0).
# * Floating base: a free joint is frozen at qpos0 (the body's pose in the file); ``base_pose`` on top.
#   Its 7 qpos / 6 dofs are not joints of the hand (a joint log does not measure them).
"""Hands from MJCF / URDF models through MuJoCo (``pip install kincontact[mujoco]``)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Sequence

import numpy as np

from ...errors import InputError, ModelError
from ...rotations import quat_wxyz_to_matrix
from ...surfaces import Surface
from ..base import Hand
from . import (
    Coupling,
    EvaluatingHand,
    JointMap,
    ModelSource,
    aliases_of,
    apply_base,
    check_base_pose,
    read_model,
    require,
    surface_from_shape,
    tendon_equality,
    tip_offset_for,
    tip_specs,
    urdf_joints,
    urdf_mesh_paths,
)

__all__ = ["MujocoHand", "urdf_for_mujoco", "compile_model"]


def urdf_for_mujoco(src: ModelSource, package_dirs=(), discard_visual: bool = True) -> str:
    """URDF text prepared for MuJoCo's importer: static links kept, package:// URIs resolved."""
    old = src.root.find("mujoco/compiler")
    meshdir = old.get("meshdir", "") if old is not None else ""
    root = urdf_mesh_paths(src, package_dirs, meshdir)
    mj = root.find("mujoco")
    if mj is None:
        mj = ET.Element("mujoco")
        root.insert(0, mj)
    comp = mj.find("compiler")
    if comp is None:
        comp = ET.SubElement(mj, "compiler")
    if src.path is not None:
        comp.attrib.pop("meshdir", None)  # folded into the (now absolute) mesh paths
    comp.set("fusestatic", "false")
    comp.set("discardvisual", "true" if discard_visual else "false")
    comp.set("balanceinertia", "true")
    comp.set("strippath", "false")
    for k, v in (("boundmass", "1e-6"), ("boundinertia", "1e-12")):
        if comp.get(k) is None:
            comp.set(k, v)
    return ET.tostring(root, encoding="unicode")


def compile_model(src: ModelSource, package_dirs=()):
    """Compile a URDF / MJCF source with MuJoCo (ModelError with MuJoCo's message on failure)."""
    mujoco = require("mujoco", "mujoco")
    where = repr(str(src.path)) if src.path else "model text"
    try:
        if src.fmt == "urdf":
            return mujoco.MjModel.from_xml_string(urdf_for_mujoco(src, package_dirs))
        if src.path is not None:
            return mujoco.MjModel.from_xml_path(str(src.path))
        return mujoco.MjModel.from_xml_string(src.text)
    except Exception as exc:  # MuJoCo raises ValueError with the compiler's message
        raise ModelError(f"MuJoCo cannot compile {where}: {exc}") from None


def _fixed_tendon(m, t: int, mujoco) -> list[tuple[str, float]] | None:
    """``[(joint, coef)]`` of a fixed tendon, ``None`` for a spatial one."""
    out = []
    for k in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
        if int(m.wrap_type[k]) != int(mujoco.mjtWrap.mjWRAP_JOINT):
            return None
        out.append((m.joint(int(m.wrap_objid[k])).name, float(m.wrap_prm[k])))
    return out


def model_couplings(m) -> list[Coupling]:
    """Linear joint couplings of the compiled model's active joint and (fixed-)tendon equalities."""
    mujoco = require("mujoco", "mujoco")
    out = []
    active = getattr(m, "eq_active0", None)
    ref = {m.joint(j).name: float(m.qpos0[m.jnt_qposadr[j]]) for j in range(m.njnt) if int(m.jnt_type[j]) in (2, 3)}
    for e in range(m.neq):
        kind = int(m.eq_type[e])
        if active is not None and not active[e]:
            continue
        o1, o2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        a = np.asarray(m.eq_data[e, :5], float)
        if kind == int(mujoco.mjtEq.mjEQ_JOINT):
            n1 = m.joint(o1).name
            c = tendon_equality([(n1, 1.0)], [(m.joint(o2).name, 1.0)] if o2 >= 0 else None, a, ref, f"joint equality on {n1!r}")
        elif kind == int(mujoco.mjtEq.mjEQ_TENDON):
            t1 = _fixed_tendon(m, o1, mujoco)
            t2 = _fixed_tendon(m, o2, mujoco) if o2 >= 0 else []
            if t1 is None or t2 is None:
                continue  # spatial tendons: not a joint coupling
            c = tendon_equality(t1, t2 or None, a, ref, f"tendon equality on {m.tendon(o1).name!r}")
        else:
            continue
        if c is not None:
            out.append(c)
    return out


_SHAPES = {"mjGEOM_SPHERE": "sphere", "mjGEOM_CAPSULE": "capsule", "mjGEOM_ELLIPSOID": "ellipsoid"}


class MujocoHand(EvaluatingHand, Hand):
    """A :class:`~kincontact.hands.base.Hand` computed by MuJoCo from an MJCF or URDF model.

    Same parameters as :class:`~kincontact.hands.adapters.PinocchioHand`; ``tips`` name MuJoCo sites or bodies
    (a site is looked up first). ``model`` may also be a compiled ``mujoco.MjModel``.
    """

    def __init__(
        self,
        model,
        tips,
        surfaces: Sequence[Surface | None] | None = None,
        couplings: Sequence[Coupling] = (),
        joint_order: Sequence[str] | None = None,
        base_pose=None,
        package_dirs: Sequence[str] = (),
    ):
        mujoco = require("mujoco", "mujoco")
        self._mj = mujoco
        order = None
        where = "MjModel"
        if isinstance(model, mujoco.MjModel):
            m = model
            self.source = None
        else:
            src = read_model(model)
            self.source = src
            where = repr(str(src.path)) if src.path else "model text"
            m = compile_model(src, package_dirs)
            if src.fmt == "urdf":
                order = urdf_joints(src.root)[0]
        self.model = m
        specs = tip_specs(tips)
        if surfaces is not None:
            if len(surfaces) != len(specs):
                raise InputError(f"surfaces: expected {len(specs)} entries (one per tip), got {len(surfaces)}")
            specs = [type(s)(s.name, s.frame, sf if sf is not None else s.surface) for s, sf in zip(specs, surfaces)]

        scalar = {}
        for j in range(m.njnt):
            t = int(m.jnt_type[j])
            name = m.joint(j).name
            if t in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                if not name:
                    raise ModelError(f"{where}: joint {j} has no name (every hinge / slide joint needs one)")
                scalar[name] = (int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]))
            elif t == int(mujoco.mjtJoint.mjJNT_BALL):
                raise ModelError(f"{where}: ball joint {name!r} is not supported")
        all_names = [n for n in (order or []) if n in scalar] + [n for n in scalar if n not in (order or [])]
        self.joint_map = JointMap.build(all_names, model_couplings(m) + list(couplings), joint_order, where)
        self.joint_names = self.joint_map.joint_names
        self._qadr = np.array([scalar[n][0] for n in self.joint_map.all_names], dtype=int)
        self._dadr = np.array([scalar[n][1] for n in self.joint_map.all_names], dtype=int)

        self.finger_names = tuple(s.name for s in specs)
        self.finger_aliases = aliases_of(specs)
        tips_b, surfs, offsets = [], [], []
        for s in specs:
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s.frame)
            if sid >= 0:
                body = int(m.site_bodyid[sid])
                R_bf, p_bf = quat_wxyz_to_matrix(m.site_quat[sid]), np.array(m.site_pos[sid])
            else:
                body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, s.frame)
                if body < 0:
                    sites = [m.site(i).name for i in range(m.nsite)]
                    bodies = [m.body(i).name for i in range(m.nbody)]
                    raise ModelError(f"{where}: no site or body named {s.frame!r} (sites: {sites}; bodies: {bodies})")
                R_bf, p_bf = np.eye(3), np.zeros(3)
            surf = s.surface
            R_off, p_off = s.pose if s.pose is not None else (np.eye(3), np.zeros(3))
            if surf is None:
                kind, dims, R_bg, p_bg = self._tip_geometry(body, where, s.frame)
                surf = surface_from_shape(kind, dims)
                # geometry in the tip frame's coordinates
                R_off, p_off = tip_offset_for(kind, R_bf.T @ R_bg, R_bf.T @ (p_bg - p_bf))
            if not isinstance(surf, Surface):
                raise InputError(f"tip {s.name!r}: surface must be a kincontact Surface, got {surf!r}")
            # body <- tip placement
            tips_b.append((body, R_bf @ R_off, p_bf + R_bf @ p_off))
            surfs.append(surf)
            offsets.append((R_off, p_off))
        self._tips = tips_b
        self.surfaces = tuple(surfs)
        self.tip_offsets = tuple(offsets)
        self.data = mujoco.MjData(m)
        self._qpos0 = np.array(m.qpos0)
        self._R_base, self._p_base = check_base_pose(base_pose)

    def _tip_geometry(self, body, where, name):
        mj = self._mj
        m = self.model
        cands = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != body:
                continue
            kind = _SHAPES.get(mj.mjtGeom(int(m.geom_type[g])).name)
            if kind is None:
                continue
            collides = bool(m.geom_contype[g] or m.geom_conaffinity[g])
            size = m.geom_size[g]
            dims = {"sphere": size[:1], "capsule": size[:2], "ellipsoid": size[:3]}[kind]
            p = np.array(m.geom_pos[g])
            cands.append((0 if collides else 1, float(np.linalg.norm(p)), kind, dims, quat_wxyz_to_matrix(m.geom_quat[g]), p))
        if not cands:
            raise ModelError(
                f"{where}: body of tip {name!r} has no sphere, capsule or ellipsoid geom; give its surface (tips file or surfaces=)"
            )
        cands.sort(key=lambda c: (c[0], c[1]))
        _, _, kind, dims, R, p = cands[0]
        return kind, dims, R, p

    def qpos(self, q) -> np.ndarray:
        """MuJoCo's ``qpos (model.nq,)`` for the hand's joint angles ``q (nq,)`` (free joints at qpos0)."""
        qp = self._qpos0.copy()
        qp[self._qadr] = self.joint_map.full(self.check_q(q))
        return qp

    def link_geometry(self, q) -> dict[str, np.ndarray]:
        """The model's link geometry, for drawing (``kincontact view``), for joint angles ``q (..., nq)``:
        every geom on a body of the hand (geoms of the world body, planes and height fields left out), world
        coordinates (m). Spheres, capsules, cylinders and ellipsoids as capsules: end points ``"a", "b" (...,
        G, 3)`` and radii ``"r" (G,)`` (a sphere has ``a = b``; an ellipsoid is the capsule along its longest
        axis with the larger other semi-axis as radius); boxes and meshes as boxes: ``"box" (..., K, 8, 3)``,
        the corners of the box or of the mesh's bounding box (MuJoCo's ``geom_aabb``), corner ``k`` at the
        signs of the bits of ``k`` along the geom's x, y, z."""
        mj = self._mj
        q = self.check_q(q)
        lead = q.shape[:-1]
        qf = self.joint_map.full(q.reshape(-1, self.nq))
        m, d = self.model, self.data
        T = mj.mjtGeom
        skip = {int(T.mjGEOM_PLANE), int(T.mjGEOM_HFIELD)}
        rounded = {int(T.mjGEOM_SPHERE), int(T.mjGEOM_CAPSULE), int(T.mjGEOM_CYLINDER), int(T.mjGEOM_ELLIPSOID)}
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0 and int(m.geom_type[g]) not in skip]
        caps = [g for g in geoms if int(m.geom_type[g]) in rounded]
        boxes = [g for g in geoms if int(m.geom_type[g]) not in rounded]
        half, r = np.zeros((len(caps), 3)), np.zeros(len(caps))  # capsule half-axis in the geom frame
        for k, g in enumerate(caps):
            kind, size = int(m.geom_type[g]), m.geom_size[g]
            if kind in (int(T.mjGEOM_CAPSULE), int(T.mjGEOM_CYLINDER)):
                r[k], half[k, 2] = size[0], size[1]
            elif kind == int(T.mjGEOM_ELLIPSOID):
                j = int(np.argmax(size[:3]))
                r[k] = max(size[i] for i in range(3) if i != j)
                half[k, j] = size[j] - r[k]
            else:
                r[k] = size[0]
        signs = np.array([[(k >> i & 1) * 2.0 - 1.0 for i in range(3)] for k in range(8)])  # (8, 3)
        corners = m.geom_aabb[boxes, None, :3] + signs[None] * m.geom_aabb[boxes, None, 3:]  # (K, 8, 3) geom frame
        A = np.empty((len(qf), len(caps), 3))
        B = np.empty((len(qf), len(caps), 3))
        C = np.empty((len(qf), len(boxes), 8, 3))
        for i, qa in enumerate(qf):
            d.qpos[:] = self._qpos0
            d.qpos[self._qadr] = qa
            mj.mj_kinematics(m, d)
            X = d.geom_xmat[caps].reshape(-1, 3, 3)
            ax = np.einsum("gij,gj->gi", X, half)
            A[i], B[i] = d.geom_xpos[caps] - ax, d.geom_xpos[caps] + ax
            C[i] = d.geom_xpos[boxes, None] + np.einsum("gij,gkj->gki", d.geom_xmat[boxes].reshape(-1, 3, 3), corners)

        def world(x):
            return (np.einsum("ij,...j->...i", self._R_base, x) + self._p_base).reshape(lead + x.shape[1:])

        return {"a": world(A), "b": world(B), "r": r, "box": world(C)}

    def _eval(self, q, jac: bool):
        mj = self._mj
        q = self.check_q(q)
        lead = q.shape[:-1]
        qf = self.joint_map.full(q.reshape(-1, self.nq))
        n, m, d = self.n, self.model, self.data
        R = np.empty((len(qf), n, 3, 3))
        p = np.empty((len(qf), n, 3))
        J = np.empty((len(qf) if jac else 0, n, 6, self.nq))  # filled only when jac
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        for k, qa in enumerate(qf):
            d.qpos[:] = self._qpos0
            d.qpos[self._qadr] = qa
            mj.mj_kinematics(m, d)
            if jac:
                mj.mj_comPos(m, d)
            for i, (b, Rl, pl) in enumerate(self._tips):
                Xb = d.xmat[b].reshape(3, 3)
                R[k, i] = Xb @ Rl
                p[k, i] = d.xpos[b] + Xb @ pl
                if jac:
                    mj.mj_jac(m, d, jacp, jacr, p[k, i], b)
                    J[k, i, :3] = jacp[:, self._dadr] @ self.joint_map.C
                    J[k, i, 3:] = jacr[:, self._dadr] @ self.joint_map.C
        if jac:
            R, p, J = apply_base(self._R_base, self._p_base, R, p, J)
            return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), J.reshape(lead + (n, 6, self.nq))
        R, p = apply_base(self._R_base, self._p_base, R, p)
        return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), None

    def __repr__(self):
        return f"MujocoHand(fingers={list(self.finger_names)}, nq={self.nq})"
