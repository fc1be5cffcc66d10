"""kincontact.io: round trips of every format, one clear InputError per bad input; kincontact.signals: joint velocities."""

from __future__ import annotations

import importlib.util
import os
import zipfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact import io, signals
from kincontact.contact import ContactType
from kincontact.errors import InputError
from kincontact.logs import FingertipLog, JointLog
from kincontact.scene import Scene
from kincontact.surfaces import Capsule, Ellipsoid, Sphere


# ------------------------------------------------------------------------------------------------
# fixtures
# ------------------------------------------------------------------------------------------------
def fingertip_arrays(m=7, n=3, seed=0, names=("thumb", "index", "middle")):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, m))
    a = {
        "t": t,
        "tip_pos": rng.normal(scale=0.05, size=(m, n, 3)),
        "tip_rot": Rotation.random(m * n, random_state=seed).as_matrix().reshape(m, n, 3, 3),
        "tip_lin_vel": rng.normal(scale=0.01, size=(m, n, 3)),
        "tip_ang_vel": rng.normal(size=(m, n, 3)),
    }
    if names is not None:
        a["finger_names"] = np.array(names[:n])
    return a


def joint_log(m=25, nq=4, seed=1, qd=True, truth=None):
    rng = np.random.default_rng(seed)
    t = 3.0 + np.cumsum(rng.uniform(0.5e-3, 1.5e-3, m))
    t = np.round(t * 1e9) / 1e9  # on the 1 ns grid of ROS stamps
    return JointLog(
        t,
        tuple(f"j{k}_{'abcdef'[k % 6]}" for k in range(nq)),
        rng.normal(size=(m, nq)),
        rng.normal(size=(m, nq)) if qd else None,
        truth or {},
    )


def save_npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def assert_joint_logs_equal(a: JointLog, b: JointLog, atol=1e-12):
    assert set(a.joint_names) == set(b.joint_names)
    idx = [b.joint_names.index(nm) for nm in a.joint_names]
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=atol)
    np.testing.assert_allclose(b.q[:, idx], a.q, rtol=0, atol=atol)
    if a.qd is None:
        assert b.qd is None
    else:
        np.testing.assert_allclose(b.qd[:, idx], a.qd, rtol=0, atol=atol)


def one_line(exc_info, *needles):
    msg = str(exc_info.value)
    assert "\n" not in msg
    for s in needles:
        assert s in msg, (s, msg)
    return msg


# ------------------------------------------------------------------------------------------------
# fingertip logs
# ------------------------------------------------------------------------------------------------
def test_fingertip_npz_written_by_numpy_alone(tmp_path):
    a = fingertip_arrays()
    a["twist_cov"] = np.diag([1e-4] * 3 + [1e-2] * 3)
    a["true_contact_point_tip"] = np.ones((7, 3, 3))
    log = io.load_fingertip_log(save_npz(tmp_path / "f.npz", **a))
    assert isinstance(log, FingertipLog)
    assert log.finger_names == ("thumb", "index", "middle")
    assert log.twist_cov.shape == (7, 3, 6, 6)
    np.testing.assert_array_equal(log.tip_rot, a["tip_rot"])
    np.testing.assert_array_equal(log.truth["contact_point_tip"], np.ones((7, 3, 3)))


@pytest.mark.parametrize("cov_shape", [None, (6, 6), (3, 6, 6), (7, 3, 6, 6)])
def test_fingertip_round_trip(tmp_path, cov_shape):
    a = fingertip_arrays()
    if cov_shape is not None:
        A = np.random.default_rng(3).normal(size=cov_shape)
        a["twist_cov"] = A @ np.swapaxes(A, -1, -2)
    log = io.load_fingertip_log(save_npz(tmp_path / "in.npz", **a))
    log = FingertipLog(
        log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names, log.twist_cov, {"u": np.zeros((7, 3, 2))}
    )
    io.save_fingertip_log(tmp_path / "out.npz", log)
    back = io.load_fingertip_log(tmp_path / "out.npz")
    for k in ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel"):
        np.testing.assert_array_equal(getattr(back, k), getattr(log, k))
    assert back.finger_names == log.finger_names
    if cov_shape is None:
        assert back.twist_cov is None
    else:
        np.testing.assert_array_equal(back.twist_cov, log.twist_cov)
    assert set(back.truth) == {"u"}
    with np.load(tmp_path / "out.npz", allow_pickle=False) as z:
        assert "true_u" in z.files


def test_fingertip_default_names(tmp_path):
    log = io.load_fingertip_log(save_npz(tmp_path / "f.npz", **fingertip_arrays(names=None)))
    assert log.finger_names == ("finger0", "finger1", "finger2")


def _bad_fingertip_cases():
    a = fingertip_arrays
    rot = a()["tip_rot"].copy()
    rot[2, 1] *= 1.01
    refl = a()["tip_rot"].copy()
    refl[0, 0] = -refl[0, 0]
    pos_nan = a()["tip_pos"].copy()
    pos_nan[3, 2, 1] = np.nan
    t_dec = a()["t"].copy()
    t_dec[4] = t_dec[2]
    cases = {
        "missing": (dict((k, v) for k, v in a().items() if k != "tip_ang_vel"), ["tip_ang_vel", "missing"]),
        "pos_shape": ({**a(), "tip_pos": np.zeros((7, 3))}, ["tip_pos", "shape"]),
        "rot_shape": ({**a(), "tip_rot": np.zeros((7, 3, 3))}, ["tip_rot", "shape"]),
        "lin_shape": ({**a(), "tip_lin_vel": np.zeros((7, 2, 3))}, ["tip_lin_vel", "shape"]),
        "t_shape": ({**a(), "t": np.arange(6.0)}, ["t:", "shape"]),
        "nan": ({**a(), "tip_pos": pos_nan}, ["tip_pos", "non-finite", "(3, 2, 1)"]),
        "not_rotation": ({**a(), "tip_rot": rot}, ["tip_rot", "not a rotation", "(2, 1)"]),
        "reflection": ({**a(), "tip_rot": refl}, ["tip_rot", "not a rotation"]),
        "m0": ({k: v[:0] for k, v in a().items() if k != "finger_names"}, ["no samples", "m = 0"]),
        "t_order": ({**a(), "t": t_dec}, ["t:", "strictly increasing", "t[4]"]),
        "names_count": ({**a(), "finger_names": np.array(["a", "b"])}, ["finger_names", "3 names"]),
        "names_dup": ({**a(), "finger_names": np.array(["a", "b", "a"])}, ["finger_names", "unique"]),
        "names_numeric": ({**a(), "finger_names": np.arange(3)}, ["finger_names", "strings"]),
        "cov_shape": ({**a(), "twist_cov": np.zeros((7, 6, 6))}, ["twist_cov", "shape"]),
        "cov_asym": ({**a(), "twist_cov": np.triu(np.ones((6, 6)))}, ["twist_cov", "symmetric"]),
        "cov_indef": ({**a(), "twist_cov": -np.eye(6)}, ["twist_cov", "semidefinite"]),
        "text": ({**a(), "tip_lin_vel": np.full((7, 3, 3), "x")}, ["tip_lin_vel", "numeric"]),
        "unknown": ({**a(), "extra": np.zeros(3)}, ["'extra'", "unknown"]),
    }
    return cases


def test_fingertip_slice_and_select_equal_the_checked_logs():
    """Slices and finger selections of a log are not checked again (they are valid since the log is): their
    arrays equal those of a log built and checked from the same parts, and the parts a log may not have
    (no samples, no or repeated fingers, time running backwards) are still refused."""
    a = fingertip_arrays()
    a["twist_cov"] = np.broadcast_to(np.diag(np.arange(1.0, 7.0)), (7, 3, 6, 6))
    a["finger_names"] = tuple(a["finger_names"])
    log = FingertipLog(**a)
    keys = ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel", "twist_cov")
    for part, sl, idx in ((log.slice(slice(2, 6)), slice(2, 6), [0, 1, 2]), (log.select(["middle", "thumb"]), slice(None), [2, 0])):
        names = tuple(a["finger_names"][i] for i in idx)
        ref = FingertipLog(**{k: a[k][sl][:, idx] if k != "t" else a[k][sl] for k in keys}, finger_names=names)
        assert part.finger_names == ref.finger_names and part.m == ref.m and part.n == ref.n
        for k in keys:
            np.testing.assert_array_equal(getattr(part, k), getattr(ref, k))
        assert part.twist_cov is not None and part.twist_cov.flags.c_contiguous
    for bad, needle in ((lambda: log.slice(slice(5, 5)), "no samples"), (lambda: log.slice(slice(None, None, -1)), "increasing"),
                        (lambda: log.select([]), "no fingers"), (lambda: log.select([0, 0]), "unique")):
        with pytest.raises(InputError) as ei:
            bad()
        one_line(ei, needle)


@pytest.mark.parametrize("case", sorted(_bad_fingertip_cases()))
def test_fingertip_bad_input(tmp_path, case):
    arrays, needles = _bad_fingertip_cases()[case]
    path = save_npz(tmp_path / f"{case}.npz", **arrays)
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(path)
    one_line(ei, f"{case}.npz", *needles)


def test_bad_files(tmp_path):
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path / "nope.npz")
    one_line(ei, "nope.npz", "no such file")
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip file")
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path / "junk.npz")
    one_line(ei, "junk.npz", "not a readable .npz")
    # a truncated archive
    good = save_npz(tmp_path / "good.npz", **fingertip_arrays())
    data = good.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path / "cut.npz")
    one_line(ei, "cut.npz")
    # an archive with a corrupted member
    with zipfile.ZipFile(tmp_path / "bad_member.npz", "w") as z:
        z.writestr("t.npy", b"\x93NUMPY garbage")
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path / "bad_member.npz")
    one_line(ei, "bad_member.npz")
    # pickled object arrays are refused
    np.savez(tmp_path / "obj.npz", t=np.array([object()], dtype=object))
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path / "obj.npz")
    one_line(ei, "obj.npz", "pickle")
    with pytest.raises(InputError) as ei:
        io.load_fingertip_log(tmp_path)
    one_line(ei, "directory")


# ------------------------------------------------------------------------------------------------
# joint logs: npz, csv
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("with_qd", [True, False])
@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_joint_log_round_trip(tmp_path, suffix, with_qd):
    log = joint_log(qd=with_qd, truth={"contact_point_tip": np.arange(25.0)} if suffix == ".npz" else None)
    path = io.save_joint_log(tmp_path / f"j{suffix}", log)
    back = io.load_joint_log(path)
    assert back.joint_names == log.joint_names
    assert_joint_logs_equal(log, back, atol=0)
    if suffix == ".npz":
        np.testing.assert_array_equal(back.truth["contact_point_tip"], np.arange(25.0))


def test_joint_npz_by_numpy(tmp_path):
    p = save_npz(tmp_path / "j.npz", t=np.arange(3.0), joint_names=np.array(["a", "b"]), q=np.zeros((3, 2)), true_x=np.ones(3))
    log = io.load_joint_log(p)
    assert log.joint_names == ("a", "b") and log.qd is None and set(log.truth) == {"x"}
    assert isinstance(io.load_log(p), JointLog)
    assert isinstance(io.load_log(save_npz(tmp_path / "f.npz", **fingertip_arrays())), FingertipLog)


def test_joint_csv_hand_written(tmp_path):
    p = tmp_path / "j.csv"
    p.write_text("# recorded by hand\nt, a, b, b.vel, a.vel\n0.0, 1, 2, 20, 10\n\n0.01, 1.5, 2.5, 21, 11\n")
    log = io.load_joint_log(p)
    assert log.joint_names == ("a", "b")
    np.testing.assert_array_equal(log.q, [[1, 2], [1.5, 2.5]])
    np.testing.assert_array_equal(log.qd, [[10, 20], [11, 21]])


@pytest.mark.parametrize(
    "text, needles",
    [
        ("", ["empty"]),
        ("time,a\n0,1\n", ["first column must be 't'"]),
        ("t,a\n", ["no data rows", "m = 0"]),
        ("t,a,b\n0,1\n", ["line 2", "expected 3 values"]),
        ("t,a\n0,x\n", ["line 2", "'a'", "not a number"]),
        ("t,a\n0,nan\n", ["line 2", "non-finite"]),
        ("t,a,a\n0,1,2\n", ["repeated"]),
        ("t,a,b,a.vel\n0,1,2,3\n", ["b.vel"]),
        ("t,a,c.vel\n0,1,2\n", ["'c.vel'", "no position column"]),
        ("t,a\n0.1,1\n0.1,2\n", ["t:", "strictly increasing"]),
        ("t\n0\n", ["no joint columns"]),
    ],
)
def test_joint_csv_bad(tmp_path, text, needles):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        io.load_joint_log(p)
    one_line(ei, "bad.csv", *needles)


@pytest.mark.parametrize(
    "arrays, needles",
    [
        (dict(t=np.arange(3.0), q=np.zeros((3, 2))), ["joint_names", "missing"]),
        (dict(t=np.arange(3.0), joint_names=np.array(["a", "b"]), q=np.zeros((3, 3))), ["joint_names", "expected 3 names, got 2"]),
        (dict(t=np.arange(3.0), joint_names=np.array(["a", "b"]), q=np.zeros((4, 2))), ["t:", "shape"]),
        (dict(t=np.arange(3.0), joint_names=np.array(["a", "b"]), q=np.zeros((3, 2)), qd=np.zeros((3, 1))), ["qd", "shape"]),
        (dict(t=np.arange(3.0), joint_names=np.array(["a", "b"]), q=np.full((3, 2), np.inf)), ["q", "non-finite"]),
        (dict(t=np.zeros(0), joint_names=np.array(["a"]), q=np.zeros((0, 1))), ["m = 0"]),
        (dict(t=np.arange(3.0), joint_names=np.array(["a"]), q=np.zeros((3, 1)), foo=np.zeros(3)), ["'foo'", "unknown"]),
        (fingertip_arrays(), ["q", "fingertip log"]),
    ],
)
def test_joint_npz_bad(tmp_path, arrays, needles):
    p = save_npz(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError) as ei:
        io.load_joint_log(p)
    one_line(ei, "bad.npz", *needles)


def test_joint_log_unknown_format(tmp_path):
    (tmp_path / "x.txt").write_text("t,a\n0,1\n")
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "x.txt")
    one_line(ei, "x.txt", "unknown joint-log format")
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "d")
    one_line(ei, "metadata.yaml")
    with pytest.raises(InputError) as ei:
        io.load_joint_log(io.save_joint_log(tmp_path / "j.csv", joint_log()), topic="/x")
    one_line(ei, "topic")


# ------------------------------------------------------------------------------------------------
# ROS 2 bags
# ------------------------------------------------------------------------------------------------
needs_rosbags = pytest.mark.skipif(importlib.util.find_spec("rosbags") is None, reason="rosbags not installed")


@needs_rosbags
@pytest.mark.parametrize("target", ["bag_sqlite", "bag_mcap", "file.mcap"])
@pytest.mark.parametrize("with_qd", [True, False])
def test_bag_round_trip(tmp_path, target, with_qd):
    log = joint_log(qd=with_qd)
    path = tmp_path / target
    storage = "mcap" if "mcap" in target else "sqlite3"
    io.write_joint_state_bag(path, log, storage=storage)
    assert path.is_file() == (target == "file.mcap")
    back = io.load_joint_log(path)
    assert back.joint_names == log.joint_names
    assert_joint_logs_equal(log, back, atol=1e-12)
    # refuses to overwrite, then replaces when asked
    with pytest.raises(InputError) as ei:
        io.write_joint_state_bag(path, log, storage=storage)
    one_line(ei, "exists", "overwrite")
    io.write_joint_state_bag(path, joint_log(m=5, qd=with_qd), storage=storage, overwrite=True)
    assert io.load_joint_log(path).m == 5


def _messages(log, rng, subsets=False):
    """JointState messages of ``log`` with the joints shuffled in every message (optionally split in two)."""
    ns = np.round(log.t * 1e9).astype(np.int64)
    for i in range(log.m):
        perm = rng.permutation(len(log.joint_names))
        parts = [perm[: len(perm) // 2], perm[len(perm) // 2 :]] if subsets else [perm]
        for part in parts:
            yield (
                ns[i],
                [log.joint_names[k] for k in part],
                log.q[i, part],
                None if log.qd is None else log.qd[i, part],
            )


@needs_rosbags
@pytest.mark.parametrize("subsets", [False, True])
def test_bag_shuffled_joints(tmp_path, subsets):
    log = joint_log(m=30, nq=5)
    rng = np.random.default_rng(5)
    msgs = list(_messages(log, rng, subsets))
    rng.shuffle(msgs)  # recorded out of order: header.stamp, not record order, is the time
    io.bags.write_joint_state_messages(tmp_path / "bag", msgs, "/js", "sqlite3")
    back = io.load_joint_log(tmp_path / "bag")
    assert_joint_logs_equal(log, back, atol=1e-12)


@needs_rosbags
def test_bag_alternating_subsets_interpolated(tmp_path):
    t = np.arange(0, 21) * 1e-2
    msgs = []
    for i, ti in enumerate(t):
        ns = int(round(ti * 1e9))
        if i % 2 == 0:
            msgs.append((ns, ["a"], [2.0 * ti], None))
        else:
            msgs.append((ns, ["b"], [-ti], None))
    io.bags.write_joint_state_messages(tmp_path / "bag", msgs, "/js", "mcap")
    back = io.load_joint_log(tmp_path / "bag")
    assert back.joint_names == ("a", "b") and back.qd is None
    np.testing.assert_allclose(back.t, t[1:-1], atol=1e-12)  # the span both joints cover
    np.testing.assert_allclose(back.q, np.c_[2 * t[1:-1], -t[1:-1]], atol=1e-12)


@needs_rosbags
def test_bag_errors(tmp_path):
    log = joint_log(m=5)
    ns = np.round(log.t * 1e9).astype(np.int64)
    # joints never seen with a finite value
    msgs = [(ns[i], ["a", "b"], [1.0, np.nan], None) for i in range(5)]
    io.bags.write_joint_state_messages(tmp_path / "nan", msgs, "/js", "sqlite3")
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "nan")
    one_line(ei, "nan", "joint(s) b", "never")
    # name/position mismatch
    io.bags.write_joint_state_messages(tmp_path / "mis", [(ns[0], ["a", "b"], [1.0], None)], "/js", "sqlite3")
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "mis")
    one_line(ei, "mis", "2 names but 1 positions")
    # wrong topic
    io.write_joint_state_bag(tmp_path / "ok", log)
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "ok", topic="/other")
    one_line(ei, "'/other'", "/joint_states")
    assert io.load_joint_log(tmp_path / "ok", topic="/joint_states").m == 5
    # a corrupt .mcap
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "junk.mcap")
    one_line(ei, "junk.mcap")


@needs_rosbags
def test_bag_two_topics_needs_topic(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JS, H, T = (ts.types[k] for k in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    with Writer(tmp_path / "bag", version=9) as w:
        for k, topic in enumerate(["/left/joint_states", "/right/joint_states"]):
            c = w.add_connection(topic, "sensor_msgs/msg/JointState", typestore=ts)
            for i in range(3):
                msg = JS(H(T(i, 0), ""), [f"j{k}"], np.array([float(i + k)]), np.zeros(0), np.zeros(0))
                w.write(c, i * 10**9, ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    with pytest.raises(InputError) as ei:
        io.load_joint_log(tmp_path / "bag")
    one_line(ei, "several", "/left/joint_states", "/right/joint_states", "topic")
    right = io.load_joint_log(tmp_path / "bag", topic="/right/joint_states")
    assert right.joint_names == ("j1",)
    np.testing.assert_array_equal(right.q[:, 0], [1.0, 2.0, 3.0])


# ------------------------------------------------------------------------------------------------
# joint velocities
# ------------------------------------------------------------------------------------------------
def _jittered(m=2000, dt=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    return np.arange(m) * dt + rng.uniform(-0.4, 0.4, m) * dt


def test_joint_velocities_jittered_unfiltered():
    t = _jittered()
    w = 2 * np.pi * 1.3
    q = np.c_[np.sin(w * t), 0.3 * t**2]
    qd = signals.joint_velocities(t, q)
    np.testing.assert_allclose(qd[:, 0], w * np.cos(w * t), atol=2e-4 * w)
    np.testing.assert_allclose(qd[:, 1], 0.6 * t, atol=1e-10)  # exact for quadratics, also at the ends
    # a naive derivative on the nominal (un-jittered) spacing would be far off
    naive = np.gradient(q[:, 0], 1e-3)
    assert np.max(np.abs(naive - w * np.cos(w * t))) > 100 * np.max(np.abs(qd[:, 0] - w * np.cos(w * t)))
    assert signals.joint_velocities(t, q[:, 0]).shape == t.shape


def test_joint_velocities_filtered():
    t = _jittered()
    w = 2 * np.pi * 1.3
    rng = np.random.default_rng(1)
    sigma = 1e-4
    q = np.sin(w * t) + rng.normal(scale=sigma, size=t.shape)
    truth = w * np.cos(w * t)
    raw = signals.joint_velocities(t, q)
    filt = signals.joint_velocities(t, q, cutoff_hz=15.0)
    inner = slice(100, -100)
    err_raw = np.std(raw[inner] - truth[inner])
    err_filt = np.std(filt[inner] - truth[inner])
    assert err_filt < err_raw / 10
    assert err_filt < 2e-2 * w  # and no delay: a 1 ms lag alone would give ~w^2 * 1e-3 / sqrt(2) = 0.047
    # without noise the filtered derivative is accurate, including near the ends (odd padding)
    clean = signals.joint_velocities(t, np.sin(w * t), cutoff_hz=15.0)
    np.testing.assert_allclose(clean[inner], truth[inner], atol=2e-3 * w)
    # predicted noise std of the unfiltered derivative (regular spacing)
    tr = np.arange(20000) * 1e-3
    noise = rng.normal(scale=sigma, size=tr.shape)
    assert np.std(signals.joint_velocities(tr, noise)) == pytest.approx(signals.velocity_noise_std(tr, sigma), rel=0.05)
    filtered = signals.joint_velocities(tr, noise, 15.0)[500:-500]
    assert np.std(filtered) == pytest.approx(signals.velocity_noise_std(tr, sigma, 15.0), rel=0.1)


@pytest.mark.parametrize(
    "t, q, cutoff, needles",
    [
        (np.arange(3.0), np.zeros(4), None, ["q", "shape"]),
        (np.array([0.0]), np.zeros(1), None, ["at least 2"]),
        (np.array([0.0, 1.0, 1.0]), np.zeros(3), None, ["strictly increasing"]),
        (np.arange(10) * 1e-3, np.zeros(10), 600.0, ["cutoff_hz", "Nyquist"]),
        (np.arange(10) * 1e-3, np.zeros(10), -1.0, ["cutoff_hz", "positive"]),
        (np.arange(3.0), np.array([0, np.nan, 0]), None, ["q", "non-finite"]),
    ],
)
def test_joint_velocities_bad(t, q, cutoff, needles):
    with pytest.raises(InputError) as ei:
        signals.joint_velocities(t, q, cutoff)
    one_line(ei, *needles)


# ------------------------------------------------------------------------------------------------
# scenes
# ------------------------------------------------------------------------------------------------
SCENE = """
contact = "rolling_twist"
length_scale = 0.02

[[finger]]
name = "thumb"
surface = { type = "sphere", radius = 0.012 }

[[finger]]
name = "index"
contact = "rolling"
surface = { type = "ellipsoid", semi_axes = [0.008, 0.010, 0.014] }

[[finger]]
name = "middle"
[finger.surface]
type = "capsule"
radius = 0.012
half_length = 0.010
"""


def test_load_scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    sc = io.load_scene(p)
    assert sc.finger_names == ("thumb", "index", "middle")
    assert sc.contact_types == (ContactType.ROLLING_TWIST, ContactType.ROLLING, ContactType.ROLLING_TWIST)
    assert isinstance(sc.surfaces[0], Sphere) and sc.surfaces[0].radius == 0.012
    assert isinstance(sc.surfaces[1], Ellipsoid) and isinstance(sc.surfaces[2], Capsule)
    assert sc.length_scale == 0.02
    io.save_scene(tmp_path / "back.toml", sc)
    back = io.load_scene(tmp_path / "back.toml")
    assert back.finger_names == sc.finger_names and back.contact_types == sc.contact_types
    assert [s.describe() for s in back.surfaces] == [s.describe() for s in sc.surfaces]
    with pytest.raises(InputError):
        io.save_scene(tmp_path / "back.toml", sc)


_F2 = '[[finger]]\nname = "b"\nsurface = { type = "sphere", radius = 0.01 }\n'


@pytest.mark.parametrize(
    "text, needles",
    [
        ('[[finger]]\nname = "a"\nsurface = { type = "sphere", radius = -0.01 }\n' + _F2, ["finger 'a'", "radius", "positive"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "sphere", radius = 0 }\n' + _F2, ["finger 'a'", "radius"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "capsule", radius = 0.01, half_length = -1 }\n' + _F2, ["finger 'a'", "half_length"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "ellipsoid", semi_axes = [0.01, 0, 0.01] }\n' + _F2, ["finger 'a'", "semi_axes"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "cone", radius = 0.01 }\n' + _F2, ["finger 'a'", "cone"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "sphere", radius = 0.01, colour = 1 }\n' + _F2, ["finger 'a'", "colour"]),
        ('[[finger]]\nname = "a"\nsurface = { type = "sphere", radius = "big" }\n' + _F2, ["finger 'a'", "radius"]),
        ('[[finger]]\nname = "a"\ncolor = "red"\nsurface = { type = "sphere", radius = 0.01 }\n' + _F2, ["finger 'a'", "color"]),
        ('[[finger]]\nname = "a"\ncontact = "glued"\nsurface = { type = "sphere", radius = 0.01 }\n' + _F2, ["finger 'a'", "glued"]),
        ('contact = "glued"\n[[finger]]\nname = "a"\nsurface = { type = "sphere", radius = 0.01 }\n' + _F2, ["contact", "glued"]),
        ('[[finger]]\nname = "b"\nsurface = { type = "sphere", radius = 0.01 }\n' + _F2, ["finger 'b'", "duplicate"]),
        ('[[finger]]\nname = "a"\n' + _F2, ["finger 'a'", "surface"]),
        ('[[finger]]\nsurface = { type = "sphere", radius = 0.01 }\n' + _F2, ["finger #1", "name"]),
        ("hand = 1\n" + _F2 + _F2.replace('"b"', '"c"'), ["hand", "unknown top-level"]),
        ('length_scale = -2\n' + _F2 + _F2.replace('"b"', '"c"'), ["length_scale"]),
        (_F2, ["at least 2 fingers"]),
        ("contact = \n", ["not valid TOML"]),
        ("", ["[[finger]]"]),
    ],
)
def test_load_scene_bad(tmp_path, text, needles):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        io.load_scene(p)
    one_line(ei, "bad.toml", *needles)


def test_load_scene_missing(tmp_path):
    with pytest.raises(InputError) as ei:
        io.load_scene(tmp_path / "none.toml")
    one_line(ei, "none.toml", "no such file")


def test_match_scene(tmp_path):
    log = io.load_fingertip_log(save_npz(tmp_path / "f.npz", **fingertip_arrays()))
    sc = Scene.uniform([Sphere(0.01)] * 3, names=["middle", "thumb", "index"])
    m = io.match_scene(log, sc)
    assert m.finger_names == ("middle", "thumb", "index")
    np.testing.assert_array_equal(m.tip_pos[:, 1], log.tip_pos[:, 0])
    # default names: by position
    dlog = io.load_fingertip_log(save_npz(tmp_path / "d.npz", **fingertip_arrays(names=None)))
    m = io.match_scene(dlog, sc)
    assert m.finger_names == sc.finger_names
    np.testing.assert_array_equal(m.tip_pos, dlog.tip_pos)
    with pytest.raises(InputError) as ei:
        io.match_scene(log, Scene.uniform([Sphere(0.01)] * 2, names=["thumb", "index"]))
    one_line(ei, "3 fingers", "2")
    with pytest.raises(InputError) as ei:
        io.match_scene(log, Scene.uniform([Sphere(0.01)] * 3, names=["thumb", "index", "ring"]))
    one_line(ei, "ring", "not in the log")


# ------------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------------
def test_save_arrays(tmp_path):
    p = tmp_path / "deep" / "er" / "r.npz"
    io.save_arrays(p, {"u": np.ones((3, 2)), "finger_names": ("a", "b", "c"), "skip": None, "status": "ok"})
    with np.load(p, allow_pickle=False) as z:
        assert sorted(z.files) == ["finger_names", "status", "u"]
        assert list(z["finger_names"]) == ["a", "b", "c"]
    with pytest.raises(InputError) as ei:
        io.save_arrays(p, {"u": np.zeros(1)})
    one_line(ei, "r.npz", "exists", "overwrite=True / --overwrite")
    # a failing write leaves the old file intact and no temporary behind
    with pytest.raises(InputError):
        io.save_arrays(p, {"u": np.zeros(1), "bad": {"a": 1}}, overwrite=True)
    with np.load(p) as z:
        np.testing.assert_array_equal(z["u"], np.ones((3, 2)))

    class Boom:
        def __array__(self, *a, **k):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        io.save_arrays(p, {"u": np.zeros(1), "x": Boom()}, overwrite=True)
    assert sorted(os.listdir(p.parent)) == ["r.npz"]
    io.save_arrays(p, {"u": np.zeros(1)}, overwrite=True)
    with np.load(p) as z:
        np.testing.assert_array_equal(z["u"], np.zeros(1))
