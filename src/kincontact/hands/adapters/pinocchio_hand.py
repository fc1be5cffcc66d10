# Pinocchio conventions and how this adapter converts them
# --------------------------------------------------------
# * Jacobians: ``pinocchio.getFrameJacobian(model, data, frame_id, rf)`` returns a 6 x nv matrix whose
#   rows are the LINEAR part first, then the angular part -- the same (v, ω) order as kincontact. ``rf``
#   (pinocchio.ReferenceFrame) is WORLD (v of the point at the world origin, world axes), LOCAL (v of the
#   frame origin, frame axes) or LOCAL_WORLD_ALIGNED (v of the frame origin, world axes). kincontact's
#   ``tip_jacobians`` are LOCAL_WORLD_ALIGNED, so that reference frame is requested and used unchanged.
# * Twist derivatives: after ``pinocchio.computeForwardKinematicsDerivatives(model, data, q, v, a)``,
#   ``getFrameVelocityDerivatives(model, data, frame_id, LOCAL_WORLD_ALIGNED)`` returns (∂V/∂q, ∂V/∂v), both
#   6 x nv. ∂V/∂v is the frame Jacobian; ∂V/∂q is the change of the twist J(q) v minus ω × (change of the
#   frame origin) in the linear rows -- exactly Hand.kinematics_with_derivatives' K (checked against its
#   central differences in tests/test_hand_derivatives.py). For a continuous joint both are per unit angle.
# * Quaternions: Pinocchio / Eigen store quaternions as (x, y, z, w) (e.g. in a free-flyer's q and in
#   ``SE3ToXYZQUAT``); this adapter never reads quaternions, it takes rotation matrices from ``oMf``.
# * Configuration vs velocity: q (nq) and v (nv) differ. A continuous (unbounded revolute) joint has
#   nq = 2 (cos θ, sin θ) and nv = 1; a free flyer nq = 7 (x, y, z, qx, qy, qz, qw), nv = 6. kincontact's
#   joint vector has one angle per scalar joint; it is written into q as θ or (cos θ, sin θ), and the
#   Jacobian columns are picked at each joint's ``idx_v``.
# * Mimic joints: models are built with ``mimic=False`` (every mimic joint is an ordinary joint in
#   Pinocchio); the coupling is applied by the adapter's affine joint map (see kincontact.hands.adapters).
# * Floating base: a URDF "floating" joint is frozen at the neutral configuration (identity, i.e. the
#   joint's origin); an MJCF <freejoint> is removed before import, which freezes the body at its pose in
#   the file (MuJoCo's qpos0, as the MuJoCo adapter does). ``base_pose`` is applied on top.
# * MJCF import (pinocchio.buildModelFromMJCF, 3.x / 4.x) reads neither <include> nor the position /
#   orientation that default classes give geoms and sites, and drops the pose of top-level bodies. The
#   adapter therefore imports a prepared copy (kincontact.hands.adapters.flatten_mjcf: includes inlined,
#   default classes written out; then free joints removed, the top-level bodies wrapped in one body at
#   the origin, mesh geoms and the sections kinematics does not need dropped) and, when MuJoCo is
#   installed, checks every body placement against MuJoCo's compiler.
# * URDF mesh paths: made absolute (kincontact.hands.adapters.urdf_mesh_paths) before the geometry is read.
# * Geometry: GeometryObject.placement is relative to its parent JOINT frame; Frame.placement too. The
#   tip geometry in tip coordinates is ``frame.placement^-1 * geom.placement``. coal shapes: Sphere
#   (radius), Capsule (radius, halfLength; axis z), Ellipsoid (radii).
"""Hands from URDF / MJCF models through Pinocchio (``pip install kincontact[pinocchio]``)."""

from __future__ import annotations

import copy
import os
import tempfile
import xml.etree.ElementTree as ET
from typing import Sequence

import numpy as np

from ..._validate import MAX_MAGNITUDE
from ...errors import InputError, ModelError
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
    flatten_mjcf,
    mjcf_joints,
    package_dirs_for,
    read_model,
    require,
    surface_from_shape,
    tip_offset_for,
    tip_specs,
    urdf_joints,
    urdf_mesh_paths,
)

__all__ = ["PinocchioHand"]


_WRAPPER = "kincontact_world"
_NOT_KINEMATIC = ("tendon", "equality", "actuator", "sensor", "contact", "keyframe", "custom", "extension", "visual", "statistic")


def mjcf_for_pinocchio(src: ModelSource) -> tuple[str, ET.Element]:
    """The MJCF text Pinocchio's importer is given, and the flattened XML (:func:`flatten_mjcf`) it was
    made from (see the notes at the top of this module)."""
    flat = flatten_mjcf(src)
    root = copy.deepcopy(flat)
    for tag in _NOT_KINEMATIC:
        for el in root.findall(tag):
            root.remove(el)
    for asset in root.findall("asset"):
        for el in [e for e in asset if e.tag in ("mesh", "hfield", "skin")]:
            asset.remove(el)
    for wb in root.findall("worldbody"):
        for parent in wb.iter():
            for c in list(parent):
                if c.tag == "freejoint" or (c.tag == "joint" and c.get("type") == "free"):
                    parent.remove(c)
                elif c.tag == "geom" and (c.get("mesh") or c.get("type") in ("mesh", "hfield", "sdf")):
                    parent.remove(c)
        tops = [c for c in wb if c.tag == "body"]
        if tops:
            wrapper = ET.Element("body", {"name": _WRAPPER})
            at = list(wb).index(tops[0])
            for c in tops:
                wb.remove(c)
                wrapper.append(c)
            wb.insert(at, wrapper)
    return ET.tostring(root, encoding="unicode"), flat


def _shape_of(geometry):
    kind = type(geometry).__name__.lower()
    if kind == "sphere":
        return "sphere", (geometry.radius,)
    if kind == "capsule":
        return "capsule", (geometry.radius, geometry.halfLength)
    if kind == "ellipsoid":
        return "ellipsoid", tuple(np.asarray(geometry.radii, float))
    return None, None


class PinocchioHand(EvaluatingHand, Hand):
    """A :class:`~kincontact.hands.base.Hand` computed by Pinocchio from a URDF or MJCF model.

    Parameters
    ----------
    model : path of a ``.urdf`` / MJCF ``.xml`` file, or its XML text (told apart by the root element).
    tips : fingertip frame names (Pinocchio frame names, e.g. URDF link names), or
        :class:`~kincontact.hands.adapters.TipSpec` / dicts ``{name, frame, surface}``; the finger order.
    surfaces : optional per-finger :class:`~kincontact.surfaces.Surface` (or ``None`` = read from the
        tip link's collision geometry); overrides surfaces given in ``tips``.
    couplings : extra :class:`~kincontact.hands.adapters.Coupling` s on top of the model's mimic / equality ones.
    joint_order : optional order of the independent joints (default: model file order).
    base_pose : optional ``(R, p)`` or 4x4 pose of the model's world in kincontact's world.
    package_dirs : extra directories for ``package://`` URIs.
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
        pin = require("pinocchio", "pinocchio")
        self._pin = pin
        src = read_model(model)
        specs = tip_specs(tips)
        if surfaces is not None:
            if len(surfaces) != len(specs):
                raise InputError(f"surfaces: expected {len(specs)} entries (one per tip), got {len(surfaces)}")
            specs = [type(s)(s.name, s.frame, sf if sf is not None else s.surface) for s, sf in zip(specs, surfaces)]
        where = repr(str(src.path)) if src.path else "model text"
        self.source = src
        dirs = package_dirs_for(src, package_dirs)
        try:
            self._geom_error = None
            if src.fmt == "urdf":
                order, _floating, model_couplings = urdf_joints(src.root)
                text = ET.tostring(urdf_mesh_paths(src, package_dirs), encoding="unicode")
                self.model = pin.buildModelFromXML(text)
                try:
                    self.geom = pin.buildGeomFromUrdfString(self.model, text, pin.GeometryType.COLLISION, package_dirs=dirs)
                except Exception as exc:  # e.g. an unreadable collision mesh: go without geometry
                    self.geom, self._geom_error = None, " ".join(str(exc).split())
            else:
                text, flat = mjcf_for_pinocchio(src)
                order, model_couplings = mjcf_joints(flat)
                fd, tmp = tempfile.mkstemp(suffix=".xml")
                try:
                    with os.fdopen(fd, "w") as fh:
                        fh.write(text)
                    self.model = pin.buildModelFromMJCF(tmp)
                    try:
                        self.geom = pin.buildGeomFromMJCF(self.model, tmp, pin.GeometryType.COLLISION)
                    except Exception as exc:
                        self.geom, self._geom_error = None, " ".join(str(exc).split())
                finally:
                    os.unlink(tmp)
        except (ModelError, InputError):
            raise
        except Exception as exc:  # pinocchio raises ValueError / RuntimeError / ...
            raise ModelError(f"Pinocchio cannot build a model from {where}: {exc}") from None
        m = self.model

        # scalar joints (one angle each) and frozen free flyers
        self._scalar = {}  # name -> (idx_q, idx_v, nq)
        self._frozen = []
        for j in range(1, m.njoints):
            jm = m.joints[j]
            name = m.names[j]
            if jm.nv == 1 and jm.nq in (1, 2):
                self._scalar[name] = (jm.idx_q, jm.idx_v, jm.nq)
            elif jm.nv == 6 and jm.nq == 7:
                self._frozen.append(name)
            else:
                raise ModelError(
                    f"{where}: joint {name!r} ({jm.shortname()}) is not supported "
                    "(only revolute, continuous, prismatic and a floating base)"
                )
        missing = [n for n in order if n not in self._scalar]
        if src.fmt == "mjcf" and missing:
            raise ModelError(
                f"{where}: Pinocchio's MJCF importer dropped joint(s) {missing}; use the MuJoCo backend "
                "(--backend mujoco, backend='mujoco') or the model's URDF"
            )
        all_names = [n for n in order if n in self._scalar]
        all_names += [n for n in self._scalar if n not in all_names]
        self.joint_map = JointMap.build(all_names, list(model_couplings) + list(couplings), joint_order, where)
        self.joint_names = self.joint_map.joint_names
        self._idx = [self._scalar[n] for n in self.joint_map.all_names]
        self._q_neutral = pin.neutral(m)
        # where each joint angle goes in Pinocchio's q (θ, or cos θ and sin θ) and v, as index arrays
        self._lin = np.array([k for k, (_iq, _iv, nq) in enumerate(self._idx) if nq == 1], dtype=int)
        self._lin_q = np.array([self._idx[k][0] for k in self._lin], dtype=int)
        self._rot = np.array([k for k, (_iq, _iv, nq) in enumerate(self._idx) if nq == 2], dtype=int)
        self._rot_q = np.array([self._idx[k][0] for k in self._rot], dtype=int)
        self._cols = np.array([iv for (_iq, iv, _nq) in self._idx], dtype=int)
        self._v = np.zeros(m.nv)  # velocity and (zero) acceleration buffers of the derivative pass
        self._a = np.zeros(m.nv)
        self._vmap = np.zeros((m.nv, self.nq))  # Pinocchio's v = vmap @ (independent joint velocities)
        self._vmap[self._cols] = self.joint_map.C

        # tips
        self.finger_names = tuple(s.name for s in specs)
        self.finger_aliases = aliases_of(specs)
        frame_ids, surfs, offsets = [], [], []
        for s in specs:
            if not m.existFrame(s.frame):
                names = [f.name for f in m.frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
                raise ModelError(f"{where}: no frame named {s.frame!r} (body / operational frames: {names})")
            fid = m.getFrameId(s.frame)
            surf = s.surface
            R_off, p_off = s.pose if s.pose is not None else (np.eye(3), np.zeros(3))
            if surf is None:
                kind, dims, R_fg, p_fg = self._tip_geometry(fid, where, s.frame)
                surf = surface_from_shape(kind, dims)
                R_off, p_off = tip_offset_for(kind, R_fg, p_fg)
            if not isinstance(surf, Surface):
                raise InputError(f"tip {s.name!r}: surface must be a kincontact Surface, got {surf!r}")
            if np.abs(R_off - np.eye(3)).max() > 1e-12 or np.abs(p_off).max() > 1e-12:
                f = m.frames[fid]
                new = pin.Frame(
                    f"{s.frame}#kincontact_tip", f.parentJoint, fid, f.placement * pin.SE3(R_off, p_off), pin.FrameType.OP_FRAME
                )
                fid = m.addFrame(new, False)
            frame_ids.append(fid)
            surfs.append(surf)
            offsets.append((R_off, p_off))
        self._fids = frame_ids
        self.surfaces = tuple(surfs)
        self.tip_offsets = tuple(offsets)
        self.data = m.createData()
        self._R_base, self._p_base = check_base_pose(base_pose)
        self._based = base_pose is not None and not (np.array_equal(self._R_base, np.eye(3)) and not self._p_base.any())
        if src.fmt == "mjcf":
            self._check_mjcf_import(where)

    def _check_mjcf_import(self, where):
        """Compare joints, body and site placements with MuJoCo's compiler (when installed), at the zero
        joint angles: what Pinocchio's importer reads differently from MuJoCo is refused, not used."""
        try:
            import mujoco

            from .mujoco_hand import compile_model
        except ImportError:
            return
        mm = compile_model(self.source)
        md = mujoco.MjData(mm)
        mujoco.mj_kinematics(mm, md)
        pin, m, d = self._pin, self.model, self.data
        pin.forwardKinematics(m, d, self._q_neutral)
        pin.updateFramePlacements(m, d)
        mj_scalar = [mm.joint(j).name for j in range(mm.njnt) if int(mm.jnt_type[j]) in (2, 3)]  # slide, hinge
        if sorted(self._scalar) != sorted(mj_scalar):
            raise ModelError(
                f"{where}: Pinocchio's MJCF importer did not import the same joints as "
                "MuJoCo; use the MuJoCo backend (--backend mujoco, backend='mujoco')"
            )
        md.qpos[:] = mm.qpos0
        for j in range(mm.njnt):
            if int(mm.jnt_type[j]) in (2, 3):
                md.qpos[mm.jnt_qposadr[j]] = 0.0
        mujoco.mj_kinematics(mm, md)
        placed = [("body", mm.body(b).name, md.xpos[b], md.xmat[b]) for b in range(1, mm.nbody)]
        placed += [("site", mm.site(k).name, md.site_xpos[k], md.site_xmat[k]) for k in range(mm.nsite)]
        for kind, name, p_mj, R_mj in placed:
            if not name or not m.existFrame(name):
                continue
            M = d.oMf[m.getFrameId(name)]
            if np.abs(M.translation - p_mj).max() > 1e-9 or np.abs(M.rotation - R_mj.reshape(3, 3)).max() > 1e-9:
                raise ModelError(
                    f"{where}: Pinocchio's MJCF importer places {kind} {name!r} differently from MuJoCo; use the MuJoCo "
                    "backend (--backend mujoco, backend='mujoco')"
                )

    # ------------------------------------------------------------------------------------------------
    def _tip_geometry(self, fid, where, frame_name):
        m = self.model
        f = m.frames[fid]
        if self.geom is None:
            raise ModelError(
                f"{where}: the collision geometry could not be read ({self._geom_error}); "
                f"give the surface of tip {frame_name!r} in the tips file"
            )
        cands = []
        for go in self.geom.geometryObjects:
            if go.parentJoint != f.parentJoint:
                continue
            kind, dims = _shape_of(go.geometry)
            if kind is None:
                continue
            rel = f.placement.inverse() * go.placement
            direct = go.parentFrame == fid or (
                0 <= go.parentFrame < m.nframes
                and m.frames[go.parentFrame].parentFrame == fid
                and np.allclose(m.frames[go.parentFrame].placement.homogeneous, f.placement.homogeneous)
            )
            cands.append(
                (0 if direct else 1, float(np.linalg.norm(rel.translation)), kind, dims, np.array(rel.rotation), np.array(rel.translation))
            )
        if not cands:
            raise ModelError(
                f"{where}: frame {frame_name!r} has no sphere, capsule or ellipsoid "
                "collision geometry; give its surface (tips file or surfaces=)"
            )
        cands.sort(key=lambda c: (c[0], c[1]))
        _, _, kind, dims, R, p = cands[0]
        return kind, dims, R, p

    def _pin_q(self, qa: np.ndarray) -> np.ndarray:
        q = self._q_neutral.copy()
        q[self._lin_q] = qa[self._lin]
        if len(self._rot):
            th = qa[self._rot]
            q[self._rot_q] = np.cos(th)
            q[self._rot_q + 1] = np.sin(th)
        return q

    def configuration(self, q) -> np.ndarray:
        """Pinocchio's configuration vector ``(model.nq,)`` for the hand's joint angles ``q (nq,)``."""
        return self._pin_q(self.joint_map.full(self.check_q(q)))

    def _eval(self, q, jac: bool):
        pin = self._pin
        q = self.check_q(q)
        lead = q.shape[:-1]
        qf = self.joint_map.full(q.reshape(-1, self.nq))
        n, mm = self.n, len(qf)
        m, d = self.model, self.data
        H = np.empty((mm, n, 4, 4))
        Jv = np.empty((mm if jac else 0, n, 6, m.nv))  # filled only when jac; in Pinocchio's velocity coordinates
        place, frame_jac, lwa = pin.updateFramePlacements, pin.getFrameJacobian, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k in range(mm):
            qp = self._pin_q(qf[k])
            if jac:
                pin.computeJointJacobians(m, d, qp)
            else:
                pin.forwardKinematics(m, d, qp)
            place(m, d)
            for i, fid in enumerate(self._fids):
                H[k, i] = d.oMf[fid].homogeneous
                if jac:
                    Jv[k, i] = frame_jac(m, d, fid, lwa)
        R, p = np.ascontiguousarray(H[..., :3, :3]), np.ascontiguousarray(H[..., :3, 3])  # contiguous, as before
        J = Jv @ self._vmap  # columns per independent joint
        if jac:
            if self._based:
                R, p, J = apply_base(self._R_base, self._p_base, R, p, J)
            return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), J.reshape(lead + (n, 6, self.nq))
        if self._based:
            R, p = apply_base(self._R_base, self._p_base, R, p)
        return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), None

    def kinematics_with_derivatives(self, q, qd):
        """As :meth:`kincontact.hands.base.Hand.kinematics_with_derivatives`, analytic: per sample one
        ``computeForwardKinematicsDerivatives`` and per tip one ``getFrameVelocityDerivatives``
        (``LOCAL_WORLD_ALIGNED``), which gives the Jacobian and ``K`` together (notes at the top)."""
        pin = self._pin
        nq, n = self.nq, self.n
        q, qd = _checked(q, "q", nq, self), _checked(qd, "qd", nq, self)
        if qd.shape != q.shape:
            raise InputError(f"qd: expected the shape of q {q.shape}, got {qd.shape}")
        lead = q.shape[:-1]
        jm = self.joint_map
        qf = jm.full(q.reshape(-1, nq))
        vf = qd.reshape(-1, nq) @ self._vmap.T  # Pinocchio's v (couplings are affine: v = C qd)
        mm = len(qf)
        m, d, a, lwa = self.model, self.data, self._a, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        H = np.empty((mm, n, 4, 4))
        G = np.empty((mm, n, 12, m.nv))  # rows: ∂V/∂q (K), then ∂V/∂v (J), in Pinocchio's velocity coordinates
        fk, place, vel = pin.computeForwardKinematicsDerivatives, pin.updateFramePlacements, pin.getFrameVelocityDerivatives
        fids = self._fids
        for k in range(mm):
            fk(m, d, self._pin_q(qf[k]), vf[k], a)
            place(m, d)
            Hk, Gk = H[k], G[k]
            for i, fid in enumerate(fids):
                Hk[i] = d.oMf[fid].homogeneous
                Gk[i, :6], Gk[i, 6:] = vel(m, d, fid, lwa)
        G = G @ self._vmap  # (mm, n, 12, nq): columns per independent joint
        R, p = np.ascontiguousarray(H[..., :3, :3]), np.ascontiguousarray(H[..., :3, 3])
        K, J = np.ascontiguousarray(G[..., :6, :]), np.ascontiguousarray(G[..., 6:, :])
        if self._based:
            R, p, J = apply_base(self._R_base, self._p_base, R, p, J)
            K = apply_base(self._R_base, self._p_base, R, p, K)[2]  # K's rows are LOCAL_WORLD_ALIGNED too
        return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), J.reshape(lead + (n, 6, nq)), K.reshape(lead + (n, 6, nq))

    def __repr__(self):
        return f"PinocchioHand({self.model.name!r}, fingers={list(self.finger_names)}, nq={self.nq})"


def _checked(x, name: str, nq: int, hand: Hand) -> np.ndarray:
    """``x`` as joint values ``(..., nq)``: a float64 array of finite, plausible values passes with one
    reduction (the per-sample path of a tracker), anything else through :meth:`Hand.check_q`."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape[-1:] == (nq,) and x.size and float(np.abs(x).max()) < MAX_MAGNITUDE:
        return x
    return hand.check_q(x, name)
