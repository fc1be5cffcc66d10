"""Logs and results as ``.npz`` files: fingertip logs, joint logs, named result arrays (``docs/formats.md``)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Mapping

import numpy as np

from .._validate import ROT_TOL, as_array, check_rotations, check_time
from ..errors import InputError
from ..logs import FingertipLog, JointLog
from .checks import check_twist_cov, joint_log, names_array, plausible_fingertip_log, split_truth, truth_arrays
from .files import MAX_LOG_BYTES, atomic_write, check_log_file, prefixed, size_text

__all__ = [
    "fingertip_log_from_arrays",
    "load_fingertip_log",
    "load_joint_npz",
    "read_npz",
    "save_arrays",
    "save_fingertip_log",
    "save_joint_npz",
]

_FINGERTIP_REQUIRED = ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel")
_FINGERTIP_OPTIONAL = ("finger_names", "twist_cov")
_JOINT_REQUIRED = ("t", "joint_names", "q")
_JOINT_OPTIONAL = ("qd",)


def read_npz(path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, loaded eagerly, after the checks of :func:`check_input_file`
    (a regular file within :data:`MAX_LOG_BYTES`, also uncompressed); object (pickled) arrays are refused.
    Any failure raises :class:`InputError` naming the file."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected an .npz file")
    check_log_file(path)
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not a readable .npz file (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as zf:  # the arrays' size before they are decompressed
            total = sum(i.file_size for i in zf.infolist())
    except Exception as exc:
        raise InputError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    if total > MAX_LOG_BYTES:
        raise InputError(
            f"{path}: its arrays take {size_text(total)} uncompressed, above the limit of {size_text(MAX_LOG_BYTES)}; split the log"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise InputError(f"{path}: is a single .npy array, expected an .npz archive of named arrays")
            return {k: z[k] for k in z.files}
    except InputError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(f"{path}: contains object (pickled) arrays, which are not read for safety") from None
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, OSError, ...
        raise InputError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None


def save_arrays(path, arrays: Mapping[str, object], overwrite: bool = False) -> Path:
    """Write named arrays to a compressed ``.npz`` file readable by ``numpy.load`` (no pickles).

    ``None`` entries are left out; strings and sequences of strings become unicode arrays. Refuses to
    replace an existing file unless ``overwrite``; creates the parent directories; writes a temporary
    file in the same directory and renames it into place (an error leaves any old file untouched).
    Returns the path written.
    """
    path = Path(path)
    out = {}
    for k, v in dict(arrays).items():
        if v is None:
            continue
        k = str(k)
        if not k or "/" in k:
            raise InputError(f"{path}: invalid array name {k!r}")
        a = np.asarray(v)
        if a.dtype.kind == "O":
            raise InputError(
                f"{path}: array {k!r} has no numeric or string dtype (got {type(v).__name__}); cannot be saved without pickling"
            )
        out[k] = a
    return atomic_write(path, overwrite, lambda f: np.savez_compressed(f, **out))


def fingertip_log_from_arrays(a: Mapping[str, np.ndarray], where: str) -> FingertipLog:
    missing = [k for k in _FINGERTIP_REQUIRED if k not in a]
    if missing:
        raise InputError(f"{where}: missing array(s) {', '.join(missing)} (the file has: {', '.join(sorted(a)) or 'nothing'})")
    try:
        truth = split_truth(a, _FINGERTIP_REQUIRED + _FINGERTIP_OPTIONAL, where, "fingertip log")
        pos = as_array(a["tip_pos"], "tip_pos", (None, None, 3))
        m, n = pos.shape[:2]
        if m == 0:
            raise InputError("tip_pos: the log has no samples (m = 0)")
        t = check_time(as_array(a["t"], "t", (m,)))
        if n == 0:
            raise InputError("tip_pos: the log has no fingers (n = 0)")
        rot = as_array(a["tip_rot"], "tip_rot", (m, n, 3, 3))
        check_rotations(rot, "tip_rot", ROT_TOL)
        lv = as_array(a["tip_lin_vel"], "tip_lin_vel", (m, n, 3))
        av = as_array(a["tip_ang_vel"], "tip_ang_vel", (m, n, 3))
        names = names_array(a["finger_names"], "finger_names", n) if "finger_names" in a else ()
        cov = check_twist_cov(a["twist_cov"], m, n) if "twist_cov" in a else None
        return plausible_fingertip_log(FingertipLog(t, pos, rot, lv, av, names, cov, truth))
    except InputError as exc:
        raise prefixed(where, exc) from None


def load_fingertip_log(path) -> FingertipLog:
    """Read a fingertip log ``.npz`` (``docs/formats.md``): ``t``, ``tip_pos``, ``tip_rot``,
    ``tip_lin_vel``, ``tip_ang_vel`` (``LOCAL_WORLD_ALIGNED``), optional ``finger_names``, ``twist_cov``
    and ``true_*`` ground truth (into ``log.truth`` without the prefix)."""
    path = Path(path)
    return fingertip_log_from_arrays(read_npz(path), str(path))


def save_fingertip_log(path, log: FingertipLog, overwrite: bool = False) -> Path:
    """Write ``log`` as a fingertip log ``.npz`` (the format :func:`load_fingertip_log` reads)."""
    if not isinstance(log, FingertipLog):
        raise InputError(f"save_fingertip_log: expected a FingertipLog, got {type(log).__name__}")
    arrays = {
        "t": log.t,
        "tip_pos": log.tip_pos,
        "tip_rot": log.tip_rot,
        "tip_lin_vel": log.tip_lin_vel,
        "tip_ang_vel": log.tip_ang_vel,
        "finger_names": np.array(log.finger_names, dtype=str),
        "twist_cov": log.twist_cov,
        **truth_arrays(log.truth),
    }
    return save_arrays(path, arrays, overwrite)


def load_joint_npz(path: Path) -> JointLog:
    a = read_npz(path)
    missing = [k for k in _JOINT_REQUIRED if k not in a]
    if missing:
        hint = " (this looks like a fingertip log)" if "tip_pos" in a else ""
        raise InputError(f"{path}: missing array(s) {', '.join(missing)}{hint} (the file has: {', '.join(sorted(a)) or 'nothing'})")
    truth = split_truth(a, _JOINT_REQUIRED + _JOINT_OPTIONAL, str(path), "joint log")
    return joint_log(a["t"], a["joint_names"], a["q"], a.get("qd"), truth, str(path))


def save_joint_npz(path, log: JointLog, overwrite: bool = False) -> Path:
    """Write a joint log as ``.npz``, with its ground truth as ``true_*`` arrays."""
    arrays = {"t": log.t, "joint_names": np.array(log.joint_names, dtype=str), "q": log.q, "qd": log.qd, **truth_arrays(log.truth)}
    return save_arrays(path, arrays, overwrite)
