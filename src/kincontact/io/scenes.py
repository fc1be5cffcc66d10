"""Scene files (``.toml``, ``docs/formats.md``) and the matching of a log's fingers to a scene's."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from .._validate import positive
from ..contact import ContactType
from ..errors import InputError
from ..logs import FingertipLog
from ..scene import Scene
from ..surfaces import surface_from_dict
from .checks import check_tip_sizes
from .files import atomic_write, prefixed, read_toml

__all__ = ["load_scene", "match_scene", "save_scene"]

_SCENE_KEYS = {"contact", "length_scale", "finger"}
_FINGER_KEYS = {"name", "surface", "contact"}


def load_scene(path) -> Scene:
    """Read a scene ``.toml`` (``docs/formats.md``): a default ``contact`` type, optional
    ``length_scale`` (m) and one ``[[finger]]`` table per finger with ``name``, ``surface`` and
    optionally its own ``contact``."""
    path = Path(path)
    doc = read_toml(path)
    extra = sorted(set(doc) - _SCENE_KEYS)
    if extra:
        raise InputError(f"{path}: unknown top-level key(s) {', '.join(extra)} (expected {', '.join(sorted(_SCENE_KEYS))})")
    default_ct = ContactType.parse(doc.get("contact", ContactType.ROLLING_TWIST.value), f"{path}: contact")
    L = None
    if "length_scale" in doc:
        if isinstance(doc["length_scale"], bool) or not isinstance(doc["length_scale"], (int, float)):
            raise InputError(f"{path}: length_scale: expected a positive number (m), got {doc['length_scale']!r}")
        L = positive(doc["length_scale"], f"{path}: length_scale")
    fingers = doc.get("finger")
    if not isinstance(fingers, list) or not fingers or not all(isinstance(x, dict) for x in fingers):
        raise InputError(f"{path}: expected one [[finger]] table per finger")
    names, surfaces, cts = [], [], []
    for k, fd in enumerate(fingers):
        name = fd.get("name")
        where = f"{path}: finger {name!r}" if isinstance(name, str) and name.strip() else f"{path}: finger #{k + 1}"
        if not isinstance(name, str) or not name.strip() or not name.isprintable():
            raise InputError(f"{where}: needs a non-empty string 'name' of printable characters")
        extra = sorted(set(fd) - _FINGER_KEYS)
        if extra:
            raise InputError(f"{where}: unknown key(s) {', '.join(extra)} (expected {', '.join(sorted(_FINGER_KEYS))})")
        if name in names:
            raise InputError(f"{where}: duplicate finger name")
        if "surface" not in fd:
            raise InputError(f"{where}: needs a 'surface' table, e.g. {{ type = \"sphere\", radius = 0.012 }}")
        sd = fd["surface"]
        if isinstance(sd, dict):
            for key, val in sd.items():
                if key != "type" and (
                    isinstance(val, (bool, str)) or (isinstance(val, list) and any(isinstance(v, (bool, str)) for v in val))
                ):
                    raise InputError(f"{where}: surface {key}: expected a number (m), got {val!r}")
        surfaces.append(surface_from_dict(sd, where))
        cts.append(ContactType.parse(fd.get("contact", default_ct), where))
        names.append(name)
    check_tip_sizes(names, surfaces, str(path))
    try:
        return Scene(tuple(names), tuple(surfaces), tuple(cts), L)
    except InputError as exc:
        raise prefixed(str(path), exc) from None


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def save_scene(path, scene: Scene, overwrite: bool = False) -> Path:
    """Write ``scene`` as a scene ``.toml`` that :func:`load_scene` reads back (built-in surfaces only)."""
    if not isinstance(scene, Scene):
        raise InputError(f"save_scene: expected a Scene, got {type(scene).__name__}")
    lines = []
    cts = {c.value for c in scene.contact_types}
    default = scene.contact_types[0].value if len(cts) == 1 else ContactType.ROLLING_TWIST.value
    lines.append(f"contact = {_toml_value(default)}")
    if scene.length_scale is not None:
        lines.append(f"length_scale = {_toml_value(scene.length_scale)}")
    for name, surf, ct in zip(scene.finger_names, scene.surfaces, scene.contact_types):
        d = surf.describe()
        if d.get("type") not in ("sphere", "ellipsoid", "capsule"):
            raise InputError(f"save_scene: finger {name!r}: a {d.get('type')} surface cannot be written to a scene file")
        lines += ["", "[[finger]]", f"name = {_toml_value(name)}"]
        if ct.value != default:
            lines.append(f"contact = {_toml_value(ct.value)}")
        lines.append("surface = { " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in d.items()) + " }")
    text = "\n".join(lines) + "\n"
    return atomic_write(Path(path), overwrite, lambda f: f.write(text.encode("utf-8")))


def match_scene(log: FingertipLog, scene: Scene) -> FingertipLog:
    """The fingertip log with its fingers in the scene's order (matched by name).

    If the log carries the default names ``finger0, finger1, ...`` and has as many fingers as the scene,
    fingers are matched by position and renamed after the scene. Raises :class:`InputError` if the
    numbers of fingers differ or a scene finger is missing from the log (restrict either with
    ``.select`` first).
    """
    if not isinstance(log, FingertipLog) or not isinstance(scene, Scene):
        raise InputError(f"match_scene: expected a FingertipLog and a Scene, got {type(log).__name__} and {type(scene).__name__}")
    if log.n != scene.n:
        raise InputError(
            f"match_scene: the log has {log.n} fingers {list(log.finger_names)}, the scene {scene.n} {list(scene.finger_names)}; "
            "select the fingers in contact (--fingers)"
        )
    if log.finger_names == scene.finger_names:
        return log
    default = tuple(f"finger{i}" for i in range(log.n))
    if log.finger_names == default:
        return replace(log, finger_names=scene.finger_names)
    missing = [f for f in scene.finger_names if f not in log.finger_names]
    if missing:
        raise InputError(f"match_scene: scene finger(s) {', '.join(missing)} not in the log (log fingers: {', '.join(log.finger_names)})")
    return log.select(scene.finger_names)
