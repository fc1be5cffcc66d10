"""Bootstrap and run the project's two main jobs with nothing but Python 3.11 and pip.

    python3 tasks.py demo     # the paper's experiment on the built-in hand -> out/demo (figures, summary)
    python3 tasks.py lint     # ruff (style, imports) on src, tests, bench; basedpyright (basic) on src
    python3 tasks.py test     # the test suite
    python3 tasks.py bench    # the benchmarks

Each creates .venv/ on first use and installs the package with all extras (again when pyproject.toml
changes). Standard library only.
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".installed"


def ensure_env() -> None:
    spec = ROOT / "pyproject.toml"
    if STAMP.exists() and STAMP.stat().st_mtime >= spec.stat().st_mtime:
        return
    if not PY.exists():
        print("creating .venv", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    print("installing kincontact with its extras into .venv", flush=True)
    subprocess.run([str(PY), "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
    subprocess.run([str(PY), "-m", "pip", "install", "-q", "-e", f"{ROOT}[all,test,dev]"], check=True)
    STAMP.touch()


def main(argv: list[str]) -> int:
    job = argv[0] if argv else ""
    commands = {
        "demo": [[str(BIN / "kincontact"), "demo", "--out", "out/demo", "--overwrite"]],
        "lint": [[str(BIN / "ruff"), "check", "src", "tests", "bench", "tasks.py"], [str(BIN / "basedpyright"), "--pythonpath", str(PY)]],
        "test": [[str(PY), "-m", "pytest", "-n", "2"]],
        "bench": [[str(PY), "bench/bench_identify.py"], [str(PY), "bench/bench_observer.py"], [str(PY), "bench/bench_window.py"]],
    }
    if job not in commands:
        print(f"usage: python3 tasks.py {{{'|'.join(commands)}}}", file=sys.stderr)
        return 2
    ensure_env()
    env = dict(os.environ, MPLBACKEND="Agg")
    for cmd in commands[job]:
        rc = subprocess.run(cmd + argv[1:], cwd=ROOT, env=env).returncode
        if rc != 0:
            return rc
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
