"""Adapters: :class:`~kincontact.hands.Hand` implementations backed by Pinocchio and MuJoCo.

* :class:`PinocchioHand` (``kincontact.adapters.pinocchio_hand``; needs ``kincontact[pinocchio]``)
  reads a URDF (or an MJCF through ``pinocchio.buildModelFromMJCF``).
* :class:`MujocoHand` (``kincontact.adapters.mujoco_hand``; needs ``kincontact[mujoco]``) reads an
  MJCF or a URDF (MuJoCo's own URDF importer).

Both take the same arguments and give the same fingertip poses and twists on the same model (to
rounding). The backends are imported only when an adapter is built; a missing one raises
:class:`~kincontact.errors.MissingDependencyError` saying which extra to install.

Shared behaviour (implemented once, here):

* **Joints.** ``joint_names`` lists the *independent* scalar joints (revolute, continuous, prismatic /
  hinge, slide), by default in the order in which they appear in the model file (both backends then
  agree; Pinocchio's internal order is depth-first and differs). ``joint_order=`` reorders them.
* **Couplings.** URDF ``<mimic joint= multiplier= offset=>`` and MJCF ``<equality><joint joint1= joint2=
  polycoef=>`` (linear part only: ``q1 = y0 + a0 + a1 (q2 - x0)``) are not enforced by the kinematics
  of either backend (MuJoCo treats them as soft constraints of the *dynamics*). The adapters apply them
  exactly through an affine map ``q_all = C q + c0`` from the independent joints to all scalar joints;
  Jacobians are ``J_all C``. Extra couplings can be given as :class:`Coupling` objects.
* **Base.** Fixed bases are used as they are. A floating base (URDF ``floating``, MJCF
  ``<freejoint>``) is *frozen* at its reference configuration (identity / MuJoCo's ``qpos0``) and its
  coordinates are not joints of the hand: a joint log does not measure them. ``base_pose=(R, p)``
  places the whole model in the world (applied on top).
* **Tips.** Each finger is a named frame (Pinocchio frame name; MuJoCo site or body name). Its surface is
  given, or read from the collision geometry attached to the tip link (sphere, capsule, ellipsoid).
  If that geometry's centre is not the frame origin, the tip frame of the hand is moved to the
  geometry centre (for a sphere only the origin moves; for a capsule / ellipsoid the frame takes the
  geometry's axes too, since those surfaces are described along the tip axes). ``tip_offsets`` tells
  the placement used, frame ← tip, per finger.
"""

from __future__ import annotations

import importlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError, MissingDependencyError, ModelError
from ..surfaces import Capsule, Ellipsoid, Sphere, Surface

__all__ = [
    "Coupling",
    "TipSpec",
    "PinocchioHand",
    "MujocoHand",
    "quat_xyzw_to_matrix",
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "example_robot_data_dir",
]


def __getattr__(name):  # lazy: importing kincontact.adapters never imports a backend
    if name == "PinocchioHand":
        from .pinocchio_hand import PinocchioHand

        return PinocchioHand
    if name == "MujocoHand":
        from .mujoco_hand import MujocoHand

        return MujocoHand
    raise AttributeError(name)


def require(module: str, extra: str):
    """Import an optional backend or raise :class:`MissingDependencyError` naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"the {module!r} package is needed for this (install kincontact[{extra}], i.e. pip install "
            f"'kincontact[{extra}]'); import failed with: {exc}"
        ) from None


# ---- quaternions (the API uses rotation matrices; these pin the backends' orders) -------------------
def quat_wxyz_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion in MuJoCo's order ``(w, x, y, z)``."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_xyzw_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion in Pinocchio's / Eigen's storage order ``(x, y, z, w)``."""
    x, y, z, w = np.asarray(q, dtype=float)
    return quat_wxyz_to_matrix([w, x, y, z])


def matrix_to_quat_wxyz(R) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)``, ``w >= 0``, of a rotation matrix."""
    R = np.asarray(R, dtype=float)
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


# ---- specs -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Coupling:
    """``q[dependent] = multiplier * q[independent] + offset`` (``independent=None``: a fixed value)."""

    dependent: str
    independent: str | None
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class TipSpec:
    """A fingertip: finger ``name``, model ``frame`` (frame / site / body name), optional ``surface``."""

    name: str
    frame: str
    surface: Surface | None = None


def tip_specs(tips) -> list[TipSpec]:
    """Normalise ``tips``: names, :class:`TipSpec` or dicts with ``name``/``frame``/``surface``."""
    if tips is None or isinstance(tips, (str, bytes)):
        raise InputError(f"tips: expected a sequence of fingertip frame names, got {tips!r}")
    out = []
    for t in tips:
        if isinstance(t, TipSpec):
            out.append(t)
        elif isinstance(t, str):
            out.append(TipSpec(t, t))
        elif isinstance(t, dict):
            frame = t.get("frame", t.get("name"))
            if frame is None:
                raise InputError(f"tips: entry {t!r} names no frame")
            out.append(TipSpec(str(t.get("name", frame)), str(frame), t.get("surface")))
        else:
            raise InputError(f"tips: cannot use entry {t!r} (expected a frame name)")
    if not out:
        raise InputError("tips: no fingertips given")
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise InputError(f"tips: finger names must be unique, got {names}")
    return out


# ---- model files -----------------------------------------------------------------------------------
@dataclass
class ModelSource:
    text: str
    fmt: str  # "urdf" or "mjcf"
    path: Path | None  # the file, when read from one
    root: ET.Element


def read_model(model) -> ModelSource:
    """Read a URDF / MJCF file (path) or XML text; the format is told by the root element."""
    path = None
    if isinstance(model, Path) or (isinstance(model, str) and not model.lstrip().startswith("<")):
        path = Path(model)
        if not path.is_file():
            raise ModelError(f"model file {str(path)!r} does not exist")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f"model file {str(path)!r} cannot be read: {exc}") from None
    elif isinstance(model, str):
        text = model
    else:
        raise InputError(f"model: expected a file path or XML text, got {type(model).__name__}")
    where = repr(str(path)) if path else "model text"
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"{where} does not parse as XML: {exc}") from None
    if root.tag == "robot":
        fmt = "urdf"
    elif root.tag == "mujoco":
        fmt = "mjcf"
    else:
        raise ModelError(f"{where}: root element <{root.tag}> is neither <robot> (URDF) nor <mujoco> (MJCF)")
    return ModelSource(text, fmt, path, root)


def example_robot_data_dir() -> Path:
    """The ``robots`` directory of the installed ``example-robot-data`` package (models only, no download).

    Found through the ``example_robot_data`` loaders when installed, else through the distribution's
    files (the PyPI wheel installs them under ``cmeel.prefix/share/example-robot-data``).
    """
    try:
        import example_robot_data as erd  # the optional loaders package

        d = Path(erd.getModelPath("allegro_hand_description/urdf/allegro_right_hand.urdf"))
        if (d / "allegro_hand_description").is_dir():
            return d
        if (d / "robots").is_dir():
            return d / "robots"
    except Exception:  # noqa: BLE001 - loaders absent or different; fall back to the data package
        pass
    try:
        import importlib.metadata as md

        dist = md.distribution("example-robot-data")
        cand = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
        if cand.is_dir():
            return cand
        for f in dist.files or ():
            s = str(f)
            if s.endswith("allegro_right_hand.urdf"):
                return Path(dist.locate_file(f)).parents[2]
    except Exception:  # noqa: BLE001
        pass
    import sys

    for p in sys.path:
        for cand in (Path(p) / "cmeel.prefix/share/example-robot-data/robots", Path(p).parent / "share/example-robot-data/robots"):
            if cand.is_dir():
                return cand
    raise MissingDependencyError(
        "the example-robot-data models are not installed (pip install example-robot-data, or "
        "install kincontact[pinocchio] / kincontact[mujoco])"
    )


def package_dirs_for(src: ModelSource, extra=()) -> list[str]:
    """Directories in which ``package://NAME/...`` URIs are resolved (``NAME`` a sub-directory)."""
    dirs = [str(d) for d in extra]
    if src.path is not None:
        dirs += [str(p) for p in list(src.path.resolve().parents)[:4]]
    for env in ("ROS_PACKAGE_PATH", "AMENT_PREFIX_PATH"):
        dirs += [d for d in os.environ.get(env, "").split(os.pathsep) if d]
    try:
        share = example_robot_data_dir().parent.parent  # .../share (holds example-robot-data/)
        dirs.append(str(share))
    except MissingDependencyError:
        pass
    return list(dict.fromkeys(dirs))


def resolve_package_uri(uri: str, dirs: Sequence[str]) -> str:
    """``package://pkg/rest`` → an existing file under one of ``dirs`` (else the URI unchanged)."""
    if not uri.startswith("package://"):
        return uri
    rest = uri[len("package://") :]
    for d in dirs:
        for cand in (Path(d) / rest, Path(d) / "share" / rest):
            if cand.is_file():
                return str(cand)
    return uri


# ---- joints and couplings --------------------------------------------------------------------------
def _float_attr(el, name, default):
    v = el.get(name)
    try:
        return float(v) if v is not None else default
    except ValueError:
        raise ModelError(f"<{el.tag}> attribute {name}={v!r} is not a number") from None


def urdf_joints(root: ET.Element) -> tuple[list[str], list[str], list[Coupling]]:
    """Scalar joints (document order), floating joints, and ``<mimic>`` couplings of a URDF."""
    scalar, floating, couplings = [], [], []
    for j in root.iter("joint"):
        if j.get("name") is None or j.find("parent") is None:
            continue  # e.g. a <joint> inside <transmission>
        kind = j.get("type", "")
        if kind in ("revolute", "continuous", "prismatic"):
            scalar.append(j.get("name"))
        elif kind == "floating":
            floating.append(j.get("name"))
        elif kind == "planar":
            raise ModelError(f"URDF joint {j.get('name')!r}: planar joints are not supported")
        mim = j.find("mimic")
        if mim is not None:
            couplings.append(
                Coupling(j.get("name"), mim.get("joint"), _float_attr(mim, "multiplier", 1.0), _float_attr(mim, "offset", 0.0))
            )
    return scalar, floating, couplings


def mjcf_joints(root: ET.Element) -> tuple[list[str], list[Coupling]]:
    """Named scalar joints (document order) and ``<equality><joint>`` couplings of an MJCF (XML only).

    Only the file's own text is read (no ``<include>``, no defaults for ``polycoef``); the MuJoCo adapter
    reads the compiled model instead.
    """
    names = []
    for j in root.iter("joint"):
        if j.get("type", "hinge") in ("hinge", "slide") and j.get("name") and j.get("joint1") is None:
            names.append(j.get("name"))
    couplings = []
    for eq in root.iter("equality"):
        for c in eq.findall("joint"):
            if c.get("active", "true") == "false":
                continue
            coef = [float(x) for x in c.get("polycoef", "0 1 0 0 0").split()]
            coef += [0.0] * (5 - len(coef))
            if any(abs(a) > 0 for a in coef[2:]):
                raise ModelError(f"MJCF equality joint {c.get('joint1')!r}: only linear polycoef is supported, got {coef}")
            j2 = c.get("joint2")
            couplings.append(Coupling(c.get("joint1"), j2, coef[1] if j2 else 0.0, coef[0]))
    return names, couplings


@dataclass
class JointMap:
    """Affine map ``q_all = C q + c0`` from the hand's independent joints to all scalar joints."""

    all_names: list[str]
    joint_names: tuple[str, ...]
    C: np.ndarray
    c0: np.ndarray

    @classmethod
    def build(cls, all_names, couplings=(), joint_order=None, where="model") -> "JointMap":
        all_names = list(all_names)
        pos = {n: i for i, n in enumerate(all_names)}
        dep: dict[str, Coupling] = {}
        for c in couplings:
            if c.dependent not in pos:
                raise ModelError(f"{where}: coupled joint {c.dependent!r} is not a joint of the model (joints: {all_names})")
            if c.independent is not None and c.independent not in pos:
                raise ModelError(f"{where}: joint {c.dependent!r} is coupled to unknown joint {c.independent!r}")
            old = dep.get(c.dependent)
            if old is not None and (old.independent, round(old.multiplier, 12), round(old.offset, 12)) != (
                c.independent,
                round(c.multiplier, 12),
                round(c.offset, 12),
            ):
                raise ModelError(f"{where}: joint {c.dependent!r} has two different couplings ({old} and {c})")
            dep[c.dependent] = c

        # resolve chains (a mimics b mimics c) to independent joints
        def resolve(name, depth=0):
            if depth > len(all_names):
                raise ModelError(f"{where}: cyclic joint couplings involving {name!r}")
            c = dep.get(name)
            if c is None:
                return name, 1.0, 0.0
            if c.independent is None:
                return None, 0.0, c.offset
            base, a, b = resolve(c.independent, depth + 1)
            return base, c.multiplier * a, c.multiplier * b + c.offset

        indep = [n for n in all_names if n not in dep]
        if joint_order is not None:
            order = [str(x) for x in joint_order]
            if sorted(order) != sorted(indep):
                raise InputError(f"joint_order: expected a permutation of the independent joints {indep}, got {order}")
            indep = order
        col = {n: k for k, n in enumerate(indep)}
        C = np.zeros((len(all_names), len(indep)))
        c0 = np.zeros(len(all_names))
        for i, n in enumerate(all_names):
            base, a, b = resolve(n)
            if base is not None:
                C[i, col[base]] = a
            c0[i] = b
        return cls(all_names, tuple(indep), C, c0)

    def full(self, q: np.ndarray) -> np.ndarray:
        return q @ self.C.T + self.c0


# ---- surfaces from geometry ------------------------------------------------------------------------
def surface_from_shape(kind: str, dims) -> Surface:
    """A fingertip surface from a geometry: ``sphere (r,)``, ``capsule (r, half_length)``, ``ellipsoid (a, b, c)``."""
    dims = [float(x) for x in dims]
    if kind == "sphere":
        return Sphere(dims[0])
    if kind == "capsule":
        return Capsule(dims[0], dims[1])
    if kind == "ellipsoid":
        return Ellipsoid(dims[:3])
    raise ModelError(f"unsupported fingertip geometry {kind!r}")


def tip_offset_for(kind: str, R_frame_geom: np.ndarray, p_frame_geom: np.ndarray, tol: float = 1e-12):
    """Placement frame ← tip for a tip geometry placed at ``(R, p)`` in the frame (see module docstring)."""
    if kind == "sphere":
        return np.eye(3), np.asarray(p_frame_geom, float)
    return np.asarray(R_frame_geom, float), np.asarray(p_frame_geom, float)


class EvaluatingHand:
    """Mixin for backends that compute poses and Jacobians in one pass, ``_eval(q, jac) -> (R, p, J | None)``."""

    def tip_poses(self, q):
        R, p, _ = self._eval(q, False)
        return R, p

    def tip_jacobians(self, q):
        return self._eval(q, True)[2]

    def tip_poses_and_jacobians(self, q):
        """``(R, p, J)`` in one pass over the samples."""
        return self._eval(q, True)


def apply_base(R_base, p_base, R, p, J=None):
    """Premultiply poses (and Jacobians) by the base pose."""
    R2 = R_base @ R
    p2 = np.einsum("ij,...j->...i", R_base, p) + p_base
    if J is None:
        return R2, p2
    J2 = np.concatenate([np.einsum("ij,...jk->...ik", R_base, J[..., :3, :]), np.einsum("ij,...jk->...ik", R_base, J[..., 3:, :])], axis=-2)
    return R2, p2, J2


def check_base_pose(base_pose):
    from .._validate import as_array, check_rotations

    if base_pose is None:
        return np.eye(3), np.zeros(3)
    if isinstance(base_pose, np.ndarray) and base_pose.shape == (4, 4):
        R, p = base_pose[:3, :3], base_pose[:3, 3]
    else:
        try:
            R, p = base_pose
        except (TypeError, ValueError):
            raise InputError("base_pose: expected (R, p) or a 4x4 matrix") from None
    R = as_array(R, "base_pose R", (3, 3))
    check_rotations(R, "base_pose R")
    return R, as_array(p, "base_pose p", (3,))
