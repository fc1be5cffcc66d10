"""Files in and out: fingertip logs, joint logs (npz, csv, ROS 2 bags), scenes (toml), results (npz).

Every format, array, shape, unit and frame is described in ``docs/formats.md``; the frame and twist
conventions in ``docs/conventions.md``. Every reader validates what it reads and raises
:class:`~kincontact.errors.InputError` with one message that names the file and the array (or finger,
or column) at fault. Writers never overwrite an existing file unless asked (``overwrite=True``) and
write through a temporary file in the target directory that is renamed into place, so an error never
leaves a half-written or destroyed file behind.

Functions
---------
- :func:`load_fingertip_log`, :func:`save_fingertip_log` — fingertip-level ``.npz``;
- :func:`load_joint_log`, :func:`save_joint_log` — joint-level ``.npz`` / ``.csv`` / ROS 2 bag / ``.mcap``;
- :func:`load_log` — either kind, decided by the file's contents;
- :func:`write_joint_state_bag` — a ROS 2 bag of ``sensor_msgs/msg/JointState`` messages;
- :func:`joint_velocities`, :func:`velocity_noise_std` — joint velocities from irregularly stamped angles;
- :func:`load_scene`, :func:`save_scene`, :func:`match_scene` — scene files;
- :func:`save_arrays` — a result ``.npz``;
- :func:`check_input_file`, :func:`read_toml` — the checks every reader makes before it reads
  (a regular file or directory, within :data:`MAX_LOG_BYTES` / :data:`MAX_TOML_BYTES`), for other readers.

Readers also check that the values are plausible in SI units (sample intervals, joint angles, tip sizes,
...; ``docs/formats.md``): a likely slip of units raises :class:`~kincontact.errors.InputError` naming it,
unless the checks are switched off with :func:`plausibility_checks` (``--no-plausibility-check``).
"""

from __future__ import annotations

import csv
import os
import shutil
import stat
import tempfile
import tomllib
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ._validate import (
    JOINT_LIMIT_MARGIN,
    MAX_JOINT_ANGLE,
    MAX_JOINT_VELOCITY,
    MAX_TIP_ANGULAR_SPEED,
    MAX_TIP_POSITION,
    MAX_TIP_SIZE,
    MAX_TIP_SPEED,
    MAX_TIP_SPREAD,
    ROT_TOL,
    as_array,
    check_magnitude,
    check_rotations,
    check_sample_intervals,
    implausible,
    plausibility_checks,
    positive,
)
from .contact import ContactType
from .errors import InputError, MissingDependencyError
from .logs import FingertipLog, JointLog
from .scene import Scene
from .surfaces import surface_from_dict

__all__ = [
    "load_fingertip_log",
    "save_fingertip_log",
    "load_joint_log",
    "save_joint_log",
    "load_log",
    "write_joint_state_bag",
    "joint_velocities",
    "velocity_noise_std",
    "load_scene",
    "save_scene",
    "match_scene",
    "save_arrays",
    "check_input_file",
    "check_tip_sizes",
    "read_npz",
    "atomic_write",
    "read_toml",
    "plausibility_checks",
    "MAX_LOG_BYTES",
    "MAX_TOML_BYTES",
    "JOINT_LIMIT_MARGIN",
    "TRUTH_PREFIX",
    "VEL_SUFFIX",
]

#: Prefix of ground-truth arrays in log files; stripped in ``log.truth`` (file ``true_x`` ↔ ``truth["x"]``).
TRUTH_PREFIX = "true_"
#: Suffix of velocity columns in joint-log CSV files (column ``<joint>.vel``, rad/s).
VEL_SUFFIX = ".vel"

_FINGERTIP_REQUIRED = ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel")
_FINGERTIP_OPTIONAL = ("finger_names", "twist_cov")
_JOINT_REQUIRED = ("t", "joint_names", "q")
_JOINT_OPTIONAL = ("qd",)
_BAG_SUFFIXES = (".mcap", ".db3")
#: Largest log a reader accepts (bytes on disk, and uncompressed for the arrays of an ``.npz``).
MAX_LOG_BYTES = 1 << 30
#: Largest TOML file (scene, tips) a reader accepts, in bytes.
MAX_TOML_BYTES = 1 << 20
_JOINT_STATE = "sensor_msgs/msg/JointState"


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------
def _prefixed(where: str, exc: InputError) -> InputError:
    """``exc`` with its message prefixed by ``where`` (a file name), on one line."""
    msg = " ".join(str(exc).split("\n"))
    return InputError(f"{where}: {msg}")


def _size_text(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB" if n >= 1 << 20 else f"{n} bytes"


def check_input_file(path, max_bytes: int = MAX_LOG_BYTES, *, directory: bool = False) -> os.stat_result:
    """Check, before reading, that ``path`` is a regular file of at most ``max_bytes`` bytes (or, with
    ``directory=True``, also a directory whose files total at most that); symbolic links are followed.

    FIFOs, devices and sockets are refused up front (reading them could block forever or never end),
    as are files above the limit. Returns the ``os.stat`` result; raises :class:`InputError`.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file or directory") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot access ({exc.strerror or exc})") from None
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        if not directory:
            raise InputError(f"{path}: is a directory, expected a file")
        total = 0
        for root, _dirs, names in os.walk(path):
            for nm in names:
                f = Path(root) / nm
                try:
                    fst = f.stat()
                except OSError:
                    continue
                if not stat.S_ISREG(fst.st_mode):
                    raise InputError(f"{f}: is not a regular file (a FIFO, device or socket); refusing to read it")
                total += fst.st_size
        if total > max_bytes:
            raise InputError(f"{path}: {_size_text(total)} exceeds the limit of {_size_text(max_bytes)} for one input; split it")
        return st
    if not stat.S_ISREG(mode):
        kind = (
            "a FIFO"
            if stat.S_ISFIFO(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket"
            if stat.S_ISSOCK(mode)
            else "not a regular file"
        )
        raise InputError(f"{path}: is {kind}, not a regular file; refusing to read it")
    if st.st_size > max_bytes:
        raise InputError(f"{path}: {_size_text(st.st_size)} exceeds the limit of {_size_text(max_bytes)} for one input; split it")
    return st


def read_toml(path, max_bytes: int = MAX_TOML_BYTES) -> dict:
    """Parse a TOML file after :func:`check_input_file`; any failure (syntax, encoding, nesting so deep
    that the parser recurses without end) raises :class:`InputError` naming the file."""
    path = Path(path)
    check_input_file(path, max_bytes)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({' '.join(str(exc).split())})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not valid UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise InputError(f"{path}: not valid TOML (nested too deeply)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _check_exists(path: Path, directory: bool = False) -> None:
    check_input_file(path, MAX_LOG_BYTES, directory=directory)


def read_npz(path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, loaded eagerly, after the checks of :func:`check_input_file`
    (a regular file within :data:`MAX_LOG_BYTES`, also uncompressed); object (pickled) arrays are refused.
    Any failure raises :class:`InputError` naming the file."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected an .npz file")
    _check_exists(path)
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not a readable .npz file (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as zf:  # the arrays' size before they are decompressed
            total = sum(i.file_size for i in zf.infolist())
    except Exception as exc:
        raise InputError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    if total > MAX_LOG_BYTES:
        raise InputError(
            f"{path}: its arrays take {_size_text(total)} uncompressed, above the limit of {_size_text(MAX_LOG_BYTES)}; split the log"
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


def _names_array(a: np.ndarray, name: str, n: int | None = None) -> tuple[str, ...]:
    a = np.asarray(a)
    if a.dtype.kind == "S":
        try:
            a = np.char.decode(a, "utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{name}: names are not valid UTF-8 ({exc.reason} at byte {exc.start})") from None
    if a.dtype.kind != "U":
        raise InputError(f"{name}: expected an array of strings, got dtype {a.dtype}")
    if a.ndim != 1:
        raise InputError(f"{name}: expected shape (n,), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise InputError(f"{name}: expected {n} names, got {a.shape[0]}")
    names = tuple(str(x) for x in a)
    bad = [s for s in names if not s.isprintable()]
    if bad:
        raise InputError(f"{name}: names must be printable text, got {bad[0]!r}")
    if any(not s.strip() for s in names):
        raise InputError(f"{name}: names must be non-empty")
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise InputError(f"{name}: names must be unique, repeated: {dup}")
    return names


def _check_time(t, name: str = "t") -> np.ndarray:
    t = as_array(t, name, (None,))
    if t.shape[0] == 0:
        raise InputError(f"{name}: the log has no samples (m = 0)")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        raise InputError(
            f"{name}: time stamps must be strictly increasing, but {name}[{i + 1}] = {float(t[i + 1])!r} <= {name}[{i}] = {float(t[i])!r}"
        )
    return t


def _split_truth(arrays: Mapping[str, np.ndarray], known: tuple[str, ...], where: str, what: str) -> dict:
    truth = {}
    for k, v in arrays.items():
        if k in known:
            continue
        if k.startswith(TRUTH_PREFIX) and len(k) > len(TRUTH_PREFIX):
            truth[k[len(TRUTH_PREFIX):]] = v
        else:
            raise InputError(
                f"{where}: unknown array {k!r} in a {what} (expected {', '.join(known)} or ground truth named {TRUTH_PREFIX}*)"
            )
    return truth


def _truth_arrays(truth: Mapping) -> dict[str, np.ndarray]:
    return {TRUTH_PREFIX + str(k): np.asarray(v) for k, v in (truth or {}).items() if v is not None}


def _check_twist_cov(c, m: int, n: int) -> np.ndarray:
    c = as_array(c, "twist_cov")
    if c.shape not in ((m, n, 6, 6), (n, 6, 6), (6, 6)):
        raise InputError(f"twist_cov: expected shape ({m}, {n}, 6, 6), ({n}, 6, 6) or (6, 6), got {c.shape}")
    asym = np.abs(c - np.swapaxes(c, -1, -2)).max(axis=(-2, -1))
    scale = np.abs(c).max(axis=(-2, -1)) + np.finfo(float).tiny
    if np.any(asym > 1e-9 * scale):
        idx = tuple(int(i) for i in np.argwhere(asym > 1e-9 * scale)[0])
        raise InputError(f"twist_cov: matrix at index {idx} is not symmetric")
    ev = np.linalg.eigvalsh(0.5 * (c + np.swapaxes(c, -1, -2)))
    bad = ev.min(axis=-1) < -1e-9 * scale
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"twist_cov: matrix at index {idx} is not positive semidefinite (eigenvalue {ev[idx].min():.3g})")
    return np.ascontiguousarray(np.broadcast_to(c, (m, n, 6, 6)))


def _refuse_existing(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise InputError(f"{path} exists; pass overwrite=True / --overwrite")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise InputError(f"{path}: is a directory, refusing to replace it")


def atomic_write(path: Path, overwrite: bool, write) -> Path:
    """Create parent directories, call ``write(fileobj)`` on a temporary file in the target folder, rename it
    to ``path`` (an error leaves neither a partial file nor a changed old one); refuses an existing ``path``
    unless ``overwrite``."""
    path = Path(path)
    _refuse_existing(path, overwrite)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file path")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


_DEGREES = ((np.pi / 180.0, "degrees"),)


def _plausible_fingertip_log(log: FingertipLog) -> FingertipLog:
    """Plausibility of a fingertip log read from a file (SI units): sample intervals, positions, speeds."""
    check_sample_intervals(log.t)
    check_magnitude(log.tip_pos, "tip_pos", MAX_TIP_POSITION, "m", ((1e-3, "millimetres"),))
    if log.n > 1:  # the fingertips of one hand lie within a hand's span of each other
        spread = np.linalg.norm(log.tip_pos[:, :, None] - log.tip_pos[:, None, :], axis=-1)
        check_magnitude(spread, "tip_pos (distance between fingertips)", MAX_TIP_SPREAD, "m", ((1e-3, "millimetres"),))
    check_magnitude(log.tip_lin_vel, "tip_lin_vel", MAX_TIP_SPEED, "m/s", ((1e-3, "millimetres per second"),))
    check_magnitude(log.tip_ang_vel, "tip_ang_vel", MAX_TIP_ANGULAR_SPEED, "rad/s", ((np.pi / 180.0, "degrees per second"),))
    return log


def _plausible_joint_log(log: JointLog) -> JointLog:
    """Plausibility of a joint log read from a file (SI units): sample intervals, angles, velocities."""
    check_sample_intervals(log.t)
    check_magnitude(log.q, "q", MAX_JOINT_ANGLE, "rad", _DEGREES)
    if log.qd is not None:
        check_magnitude(log.qd, "qd", MAX_JOINT_VELOCITY, "rad/s", ((np.pi / 180.0, "degrees per second"),))
    return log


def check_tip_sizes(names, surfaces, where: str) -> None:
    """Plausibility of fingertip surfaces (m): a size above :data:`MAX_TIP_SIZE` is likely millimetres."""
    for name, surf in zip(names, surfaces):
        if surf.size > MAX_TIP_SIZE:
            hint = " (looks like millimetres)" if surf.size * 1e-3 <= MAX_TIP_SIZE else ""
            implausible(
                f"{where}: finger {name!r}: a {type(surf).__name__.lower()} of size "
                f"{surf.size:g} m is larger than a fingertip ({MAX_TIP_SIZE:g} m){hint}"
            )


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# fingertip logs
# --------------------------------------------------------------------------------------------
def _fingertip_log_from_arrays(a: Mapping[str, np.ndarray], where: str) -> FingertipLog:
    missing = [k for k in _FINGERTIP_REQUIRED if k not in a]
    if missing:
        raise InputError(f"{where}: missing array(s) {', '.join(missing)} (the file has: {', '.join(sorted(a)) or 'nothing'})")
    try:
        truth = _split_truth(a, _FINGERTIP_REQUIRED + _FINGERTIP_OPTIONAL, where, "fingertip log")
        pos = as_array(a["tip_pos"], "tip_pos", (None, None, 3))
        m, n = pos.shape[:2]
        if m == 0:
            raise InputError("tip_pos: the log has no samples (m = 0)")
        t = _check_time(as_array(a["t"], "t", (m,)))
        if n == 0:
            raise InputError("tip_pos: the log has no fingers (n = 0)")
        rot = as_array(a["tip_rot"], "tip_rot", (m, n, 3, 3))
        check_rotations(rot, "tip_rot", ROT_TOL)
        lv = as_array(a["tip_lin_vel"], "tip_lin_vel", (m, n, 3))
        av = as_array(a["tip_ang_vel"], "tip_ang_vel", (m, n, 3))
        names = _names_array(a["finger_names"], "finger_names", n) if "finger_names" in a else ()
        cov = _check_twist_cov(a["twist_cov"], m, n) if "twist_cov" in a else None
        return _plausible_fingertip_log(FingertipLog(t, pos, rot, lv, av, names, cov, truth))
    except InputError as exc:
        raise _prefixed(where, exc) from None


def load_fingertip_log(path) -> FingertipLog:
    """Read a fingertip log ``.npz`` (``docs/formats.md``): ``t``, ``tip_pos``, ``tip_rot``,
    ``tip_lin_vel``, ``tip_ang_vel`` (``LOCAL_WORLD_ALIGNED``), optional ``finger_names``, ``twist_cov``
    and ``true_*`` ground truth (into ``log.truth`` without the prefix)."""
    path = Path(path)
    return _fingertip_log_from_arrays(read_npz(path), str(path))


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
        **_truth_arrays(log.truth),
    }
    return save_arrays(path, arrays, overwrite)


# --------------------------------------------------------------------------------------------
# joint logs
# --------------------------------------------------------------------------------------------
def _joint_log(t, names, q, qd, truth, where: str) -> JointLog:
    try:
        q = as_array(q, "q", (None, None))
        m = q.shape[0]
        if m == 0:
            raise InputError("q: the log has no samples (m = 0)")
        t = _check_time(as_array(t, "t", (m,)))
        names = _names_array(np.asarray(names), "joint_names", q.shape[1])
        if q.shape[1] == 0:
            raise InputError("q: the log has no joints (nq = 0)")
        if qd is not None:
            qd = as_array(qd, "qd", q.shape)
        return _plausible_joint_log(JointLog(t, names, q, qd, dict(truth)))
    except InputError as exc:
        raise _prefixed(where, exc) from None


def _load_joint_npz(path: Path) -> JointLog:
    a = read_npz(path)
    missing = [k for k in _JOINT_REQUIRED if k not in a]
    if missing:
        hint = " (this looks like a fingertip log)" if "tip_pos" in a else ""
        raise InputError(f"{path}: missing array(s) {', '.join(missing)}{hint} (the file has: {', '.join(sorted(a)) or 'nothing'})")
    truth = _split_truth(a, _JOINT_REQUIRED + _JOINT_OPTIONAL, str(path), "joint log")
    return _joint_log(a["t"], a["joint_names"], a["q"], a.get("qd"), truth, str(path))


def _load_joint_csv(path: Path) -> JointLog:
    _check_exists(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a byte-order mark (spreadsheets) is skipped
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(f))]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: cannot read as CSV ({exc})") from None
    lines = [
        (i, [c.strip() for c in row]) for i, row in lines if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]
    if not lines:
        raise InputError(f"{path}: empty CSV file (expected a header row 't,<joint>,...')")
    hline, header = lines[0]
    if header[0] != "t":
        raise InputError(f"{path}: line {hline}: the first column must be 't' (time in s), got {header[0]!r}")
    cols = header[1:]
    if len(set(header)) != len(header):
        dup = sorted({c for c in header if header.count(c) > 1})
        raise InputError(f"{path}: line {hline}: repeated column(s) {dup}")
    if any(not c for c in cols):
        raise InputError(f"{path}: line {hline}: empty column name")
    joints = [c for c in cols if not c.endswith(VEL_SUFFIX)]
    vel = [c for c in cols if c.endswith(VEL_SUFFIX)]
    for c in vel:
        if c[: -len(VEL_SUFFIX)] not in joints:
            raise InputError(f"{path}: velocity column {c!r} has no position column {c[: -len(VEL_SUFFIX)]!r}")
    if vel and len(vel) != len(joints):
        lack = [j for j in joints if j + VEL_SUFFIX not in vel]
        raise InputError(
            f"{path}: velocity columns must be given for all joints or none; missing {', '.join(x + VEL_SUFFIX for x in lack)}"
        )
    if not joints:
        raise InputError(f"{path}: line {hline}: no joint columns after 't'")
    rows = lines[1:]
    if not rows:
        raise InputError(f"{path}: no data rows (m = 0)")
    data = np.empty((len(rows), len(header)))
    for r, (ln, row) in enumerate(rows):
        if len(row) != len(header):
            raise InputError(f"{path}: line {ln}: expected {len(header)} values, got {len(row)}")
        for c, cell in enumerate(row):
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {ln}, column {header[c]!r}: not a number: {cell!r}") from None
            if not np.isfinite(data[r, c]):
                raise InputError(f"{path}: line {ln}, column {header[c]!r}: non-finite value {cell!r}")
    idx = {c: k for k, c in enumerate(header)}
    q = data[:, [idx[j] for j in joints]]
    qd = data[:, [idx[j + VEL_SUFFIX] for j in joints]] if vel else None
    return _joint_log(data[:, 0], np.array(joints, dtype=str), q, qd, {}, str(path))


def _is_bag(path: Path) -> bool:
    return (path.is_dir() and (path / "metadata.yaml").exists()) or path.suffix in _BAG_SUFFIXES


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("reading ROS 2 bags needs the 'rosbags' package: pip install 'kincontact[rosbag]'") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def _load_joint_bag(path: Path, topic: str | None) -> JointLog:
    _check_exists(path, directory=True)
    AnyReader, typestore = _rosbags()
    where = str(path)
    msgs: list[tuple[int, int, list[str], np.ndarray, np.ndarray]] = []
    vel_complete = True
    try:
        with AnyReader([path], default_typestore=typestore) as reader:
            js = sorted({c.topic for c in reader.connections if c.msgtype == _JOINT_STATE})
            if topic is None:
                if not js:
                    found = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
                    raise InputError(f"{where}: no {_JOINT_STATE} topic (the bag has: {', '.join(found) or 'no topics'})")
                if len(js) > 1:
                    raise InputError(f"{where}: several {_JOINT_STATE} topics ({', '.join(js)}); choose one with topic= / --topic")
                topic = js[0]
            elif topic not in js:
                raise InputError(f"{where}: no {_JOINT_STATE} topic {topic!r} (JointState topics: {', '.join(js) or 'none'})")
            conns = [c for c in reader.connections if c.topic == topic and c.msgtype == _JOINT_STATE]
            for k, (conn, recv_ns, raw) in enumerate(reader.messages(connections=conns)):
                msg: Any = reader.deserialize(raw, conn.msgtype)  # a sensor_msgs/JointState
                names = [str(x) for x in msg.name]
                pos = np.asarray(msg.position, dtype=float).reshape(-1)
                vel = np.asarray(msg.velocity, dtype=float).reshape(-1)
                if pos.size == 0:
                    continue  # a message without positions (e.g. efforts only)
                if pos.size != len(names):
                    raise InputError(f"{where}: {topic} message {k}: {len(names)} names but {pos.size} positions")
                if len(set(names)) != len(names):
                    raise InputError(f"{where}: {topic} message {k}: repeated joint names {names}")
                if vel.size not in (0, len(names)):
                    raise InputError(f"{where}: {topic} message {k}: {len(names)} names but {vel.size} velocities")
                if vel.size == 0:
                    vel_complete = False
                    vel = np.full(len(names), np.nan)
                stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                msgs.append((stamp, int(recv_ns), names, pos, vel))
    except (InputError, MissingDependencyError):
        raise
    except Exception as exc:  # rosbags' reader errors, corrupt storage, undecodable messages
        raise InputError(f"{where}: cannot read as a ROS 2 bag ({type(exc).__name__}: {exc})") from None
    if not msgs:
        raise InputError(f"{where}: topic {topic} has no JointState messages with positions (m = 0)")
    use_recv = len(msgs) > 1 and all(m_[0] == 0 for m_ in msgs)  # publisher never set header.stamp
    # one row per distinct stamp; messages with the same stamp are merged (later values win)
    rows: dict[int, dict[str, tuple[float, float]]] = {}
    order: list[str] = []
    for stamp, recv_ns, names, pos, vel in sorted(msgs, key=lambda x: x[1] if use_recv else x[0]):
        row = rows.setdefault(recv_ns if use_recv else stamp, {})
        for j, nm in enumerate(names):
            if nm not in order:
                order.append(nm)
            row[nm] = (pos[j], vel[j])
    stamps = np.array(sorted(rows), dtype=np.int64)
    nq = len(order)
    P = np.full((len(stamps), nq), np.nan)
    V = np.full((len(stamps), nq), np.nan)
    col = {nm: j for j, nm in enumerate(order)}
    for i, s in enumerate(stamps):
        for nm, (p, v) in rows[int(s)].items():
            P[i, col[nm]] = p
            V[i, col[nm]] = v
    t = stamps.astype(float) / 1e9
    seen = np.isfinite(P)
    never = [order[j] for j in range(nq) if not seen[:, j].any()]
    if never:
        raise InputError(f"{where}: {topic}: joint(s) {', '.join(never)} never have a finite position")
    vel_complete = vel_complete and bool(np.all(np.isfinite(V) == seen))
    if not seen.all():
        # joints published in different messages (or with NaN): interpolate each joint linearly from
        # its own samples onto the union of stamps, keeping only the span every joint covers
        first = max(int(np.argmax(seen[:, j])) for j in range(nq))
        last = min(len(t) - 1 - int(np.argmax(seen[::-1, j])) for j in range(nq))
        if last < first:
            raise InputError(f"{where}: {topic}: the joints' sample spans do not overlap")
        keep = slice(first, last + 1)
        for j in range(nq):
            ok = seen[:, j]
            P[:, j] = np.interp(t, t[ok], P[ok, j])
            if vel_complete:
                V[:, j] = np.interp(t, t[ok], V[ok, j])
        t, P, V = t[keep], P[keep], V[keep]
    return _joint_log(t, np.array(order, dtype=str), P, V if vel_complete else None, {}, f"{where} ({topic})")


def load_joint_log(path, topic: str | None = None) -> JointLog:
    """Read a joint-level log: ``.npz``, ``.csv``, a ROS 2 bag directory or a standalone ``.mcap``/``.db3``.

    Formats in ``docs/formats.md``. ``topic`` picks the ``sensor_msgs/msg/JointState`` topic of a bag
    (needed only if the bag has several). Bags are read with the ``rosbags`` package, no ROS
    installation needed; ``header.stamp`` is the time, joints are matched by name in every message.
    """
    path = Path(path)
    _check_exists(path, directory=True)
    if _is_bag(path):
        return _load_joint_bag(path, topic)
    if topic is not None:
        raise InputError(f"{path}: topic= applies only to ROS 2 bags (a directory with metadata.yaml, or .mcap/.db3)")
    if path.suffix.lower() == ".csv":
        return _load_joint_csv(path)
    if path.suffix.lower() == ".npz":
        return _load_joint_npz(path)
    if path.is_dir():
        raise InputError(f"{path}: a directory without metadata.yaml is not a ROS 2 bag")
    raise InputError(f"{path}: unknown joint-log format {path.suffix!r} (expected .npz, .csv, .mcap, .db3 or a ROS 2 bag directory)")


def load_log(path, topic: str | None = None) -> FingertipLog | JointLog:
    """Read a fingertip log (an ``.npz`` with ``tip_pos``) or else a joint log (:func:`load_joint_log`)."""
    path = Path(path)
    _check_exists(path, directory=True)
    if path.suffix.lower() == ".npz" and path.is_file():
        a = read_npz(path)
        if "tip_pos" in a:
            if topic is not None:
                raise InputError(f"{path}: topic= applies only to ROS 2 bags")
            return _fingertip_log_from_arrays(a, str(path))
    return load_joint_log(path, topic)


def save_joint_log(path, log: JointLog, overwrite: bool = False) -> Path:
    """Write a joint log as ``.npz`` (with ``true_*`` ground truth) or, by suffix, ``.csv`` (no truth)."""
    if not isinstance(log, JointLog):
        raise InputError(f"save_joint_log: expected a JointLog, got {type(log).__name__}")
    path = Path(path)
    if path.suffix.lower() == ".csv":
        bad = [nm for nm in log.joint_names if nm != nm.strip() or nm.endswith(VEL_SUFFIX) or nm == "t" or nm.startswith("#")]
        if bad:
            raise InputError(f"{path}: joint name(s) {bad} cannot be written as CSV columns")

        def write(f):
            import io as _io

            s = _io.StringIO()
            w = csv.writer(s, lineterminator="\n")
            head = ["t", *log.joint_names]
            if log.qd is not None:
                head += [nm + VEL_SUFFIX for nm in log.joint_names]
            w.writerow(head)
            data = log.t[:, None]
            data = np.hstack([data, log.q] + ([log.qd] if log.qd is not None else []))
            for row in data:
                w.writerow([repr(float(x)) for x in row])
            f.write(s.getvalue().encode("utf-8"))

        return atomic_write(path, overwrite, write)
    arrays = {"t": log.t, "joint_names": np.array(log.joint_names, dtype=str), "q": log.q, "qd": log.qd, **_truth_arrays(log.truth)}
    return save_arrays(path, arrays, overwrite)


def _write_joint_state_messages(path: Path, messages, topic: str, storage: str) -> None:
    """Write ``(stamp_ns, names, positions, velocities | None)`` tuples as JointState messages to a new bag."""
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("writing ROS 2 bags needs the 'rosbags' package: pip install 'kincontact[rosbag]'") from None
    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState = ts.types[_JOINT_STATE]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    try:
        writer = Writer(path, version=9, storage_plugin=plugin)
    except TypeError:  # rosbags < 0.10 has no version argument
        writer = Writer(path)  # pyright: ignore[reportCallIssue]  # the signature of rosbags < 0.10
        if storage != "sqlite3":
            raise MissingDependencyError("writing .mcap bags needs rosbags >= 0.10") from None
    empty = np.zeros(0)
    with writer:
        conn = writer.add_connection(topic, _JOINT_STATE, typestore=ts)
        for stamp, names, pos, vel in messages:
            stamp = int(stamp)
            sec, nsec = divmod(stamp, 1_000_000_000)
            msg = JointState(
                header=Header(stamp=Time(sec=int(sec), nanosec=int(nsec)), frame_id=""),
                name=[str(x) for x in names],
                position=np.ascontiguousarray(pos, dtype=np.float64),
                velocity=empty if vel is None else np.ascontiguousarray(vel, dtype=np.float64),
                effort=empty,
            )
            writer.write(conn, max(stamp, 0), ts.serialize_cdr(msg, _JOINT_STATE))


def write_joint_state_bag(
    path, log: JointLog, topic: str = "/joint_states", *, storage: str | None = None, overwrite: bool = False
) -> Path:
    """Write ``log`` as a ROS 2 bag of ``sensor_msgs/msg/JointState`` messages (one per sample).

    ``path`` is the bag directory (``storage`` ``"sqlite3"``, the default, or ``"mcap"``), or a file
    ending in ``.mcap`` for a standalone MCAP file. Stamps are ``round(t * 1e9)`` ns in ``header.stamp``
    and as the record time; velocities are written when ``log.qd`` is set. Needs ``rosbags``.
    """
    if not isinstance(log, JointLog):
        raise InputError(f"write_joint_state_bag: expected a JointLog, got {type(log).__name__}")
    path = Path(path)
    single = path.suffix.lower() == ".mcap"
    storage = storage or ("mcap" if single else "sqlite3")
    if storage not in ("sqlite3", "mcap") or (single and storage != "mcap"):
        raise InputError(f"write_joint_state_bag: storage must be 'sqlite3' or 'mcap' (and 'mcap' for a .mcap file), got {storage!r}")
    if not str(topic).startswith("/"):
        raise InputError(f"write_joint_state_bag: topic must start with '/', got {topic!r}")
    _refuse_existing(path, overwrite)
    ns = np.round(log.t * 1e9).astype(np.int64)
    if np.any(np.diff(ns) <= 0):
        raise InputError("write_joint_state_bag: time stamps closer than 1 ns cannot be stored in a bag")
    msgs = (
        (ns[i], log.joint_names, log.q[i], None if log.qd is None else log.qd[i]) for i in range(log.m)
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        bag = tmpdir / (path.stem if single else path.name)
        _write_joint_state_messages(bag, msgs, str(topic), storage)
        src = next(bag.glob("*.mcap")) if single else bag
        if path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        os.replace(src, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path


# --------------------------------------------------------------------------------------------
# joint velocities
# --------------------------------------------------------------------------------------------
def _uniform_grid(t: np.ndarray) -> np.ndarray:
    dt = float(np.median(np.diff(t)))
    N = int(round((t[-1] - t[0]) / dt)) + 1
    if N > 20 * len(t) + 1000:
        raise InputError(f"t: the time stamps have gaps too long to resample ({N} grid points for {len(t)} samples); split the log")
    return np.linspace(t[0], t[-1], max(N, 2))


def _butter(cutoff_hz: float, fs: float, order: int, span: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import butter

    if cutoff_hz * span < 1.0:  # below that the filter's response is longer than the log (and singular)
        raise InputError(f"cutoff_hz: {cutoff_hz:g} Hz is below 1 / (the log's duration {span:g} s); a low-pass this slow leaves no motion")
    if cutoff_hz >= 0.5 * fs:
        raise InputError(f"cutoff_hz: {cutoff_hz:g} Hz must be below the Nyquist frequency {0.5 * fs:g} Hz of the median sample spacing")
    return butter(order, cutoff_hz, btype="low", fs=fs)  # pyright: ignore[reportReturnType]  # output="ba": (b, a)


def joint_velocities(t, q, cutoff_hz: float | None = None, *, order: int = 2) -> np.ndarray:
    """Velocities ``qd`` (same shape as ``q``) of samples ``q (m,)`` or ``(m, nq)`` at stamps ``t (m,)`` s.

    Without ``cutoff_hz``: three-point finite differences that are exact for quadratics on *irregular*
    stamps (``numpy.gradient`` with the stamps as coordinates; second order inside, one-sided
    second-order differences at the ends), error ``O(h²)``.

    With ``cutoff_hz``: the samples are resampled by a cubic spline onto a uniform grid of the median
    spacing, low-passed with a Butterworth filter of ``order`` run forwards and backwards
    (``scipy.signal.filtfilt``: zero phase, so **no delay**; magnitude response ``|H|²``, −6 dB at the
    cutoff), and differentiated by the cubic spline through the filtered grid, evaluated at the original
    stamps. A causal (real-time) version of the same filter would delay the velocities by its group
    delay, ``√2 / (2π f_c) ≈ 0.225 / f_c`` at low frequencies for ``order = 2``, plus half a sample for a
    backward difference (``docs/formats.md``).
    """
    from scipy.interpolate import CubicSpline
    from scipy.signal import filtfilt

    t = _check_time(t)
    m = t.shape[0]
    if m < 2:
        raise InputError(f"t: at least 2 samples are needed to differentiate, got {m}")
    qa = as_array(q, "q")
    if qa.ndim not in (1, 2) or qa.shape[0] != m:
        raise InputError(f"q: expected shape ({m},) or ({m}, nq), got {qa.shape}")
    if cutoff_hz is None:
        return np.gradient(qa, t, axis=0, edge_order=2 if m >= 3 else 1)
    fc = positive(cutoff_hz, "cutoff_hz")
    if int(order) != order or order < 1:
        raise InputError(f"order: expected a positive integer, got {order!r}")
    grid = _uniform_grid(t)
    fs = (len(grid) - 1) / (grid[-1] - grid[0])
    b, a = _butter(fc, fs, int(order), float(t[-1] - t[0]))
    qg = CubicSpline(t, qa, axis=0)(grid)
    padlen = min(3 * max(len(a), len(b)), len(grid) - 1)
    qf = filtfilt(b, a, qg, axis=0, padlen=padlen)
    return CubicSpline(grid, qf, axis=0)(t, 1)


def velocity_noise_std(t, sigma_q: float, cutoff_hz: float | None = None, *, order: int = 2) -> float:
    """Standard deviation (rad/s) of the velocities :func:`joint_velocities` returns for white joint-angle
    noise of standard deviation ``sigma_q`` (rad), at the median sample spacing of ``t``, away from the ends.

    Central differences: ``σ_q / (√2 Δt)``. With the filter: ``σ_q · √(Σ h_k²)`` with ``h`` the impulse
    response of filter + differentiation on the uniform grid.
    """
    t = _check_time(t)
    if t.shape[0] < 2:
        raise InputError("t: at least 2 samples are needed")
    s = float(sigma_q)
    if not np.isfinite(s) or s < 0:
        raise InputError(f"sigma_q: expected a number >= 0, got {sigma_q!r}")
    dt = float(np.median(np.diff(t)))
    if cutoff_hz is None:
        return s / (np.sqrt(2.0) * dt)
    from scipy.signal import filtfilt

    fc = positive(cutoff_hz, "cutoff_hz")
    b, a = _butter(fc, 1.0 / dt, int(order), float(t[-1] - t[0]))
    L = int(20.0 / (fc * dt)) + 50
    x = np.zeros(2 * L + 1)
    x[L] = 1.0
    y = np.gradient(filtfilt(b, a, x, padlen=0), dt)
    return s * float(np.sqrt(np.sum(y**2)))


# --------------------------------------------------------------------------------------------
# scenes
# --------------------------------------------------------------------------------------------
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
        raise _prefixed(str(path), exc) from None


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
