"""Known hands and hands from model files: :func:`load_hand`, :func:`available_hands`.

Known hands (``load_hand(name)``):

* ``"allegro_right"``, ``"allegro_left"``: the Allegro hand of example-robot-data
  (``robots/allegro_hand_description/urdf/allegro_{right,left}_hand.urdf``), 16 joints
  ``joint_0.0 … joint_15.0``, fingers = its fingertip links ``link_3.0_tip`` (index), ``link_7.0_tip``
  (middle), ``link_11.0_tip`` (ring), ``link_15.0_tip`` (thumb), each a sphere of radius 12 mm read from
  the collision geometry. Needs ``kincontact[pinocchio]`` (or ``[mujoco]`` with ``backend="mujoco"``);
  the model files are found in the installed package, nothing is downloaded.
* ``"dlr_hand_ii"``: the built-in serial-chain description (:func:`kincontact.chain.dlr_hand_ii`), no
  optional dependency; with ``backend="pinocchio"`` / ``"mujoco"`` it is rebuilt from its own URDF / MJCF.

Any other URDF / MJCF: ``load_hand(model="hand.urdf", tips="hand_tips.toml")``.

Tips file (TOML)
----------------
::

    # optional: the model, relative to this file, or "example-robot-data:<path under robots/>"
    model = "hand.urdf"
    # optional: order of the independent joints (default: model file order)
    joint_order = ["j1", "j2"]

    [[finger]]                 # one table per finger, in finger order
    name = "index"             # finger name (default: the frame name)
    frame = "index_tip"        # Pinocchio frame (URDF link) / MuJoCo site or body name
    surface = { type = "sphere", radius = 0.012 }   # optional; default: the frame's collision geometry
    # other surfaces: { type = "capsule", radius = r, half_length = h }, { type = "ellipsoid", semi_axes = [a, b, c] }

    [[coupling]]               # optional extra joint couplings (URDF <mimic> / MJCF equalities are read anyway)
    joint = "index_dip"        # dependent joint ...
    mimics = "index_pip"       # ... = multiplier * mimics + offset   (omit 'mimics' for a fixed joint)
    multiplier = 1.0
    offset = 0.0

``tips`` may also be a list of frame names, or the parsed dict. Surfaces are in tip coordinates (m).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import InputError, KinContactError, ModelError
from .hands import Hand
from .surfaces import surface_from_dict

__all__ = ["load_hand", "available_hands", "read_tips", "DATA_DIR"]

DATA_DIR = Path(__file__).parent / "data"
_ERD = "example-robot-data:"
_FILE_HANDS = {"allegro_right": "allegro_right.toml", "allegro_left": "allegro_left.toml"}
_BUILTIN = ("dlr_hand_ii",)
_BACKENDS = ("pinocchio", "mujoco")


def available_hands() -> list[str]:
    """Names accepted by :func:`load_hand` (the model files ship with example-robot-data)."""
    return sorted(list(_FILE_HANDS) + list(_BUILTIN))


def _resolve_model(ref: str, base: Path | None) -> Path:
    if ref.startswith(_ERD):
        from .adapters import example_robot_data_dir

        p = example_robot_data_dir() / ref[len(_ERD) :]
    else:
        p = Path(ref)
        if not p.is_absolute() and base is not None:
            p = base / p
    if not p.is_file():
        raise ModelError(f"model file {ref!r} not found (looked at {str(p)!r})")
    return p


def read_tips(tips) -> dict:
    """Parse a tips description (TOML path, dict or list of frame names) into
    ``{"fingers": [TipSpec], "couplings": [Coupling], "joint_order": list | None, "model": Path | None}``."""
    from .adapters import Coupling, TipSpec

    base = None
    if isinstance(tips, (str, Path)) and not isinstance(tips, bytes):
        path = Path(tips)
        if not path.is_file():
            raise InputError(f"tips: file {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"tips file {str(path)!r}: not valid TOML ({exc})") from None
        base = path.parent
        where = f"tips file {str(path)!r}"
    elif isinstance(tips, dict):
        data, where = tips, "tips"
    elif isinstance(tips, (list, tuple)):
        data, where = {"finger": [t if isinstance(t, dict) else {"frame": str(t)} for t in tips]}, "tips"
    else:
        raise InputError(f"tips: expected a TOML file, a dict or a list of frame names, got {type(tips).__name__}")
    unknown = set(data) - {"model", "joint_order", "finger", "coupling"}
    if unknown:
        raise InputError(f"{where}: unknown key(s) {sorted(unknown)} (expected model, joint_order, finger, coupling)")
    fingers = data.get("finger")
    if not isinstance(fingers, list) or not fingers:
        raise InputError(f"{where}: no [[finger]] tables")
    specs = []
    for k, f in enumerate(fingers):
        w = f"{where}, finger {k}"
        if not isinstance(f, dict) or "frame" not in f and "name" not in f:
            raise InputError(f"{w}: needs a 'frame' (the model's fingertip frame name)")
        bad = set(f) - {"name", "frame", "surface"}
        if bad:
            raise InputError(f"{w}: unknown key(s) {sorted(bad)} (expected name, frame, surface)")
        frame = str(f.get("frame", f.get("name")))
        surf = surface_from_dict(f["surface"], f"{w} surface") if "surface" in f else None
        specs.append(TipSpec(str(f.get("name", frame)), frame, surf))
    couplings = []
    for k, c in enumerate(data.get("coupling", [])):
        w = f"{where}, coupling {k}"
        if not isinstance(c, dict) or "joint" not in c:
            raise InputError(f"{w}: needs 'joint' (the dependent joint)")
        bad = set(c) - {"joint", "mimics", "multiplier", "offset"}
        if bad:
            raise InputError(f"{w}: unknown key(s) {sorted(bad)} (expected joint, mimics, multiplier, offset)")
        try:
            couplings.append(Coupling(str(c["joint"]), c.get("mimics"), float(c.get("multiplier", 1.0)), float(c.get("offset", 0.0))))
        except (TypeError, ValueError):
            raise InputError(f"{w}: multiplier and offset must be numbers") from None
    model = _resolve_model(str(data["model"]), base) if "model" in data else None
    jo = data.get("joint_order")
    return {"fingers": specs, "couplings": couplings, "joint_order": list(jo) if jo is not None else None, "model": model}


def load_hand(name: str | None = None, model=None, tips=None, backend: str | None = None, **kwargs) -> Hand:
    """A :class:`~kincontact.hands.Hand` by name (see :func:`available_hands`) or from a model file.

    ``backend`` is ``"pinocchio"`` (the default for model files) or ``"mujoco"``; for the built-in
    ``"dlr_hand_ii"`` the default is the built-in chain (``"builtin"``). ``tips``: a tips file (TOML, see the
    module docstring), a dict of the same content or a list of frame names; with ``name`` it replaces the
    shipped one. Further keyword arguments go to the adapter (``base_pose``, ``package_dirs``, ...).

    Raises :class:`~kincontact.errors.InputError` (unknown name / backend, bad tips file),
    :class:`~kincontact.errors.ModelError` (model does not parse, unknown frame) and
    :class:`~kincontact.errors.MissingDependencyError` (backend not installed).
    """
    if name is None and model is None and tips is None:
        raise InputError(f"load_hand: give a hand name ({', '.join(available_hands())}) or model= (URDF / MJCF) with tips=")
    if name is not None:
        key = str(name).strip().lower()
        if key in _BUILTIN:
            return _builtin(key, backend, tips, **kwargs)
        if key not in _FILE_HANDS:
            raise InputError(f"load_hand: unknown hand {name!r} (available: {', '.join(available_hands())}; or pass model= and tips=)")
        if tips is None:
            tips = DATA_DIR / _FILE_HANDS[key]
    if tips is None:
        raise InputError("load_hand: model= needs tips= (a TOML file naming the fingertip frames, or a list of frame names)")
    spec = read_tips(tips)
    model = model if model is not None else spec["model"]
    if model is None:
        raise InputError("load_hand: no model file (pass model= or set 'model' in the tips file)")
    return _adapter(backend or "pinocchio", model, spec, **kwargs)


def _adapter(backend: str, model, spec: dict, **kwargs) -> Hand:
    b = str(backend).lower()
    if b == "pinocchio":
        from .adapters.pinocchio_hand import PinocchioHand as cls
    elif b == "mujoco":
        from .adapters.mujoco_hand import MujocoHand as cls
    else:
        raise InputError(f"load_hand: unknown backend {backend!r} (expected one of {', '.join(_BACKENDS)})")
    return cls(model, spec["fingers"], couplings=spec["couplings"], joint_order=spec["joint_order"], **kwargs)


def _builtin(key: str, backend, tips, **kwargs) -> Hand:
    try:
        from . import chain
    except ImportError as exc:
        raise ModelError(f"load_hand({key!r}): the built-in hands (kincontact.chain) are not available: {exc}") from None
    if not hasattr(chain, key):
        raise ModelError(f"load_hand({key!r}): kincontact.chain has no {key}()")
    hand = getattr(chain, key)()
    b = (backend or "builtin").lower()
    if b in ("builtin", "chain"):
        if tips is not None:
            raise InputError(f"load_hand({key!r}): tips= is only used with a model file backend")
        return hand
    if b not in _BACKENDS:
        raise InputError(f"load_hand: unknown backend {backend!r} (expected builtin, {', '.join(_BACKENDS)})")
    text = hand.to_urdf() if b == "pinocchio" else hand.to_mjcf()
    spec = read_tips(tips) if tips is not None else {
        "fingers": list(hand.finger_names), "couplings": [], "joint_order": list(hand.joint_names), "model": None
    }
    if tips is None:
        from .adapters import TipSpec

        spec["fingers"] = [TipSpec(f, f, s) for f, s in zip(hand.finger_names, hand.surfaces)]
    try:
        return _adapter(b, text, spec, **kwargs)
    except KinContactError:
        raise
