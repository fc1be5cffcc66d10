"""Bad input never gives a traceback, a hang or an overwritten file: regression tests for every crash and
hang of the fuzz run in issue 9, input plausibility (units slips), bad arguments to the library, and a
small in-process fuzz loop over the command line (``bench/fuzz_cli.py`` is the large one).

Every command-line case must exit with status 2 and exactly one line ``kincontact: error: ...``.
"""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kincontact as kc
from kincontact import io, signals
from kincontact.app import cli
from kincontact.app.cli import main
from kincontact.errors import InputError, KinContactError

SRC = str(Path(__file__).resolve().parents[1] / "src")
NAMES = ("thumb", "index", "middle")


@pytest.fixture(scope="module")
def base():
    log, truth = kc.synthetic_log(kc.Scene.uniform([kc.Sphere(0.012)] * 3, names=NAMES), m=20)
    arrays = {
        "t": log.t,
        "tip_pos": log.tip_pos,
        "tip_rot": log.tip_rot,
        "tip_lin_vel": log.tip_lin_vel,
        "tip_ang_vel": log.tip_ang_vel,
        "finger_names": np.array(NAMES),
    }
    return arrays, truth


@pytest.fixture
def files(tmp_path, base, sphere_scene):
    arrays, _ = base
    np.savez(tmp_path / "log.npz", **arrays)
    (tmp_path / "scene.toml").write_text(sphere_scene(NAMES, contact=None))
    return tmp_path


def error_line(capsys, *argv) -> str:
    """Run the CLI in-process; assert exit 2 with one 'kincontact: error:' line; return the message."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("kincontact:")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("kincontact: error: "), err
    assert "Traceback" not in err
    return lines[0][len("kincontact: error: "):]


def save(path, arrays, **changes):
    a = {**arrays, **changes}
    np.savez(path, **{k: v for k, v in a.items() if v is not None})
    return path


def identify_args(d, log="log.npz", scene="scene.toml"):
    return ["identify", d / log, "--scene", d / scene, "--out", d / "r.npz"]


# ------------------------------------------------------------------------------------------------
# the crashes of the fuzz run
# ------------------------------------------------------------------------------------------------
def test_capsule_tips_on_a_flat_object_do_not_crash_the_window_estimator():
    """Capsule fingertips (Menagerie Allegro): the cylindrical side has no curvature along its axis, so
    S_f + S_o is singular on a flat object; the rolling rates take the least-norm solution instead."""
    sc = kc.Scene.uniform([kc.Capsule(0.012, 0.01)] * 3, "rolling_twist")
    log, truth = kc.synthetic_log(sc, m=50)
    res = kc.estimate_window(log, sc)
    assert res.contact_point_tip.shape == (50, 3, 3) and np.all(np.isfinite(res.contact_point_tip))
    # started near the truth (cold start on this noise-free log); accuracy is test_window's job
    assert np.linalg.norm(res.contact_point_tip[0] - truth["contact_point_tip"], axis=-1).max() < 1e-3


def test_capsule_tips_on_a_flat_object_do_not_crash_the_observer():
    sc = kc.Scene.uniform([kc.Capsule(0.012, 0.01)] * 3, "rolling_twist")
    log, _ = kc.synthetic_log(sc, m=50)
    assert np.all(np.isfinite(kc.observe(log, sc).contact_point_tip))


def test_finger_names_with_invalid_utf8(capsys, files, base):
    save(files / "log.npz", base[0], finger_names=np.array([b"thumb", b"ind\xffex", b"middle"]))
    assert "not valid UTF-8" in error_line(capsys, *identify_args(files))
    save(files / "log.npz", base[0])
    # and on the command line: undecodable bytes arrive as surrogates (os.fsdecode)
    msg = error_line(capsys, *identify_args(files), "--fingers", "thumb," + os.fsdecode(b"\xff"))
    assert "--fingers" in msg


def test_deeply_nested_toml(capsys, files):
    (files / "scene.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nested too deeply" in error_line(capsys, *identify_args(files))


@pytest.mark.parametrize("name", ["L", "L.npz", "L.txt"])
def test_landscape_out_needs_an_image_suffix_and_never_writes_another_file(capsys, files, name):
    """--out L used to write L.png (over an existing one); --out L.npz crashed in matplotlib."""
    (files / "L.png").write_bytes(b"sentinel")
    msg = error_line(capsys, "landscape", files / "log.npz", "--scene", files / "scene.toml", "--out", files / name, "--resolution", "3")
    assert "--out" in msg and ".png" in msg
    assert (files / "L.png").read_bytes() == b"sentinel"
    assert not (files / name).exists()


def test_landscape_writes_the_named_image_format(capsys, files):
    out = files / "p.svg"
    assert (
        main(
            [
                "landscape",
                str(files / "log.npz"),
                "--scene",
                str(files / "scene.toml"),
                "--out",
                str(out),
                "--resolution",
                "3",
                "--center",
                "0,60,90,60,180,60",
            ]
        )
        == 0
    )
    assert out.read_bytes().lstrip().startswith(b"<?xml") and not (files / "p.svg.png").exists()


@pytest.mark.parametrize("value", ["1e300", "2", "inf"])
def test_joint_noise_out_of_range(capsys, files, value):
    msg = error_line(capsys, "observe", files / "log.npz", "--hand", "dlr_hand_ii", "--out", files / "r.npz", "--joint-noise", value)
    assert "--joint-noise" in msg


def test_cutoff_too_low_for_the_log(capsys, tmp_path):
    t = np.arange(50) * 0.01
    np.savez(tmp_path / "q.npz", t=t, joint_names=np.array(["a"]), q=np.sin(t)[:, None])
    with pytest.raises(InputError, match="duration"):
        signals.joint_velocities(t, np.sin(t), cutoff_hz=1e-320)


def test_time_stamps_1e300_times_too_close(capsys, files, base):
    save(files / "log.npz", base[0], t=np.arange(20) * 1e-300)
    assert "sample interval" in error_line(capsys, *identify_args(files))


@pytest.mark.parametrize("key", ["tip_pos", "tip_lin_vel", "tip_ang_vel"])
def test_values_times_1e200(capsys, files, base, key):
    save(files / "log.npz", base[0], **{key: base[0][key] * 1e200})
    with io.plausibility_checks(False):  # refused even without the plausibility checks: they overflow
        assert "overflow" in error_line(capsys, *identify_args(files), "--no-plausibility-check")


@pytest.mark.parametrize("scale", [1e300, 1e-300])
def test_covariances_times_1e300_either_way(capsys, files, base, scale):
    cov = np.broadcast_to(np.diag([1e-6] * 3 + [1e-4] * 3), (20, 3, 6, 6)) * scale
    save(files / "log.npz", base[0], twist_cov=cov)
    assert "twist_cov" in error_line(capsys, *identify_args(files))


def test_library_covariances_too_small_to_invert(base):
    a = base[0]
    with pytest.raises(InputError, match="twist_cov"):
        kc.FingertipLog(a["t"], a["tip_pos"], a["tip_rot"], a["tip_lin_vel"], a["tip_ang_vel"], NAMES, np.eye(6) * 1e-300)


# ------------------------------------------------------------------------------------------------
# the hangs: files that are not regular, or too large; unbounded work
# ------------------------------------------------------------------------------------------------
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
@pytest.mark.parametrize("which", ["log.npz", "scene.toml"])
def test_fifo_as_log_or_scene_is_refused_up_front(capsys, files, which):
    (files / which).unlink()
    os.mkfifo(files / which)  # reading it would block forever
    assert "FIFO" in error_line(capsys, *identify_args(files))


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_log_symlinked_to_dev_zero_is_refused(capsys, files):
    (files / "log.npz").unlink()
    (files / "log.npz").symlink_to("/dev/zero")
    assert "device" in error_line(capsys, *identify_args(files))
    (files / "q.csv").symlink_to("/dev/zero")
    assert "device" in error_line(capsys, "observe", files / "q.csv", "--hand", "dlr_hand_ii", "--out", files / "r.npz")


def test_oversized_files_are_refused(capsys, files, base, monkeypatch):
    with open(files / "big.npz", "wb") as f:  # sparse: costs no disk
        f.truncate(io.MAX_LOG_BYTES + 1)
    assert "exceeds the limit" in error_line(capsys, *identify_args(files, log="big.npz"))
    monkeypatch.setattr(io.npz, "MAX_LOG_BYTES", 30_000)  # an .npz that is small on disk but large unpacked (the limit read_npz uses)
    np.savez_compressed(files / "log.npz", **base[0], true_pad=np.zeros(100_000))
    assert (files / "log.npz").stat().st_size < io.npz.MAX_LOG_BYTES
    assert "uncompressed" in error_line(capsys, *identify_args(files))
    scene = (files / "scene.toml").read_text()
    (files / "scene.toml").write_text("# " + "x" * io.MAX_TOML_BYTES + "\n" + scene)
    np.savez(files / "log.npz", **base[0])
    assert "exceeds the limit" in error_line(capsys, *identify_args(files))


def test_landscape_resolution_is_bounded(capsys, files):
    msg = error_line(
        capsys, "landscape", files / "log.npz", "--scene", files / "scene.toml", "--out", files / "p.png", "--resolution", "5000"
    )
    assert f"2 to {cli.MAX_RESOLUTION}" in msg
    with pytest.raises(InputError, match="resolution"):
        kc.landscape(
            *kc.synthetic_log(kc.Scene.uniform([kc.Sphere(0.01)] * 2), m=3)[:1],
            kc.Scene.uniform([kc.Sphere(0.01)] * 2),
            np.zeros((2, 2)),
            resolution=5000,
        )


def test_identify_sample_count_is_bounded(capsys, files, monkeypatch):
    monkeypatch.setattr(cli, "MAX_BATCH_SAMPLES", 10)  # the log has 20 samples
    assert "at most 10 samples" in error_line(capsys, *identify_args(files))


# ------------------------------------------------------------------------------------------------
# plausibility: one error line naming the likely slip, one switch to go on
# ------------------------------------------------------------------------------------------------
def test_time_in_milliseconds(capsys, files, base):
    save(files / "log.npz", base[0], t=base[0]["t"] * 1e3)
    assert "looks like milliseconds" in error_line(capsys, *identify_args(files))
    save(files / "log.npz", base[0], t=base[0]["t"] * 1e6)
    assert "looks like microseconds" in error_line(capsys, *identify_args(files))


def test_tip_radius_in_millimetres(capsys, files):
    scene = files / "scene.toml"
    scene.write_text(scene.read_text().replace("0.012", "12", 1))
    assert "looks like millimetres" in error_line(capsys, *identify_args(files))


def test_fingertip_positions_in_millimetres(capsys, files, base):
    save(files / "log.npz", base[0], tip_pos=base[0]["tip_pos"] * 1e3)
    assert "looks like millimetres" in error_line(capsys, *identify_args(files))


def joint_log_file(tmp_path, degrees: bool):
    hand = kc.load_hand("dlr_hand_ii")
    t = np.arange(30) * 0.01
    q = 0.5 * (hand.lower + hand.upper) + 0.1 * np.sin(2 * np.pi * t[:, None] + np.arange(hand.nq))
    q = np.degrees(q) if degrees else q
    path = tmp_path / "q.npz"
    np.savez(path, t=t, joint_names=np.array(hand.joint_names), q=q)
    return path


def test_joint_angles_in_degrees(capsys, tmp_path):
    path = joint_log_file(tmp_path, degrees=True)
    msg = error_line(capsys, "observe", path, "--hand", "dlr_hand_ii", "--out", tmp_path / "r.npz")
    assert "looks like degrees" in msg and "--no-plausibility-check" in msg


def test_joint_angles_outside_the_model_limits_in_degrees(tmp_path):
    """Small angles in degrees pass the 2π bound but not the model's limits."""
    hand = kc.load_hand("dlr_hand_ii")
    t = np.arange(30) * 0.01
    q = np.tile(0.5 * (hand.lower + hand.upper), (30, 1))
    q[:, 1] = 4.0  # 4 "rad" for a joint whose range is [-0.3, 2.0]: 4 degrees
    log = kc.JointLog(t, hand.joint_names, q, np.zeros_like(q))
    with pytest.raises(InputError, match="outside the model's limits.*looks like degrees"):
        hand.fingertip_log(log)
    with io.plausibility_checks(False):
        assert hand.fingertip_log(log).m == 30


def test_no_plausibility_check_goes_on(capsys, tmp_path, monkeypatch):
    """The one switch: the same log in degrees runs (to whatever it gives) with the flag."""
    path = joint_log_file(tmp_path, degrees=True)
    seen = {}

    def fake_estimate(flog, scene, method, **kw):
        seen["m"] = flog.m
        raise KinContactError("stop here")

    import kincontact.pipeline as pipeline

    monkeypatch.setattr(pipeline, "estimate_fingertip_log", fake_estimate)
    msg = error_line(
        capsys, "observe", path, "--hand", "dlr_hand_ii", "--out", tmp_path / "r.npz", "--no-plausibility-check", "--joint-noise", "0.001"
    )
    assert msg == "stop here" and seen["m"] == 30


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("t", lambda a: (a * 1e3).astype("datetime64[ms]"), "datetime"),
        ("tip_pos", lambda a: a + 0j, "complex"),
        ("tip_lin_vel", lambda a: a.astype(str), "string"),
        ("t", lambda a: a.astype("timedelta64[ms]"), "timedelta"),
    ],
)
def test_non_numeric_arrays(capsys, files, base, key, value, needle):
    save(files / "log.npz", base[0], **{key: value(base[0][key])})
    assert needle in error_line(capsys, *identify_args(files))


# ------------------------------------------------------------------------------------------------
# the library raises the package's error class for bad arguments
# ------------------------------------------------------------------------------------------------
def _api_calls(log, sc):
    """name -> bad calls of every public callable of kincontact (kc.__all__)."""
    return {
        "ContactType": [lambda: kc.ContactType.parse(5), lambda: kc.ContactType.parse("welded")],
        "adjoint": [lambda: kc.adjoint("a", 1), lambda: kc.adjoint(np.eye(3), np.zeros(2))],
        "contact_jacobian": [lambda: kc.contact_jacobian(1, 2)],
        "free_basis": [lambda: kc.free_basis("x", np.zeros(3), np.zeros(3)), lambda: kc.free_basis("rolling", 1, 2)],
        "rolling_rates": [
            lambda: kc.rolling_rates(1, 2, 3, 4, 5),
            lambda: kc.rolling_rates(np.eye(3), "a", np.ones(3), np.ones(3), np.ones(3)),
        ],
        "Hand": [lambda: kc.load_hand("dlr_hand_ii").tip_poses(np.zeros(2))],
        "identify": [lambda: kc.identify(log, None), lambda: kc.identify(None, sc), lambda: kc.identify(log, sc, u0="x")],
        "LMOptions": [lambda: kc.LMOptions(max_iter=0), lambda: kc.LMOptions(step_tol="a")],
        "minimize": [
            lambda: kc.minimize(None, [0.0]),
            lambda: kc.minimize(lambda x: (x, np.eye(1)), "a"),
            lambda: kc.minimize(lambda x: (x, np.eye(1)), [0.0], form="x"),  # pyright: ignore[reportArgumentType]
        ],
        "IdentifyOptions": [
            lambda: kc.IdentifyOptions(max_iter=0),
            lambda: kc.IdentifyOptions(step_tol="a"),
            lambda: kc.IdentifyOptions(seed=1.5),
        ],
        "landscape": [
            lambda: kc.landscape(log, sc, None),
            lambda: kc.landscape(log, sc, np.zeros((3, 2)), resolution=1.5),
            lambda: kc.landscape(log, sc, np.zeros((3, 2)), x_params=5),
        ],
        "FingertipLog": [
            lambda: kc.FingertipLog(1, 2, 3, 4, 5),
            lambda: log.select(["nope"]),
            lambda: log.select([None]),
            lambda: log.select(5),
            lambda: log.slice(5),
        ],
        "JointLog": [lambda: kc.JointLog(1, 2, 3), lambda: kc.JointLog(np.arange(3.0), ["a"], np.zeros((3, 1)), "x")],
        "Observer": [lambda: kc.Observer(None), lambda: kc.Observer(sc, options=3)],
        "ObserverOptions": [
            lambda: kc.ObserverOptions(prior_std=0),
            lambda: kc.ObserverOptions(false_alarm=2.0),
            lambda: kc.ObserverOptions(estimate_curvature="yes"),
        ],
        "observe": [lambda: kc.observe(log, None), lambda: kc.observe(None, sc)],
        "Tracker": [lambda: kc.Tracker(None), lambda: kc.Tracker(kc.load_hand("dlr_hand_ii"), options=3)],
        "TrackerOptions": [lambda: kc.TrackerOptions(warmup=0), lambda: kc.TrackerOptions(noise_every="a")],
        "InitInfo": [lambda: kc.InitInfo(how=5), lambda: kc.InitInfo(window="a")],
        "estimate_joint_log": [lambda: kc.estimate_joint_log(None, None), lambda: kc.estimate_joint_log(kc.load_hand("dlr_hand_ii"), log)],
        "PipelineOptions": [lambda: kc.PipelineOptions(joint_noise=-1.0), lambda: kc.PipelineOptions(cutoff="a")],
        "cross_check": [lambda: kc.cross_check(None, None, sc), lambda: kc.cross_check(log, log, sc), lambda: kc.cross_check(1, 2, None)],
        "CrossCheckOptions": [lambda: kc.CrossCheckOptions(level=2.0), lambda: kc.CrossCheckOptions(calibration_span="a")],
        "reversed_log": [lambda: kc.reversed_log(None), lambda: kc.reversed_log(log, rng="a")],
        "estimate_joint_noise": [lambda: kc.estimate_joint_noise(1, 2, 3, derived=False)],
        "estimate_window": [lambda: kc.estimate_window(log, None), lambda: kc.estimate_window(log, sc, options="a")],
        "WindowOptions": [
            lambda: kc.WindowOptions(window="abc"),
            lambda: kc.WindowOptions(stride=0),
            lambda: kc.WindowOptions(robust_scale=-1.0),
        ],
        "Scene": [
            lambda: kc.Scene.uniform(5),
            lambda: kc.Scene(1, 2, 3),
            lambda: kc.Scene.uniform([kc.Sphere(0.01)] * 2, "x"),
            lambda: sc.scaled("a"),
            lambda: sc.select([9]),
        ],
        "solvability": [lambda: kc.solvability(None, sc)],
        "Sphere": [lambda: kc.Sphere("a"), lambda: kc.Sphere(None), lambda: kc.Sphere(-1)],
        "Ellipsoid": [lambda: kc.Ellipsoid(1), lambda: kc.Ellipsoid([1, 2, "x"])],
        "Capsule": [lambda: kc.Capsule(0.01, "x"), lambda: kc.Capsule("x", 0.01), lambda: kc.Capsule(0.01, -1)],
        "ImplicitSurface": [lambda: kc.ImplicitSurface(lambda p: np.ones(p.shape[:-1]), None, None, 0.01)],
        "synthetic_log": [lambda: kc.synthetic_log(None), lambda: kc.synthetic_log(sc, m=-1), lambda: kc.synthetic_log(sc, m="a")],
        "load_hand": [lambda: kc.load_hand("nope"), lambda: kc.load_hand(5)],
    }


#: bad calls that still raise another error class, in code other engineers own (issue 9, item 6)
KNOWN_ELSEWHERE = {
    ("identify", 0), ("identify", 2), ("solvability", 0), ("synthetic_log", 0), ("synthetic_log", 1), ("synthetic_log", 2),
}  # fmt: skip


def test_public_api_raises_the_package_error_class_for_bad_arguments(base):
    sc = kc.Scene.uniform([kc.Sphere(0.012)] * 3, names=NAMES)
    log = kc.FingertipLog(*(base[0][k] for k in ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel")), NAMES)
    calls = _api_calls(log, sc)
    public = {
        n
        for n in kc.__all__
        if callable(getattr(kc, n)) and not (inspect.isclass(getattr(kc, n)) and issubclass(getattr(kc, n), Exception))
    }
    assert (
        public
        - set(calls)
        - {"Estimate", "ObserverResult", "IdentificationResult", "Status", "Outcome", "LMResult", "Landscape", "Surface", "JointNoise"}
        == set()
    )
    wrong = []
    for name, fns in calls.items():
        for k, fn in enumerate(fns):
            try:
                fn()
                wrong.append(f"{name}[{k}]: no error")
            except KinContactError:
                if (name, k) in KNOWN_ELSEWHERE:
                    wrong.append(f"{name}[{k}]: fixed, remove it from KNOWN_ELSEWHERE")
            except Exception as exc:  # that is what is tested
                if (name, k) not in KNOWN_ELSEWHERE:
                    wrong.append(f"{name}[{k}]: {type(exc).__name__}: {exc}")
    assert not wrong, "\n".join(wrong)


# ------------------------------------------------------------------------------------------------
# a small fuzz loop over the command line
# ------------------------------------------------------------------------------------------------
def _mutations(a: np.ndarray):
    yield "nan", np.where(np.arange(a.size).reshape(a.shape) == a.size // 2, np.nan, a)
    yield "x1e200", a * 1e200
    yield "complex", a + 1j
    yield "strings", a.astype(str)
    yield "transposed", np.swapaxes(a, 0, 1) if a.ndim > 1 else a[:, None]
    yield "short", a[:-1]
    yield "scalar", np.array(1.0)
    yield "missing", None


@pytest.mark.parametrize("key", ["t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel"])
def test_fuzz_fingertip_arrays(capsys, files, base, key):
    (files / "r.npz").write_bytes(b"sentinel")  # an existing output must survive every case
    for label, value in _mutations(base[0][key]):
        save(files / "log.npz", base[0], **{key: value})
        msg = error_line(capsys, *identify_args(files)[:-1], files / "r2.npz")
        assert msg, (key, label)
        assert not (files / "r2.npz").exists(), (key, label)
    assert (files / "r.npz").read_bytes() == b"sentinel"


@pytest.mark.parametrize(
    "edit",
    [
        lambda s: "",
        lambda s: "[[[[ = =",
        lambda s: s.replace("sphere", "cube", 1),
        lambda s: s.replace("0.012", '"a"', 1),
        lambda s: s.replace("0.012", "-1", 1),
        lambda s: s.replace("0.012", "nan", 1),
        lambda s: s.replace("0.012", "1e308", 1),
        lambda s: s.replace('"index"', '"thumb"'),
        lambda s: s + "colour = 1\n",
        lambda s: "finger = 5\n",
        lambda s: "length_scale = true\n" + s,
    ],
)
def test_fuzz_scene_files(capsys, files, edit):
    """Each edit of a valid scene file (the files fixture's) is refused with one error line."""
    scene = files / "scene.toml"
    scene.write_text(edit(scene.read_text()))
    assert error_line(capsys, *identify_args(files))


@pytest.mark.parametrize(
    "args",
    [
        ["--u0", "abc"],
        ["--u0", "1e400,60,0,60,0,60"],
        ["--fingers", ","],
        ["--fingers", "thumb,thumb"],
        ["--fingers", "pinky,index"],
        ["--fingers", "a\x00b"],
        ["--frobnicate"],
    ],
)
def test_fuzz_arguments(capsys, files, args):
    assert error_line(capsys, *identify_args(files), *args)


def test_fuzz_subprocess_one_line_and_no_traceback(tmp_path, base):
    """Two runs through the installed entry point's code path in a fresh interpreter."""
    np.savez(tmp_path / "log.npz", **{**base[0], "t": base[0]["t"] * 1e3})
    (tmp_path / "scene.toml").write_text("a = " + "[" * 3000 + "]" * 3000)
    env = {**os.environ, "PYTHONPATH": SRC}
    for argv in (
        ["identify", "log.npz", "--scene", "scene.toml", "--out", "r.npz"],
        ["observe", "log.npz", "--hand", "dlr_hand_ii", "--out", "r.npz", "--joint-noise", "1e300"],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "kincontact", *argv], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120
        )
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("kincontact: error: "), proc.stderr
        assert not (tmp_path / "r.npz").exists()
