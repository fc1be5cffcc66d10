"""Checks every reader makes before it reads, and the writer every file goes through.

A reader accepts a regular file (or a bag directory) within :data:`MAX_LOG_BYTES` / :data:`MAX_TOML_BYTES`
(FIFOs, devices and sockets are refused: reading them could block forever); a writer never overwrites an
existing file unless asked (``overwrite=True``) and writes through a temporary file in the target
directory that is renamed into place, so an error never leaves a half-written or destroyed file behind.
"""

from __future__ import annotations

import os
import stat
import tempfile
import tomllib
from pathlib import Path

from ..errors import InputError

__all__ = [
    "MAX_LOG_BYTES",
    "MAX_TOML_BYTES",
    "atomic_write",
    "check_input_file",
    "check_log_file",
    "prefixed",
    "read_toml",
    "refuse_existing",
]

#: Largest log a reader accepts (bytes on disk, and uncompressed for the arrays of an ``.npz``).
MAX_LOG_BYTES = 1 << 30
#: Largest TOML file (scene, tips) a reader accepts, in bytes.
MAX_TOML_BYTES = 1 << 20


def prefixed(where: str, exc: InputError) -> InputError:
    """``exc`` with its message prefixed by ``where`` (a file name), on one line."""
    msg = " ".join(str(exc).split("\n"))
    return InputError(f"{where}: {msg}")


def size_text(n: int) -> str:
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
            raise InputError(f"{path}: {size_text(total)} exceeds the limit of {size_text(max_bytes)} for one input; split it")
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
        raise InputError(f"{path}: {size_text(st.st_size)} exceeds the limit of {size_text(max_bytes)} for one input; split it")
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


def check_log_file(path: Path, directory: bool = False) -> None:
    """:func:`check_input_file` with the limit of a log (:data:`MAX_LOG_BYTES`); ``directory``: a bag directory is allowed."""
    check_input_file(path, MAX_LOG_BYTES, directory=directory)


def refuse_existing(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise InputError(f"{path} exists; pass overwrite=True / --overwrite")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise InputError(f"{path}: is a directory, refusing to replace it")


def atomic_write(path: Path, overwrite: bool, write) -> Path:
    """Create parent directories, call ``write(fileobj)`` on a temporary file in the target folder, rename it
    to ``path`` (an error leaves neither a partial file nor a changed old one); refuses an existing ``path``
    unless ``overwrite``."""
    path = Path(path)
    refuse_existing(path, overwrite)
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
