"""kincontact.app.cli: exit codes, one-line errors, overwrite refusal, and the plumbing of every command.

The computational modules (identify, observer, landscape, hands.models, app.demo, sim.reports) are replaced by small
fakes for the plumbing tests; the end-to-end tests with the real ``identify`` / ``observe`` are skipped
while those functions do not exist yet.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact import io
from kincontact.app.cli import main
from kincontact.hands.base import Hand
from kincontact.logs import JointLog
from kincontact.surfaces import Sphere

SRC = str(Path(__file__).resolve().parents[1] / "src")
RADIUS = 0.012


# ------------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------------
def pivot_log(m=60, dt=2e-3, seed=0, names=("thumb", "index", "middle")):
    """Fingertips (spheres of RADIUS) pivoting about fixed contact points on a static object.

    Consistent with rolling-with-twist contacts: the tip material point at the contact does not move.
    Returns the arrays of a fingertip log and the true contact chart parameters (n, 2).
    """
    rng = np.random.default_rng(seed)
    n = len(names)
    u_true = np.c_[rng.uniform(-2.5, 2.5, n), rng.uniform(0.6, 1.4, n)]
    s = np.c_[np.sin(u_true[:, 1]) * np.cos(u_true[:, 0]), np.sin(u_true[:, 1]) * np.sin(u_true[:, 0]), np.cos(u_true[:, 1])]
    R = Rotation.random(n, random_state=seed).as_matrix()
    p = rng.normal(scale=0.04, size=(n, 3))
    c = p + np.einsum("fij,fj->fi", R, RADIUS * s)  # contact points (world), fixed
    t = np.arange(m) * dt
    freqs = rng.uniform(0.5, 2.0, (n, 3))
    phases = rng.uniform(0, 2 * np.pi, (n, 3))
    out = {k: np.zeros((m, n) + sh) for k, sh in (("tip_pos", (3,)), ("tip_rot", (3, 3)), ("tip_lin_vel", (3,)), ("tip_ang_vel", (3,)))}
    for i, ti in enumerate(t):
        w = 2.0 * np.sin(2 * np.pi * freqs * ti + phases)
        out["tip_pos"][i], out["tip_rot"][i] = p, R
        out["tip_ang_vel"][i] = w
        out["tip_lin_vel"][i] = np.cross(w, p - c)
        dR = Rotation.from_rotvec(w * dt).as_matrix()
        R = dR @ R
        p = c + np.einsum("fij,fj->fi", dR, p - c)
    return {"t": t, "finger_names": np.array(names), **out}, u_true


@pytest.fixture
def files(tmp_path, sphere_scene):
    arrays, u_true = pivot_log()
    np.savez(tmp_path / "log.npz", **arrays)
    (tmp_path / "scene.toml").write_text(sphere_scene(("middle", "thumb", "index")))
    return types.SimpleNamespace(
        dir=tmp_path, log=str(tmp_path / "log.npz"), scene=str(tmp_path / "scene.toml"), u_true=u_true, arrays=arrays
    )


class Result:
    def __init__(self, names):
        self.names = tuple(names)
        self.init = {}

    def to_arrays(self):
        return {"finger_names": np.array(self.names), "u": np.zeros((len(self.names), 2))}

    def summary(self):
        return f"fake result for {', '.join(self.names)}"


def fake_module(monkeypatch, name, **funcs):
    mod = types.ModuleType(f"kincontact.{name}")
    for k, v in funcs.items():
        setattr(mod, k, v)
    monkeypatch.setitem(sys.modules, f"kincontact.{name}", mod)
    return mod


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("kincontact: error: ")
    assert "Traceback" not in err
    for s in needles:
        assert s in lines[0], (s, lines[0])


# ------------------------------------------------------------------------------------------------
# usage and errors
# ------------------------------------------------------------------------------------------------
def test_usage_errors(capsys):
    code, _, err = run(capsys)
    assert code == 2 and err.strip().splitlines()[-1].startswith("kincontact: error:")
    code, _, err = run(capsys, "identify", "x.npz")  # --scene and --out missing
    assert code == 2 and "--scene" in err.strip().splitlines()[-1]
    code, _, err = run(capsys, "observe", "x.npz", "--out", "r.npz", "--scene", "s.toml", "--hand", "h")
    assert code == 2 and "not allowed with" in err
    code, _, err = run(capsys, "landscape", "x.npz", "--scene", "s", "--out", "p.png", "--span", "wide")
    assert code == 2 and "--span" in err
    assert main(["--help"]) == 0
    assert "identify" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["identify", "landscape", "observe"])
def test_missing_log(capsys, files, command):
    out = files.dir / ("p.png" if command == "landscape" else "r.npz")
    code, _, err = run(capsys, command, files.dir / "nope.npz", "--scene", files.scene, "--out", out)
    assert_one_error(code, err, "nope.npz", "no such file")
    assert not out.exists()


def test_bad_inputs_one_line(capsys, files):
    bad = files.dir / "bad.toml"
    bad.write_text(Path(files.scene).read_text().replace("0.012 }\n[[finger]]\nname = \"thumb\"", "-1 }\n[[finger]]\nname = \"thumb\""))
    code, _, err = run(capsys, "identify", files.log, "--scene", bad, "--out", files.dir / "r.npz")
    assert_one_error(code, err, "bad.toml", "finger 'middle'", "radius")
    arrays = dict(files.arrays)
    arrays["tip_rot"] = arrays["tip_rot"] * 1.1
    np.savez(files.dir / "badrot.npz", **arrays)
    code, _, err = run(capsys, "identify", files.dir / "badrot.npz", "--scene", files.scene, "--out", files.dir / "r.npz")
    assert_one_error(code, err, "badrot.npz", "tip_rot", "not a rotation")
    (files.dir / "junk.npz").write_bytes(b"junk")
    code, _, err = run(capsys, "observe", files.dir / "junk.npz", "--scene", files.scene, "--out", files.dir / "r.npz")
    assert_one_error(code, err, "junk.npz")
    code, _, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", files.dir / "r.npz", "--u0", "0,60,180")
    assert_one_error(code, err, "--u0", "6 values")
    code, _, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", files.dir / "r.npz", "--u0", "a,b")
    assert_one_error(code, err, "--u0", "degrees")
    code, _, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", files.dir / "r.npz", "--fingers", "thumb,ring")
    assert_one_error(code, err, "--fingers", "ring")
    assert not (files.dir / "r.npz").exists()


def test_subprocess_error_is_one_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from kincontact.app.cli import main; raise SystemExit(main())",
            "identify",
            "missing.npz",
            "--scene",
            "s.toml",
            "--out",
            "r.npz",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.splitlines() == ["kincontact: error: missing.npz: no such file or directory"]


def test_help_and_input_errors_do_not_load_the_estimators(tmp_path):
    """--help and an error on a missing file come before scipy.stats, the estimators, the hand backends
    and matplotlib are imported (what makes them take seconds); checked in a fresh interpreter."""
    code = (
        "import sys, contextlib, io\n"
        "from kincontact.app.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert main(['--help']) == 0\n"
        "with contextlib.redirect_stderr(io.StringIO()):\n"
        "    assert main(['observe', 'missing.npz', '--hand', 'allegro_right', '--out', 'r.npz']) == 2\n"
        "    assert main(['identify', 'missing.npz', '--scene', 's.toml', '--out', 'r.npz']) == 2\n"
        "    assert main(['landscape', 'missing.npz', '--scene', 's.toml', '--out', 'p.png']) == 2\n"
        "heavy = [m for m in ('scipy.stats', 'scipy.optimize', 'matplotlib', 'pinocchio', 'mujoco', 'kincontact.observer', "
        "'kincontact.window', 'kincontact.identify', 'kincontact.hands.models') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_library_errors_from_commands_are_one_line(capsys, files, monkeypatch):
    from kincontact.errors import IdentificationError

    def identify(log, scene, u0=None):
        raise IdentificationError("the fingers did not move\n(all twists are zero)")

    fake_module(monkeypatch, "identify", identify=identify)
    code, _, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", files.dir / "r.npz")
    assert_one_error(code, err, "did not move (all twists are zero)")


# ------------------------------------------------------------------------------------------------
# overwrite
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["identify", "landscape", "observe"])
def test_refuses_to_overwrite_file(capsys, files, command):
    out = files.dir / ("p.png" if command == "landscape" else "r.npz")
    out.write_bytes(b"precious")
    code, _, err = run(capsys, command, files.log, "--scene", files.scene, "--out", out)
    assert_one_error(code, err, str(out), "exists", "--overwrite")
    assert out.read_bytes() == b"precious"


@pytest.mark.parametrize("command, module, func", [("demo", "app.demo", "run_demo"), ("validate", "sim.reports", "run_validation")])
def test_dir_commands(capsys, tmp_path, monkeypatch, command, module, func):
    calls = []

    def fn(out_dir, **kw):
        calls.append((Path(out_dir), kw))
        return f"{command} done"

    fake_module(monkeypatch, module, **{func: fn})
    out = tmp_path / "out"
    code, stdout, _ = run(capsys, command, "--out", out, "--quick", "--noise", "1e-3")
    assert code == 0 and stdout.strip() == f"{command} done"
    assert calls[-1] == (out, {"overwrite": False, "quick": True, "noise": 1e-3})
    out.mkdir()
    (out / "old.png").write_bytes(b"x")
    code, _, err = run(capsys, command, "--out", out)
    assert_one_error(code, err, "not empty", "--overwrite")
    code, _, _ = run(capsys, command, "--out", out, "--overwrite")
    assert code == 0 and calls[-1] == (out, {"overwrite": True, "quick": False})
    code, _, err = run(capsys, command, "--out", out, "--overwrite", "--noise", "-1")
    assert_one_error(code, err, "--noise")


# ------------------------------------------------------------------------------------------------
# plumbing with fakes
# ------------------------------------------------------------------------------------------------
def test_identify_plumbing(capsys, files, monkeypatch):
    seen = {}

    def identify(log, scene, u0=None):
        seen.update(log=log, scene=scene, u0=u0)
        return Result(scene.finger_names)

    fake_module(monkeypatch, "identify", identify=identify)
    out = files.dir / "sub" / "r.npz"
    code, stdout, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", out, "--u0", "10,20, 30,40, -50,60")
    assert code == 0, err
    assert stdout.strip() == "fake result for middle, thumb, index"
    assert seen["log"].finger_names == ("middle", "thumb", "index")  # matched to the scene's order
    np.testing.assert_allclose(seen["log"].tip_pos[:, 0], files.arrays["tip_pos"][:, 2])
    np.testing.assert_allclose(seen["u0"], np.radians([[10, 20], [30, 40], [-50, 60]]))
    with np.load(out) as z:
        assert list(z["finger_names"]) == ["middle", "thumb", "index"]
    code, _, err = run(capsys, "identify", files.log, "--scene", files.scene, "--out", out)
    assert_one_error(code, err, "exists")
    code, _, _ = run(capsys, "identify", files.log, "--scene", files.scene, "--out", out, "--overwrite", "--fingers", "thumb,index")
    assert code == 0 and seen["scene"].finger_names == ("thumb", "index") and seen["u0"] is None


def test_landscape_plumbing(capsys, files, monkeypatch):
    seen = {}

    def run_landscape(log, scene, out_png, **kw):
        seen.update(kw, out=Path(out_png), n=log.n)
        Path(out_png).write_bytes(b"png")
        return "landscape written"

    from kincontact.app import plots

    monkeypatch.setattr(plots, "run_landscape", run_landscape)
    out = files.dir / "p.png"
    code, stdout, _ = run(
        capsys,
        "landscape",
        files.log,
        "--scene",
        files.scene,
        "--out",
        out,
        "--span",
        "30",
        "--resolution",
        "21",
        "--center",
        "0,90,0,90,0,90",
    )
    assert code == 0 and stdout.strip() == "landscape written"
    assert seen["out"] == out and seen["resolution"] == 21 and seen["overwrite"] is False
    assert seen["span"] == pytest.approx(np.radians(30))
    np.testing.assert_allclose(seen["center"], np.full((3, 2), [0, np.pi / 2]))
    seen.clear()
    code, _, _ = run(capsys, "landscape", files.log, "--scene", files.scene, "--out", out, "--overwrite")
    assert code == 0 and "span" not in seen and "resolution" not in seen and seen["center"] is None
    assert seen["overwrite"] is True


class PlanarHand(Hand):
    """Two one-joint fingers turning about world z (fake backend for the CLI plumbing)."""

    def __init__(self):
        self.joint_names = ("j_thumb", "j_index")
        self.finger_names = ("thumb", "index")
        self.surfaces = (Sphere(0.01), Sphere(0.012))
        self.bases = np.array([[0.0, 0.0, 0.0], [0.0, 0.05, 0.0]])
        self.length = 0.04

    def tip_poses(self, q):
        q = np.asarray(q, dtype=float)
        c, s = np.cos(q), np.sin(q)
        z, o = np.zeros_like(q), np.ones_like(q)
        R = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)
        p = self.bases + self.length * np.stack([c, s, z], -1)
        return R, p

    def tip_jacobians(self, q):
        q = np.asarray(q, dtype=float)
        _, p = self.tip_poses(q)
        J = np.zeros(q.shape[:-1] + (2, 6, 2))
        for f in range(2):
            J[..., f, :3, f] = np.cross([0.0, 0.0, 1.0], p[..., f, :] - self.bases[f])
            J[..., f, 5, f] = 1.0
        return J


@pytest.fixture
def fake_hand_observer(monkeypatch):
    seen = {}

    def load_hand(name=None, model=None, tips=None):
        seen["hand_args"] = (name, model, tips)
        return PlanarHand()

    def observe(log, scene, u0=None, progress=False, method="observer"):
        if isinstance(log, tuple):  # the cross-check's run on the reversed log (below)
            seen["backward_runs"] = seen.get("backward_runs", 0) + 1
        else:
            seen.update(log=log, scene=scene, u0=u0, method=method)
        return Result(scene.finger_names)

    def estimate_window(log, scene, u0=None, progress=False):
        return observe(log, scene, u0, progress, method="window")

    def cross_check(fwd, bwd, scene):
        seen["cross_checked"] = True
        return fwd

    fake_module(monkeypatch, "hands.models", load_hand=load_hand)
    fake_module(monkeypatch, "observer", observe=observe)
    fake_module(monkeypatch, "window", estimate_window=estimate_window)
    fake_module(monkeypatch, "crosscheck", cross_check=cross_check, reversed_log=lambda log, rng=None: ("reversed", log),
                reversed_result=lambda res, t: res)
    # the backward run in this process, where the fakes can count it (a forked one would count in its own copy)
    import kincontact.pipeline as pipeline

    monkeypatch.setattr(pipeline, "_second_process", lambda: None)
    return seen


def _planar_joint_log(m=400, seed=2):
    rng = np.random.default_rng(seed)
    t = np.arange(m) * 1e-3 + rng.uniform(-3e-4, 3e-4, m)
    t = np.round(t * 1e9) / 1e9
    q = np.c_[0.3 * np.sin(2 * np.pi * t), 0.2 * np.cos(3 * t)]
    qd = np.c_[0.6 * np.pi * np.cos(2 * np.pi * t), -0.6 * np.sin(3 * t)]
    return JointLog(t, ("j_index", "j_thumb"), q[:, ::-1], qd[:, ::-1])  # stored in another order


@pytest.mark.parametrize("fmt", ["csv", "npz", "bag", "mcap"])
def test_observe_joint_log_with_hand(capsys, tmp_path, fake_hand_observer, fmt):
    if fmt in ("bag", "mcap") and importlib.util.find_spec("rosbags") is None:
        pytest.skip("rosbags not installed")
    seen = fake_hand_observer
    full = _planar_joint_log()
    nov = JointLog(full.t, full.joint_names, full.q)  # no velocities: the CLI derives them
    path = tmp_path / {"csv": "j.csv", "npz": "j.npz", "bag": "bag", "mcap": "j.mcap"}[fmt]
    if fmt in ("bag", "mcap"):
        io.write_joint_state_bag(path, nov)
    else:
        io.save_joint_log(path, nov)
    out = tmp_path / "r.npz"
    code, stdout, err = run(capsys, "observe", path, "--hand", "planar", "--out", out, "--joint-noise", "1e-4", "--u0", "0,90,180,90")
    assert code == 0, err
    assert seen["hand_args"] == ("planar", None, None)
    flog, scene = seen["log"], seen["scene"]
    assert scene.finger_names == flog.finger_names == ("thumb", "index")
    assert [s.radius for s in scene.surfaces] == [0.01, 0.012]
    assert all(c.value == "rolling_twist" for c in scene.contact_types)
    # fingertip twists from the derived joint velocities match the analytic ones
    hand = PlanarHand()
    V = hand.tip_twists(full.q[:, ::-1], full.qd[:, ::-1])
    np.testing.assert_allclose(flog.twists, V, atol=1e-4)
    assert flog.twist_cov is not None and np.all(flog.twist_cov[:, :, 5, 5] > 0)
    np.testing.assert_allclose(seen["u0"], np.radians([[0, 90], [180, 90]]))
    assert seen.pop("cross_checked") and seen.pop("backward_runs") == 1  # by default a second run on the reversed log
    with np.load(out) as z:
        assert list(z["finger_names"]) == ["thumb", "index"]
    # --fingers restricts; velocities measured in the log are used as they are; --no-cross-check: one run
    io.save_joint_log(tmp_path / "withqd.npz", full)
    code, _, err = run(
        capsys,
        "observe",
        tmp_path / "withqd.npz",
        "--model",
        "hand.urdf",
        "--tips",
        "tips.toml",
        "--out",
        out,
        "--overwrite",
        "--fingers",
        "index,thumb",
        "--velocity-noise",
        "0.01",
        "--no-cross-check",
    )
    assert code == 0, err
    assert "cross_checked" not in seen and "backward_runs" not in seen
    assert seen["hand_args"] == (None, "hand.urdf", "tips.toml")
    assert seen["log"].finger_names == ("index", "thumb")
    np.testing.assert_allclose(seen["log"].twists, V[:, ::-1], atol=1e-12)
    np.testing.assert_allclose(seen["log"].twist_cov[:, 0, 5, 5], 1e-4, rtol=1e-12)


def test_observe_option_errors(capsys, tmp_path, files, fake_hand_observer):
    jl = tmp_path / "j.npz"
    io.save_joint_log(jl, _planar_joint_log())
    out = tmp_path / "r.npz"
    code, _, err = run(capsys, "observe", jl, "--scene", files.scene, "--out", out)
    assert_one_error(code, err, "fingertip-level")
    code, _, err = run(capsys, "observe", jl, "--hand", "h", "--out", out, "--cutoff", "5")
    assert_one_error(code, err, "measured velocities", "--cutoff")
    code, _, err = run(capsys, "observe", jl, "--hand", "h", "--tips", "t.toml", "--out", out)
    assert_one_error(code, err, "--tips", "--model")
    code, _, err = run(capsys, "observe", jl, "--hand", "h", "--out", out, "--topic", "/js")
    assert_one_error(code, err, "topic")
    code, _, err = run(capsys, "observe", jl, "--hand", "h", "--out", out, "--fingers", "pinky")
    assert_one_error(code, err, "pinky")
    assert not out.exists()


def test_observe_fingertip_log_with_scene(capsys, files, fake_hand_observer):
    code, stdout, err = run(capsys, "observe", files.log, "--scene", files.scene, "--out", files.dir / "r.npz")
    assert code == 0, err
    assert fake_hand_observer["log"].finger_names == ("middle", "thumb", "index")
    assert "fake result" in stdout


# ------------------------------------------------------------------------------------------------
# end to end with the real modules (skipped until they exist)
# ------------------------------------------------------------------------------------------------
def _real(module, name):
    try:
        mod = importlib.import_module(f"kincontact.{module}")
    except ImportError:
        pytest.skip(f"kincontact.{module} not available yet")
    if not hasattr(mod, name):
        pytest.skip(f"kincontact.{module}.{name} not available yet")


@pytest.mark.parametrize("command, module, name", [("identify", "identify", "identify"), ("observe", "observer", "observe")])
def test_real_command(capsys, files, command, module, name):
    _real(module, name)
    out = files.dir / "r.npz"
    code, stdout, err = run(capsys, command, files.log, "--scene", files.scene, "--out", out)
    assert code == 0, err
    assert stdout.strip()
    with np.load(out, allow_pickle=False) as z:
        assert list(z["finger_names"]) == ["middle", "thumb", "index"]
        if command == "identify":  # noise-free, consistent data: the true contacts
            np.testing.assert_allclose(z["u"], files.u_true[[2, 0, 1]], atol=1e-6)
