"""Shared fixtures, and the numba cache built once before a whole-suite run (``tests/warm_kernels.py``).

The warm-up: when the whole suite runs (no test paths, ``-k`` or ``-m`` given) with the compiled kernels, the
main process (the pytest-xdist controller) starts one process per part of ``warm_kernels.PARTS`` at
configuration, in parallel, and the workers wait for them after their collection. On an empty cache this
compiles each kernel once, on both cores, instead of once per worker at the same time; on a built cache it
costs the parts' imports, hidden behind the workers' start. ``KINCONTACT_TEST_WARMUP=0`` turns it off,
``=1`` on for any selection.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

_WARM_ENV = "KINCONTACT_TEST_WARMUP"
_DONE_ENV = "KINCONTACT_TEST_WARMUP_DONE"  # the file the controller writes when the parts have ended
_WARM_TIMEOUT = 1800.0  # s: a part that hangs delays the tests by this much at most, then they compile as before


def _wants_warmup(config) -> bool:
    flag = os.environ.get(_WARM_ENV, "").strip()
    if flag in ("0", "1"):
        return flag == "1"
    if os.environ.get("KINCONTACT_KERNELS", "numba").strip().lower() == "numpy":
        return False
    if config.option.keyword or config.option.markexpr or config.option.collectonly:
        return False
    here = Path(__file__).resolve().parent
    return config.args_source == pytest.Config.ArgsSource.TESTPATHS or all(Path(a).resolve() == here for a in config.args)


def _wait_parts(procs: dict, done: Path, report: list) -> None:
    """Wait for the warm-up parts, then write ``done`` for the workers (a thread of the main process)."""
    t0 = time.monotonic()
    took = {}
    while len(took) < len(procs):
        for part, proc in procs.items():
            if part not in took and (proc.poll() is not None or time.monotonic() - t0 > _WARM_TIMEOUT):
                took[part] = time.monotonic() - t0
        time.sleep(0.2)
    for part, proc in procs.items():
        if proc.poll() is None:
            proc.kill()
        if proc.wait():  # not an error of the suite: the tests compile what is missing
            tail = done.with_name(f"{part}.err").read_text(errors="replace").strip().splitlines()[-1:] or [""]
            report.append(f"numba warm-up part {part!r} exited with {proc.returncode}: {tail[0]}")
    report.append("numba warm-up, parts in parallel: " + ", ".join(f"{part} {dt:.1f} s" for part, dt in took.items()))
    done.write_text("\n".join(report))


_warm_key = pytest.StashKey[tuple]()


def pytest_configure(config):
    if hasattr(config, "workerinput") or not _wants_warmup(config):
        return
    from warm_kernels import PARTS

    script = Path(__file__).with_name("warm_kernels.py")
    done = Path(tempfile.mkdtemp(prefix="kincontact-warmup-")) / "done"
    procs = {}
    for part in PARTS:  # stderr to a file: a pipe nobody reads while waiting for another part could fill and stall
        with open(done.with_name(f"{part}.err"), "wb") as err:
            procs[part] = subprocess.Popen([sys.executable, str(script), part], stdout=subprocess.DEVNULL, stderr=err)
    os.environ[_DONE_ENV] = str(done)  # inherited by the xdist workers, which start after this hook
    report: list[str] = []
    threading.Thread(target=_wait_parts, args=(procs, done, report), daemon=True).start()
    config.stash[_warm_key] = (procs, done, report)


def pytest_sessionstart(session):
    warm = session.config.stash.get(_warm_key, None)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if warm is not None and reporter is not None:  # the tests start when it ends: minutes on an empty cache
        reporter.write_line(f"numba warm-up: {', '.join(warm[0])} in parallel (tests/warm_kernels.py)")


def pytest_collection_finish(session):
    """Tests start once the warm-up has ended (in the workers; in the main process without xdist)."""
    path = os.environ.get(_DONE_ENV)
    if path is None:
        return
    t_end = time.monotonic() + _WARM_TIMEOUT
    while not os.path.exists(path) and time.monotonic() < t_end:
        time.sleep(0.2)


def pytest_terminal_summary(terminalreporter, config):
    warm = config.stash.get(_warm_key, None)
    if warm is not None:
        for line in warm[2]:
            terminalreporter.write_line(line)


def pytest_unconfigure(config):
    warm = config.stash.get(_warm_key, None)
    if warm is None:
        return
    procs, done, _ = warm
    for proc in procs.values():  # still running only if the session ended early (interrupted)
        if proc.poll() is None:
            proc.kill()
    os.environ.pop(_DONE_ENV, None)
    shutil.rmtree(done.parent, ignore_errors=True)


def _sphere_scene(names, radius: float = 0.012, contact: str | None = "rolling_twist") -> str:
    head = f'contact = "{contact}"\n' if contact else ""
    return head + "".join(f'[[finger]]\nname = "{n}"\nsurface = {{ type = "sphere", radius = {radius} }}\n' for n in names)


@pytest.fixture
def sphere_scene():
    """The text of a scene file (``docs/formats.md``) with one sphere tip per finger: call it with the finger
    names (and optionally ``radius`` in m and the default ``contact`` type, None: no contact line); shared by
    the tests that write scene files."""
    return _sphere_scene
