"""Known hands and hands from model files: :func:`load_hand`, :func:`available_hands`, :func:`read_tips`.

Known hands (``load_hand(name)``; ``kincontact observe --hand list`` prints them):

* ``"allegro_right"``, ``"allegro_left"``: the Allegro hand of example-robot-data
  (``robots/allegro_hand_description/urdf/allegro_{right,left}_hand.urdf``), 16 joints
  ``joint_0.0 … joint_15.0``, fingers = its fingertip links ``link_3.0_tip`` (alias ``index``),
  ``link_7.0_tip`` (``middle``), ``link_11.0_tip`` (``ring``), ``link_15.0_tip`` (``thumb``), each a
  sphere of radius 12 mm read from the collision geometry. Needs ``kincontact[pinocchio]`` (or
  ``[mujoco]`` with ``backend="mujoco"``); the model files are found in the installed package, nothing
  is downloaded.
* ``"dlr_hand_ii"``: the built-in serial-chain description (:func:`kincontact.hands.chain.dlr_hand_ii`), no
  optional dependency; with ``backend="pinocchio"`` / ``"mujoco"`` it is rebuilt from its own URDF / MJCF.

Any other URDF / MJCF: ``load_hand(model="hand.xml", tips="hand_tips.toml")``, or ``load_hand(tips=...)``
when the tips file names the model. The tips file (TOML) is documented in ``docs/formats.md``
("Tips file"); ``tips`` may also be a list of frame names, or the parsed dict.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError, KinContactError, ModelError
from .base import Hand

__all__ = ["load_hand", "available_hands", "describe_hands", "read_tips", "resolve_fingers", "BACKENDS", "DATA_DIR"]

DATA_DIR = Path(__file__).parent / "data"
_ERD = "example-robot-data:"
_FILE_HANDS = {"allegro_right": "allegro_right.toml", "allegro_left": "allegro_left.toml"}
_BUILTIN = {"dlr_hand_ii": "built-in three-finger DLR-Hand-II-like chain (thumb, index, middle); no optional dependency"}
#: backends accepted by :func:`load_hand` (``"auto"``: MJCF → MuJoCo, URDF → Pinocchio, built-in → chain)
BACKENDS = ("auto", "pinocchio", "mujoco")
_TOP_KEYS = ("model", "description", "joint_order", "finger", "coupling")
_COUPLING_KEYS = ("joint", "mimics", "multiplier", "offset")


def available_hands() -> list[str]:
    """Names accepted by :func:`load_hand` (the model files ship with example-robot-data)."""
    return sorted(list(_FILE_HANDS) + list(_BUILTIN))


def describe_hands() -> str:
    """One line per known hand: its name, what it is and its finger names (with aliases)."""
    lines = []
    for name in available_hands():
        if name in _BUILTIN:
            from . import chain

            hand = getattr(chain, name)()
            alias = {t: a for a, t in hand.finger_aliases.items()}
            desc, fingers = _BUILTIN[name], ", ".join(f + (f" ({alias[f]})" if f in alias else "") for f in hand.finger_names)
        else:
            spec = read_tips(DATA_DIR / _FILE_HANDS[name])
            desc = spec["description"] or ""
            fingers = ", ".join(f.name + (f" ({', '.join(f.aliases)})" if f.aliases else "") for f in spec["fingers"])
        lines.append(f"{name:14s} {desc}; fingers: {fingers}")
    return "\n".join(lines)


def _resolve_model(ref: str, base: Path | None, where: str) -> Path:
    if ref.startswith(_ERD):
        from .adapters import example_robot_data_dir

        p = example_robot_data_dir() / ref[len(_ERD) :]
    else:
        p = Path(ref)
        if not p.is_absolute() and base is not None:
            p = base / p
    if not p.is_file():
        raise ModelError(f"{where}: model file {ref!r} not found (looked at {str(p)!r})")
    return p


def read_tips(tips, resolve_model: bool = True) -> dict:
    """Parse a tips description (TOML path, dict or list of frame names) into ``{"fingers": [TipSpec],
    "couplings": [Coupling], "joint_order": list | None, "model": Path | str | None, "description": str |
    None}``. ``model`` is resolved (relative to the tips file; ``example-robot-data:`` prefix) and checked
    to exist only if ``resolve_model``; else it is the file's text (``None`` if absent)."""
    from .adapters import Coupling, TipSpec, tip_spec_from_dict, tip_specs

    base = None
    if isinstance(tips, (str, Path)):
        from ..io.files import read_toml

        path = Path(tips)
        if not path.exists():
            raise InputError(f"tips file (--tips, tips=) {str(path)!r} does not exist")
        try:  # the checked reader: regular files of bounded size only, any parse failure as one line
            data = read_toml(path)
        except InputError as exc:
            raise InputError(f"tips file (--tips, tips=): {exc}") from None
        base = path.parent
        where = f"tips file {str(path)!r}"
    elif isinstance(tips, dict):
        data, where = tips, "tips"
    elif isinstance(tips, (list, tuple)):
        data, where = {"finger": [t if isinstance(t, (dict, TipSpec)) else {"frame": str(t)} for t in tips]}, "tips"
    else:
        raise InputError(f"tips: expected a TOML file, a dict or a list of frame names, got {type(tips).__name__}")
    unknown = set(data) - set(_TOP_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {sorted(unknown)} (expected {', '.join(_TOP_KEYS)})")
    fingers = data.get("finger")
    if not isinstance(fingers, list) or not fingers:
        raise InputError(f"{where}: no [[finger]] tables")
    specs = tip_specs([f if isinstance(f, TipSpec) else tip_spec_from_dict(f, f"{where}, finger {k}") for k, f in enumerate(fingers)])
    couplings = []
    for k, c in enumerate(data.get("coupling", [])):
        w = f"{where}, coupling {k}"
        if not isinstance(c, dict) or "joint" not in c:
            raise InputError(f"{w}: needs 'joint' (the dependent joint)")
        bad = set(c) - set(_COUPLING_KEYS)
        if bad:
            raise InputError(f"{w}: unknown key(s) {sorted(bad)} (expected {', '.join(_COUPLING_KEYS)})")
        try:
            couplings.append(Coupling(str(c["joint"]), c.get("mimics"), float(c.get("multiplier", 1.0)), float(c.get("offset", 0.0))))
        except (TypeError, ValueError):
            raise InputError(f"{w}: multiplier and offset must be numbers") from None
    model = data.get("model")
    if model is not None and not isinstance(model, str):
        raise InputError(f"{where}: model must be a file name (string), got {model!r}")
    if model is not None and resolve_model:
        model = _resolve_model(model, base, where)
    jo = data.get("joint_order")
    if jo is not None and (not isinstance(jo, list) or not all(isinstance(j, str) for j in jo)):
        raise InputError(f"{where}: joint_order must be a list of joint names")
    desc = data.get("description")
    return {"fingers": specs, "couplings": couplings, "joint_order": list(jo) if jo is not None else None, "model": model,
            "description": str(desc) if desc is not None else None}


def _auto_backend(model) -> str:
    from .adapters import read_model

    if not isinstance(model, (str, Path)):
        return "mujoco"  # e.g. a compiled mujoco.MjModel
    return "mujoco" if read_model(model).fmt == "mjcf" else "pinocchio"


def load_hand(name: str | None = None, model=None, tips=None, backend: str | None = None, **kwargs) -> Hand:
    """A :class:`~kincontact.hands.base.Hand` by name (see :func:`available_hands`) or from a model file.

    ``backend`` (``--backend``): ``"auto"`` / ``None`` (default: MJCF → MuJoCo, URDF → Pinocchio, the
    built-in ``"dlr_hand_ii"`` → its chain), ``"pinocchio"`` or ``"mujoco"``. ``model`` (``--model``): a
    URDF / MJCF file (or its text). ``tips`` (``--tips``): a tips file (TOML, ``docs/formats.md``), a dict
    of the same content or a list of frame names; with ``name`` it replaces the shipped one. When both
    ``model`` and the tips file's ``model`` are given, ``model`` is used and the file's entry is ignored
    (not even looked up). Further keyword arguments go to the adapter (``base_pose``, ``package_dirs``).

    Raises :class:`~kincontact.errors.InputError` (unknown name / backend, bad tips file),
    :class:`~kincontact.errors.ModelError` (model does not parse, unknown frame) and
    :class:`~kincontact.errors.MissingDependencyError` (backend not installed).
    """
    if backend is not None and str(backend).lower() not in BACKENDS + ("builtin", "chain"):
        raise InputError(f"unknown backend {backend!r} (--backend, backend=: expected one of {', '.join(BACKENDS)})")
    b = None if backend is None or str(backend).lower() == "auto" else str(backend).lower()
    if name is None and model is None and tips is None:
        raise InputError(
            f"no hand given: a known hand (--hand, name=: {', '.join(available_hands())}) or a model file "
            "(--model, model=) with a tips file (--tips, tips=)"
        )
    if name is not None:
        key = str(name).strip().lower()
        if key in _BUILTIN:
            return _builtin(key, b, tips, **kwargs)
        if key not in _FILE_HANDS:
            raise InputError(
                f"unknown hand {name!r} (--hand, name=): known hands are {', '.join(available_hands())} "
                "(--hand list describes them); for other hands give --model and --tips"
            )
        if tips is None:
            tips = DATA_DIR / _FILE_HANDS[key]
    if tips is None:
        raise InputError(
            "a model file (--model, model=) needs a tips file (--tips, tips=: "
            "a TOML file naming the fingertip frames, or a list of frame names)"
        )
    spec = read_tips(tips, resolve_model=model is None)
    model = model if model is not None else spec["model"]
    if model is None:
        raise InputError("no model file: give --model (model=) or set 'model' in the tips file")
    if b in ("builtin", "chain"):
        raise InputError("backend 'builtin' is only for the built-in hands (--hand dlr_hand_ii)")
    return _adapter(b or _auto_backend(model), model, spec, **kwargs)


def resolve_fingers(hand: Hand, names) -> list[str]:
    """The hand's finger names for ``names`` (finger names or their aliases, e.g. ``"thumb"``), in the
    given order; :class:`~kincontact.errors.InputError` naming ``--fingers`` for an unknown name."""
    aliases = dict(getattr(hand, "finger_aliases", {}) or {})
    out = []
    for n in names:
        f = n if n in hand.finger_names else aliases.get(n)
        if f is None:
            known = ", ".join(hand.finger_names)
            al = ", ".join(f"{a} = {t}" for a, t in aliases.items())
            raise InputError(f"--fingers: {n!r} is not a finger of the hand (fingers: {known}" + (f"; aliases: {al})" if al else ")"))
        out.append(f)
    if len(set(out)) != len(out):
        raise InputError(f"--fingers: {list(names)} names a finger twice")
    return out


def _adapter(backend: str, model, spec: dict, **kwargs) -> Hand:
    if backend == "pinocchio":
        from .adapters.pinocchio_hand import PinocchioHand as cls
    elif backend == "mujoco":
        from .adapters.mujoco_hand import MujocoHand as cls
    else:
        raise InputError(f"unknown backend {backend!r} (--backend, backend=: expected one of {', '.join(BACKENDS)})")
    return cls(model, spec["fingers"], couplings=spec["couplings"], joint_order=spec["joint_order"], **kwargs)


def _builtin(key: str, backend, tips, **kwargs) -> Hand:
    try:
        from . import chain
    except ImportError as exc:
        raise ModelError(f"hand {key!r}: the built-in hands (kincontact.hands.chain) are not available: {exc}") from None
    hand = getattr(chain, key)()
    if backend in (None, "builtin", "chain"):
        if tips is not None:
            raise InputError(f"hand {key!r}: a tips file (--tips, tips=) is only used with --backend pinocchio or mujoco")
        return hand
    text = hand.to_urdf() if backend == "pinocchio" else hand.to_mjcf()
    if tips is not None:
        spec = read_tips(tips)
    else:
        from .adapters import TipSpec

        alias = {t: a for a, t in hand.finger_aliases.items()}
        fingers = [TipSpec(f, f, s, None, (alias[f],) if f in alias else ()) for f, s in zip(hand.finger_names, hand.surfaces)]
        spec = {"fingers": fingers, "couplings": [], "joint_order": list(hand.joint_names), "model": None}
    try:
        return _adapter(backend, text, spec, **kwargs)
    except KinContactError:
        raise
