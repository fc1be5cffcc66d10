"""Adapters: :class:`~kincontact.hands.base.Hand` implementations backed by Pinocchio and MuJoCo.

* :class:`PinocchioHand` (``kincontact.hands.adapters.pinocchio_hand``; needs ``kincontact[pinocchio]``)
  reads a URDF (or an MJCF through ``pinocchio.buildModelFromMJCF``).
* :class:`MujocoHand` (``kincontact.hands.adapters.mujoco_hand``; needs ``kincontact[mujoco]``) reads an
  MJCF or a URDF (MuJoCo's own URDF importer).

Both take the same arguments and give the same fingertip poses and twists on the same model (to
rounding). The backends are imported only when an adapter is built; a missing one raises
:class:`~kincontact.errors.MissingDependencyError` saying which extra to install.

Shared behaviour (implemented once, here):

* **Joints.** ``joint_names`` lists the *independent* scalar joints (revolute, continuous, prismatic /
  hinge, slide), by default in the order in which they appear in the model file (both backends then
  agree; Pinocchio's internal order is depth-first and differs). ``joint_order=`` reorders them.
* **Couplings.** URDF ``<mimic joint= multiplier= offset=>``, MJCF ``<equality><joint joint1= joint2=
  polycoef=>`` (linear part only: ``q1 = y0 + a0 + a1 (q2 - x0)``) and MJCF ``<equality><tendon>`` on
  fixed tendons (:func:`tendon_equality`; e.g. the Shadow hand's J1 = J2) are not enforced by the
  kinematics of either backend (MuJoCo treats them as soft constraints of the *dynamics*). The adapters
  apply them exactly through an affine map ``q_all = C q + c0`` from the independent joints to all scalar
  joints; Jacobians are ``J_all C``. Extra couplings can be given as :class:`Coupling` objects. A joint log
  that carries coupled joints is checked against the couplings (:meth:`EvaluatingHand.fingertip_log`
  warns with the size of a violation).
* **Base.** Fixed bases are used as they are, top-level bodies where the file puts them. A floating base
  (URDF ``floating``, MJCF ``<freejoint>``) is *frozen* at its pose in the file (MuJoCo's ``qpos0``; a URDF
  floating joint at its origin) and its coordinates are not joints of the hand: a joint log does not
  measure them. ``base_pose=(R, p)`` places the whole model in the world (applied on top).
* **Model files.** MJCF ``<include>``, default classes and ``fromto`` are MuJoCo's business for the MuJoCo
  adapter; for Pinocchio the file is flattened first (:func:`flatten_mjcf`). URDF mesh paths are made
  absolute (:func:`urdf_mesh_paths`: relative to the URDF's folder, ``package://`` resolved), so models
  load from any working directory.
* **Tips.** Each finger is a named frame (Pinocchio frame name; MuJoCo site or body name). Its surface is
  given, or read from the collision geometry attached to the tip link (sphere, capsule, ellipsoid).
  If that geometry's centre is not the frame origin, the tip frame of the hand is moved to the
  geometry centre (for a sphere only the origin moves; for a capsule / ellipsoid the frame takes the
  geometry's axes too, since those surfaces are described along the tip axes). A given surface can be
  placed in the frame (:attr:`TipSpec.pose`, the tips file's ``origin`` / ``rpy`` / ``quat``): the tip
  frame is then ``frame * pose``. ``tip_offsets`` tells the placement used, frame ← tip, per finger;
  ``finger_aliases`` maps other names of the fingers (``"thumb"``) to their names.
"""

from __future__ import annotations

import copy
import importlib
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, overload

import numpy as np

from ...errors import InputError, MissingDependencyError, ModelError
from ...rotations import quat_wxyz_to_matrix, rpy_to_matrix
from ...surfaces import Capsule, Ellipsoid, Sphere, Surface, surface_from_dict

if TYPE_CHECKING:  # the backends are imported lazily (__getattr__ below); type checkers see them here
    from .mujoco_hand import MujocoHand
    from .pinocchio_hand import PinocchioHand

__all__ = [
    "Coupling",
    "TipSpec",
    "PinocchioHand",
    "MujocoHand",
    "example_robot_data_dir",
    "tip_spec_from_dict",
    "tip_specs",
    "surface_pose",
    "aliases_of",
    "flatten_mjcf",
    "urdf_mesh_paths",
    "mjcf_joints",
    "urdf_joints",
    "tendon_equality",
    "coupling_violations",
    "COUPLING_WARN_RMS",
]


def __getattr__(name):  # lazy: importing kincontact.hands.adapters never imports a backend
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
    """A fingertip: finger ``name``, model ``frame`` (frame / site / body name), optional ``surface``.

    ``pose``: optional ``(R, p)`` of the surface in the frame's coordinates (``p`` in m); the hand's tip
    frame is then ``frame * pose`` (its origin the surface centre). Only with a given ``surface``.
    ``aliases``: other names by which the finger can be selected (e.g. ``("index",)``).
    """

    name: str
    frame: str
    surface: Surface | None = None
    pose: tuple[np.ndarray, np.ndarray] | None = None
    aliases: tuple[str, ...] = ()


def surface_pose(origin=None, rpy=None, quat=None, where: str = "tip") -> tuple[np.ndarray, np.ndarray] | None:
    """The pose ``(R, p)`` of a surface in its tip frame from ``origin`` (m, 3 numbers) and ``rpy`` (rad:
    roll, pitch, yaw about the fixed x, y, z axes, as URDF: ``R = Rz(yaw) Ry(pitch) Rx(roll)``) or
    ``quat`` (unit quaternion ``(w, x, y, z)``, as MuJoCo). ``None`` if all three are ``None``."""
    if origin is None and rpy is None and quat is None:
        return None
    if rpy is not None and quat is not None:
        raise InputError(f"{where}: give rpy or quat for the surface's orientation, not both")

    def vec(v, n, what):
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise InputError(f"{where}: {what} must be {n} finite numbers, got {v!r}")
        return a

    p = vec(origin, 3, "origin (m)") if origin is not None else np.zeros(3)
    R = np.eye(3)
    if rpy is not None:
        R = rpy_to_matrix(vec(rpy, 3, "rpy (rad)"))
    elif quat is not None:
        q = vec(quat, 4, "quat (w, x, y, z)")
        if abs(np.linalg.norm(q) - 1.0) > 1e-5:
            raise InputError(f"{where}: quat (w, x, y, z) must be a unit quaternion, got norm {np.linalg.norm(q):.6g}")
        R = quat_wxyz_to_matrix(q)
    return R, p


_TIP_KEYS = ("name", "frame", "surface", "origin", "rpy", "quat", "aliases")


def tip_spec_from_dict(d: dict, where: str = "tip") -> TipSpec:
    """A :class:`TipSpec` from a tips-file ``[[finger]]`` table (keys ``name, frame, surface, origin, rpy,
    quat, aliases``; ``surface`` a table as in :func:`kincontact.surfaces.surface_from_dict` or a Surface)."""
    if not isinstance(d, dict) or ("frame" not in d and "name" not in d):
        raise InputError(f"{where}: needs a 'frame' (the model's fingertip frame, site or body name)")
    bad = set(d) - set(_TIP_KEYS)
    if bad:
        raise InputError(f"{where}: unknown key(s) {sorted(bad)} (expected {', '.join(_TIP_KEYS)})")
    frame = str(d.get("frame", d.get("name")))
    surf = d.get("surface")
    if surf is not None and not isinstance(surf, Surface):
        surf = surface_from_dict(surf, f"{where} surface")
    pose = surface_pose(d.get("origin"), d.get("rpy"), d.get("quat"), where)
    if pose is not None and surf is None:
        raise InputError(f"{where}: origin / rpy / quat place a given surface; add 'surface' (without it the tip "
                         "geometry of the model is used, at its own pose)")
    aliases = d.get("aliases", ())
    if isinstance(aliases, str) or not all(isinstance(a, str) for a in aliases):
        raise InputError(f"{where}: aliases must be a list of names, got {aliases!r}")
    return TipSpec(str(d.get("name", frame)), frame, surf, pose, tuple(aliases))


def tip_specs(tips) -> list[TipSpec]:
    """Normalise ``tips``: names, :class:`TipSpec` or dicts (see :func:`tip_spec_from_dict`)."""
    if tips is None or isinstance(tips, (str, bytes)):
        raise InputError(f"tips: expected a sequence of fingertip frame names, got {tips!r}")
    out = []
    for k, t in enumerate(tips):
        if isinstance(t, TipSpec):
            out.append(t)
        elif isinstance(t, str):
            out.append(TipSpec(t, t))
        elif isinstance(t, dict):
            out.append(tip_spec_from_dict(t, f"tips: entry {k}"))
        else:
            raise InputError(f"tips: cannot use entry {t!r} (expected a frame name)")
    if not out:
        raise InputError("tips: no fingertips given")
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise InputError(f"tips: finger names must be unique, got {names}")
    aliases = aliases_of(out)
    clash = sorted(set(aliases) & set(names))
    if clash:
        raise InputError(f"tips: alias(es) {clash} are also finger names")
    return out


def aliases_of(specs: Sequence[TipSpec]) -> dict[str, str]:
    """``{alias: finger name}`` of the tips (an alias names one finger only)."""
    out: dict[str, str] = {}
    for s in specs:
        for a in s.aliases:
            if a in out and out[a] != s.name:
                raise InputError(f"tips: alias {a!r} names two fingers ({out[a]!r} and {s.name!r})")
            out[a] = s.name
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
        import example_robot_data as erd  # pyright: ignore[reportMissingImports]  # optional loaders; the wheel has only models

        d = Path(erd.getModelPath("allegro_hand_description/urdf/allegro_right_hand.urdf"))
        if (d / "allegro_hand_description").is_dir():
            return d
        if (d / "robots").is_dir():
            return d / "robots"
    except Exception:  # loaders absent or different; fall back to the data package
        pass
    try:
        import importlib.metadata as md

        dist = md.distribution("example-robot-data")
        cand = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
        if cand.is_dir():
            return cand
        for f in dist.files or ():
            s = str(f)
            if s.endswith("allegro_right_hand.urdf"):
                return Path(str(dist.locate_file(f))).parents[2]
    except Exception:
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


def urdf_mesh_paths(src: ModelSource, package_dirs=(), meshdir: str = "") -> ET.Element:
    """A copy of a URDF's XML with every mesh file name made absolute: ``package://`` URIs resolved in
    ``package_dirs`` (:func:`package_dirs_for`), ``file://`` stripped, relative paths taken relative to the
    URDF file's folder (as ROS and the dex-urdf hands mean them), so that the model loads from any working
    directory with either backend (``meshdir``: a folder of the mesh files relative to the URDF's, as
    in a ``<mujoco><compiler meshdir=>`` element). Model text without a file keeps its relative paths."""
    root = copy.deepcopy(src.root)
    dirs = package_dirs_for(src, package_dirs)
    base = src.path.resolve().parent / meshdir if src.path is not None else None
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename")
        if not fn:
            continue
        fn = resolve_package_uri(fn, dirs)
        if fn.startswith("file://"):
            fn = fn[len("file://") :]
        if base is not None and "://" not in fn and not Path(fn).is_absolute():
            fn = str(base / fn)
        mesh.set("filename", fn)
    return root


_ORIENT = ("quat", "euler", "axisangle", "xyaxes", "zaxis")
_SECTIONS = ("worldbody", "asset", "tendon", "equality", "actuator", "sensor", "contact", "keyframe", "default", "compiler")


def _include(el: ET.Element, main_dir: Path, cur_dir: Path, seen: tuple) -> None:
    for child in list(el):
        if child.tag != "include":
            _include(child, main_dir, cur_dir, seen)
            continue
        fn = child.get("file")
        if not fn:
            raise ModelError("MJCF <include> without a file attribute")
        cands = [main_dir / fn, cur_dir / fn]
        path = next((c for c in cands if c.is_file()), None)
        if path is None:
            raise ModelError(f"MJCF <include file={fn!r}>: no such file (looked at {str(cands[0])!r})")
        key = path.resolve()
        if key in seen:
            raise ModelError(f"MJCF <include file={fn!r}>: the file includes itself")
        try:
            sub = ET.parse(path).getroot()
        except ET.ParseError as exc:
            raise ModelError(f"MJCF include {str(path)!r} does not parse as XML: {exc}") from None
        if sub.tag != "mujoco":
            raise ModelError(f"MJCF include {str(path)!r}: root element <{sub.tag}> is not <mujoco>")
        _include(sub, main_dir, path.parent, seen + (key,))
        at = list(el).index(child)
        el.remove(child)
        for k, c in enumerate(list(sub)):
            el.insert(at + k, c)


def _default_classes(root: ET.Element) -> dict[str, dict[str, dict[str, str]]]:
    """``{class: {element tag: attributes}}`` of an MJCF's ``<default>`` tree (inheritance applied)."""
    classes: dict[str, dict[str, dict[str, str]]] = {}
    main: dict[str, dict[str, str]] = {}
    tops = root.findall("default")
    for d in tops:
        for c in d:
            if c.tag != "default":
                main.setdefault(c.tag, {}).update(c.attrib)
    classes["main"] = main

    def walk(d, parent):
        own = {tag: dict(a) for tag, a in parent.items()}
        for c in d:
            if c.tag != "default":
                own.setdefault(c.tag, {}).update(c.attrib)
        classes[d.get("class", "main")] = own
        for c in d:
            if c.tag == "default":
                walk(c, own)

    for d in tops:
        for c in d:
            if c.tag == "default":
                walk(c, main)
    return classes


def _apply_defaults(el: ET.Element, classes, cls: str) -> None:
    for c in el:
        if c.tag in ("body", "frame"):
            _apply_defaults(c, classes, c.get("childclass", cls))
            c.attrib.pop("childclass", None)
            continue
        if c.tag not in ("joint", "geom", "site"):
            continue
        name = c.get("class", cls)
        if name not in classes:
            raise ModelError(f"MJCF <{c.tag} name={c.get('name')!r}>: unknown default class {name!r}")
        have = set(c.attrib)
        for k, v in classes[name].get(c.tag, {}).items():
            if k in have or k == "class":
                continue
            if "fromto" in have and (k == "pos" or k in _ORIENT):
                continue  # fromto sets position and orientation
            if k in _ORIENT and have & set(_ORIENT):
                continue  # one orientation specifier
            if k == "fromto" and ("pos" in have or have & set(_ORIENT)):
                continue
            c.set(k, v)
        c.attrib.pop("class", None)
        if c.tag == "geom" and c.get("fromto"):
            _fromto_to_pose(c)


def _fromto_to_pose(g: ET.Element) -> None:
    """Replace a geom's ``fromto`` by ``pos``, ``quat`` and the half-length in ``size`` as MuJoCo's compiler
    does (z axis along ``from - to``, the smallest rotation from +z), so that no importer has to guess."""
    try:
        a = np.array([float(x) for x in g.get("fromto", "").split()])
        size = [float(x) for x in g.get("size", "").split()]
    except ValueError:
        raise ModelError(f"MJCF geom {g.get('name')!r}: fromto / size are not numbers") from None
    if a.shape != (6,):
        raise ModelError(f"MJCF geom {g.get('name')!r}: fromto needs 6 numbers, got {g.get('fromto')!r}")
    v = a[:3] - a[3:]
    hl = float(np.linalg.norm(v)) / 2
    if hl < 1e-12:
        raise ModelError(f"MJCF geom {g.get('name')!r}: fromto has zero length")
    z = v / (2 * hl)
    c = float(np.clip(z[2], -1.0, 1.0))
    axis = np.cross([0.0, 0.0, 1.0], z)
    if np.linalg.norm(axis) < 1e-12:
        quat = [1.0, 0.0, 0.0, 0.0] if c > 0 else [0.0, 1.0, 0.0, 0.0]
    else:
        axis = axis / np.linalg.norm(axis)
        th = np.arccos(c)
        quat = [np.cos(th / 2), *(np.sin(th / 2) * axis)]
    keep = 2 if g.get("type") in ("box", "ellipsoid") else 1
    g.attrib.pop("fromto")
    for k in _ORIENT:
        g.attrib.pop(k, None)
    g.set("pos", " ".join(repr(float(x)) for x in (a[:3] + a[3:]) / 2))
    g.set("quat", " ".join(repr(float(x)) for x in quat))
    g.set("size", " ".join(repr(float(x)) for x in size[:keep] + [hl]))


def flatten_mjcf(src: ModelSource) -> ET.Element:
    """A copy of an MJCF's XML that needs no other file and no default classes: ``<include>`` s inlined
    (paths relative to the main file, as MuJoCo resolves them), repeated top-level sections merged, and
    the attributes of the ``<default>`` classes (``class`` / ``childclass``) written onto every joint, geom
    and site. Used where MuJoCo's own compiler is not (Pinocchio's MJCF importer, the coupling parser)."""
    root = copy.deepcopy(src.root)
    base = src.path.resolve().parent if src.path is not None else Path.cwd()
    _include(root, base, base, (src.path.resolve(),) if src.path is not None else ())
    for tag in _SECTIONS:
        found = root.findall(tag)
        if tag == "compiler":
            for extra in found[1:]:
                found[0].attrib.update(extra.attrib)
                root.remove(extra)
        elif tag != "default":
            for extra in found[1:]:
                found[0].extend(list(extra))
                root.remove(extra)
    classes = _default_classes(root)
    for wb in root.findall("worldbody"):
        _apply_defaults(wb, classes, "main")
    for d in root.findall("default"):
        root.remove(d)
    return root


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
                Coupling(str(j.get("name")), mim.get("joint"), _float_attr(mim, "multiplier", 1.0), _float_attr(mim, "offset", 0.0))
            )
    return scalar, floating, couplings


def linear_coupling(terms: dict[str, float], rhs: float, order: Sequence[str], where: str) -> Coupling | None:
    """The :class:`Coupling` of one linear joint equation ``Σ terms[j] q_j = rhs``.

    The dependent joint is the first of ``order`` (e.g. the tendon's first joint) with a nonzero
    coefficient; the equation must involve one joint (a fixed joint) or two. Other equations (three or
    more joints) cannot be written as a coupling: a warning says so and ``None`` is returned (those joints
    then stay independent joints of the hand, as MuJoCo's kinematics treats them)."""
    live = [j for j in dict.fromkeys(order) if abs(terms.get(j, 0.0)) > 1e-12]
    if not live:
        return None
    d = live[0]
    cd = terms[d]
    if len(live) == 1:
        return Coupling(d, None, 0.0, rhs / cd)
    if len(live) == 2:
        return Coupling(d, live[1], -terms[live[1]] / cd, rhs / cd)
    warnings.warn(f"{where}: couples {len(live)} joints {live}; only one- and two-joint couplings are applied, "
                  "so these joints are treated as independent", stacklevel=3)
    return None


def tendon_equality(t1: Sequence[tuple[str, float]], t2: Sequence[tuple[str, float]] | None, polycoef, ref: dict[str, float],
                    where: str) -> Coupling | None:
    """Coupling of an MJCF ``<equality><tendon>`` on fixed tendons ``t1`` (and ``t2``), each a list of
    ``(joint, coef)``: ``L1 - L1_0 = a0 + a1 (L2 - L2_0)`` with ``L = Σ coef q`` and ``L_0`` its value at
    the joints' reference angles ``ref``. Quadratic and higher polycoef terms are refused."""
    a = [float(x) for x in polycoef] + [0.0] * 5
    if any(abs(x) > 0 for x in a[2:5]):
        raise ModelError(f"{where}: only linear polycoef is supported, got {a[:5]}")
    terms: dict[str, float] = {}
    rhs = a[0]
    for j, c in t1:
        terms[j] = terms.get(j, 0.0) + c
        rhs += c * ref.get(j, 0.0)
    for j, c in t2 or ():
        terms[j] = terms.get(j, 0.0) - a[1] * c
        rhs -= a[1] * c * ref.get(j, 0.0)
    return linear_coupling(terms, rhs, [j for j, _ in t1] + [j for j, _ in (t2 or ())], where)


def mjcf_joints(root: ET.Element) -> tuple[list[str], list[Coupling]]:
    """Named scalar joints (document order) and the couplings of ``<equality><joint>`` and ``<equality>
    <tendon>`` (on fixed tendons) of an MJCF's XML; give it :func:`flatten_mjcf` 's output so that
    includes and default classes count. The MuJoCo adapter reads the compiled model instead."""
    names, ref = [], {}
    for wb in root.iter("worldbody"):
        for j in wb.iter("joint"):
            if j.get("type", "hinge") in ("hinge", "slide") and j.get("name"):
                names.append(j.get("name"))
                ref[j.get("name")] = _float_attr(j, "ref", 0.0)
    tendons = {}
    for ts in root.iter("tendon"):
        for f in ts.findall("fixed"):
            tendons[f.get("name")] = [(j.get("joint"), _float_attr(j, "coef", 1.0)) for j in f.findall("joint")]
    couplings = []
    for eq in root.iter("equality"):
        for c in eq:
            if c.get("active", "true") == "false" or c.tag not in ("joint", "tendon"):
                continue
            coef = c.get("polycoef", "0 1 0 0 0").split()
            if c.tag == "joint":
                j1, j2 = c.get("joint1"), c.get("joint2")
                # MJCF requires joint1 (MuJoCo refuses an equality without it); the name is passed on as read
                out = tendon_equality([(j1, 1.0)], [(j2, 1.0)] if j2 else None, coef, ref,  # pyright: ignore[reportArgumentType]
                                      f"MJCF equality joint {j1!r}")
            else:
                n1, n2 = c.get("tendon1"), c.get("tendon2")
                if n1 not in tendons or (n2 is not None and n2 not in tendons):
                    continue  # a spatial tendon: not a joint coupling
                out = tendon_equality(tendons[n1], tendons[n2] if n2 else None, coef, ref, f"MJCF equality tendon {n1!r}")
            if out is not None:
                couplings.append(out)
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


#: RMS deviation (rad for hinges, m for slides) of a logged coupled joint from the value its coupling
#: gives, above which :meth:`EvaluatingHand.fingertip_log` warns (well above encoder noise, well below
#: a coupling that does not hold).
COUPLING_WARN_RMS = 1e-3


def coupling_violations(joint_map: "JointMap", log) -> list[tuple[str, str, float, float]]:
    """Coupled (dependent) joints that a joint log measures but that break the model's coupling:
    ``[(joint, coupling text, max |deviation|, rms deviation)]`` for deviations above
    :data:`COUPLING_WARN_RMS` (rms). Joints the log does not have are left out."""
    idx = [log.joint_names.index(j) for j in joint_map.joint_names if j in log.joint_names]
    if len(idx) != len(joint_map.joint_names):
        return []  # missing independent joints: reported by fingertip_log
    q = np.asarray(log.q, float)[:, idx]
    full = joint_map.full(q)
    out = []
    for i, name in enumerate(joint_map.all_names):
        if name in joint_map.joint_names or name not in log.joint_names:
            continue
        dev = np.asarray(log.q, float)[:, log.joint_names.index(name)] - full[:, i]
        rms = float(np.sqrt(np.mean(dev**2)))
        if rms > COUPLING_WARN_RMS:
            terms = [f"{joint_map.C[i, k]:.4g} {joint_map.joint_names[k]}" for k in np.flatnonzero(np.abs(joint_map.C[i]) > 0)]
            text = f"{name} = {' + '.join(terms) if terms else '0'} + {joint_map.c0[i]:.4g}"
            out.append((name, text, float(np.max(np.abs(dev))), rms))
    return out


class EvaluatingHand:
    """Mixin for backends that compute poses and Jacobians in one pass, ``_eval(q, jac) -> (R, p, J | None)``.

    It also checks joint logs against the model's couplings (:meth:`fingertip_log`) and resolves finger
    aliases (``finger_aliases``, ``{alias: finger name}``)."""

    joint_map: "JointMap"
    finger_aliases: dict[str, str] = {}
    _eval: Callable[..., Any]  # the backend's ``_eval(q, jac)``

    def tip_poses(self, q):
        R, p, _ = self._eval(q, False)
        return R, p

    def tip_jacobians(self, q):
        return self._eval(q, True)[2]

    def kinematics(self, q):
        """``(R, p, J)`` in one pass over the samples (:meth:`kincontact.hands.base.Hand.kinematics`)."""
        return self._eval(q, True)

    def fingertip_log(self, log, joint_cov=None, q_cov=None):
        """As :meth:`kincontact.hands.base.Hand.fingertip_log`; in addition, coupled joints (URDF mimic, MJCF
        joint / tendon equalities) that the log measures are compared with their coupling, and a
        ``UserWarning`` gives the size of any violation (the coupling is used, the logged values of the
        coupled joints are not)."""
        bad = coupling_violations(self.joint_map, log)
        if bad:
            parts = "; ".join(f"{t} is off by up to {mx:.3g} (rms {r:.3g})" for _, t, mx, r in bad)
            warnings.warn(
                f"joint log: {len(bad)} coupled joint(s) of the model do not follow their coupling: {parts} "
                "(rad or m); the coupling is used and the logged values of these joints are ignored",
                stacklevel=2,
            )
        return super().fingertip_log(log, joint_cov=joint_cov, q_cov=q_cov)  # pyright: ignore[reportAttributeAccessIssue]  # a mixin: next in the MRO is a Hand


@overload
def apply_base(R_base, p_base, R, p, J: None = None) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def apply_base(R_base, p_base, R, p, J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
def apply_base(R_base, p_base, R, p, J=None):
    """Premultiply poses (and Jacobians) by the base pose."""
    R2 = R_base @ R
    p2 = np.einsum("ij,...j->...i", R_base, p) + p_base
    if J is None:
        return R2, p2
    J2 = np.concatenate([np.einsum("ij,...jk->...ik", R_base, J[..., :3, :]), np.einsum("ij,...jk->...ik", R_base, J[..., 3:, :])], axis=-2)
    return R2, p2, J2


def check_base_pose(base_pose):
    from ..._validate import as_array, check_rotations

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
