"""Fuzz the kincontact command line with malformed files, arguments and values.

Every input is a small, valid base case (a fingertip log with a scene, a joint log for the built-in
DLR-like hand) with one thing broken: an array dropped, of the wrong shape, dtype or scale, non-finite,
in the wrong units; a file that is empty, random bytes, a FIFO, a device, too large, nested too deeply;
an argument out of range; an output that already exists. Each is run in-process through
``kincontact.app.cli.main`` with a time limit and classified:

- ``error``: exit status 2 with exactly one line ``kincontact: error: ...`` on stderr (what bad input must give);
- ``ok``: exit status 0 (the input was acceptable after all, e.g. a harmless scale);
- ``accepted``: exit status 0 for an input that must be refused (a units slip, an impossible value);
- ``traceback``: any exception out of ``main`` (a bug);
- ``hang``: the time limit passed (a bug);
- ``overwritten``: an existing output changed without ``--overwrite``, or an error left a file behind.

Usage: python bench/fuzz_cli.py [--out DIR] [--timeout S] [--only SUBSTRING] [--list]
Prints the counts and every case that is not ``error`` / ``ok``. Not run by the tests (tests/test_fuzz.py
runs a small fast subset); takes a few minutes here.
"""

from __future__ import annotations

import argparse
import contextlib
import io as _io
import os
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header

from kincontact.app.cli import main

M = 25  # samples in the base logs (small: the estimators run on the inputs that pass)
DT = 0.01


# --------------------------------------------------------------------------------------------
# base data
# --------------------------------------------------------------------------------------------
def fingertip_arrays() -> dict[str, np.ndarray]:
    from kincontact import Scene, Sphere, synthetic_log

    log, _ = synthetic_log(Scene.uniform([Sphere(0.012)] * 3, names=("thumb", "index", "middle")), m=M)
    return {
        "t": log.t.copy(),
        "tip_pos": log.tip_pos.copy(),
        "tip_rot": log.tip_rot.copy(),
        "tip_lin_vel": log.tip_lin_vel.copy(),
        "tip_ang_vel": log.tip_ang_vel.copy(),
        "finger_names": np.array(log.finger_names),
    }


SCENE = """contact = "rolling_twist"
[[finger]]
name = "thumb"
surface = { type = "sphere", radius = 0.012 }
[[finger]]
name = "index"
surface = { type = "sphere", radius = 0.012 }
[[finger]]
name = "middle"
surface = { type = "sphere", radius = 0.012 }
"""


def joint_arrays() -> dict[str, np.ndarray]:
    from kincontact import load_hand

    hand = load_hand("dlr_hand_ii")
    t = np.arange(M) * DT
    mid = 0.5 * (hand.lower + hand.upper)
    q = mid + 0.2 * np.sin(2 * np.pi * 1.5 * t[:, None] + np.arange(hand.nq))
    qd = np.gradient(q, t, axis=0)
    return {"t": t, "joint_names": np.array(hand.joint_names), "q": q, "qd": qd}


# --------------------------------------------------------------------------------------------
# mutations of one array (name -> value, or None to drop it); `must_fail` marks slips to be refused
# --------------------------------------------------------------------------------------------
def array_mutations(a: np.ndarray, numeric: bool):
    """(label, value or None, must_fail) for one array."""
    out = [("missing", None, True), ("scalar", np.array(1.0), True), ("empty", a[:0], True)]
    if a.ndim >= 1:
        out.append(("drop-axis", a.reshape(-1) if a.ndim > 1 else a[:, None], True))
        out.append(("one-sample-less", a[:-1], True))
    if a.ndim >= 2:
        out.append(("transposed", np.swapaxes(a, 0, 1), True))
    out += [
        ("object", np.array([object()] * len(a), dtype=object), True),
        ("bytes-invalid-utf8", np.array([b"\xff\xfe"] * len(a)), True),
        ("strings", np.array(["x"] * len(a)), True),
    ]
    if numeric:
        out += [
            ("nan", _poke(a, np.nan), True),
            ("inf", _poke(a, np.inf), True),
            ("x1e200", a * 1e200, True),
            ("x1e-300", a * 1e-300, False),
            ("x1e3", a * 1e3, False),
            ("complex", a + 1j, True),
            ("datetime", (a * 1e3).astype("datetime64[ms]") if a.ndim else a, True),
            ("timedelta", (a * 1e3).astype("timedelta64[ms]"), True),
            ("int", np.round(a).astype(np.int64), False),
            ("float16", a.astype(np.float16), False),
            ("bool", a > 0, False),
            ("structured", np.zeros(a.shape[:1], dtype=[("x", float), ("y", float)]), True),
            ("huge-int", np.full(a.shape, 2**62, dtype=np.int64), True),
        ]
    else:
        out += [
            ("duplicates", np.array([a[0]] * len(a)), True),
            ("blank", np.array([""] * len(a)), True),
            ("control-chars", np.array(["a\x00b"] * len(a)), True),
            ("numbers", np.arange(len(a)), True),
            ("one-name-less", a[:-1], True),
            ("long", np.array([n * 2000 for n in a]), False),
        ]
    return out


def _poke(a: np.ndarray, v) -> np.ndarray:
    b = np.array(a, dtype=float, copy=True)
    b.reshape(-1)[b.size // 2] = v
    return b


def time_mutations(t: np.ndarray):
    return [
        ("t-decreasing", t[::-1].copy(), True),
        ("t-repeated", np.r_[t[:1], t[:-1]], True),
        ("t-ms", t * 1e3, True),
        ("t-us", t * 1e6, True),
        ("t-ns", t * 1e9, True),
        ("t-x1e-300", np.arange(len(t)) * 1e-300, True),
        ("t-epoch", t + 1.7e9, False),
        ("t-1s-gaps", np.arange(len(t)) * 5.0, True),
    ]


# --------------------------------------------------------------------------------------------
# cases
# --------------------------------------------------------------------------------------------
@dataclass
class Case:
    name: str
    build: Callable[[Path], list[str]]  # writes files into the case folder, returns argv
    must_fail: bool = True
    sentinels: list[str] = field(default_factory=list)  # outputs that exist before and must not change


def _npz(path: Path, arrays: dict) -> None:
    with open(path, "wb") as f:
        np.savez(f, **{k: v for k, v in arrays.items() if v is not None})


def fingertip_commands(d: Path, log: str) -> list[list[str]]:
    scene = str(d / "scene.toml")
    (d / "scene.toml").write_text(SCENE)
    return [
        ["identify", log, "--scene", scene, "--out", str(d / "r.npz")],
        ["observe", log, "--scene", scene, "--out", str(d / "r.npz"), "--method", "observer"],
    ]


def cases() -> list[Case]:
    out: list[Case] = []
    fa, ja = fingertip_arrays(), joint_arrays()
    numeric_ft = ("tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel", "t")
    # fingertip-log arrays, through identify and observe --scene
    for k in (*numeric_ft, "finger_names"):
        muts = array_mutations(fa[k], numeric=k != "finger_names")
        if k == "t":
            muts += time_mutations(fa["t"])
        for label, val, fail in muts:
            if k == "finger_names" and label == "missing":
                fail = False  # optional: matched by position
            if label == "x1e3" and k in ("tip_pos", "tip_lin_vel", "tip_ang_vel"):
                fail = True  # millimetres / degrees: a units slip
            if label in ("int", "bool", "float16") and k == "tip_rot":
                fail = True  # not rotations any more
            if label in ("int", "bool", "x1e-300") and k == "t":
                fail = True  # repeated stamps / sub-0.1 ms intervals
            if label in ("x1e-300", "int", "bool", "float16") and k == "tip_pos":
                fail = False
            for ci in range(2):
                def build(d, k=k, val=val, ci=ci):
                    arrays = dict(fa)
                    arrays[k] = val
                    _npz(d / "log.npz", arrays)
                    return fingertip_commands(d, str(d / "log.npz"))[ci]

                out.append(Case(f"fingertip {k} {label} [{('identify', 'observe')[ci]}]", build, fail))
    # twist covariances
    cov = np.broadcast_to(np.diag([1e-6] * 3 + [1e-4] * 3), (M, 3, 6, 6)).copy()
    for label, val, fail in [
        ("cov-ok", cov, False),
        ("cov-x1e300", cov * 1e300, True),
        ("cov-x1e-300", cov * 1e-300, True),
        ("cov-asymmetric", cov + np.triu(np.ones((6, 6)), 1) * 1e-3, True),
        ("cov-negative", -cov, True),
        ("cov-zero", cov * 0, True),
        ("cov-nan", _poke(cov, np.nan), True),
        ("cov-shape", cov[:, :, :5, :5], True),
        ("cov-complex", cov + 0j, True),
    ]:
        for ci in range(2):
            def build(d, val=val, ci=ci):
                _npz(d / "log.npz", {**fa, "twist_cov": val})
                return fingertip_commands(d, str(d / "log.npz"))[ci]

            out.append(Case(f"fingertip twist_cov {label} [{('identify', 'observe')[ci]}]", build, fail))
    # joint-log arrays, through observe --hand (npz)
    for k in ("t", "joint_names", "q", "qd"):
        muts = array_mutations(ja[k], numeric=k != "joint_names")
        if k == "t":
            muts += time_mutations(ja["t"])
        for label, val, fail in muts:
            if k == "qd" and label == "missing":
                fail = False  # differentiated from q
            if k in ("q", "qd") and label in ("x1e3",):
                fail = True  # degrees
            if k in ("q",) and label in ("x1e-300", "int", "bool", "float16"):
                fail = False
            if k in ("qd",) and label in ("x1e-300", "int", "bool", "float16"):
                fail = False
            if k == "t" and label in ("int", "bool", "x1e-300"):
                fail = True
            if k == "joint_names" and label == "long":
                fail = True  # the hand's joints are missing then

            def build(d, k=k, val=val):
                arrays = dict(ja)
                arrays[k] = val
                _npz(d / "q.npz", arrays)
                return ["observe", str(d / "q.npz"), "--hand", "dlr_hand_ii", "--out", str(d / "r.npz"), "--method", "observer"]

            out.append(Case(f"joint {k} {label}", build, fail))
    out += csv_cases(ja)
    out += toml_cases(fa)
    out += file_cases(fa)
    out += argument_cases(fa, ja)
    out += output_cases(fa)
    return out


def csv_cases(ja) -> list[Case]:
    head = "t," + ",".join(ja["joint_names"])
    rows = [",".join(repr(float(x)) for x in [t, *q]) for t, q in zip(ja["t"], ja["q"])]
    good = head + "\n" + "\n".join(rows) + "\n"
    variants = [
        ("csv-ok", good.encode(), False),
        ("csv-empty", b"", True),
        ("csv-header-only", (head + "\n").encode(), True),
        ("csv-no-t", good.replace("t,", "time,", 1).encode(), True),
        ("csv-ragged", (good + "1.0,2.0\n").encode(), True),
        ("csv-text-cell", good.replace(rows[3].split(",")[1], "abc", 1).encode(), True),
        ("csv-nan-cell", good.replace(rows[3].split(",")[1], "nan", 1).encode(), True),
        ("csv-invalid-utf8", good.encode() + b"\xff\xfe\n", True),
        ("csv-nul", good.encode().replace(b",", b"\x00", 3), True),
        (
            "csv-degrees",
            (
                head + "\n" + "\n".join(",".join(repr(float(x)) for x in [t, *np.degrees(q)]) for t, q in zip(ja["t"], ja["q"])) + "\n"
            ).encode(),
            True,
        ),
        (
            "csv-ms",
            (head + "\n" + "\n".join(",".join(repr(float(x)) for x in [t * 1e3, *q]) for t, q in zip(ja["t"], ja["q"])) + "\n").encode(),
            True,
        ),
        ("csv-duplicate-column", good.replace(ja["joint_names"][1], ja["joint_names"][0], 1).encode(), True),
        ("csv-huge-field", (head + "\n" + "1" * 200_000 + "\n").encode(), True),
        ("csv-semicolons", good.replace(",", ";").encode(), True),
        ("csv-bom", b"\xef\xbb\xbf" + good.encode(), False),  # a byte-order mark (spreadsheets) is fine
        ("csv-1e400", good.replace(rows[3].split(",")[1], "1e400", 1).encode(), True),
    ]
    out = []
    for label, data, fail in variants:
        def build(d, data=data):
            (d / "q.csv").write_bytes(data)
            return ["observe", str(d / "q.csv"), "--hand", "dlr_hand_ii", "--out", str(d / "r.npz"), "--method", "observer"]

        out.append(Case(f"joint {label}", build, fail))
    return out


def toml_cases(fa) -> list[Case]:
    sphere = 'surface = { type = "sphere", radius = 0.012 }'
    variants = [
        ("toml-empty", "", True),
        ("toml-garbage", "[[[[ = =", True),
        ("toml-deep-5000", "a = " + "[" * 5000 + "]" * 5000 + "\n", True),
        ("toml-deep-tables", "".join(f"[{'x.' * 300}y]\n"), True),
        ("toml-radius-12m", SCENE.replace("0.012", "12", 1), True),
        ("toml-radius-mm", SCENE.replace("0.012", "12.0"), True),
        ("toml-radius-negative", SCENE.replace("0.012", "-0.012", 1), True),
        ("toml-radius-zero", SCENE.replace("0.012", "0", 1), True),
        ("toml-radius-string", SCENE.replace("0.012", '"a"', 1), True),
        ("toml-radius-nan", SCENE.replace("0.012", "nan", 1), True),
        ("toml-radius-inf", SCENE.replace("0.012", "inf", 1), True),
        ("toml-radius-1e308", SCENE.replace("0.012", "1e308", 1), True),
        ("toml-radius-bool", SCENE.replace("0.012", "true", 1), True),
        ("toml-radius-array", SCENE.replace("0.012", "[0.012]", 1), True),
        ("toml-type-unknown", SCENE.replace('"sphere"', '"cube"', 1), True),
        ("toml-type-number", SCENE.replace('"sphere"', "5", 1), True),
        (
            "toml-capsule",
            SCENE.replace('{ type = "sphere", radius = 0.012 }', '{ type = "capsule", radius = 0.012, half_length = 0.01 }'),
            False,
        ),
        (
            "toml-capsule-halflength-string",
            SCENE.replace('{ type = "sphere", radius = 0.012 }', '{ type = "capsule", radius = 0.012, half_length = "x" }', 1),
            True,
        ),
        (
            "toml-ellipsoid-2-axes",
            SCENE.replace('{ type = "sphere", radius = 0.012 }', '{ type = "ellipsoid", semi_axes = [0.01, 0.02] }', 1),
            True,
        ),
        (
            "toml-ellipsoid-nested",
            SCENE.replace('{ type = "sphere", radius = 0.012 }', '{ type = "ellipsoid", semi_axes = [[0.01], 0.02, 0.03] }', 1),
            True,
        ),
        ("toml-contact-unknown", SCENE.replace("rolling_twist", "welded"), True),
        ("toml-contact-number", SCENE.replace('"rolling_twist"', "3"), True),
        ("toml-one-finger", SCENE.split("[[finger]]")[0] + "[[finger]]" + SCENE.split("[[finger]]")[1], True),
        ("toml-duplicate-name", SCENE.replace('"index"', '"thumb"'), True),
        ("toml-name-number", SCENE.replace('"index"', "7"), True),
        ("toml-name-control", SCENE.replace('"index"', '"in\\u0000dex"'), True),
        ("toml-unknown-key", SCENE + "colour = 'red'\n", True),
        ("toml-finger-not-table", 'contact = "rolling"\nfinger = 5\n', True),
        ("toml-length-scale-negative", "length_scale = -1\n" + SCENE, True),
        ("toml-length-scale-string", 'length_scale = "1"\n' + SCENE, True),
        ("toml-invalid-utf8", None, True),
        ("toml-huge", "# " + "x" * (2 << 20) + "\n" + SCENE, True),
        ("toml-finger-missing-surface", SCENE.replace(sphere, "", 1), True),
    ]
    log_arrays = dict(fa)
    out = []
    for label, text, fail in variants:
        for ci, cmd in enumerate(("identify", "landscape")):
            def build(d, text=text, cmd=cmd, label=label):
                _npz(d / "log.npz", log_arrays)
                p = d / "scene.toml"
                if text is None:
                    p.write_bytes(SCENE.encode().replace(b"index", b"ind\xffex"))
                else:
                    p.write_text(text)
                outp = d / ("r.npz" if cmd == "identify" else "p.png")
                extra = ["--resolution", "5", "--center", "0,60,90,60,180,60"] if cmd == "landscape" else []
                return [cmd, str(d / "log.npz"), "--scene", str(p), "--out", str(outp), *extra]

            out.append(Case(f"scene {label} [{cmd}]", build, fail))
    return out


def file_cases(fa) -> list[Case]:
    def make(kind):
        def build(d):
            p = d / "log.npz"
            if kind == "empty":
                p.write_bytes(b"")
            elif kind == "random":
                p.write_bytes(np.random.default_rng(0).bytes(4096))
            elif kind == "truncated-zip":
                _npz(p, fa)
                data = p.read_bytes()
                p.write_bytes(data[: len(data) // 2])
            elif kind == "single-npy":
                np.save(d / "x.npy", fa["tip_pos"])
                os.replace(d / "x.npy", p)
            elif kind == "pickled":
                np.savez(p, **fa, extra=np.array([{"a": 1}], dtype=object))
            elif kind == "directory":
                p.mkdir()
            elif kind == "fifo":
                os.mkfifo(p)
            elif kind == "dev-zero":
                p.symlink_to("/dev/zero")
            elif kind == "dev-null":
                p.symlink_to("/dev/null")
            elif kind == "dangling-symlink":
                p.symlink_to(d / "nowhere.npz")
            elif kind == "sparse-2GiB":
                with open(p, "wb") as f:
                    f.truncate(2 << 30)
            elif kind == "zip-bomb":
                import zipfile

                with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
                    with z.open("tip_pos.npy", "w", force_zip64=True) as f:
                        hdr = _io.BytesIO()
                        np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False, "shape": ((5 << 28) // 8,)})
                        f.write(hdr.getvalue())
                        chunk = bytes(1 << 20)
                        for _ in range(5 << 8):
                            f.write(chunk)
            elif kind == "unreadable":
                _npz(p, fa)
                p.chmod(0)
            elif kind == "missing":
                pass
            return fingertip_commands(d, str(p))[0]

        return build

    kinds = ["empty", "random", "truncated-zip", "single-npy", "pickled", "directory", "fifo", "dev-zero", "dev-null",
             "dangling-symlink", "sparse-2GiB", "zip-bomb", "missing"]
    if os.geteuid() != 0:
        kinds.append("unreadable")
    out = [Case(f"file {k} [identify]", make(k), True) for k in kinds]

    def fifo_scene(d):
        _npz(d / "log.npz", fa)
        os.mkfifo(d / "scene.toml")
        return ["identify", str(d / "log.npz"), "--scene", str(d / "scene.toml"), "--out", str(d / "r.npz")]

    def fifo_joint(d):
        os.mkfifo(d / "q.csv")
        return ["observe", str(d / "q.csv"), "--hand", "dlr_hand_ii", "--out", str(d / "r.npz")]

    def devzero_bag(d):
        (d / "bag").mkdir()
        (d / "bag" / "metadata.yaml").symlink_to("/dev/zero")
        return ["observe", str(d / "bag"), "--hand", "dlr_hand_ii", "--out", str(d / "r.npz")]

    def tips(kind):
        def build(d):
            arrays = joint_arrays()
            _npz(d / "q.npz", arrays)
            p = d / "tips.toml"
            if kind == "fifo":
                os.mkfifo(p)
            elif kind == "deep":
                p.write_text('model = "dlr_hand_ii"\na = ' + "[" * 5000 + "]" * 5000 + "\n")
            elif kind == "dev-zero":
                p.symlink_to("/dev/zero")
            elif kind == "invalid-utf8":
                p.write_bytes(b'model = "\xff"\n')
            return ["observe", str(d / "q.npz"), "--tips", str(p), "--out", str(d / "r.npz")]

        return build

    out += [Case("file fifo scene", fifo_scene), Case("file fifo csv", fifo_joint), Case("file bag metadata -> /dev/zero", devzero_bag)]
    out += [Case(f"file tips {k}", tips(k)) for k in ("fifo", "deep", "dev-zero", "invalid-utf8")]
    return out


def argument_cases(fa, ja) -> list[Case]:
    def ft(extra, cmd="identify", out_name="r.npz"):
        def build(d):
            _npz(d / "log.npz", fa)
            (d / "scene.toml").write_text(SCENE)
            return [cmd, str(d / "log.npz"), "--scene", str(d / "scene.toml"), "--out", str(d / out_name), *extra]

        return build

    def jl(extra):
        def build(d):
            arrays = dict(ja)
            arrays.pop("qd")
            _npz(d / "q.npz", arrays)
            return ["observe", str(d / "q.npz"), "--hand", "dlr_hand_ii", "--out", str(d / "r.npz"), "--method", "observer", *extra]

        return build

    bad_floats = ["1e300", "-1", "0", "nan", "inf", "-inf", "abc", "", "1e-320", "0x10"]
    out = []
    for v in bad_floats:
        tiny = v == "1e-320"  # a positive number, if a useless one: may be accepted
        out.append(Case(f"arg --joint-noise {v!r}", jl(["--joint-noise", v]), not tiny))
        out.append(Case(f"arg --cutoff {v!r}", jl(["--cutoff", v])))
        out.append(Case(f"arg landscape --span {v!r}", ft(["--span", v, "--resolution", "5"], "landscape", "p.png"), not tiny))
    for v in ["5000", "1", "0", "-3", "1e3", "abc", "100000000000000000000"]:
        out.append(Case(f"arg landscape --resolution {v!r}", ft(["--resolution", v], "landscape", "p.png")))
    for v in ["abc", "0,60", "1e400,60,0,60,0,60", "nan,1,2,3,4,5", "0;60;0;60;0;60;0", ",,,,", "0,60,90,60,180,60,0,0"]:
        out.append(Case(f"arg --u0 {v!r}", ft(["--u0", v])))
        out.append(Case(f"arg landscape --center {v!r}", ft(["--center", v, "--resolution", "5"], "landscape", "p.png")))
    for v in ["", ",", "thumb,thumb", "pinky", "thumb", "thumb,\udcff", "\x00", "thumb,index,middle,ring"]:
        out.append(Case(f"arg --fingers {v!r}", ft(["--fingers", v])))
    for v in ["1e300", "-1", "nan", "inf", "0.5,0.5"]:
        out.append(Case(f"arg observe --velocity-noise {v!r}", jl(["--velocity-noise", v])))
    out.append(Case("arg both noises", jl(["--joint-noise", "0.001", "--velocity-noise", "0.01"])))
    out.append(Case("arg --method bogus", jl(["--method", "bogus"])))
    out.append(Case("arg --topic for npz", jl(["--topic", "/js"])))
    out.append(Case("arg --hand unknown", lambda d: ["observe", "x.npz", "--hand", "nohand", "--out", str(d / "r.npz")]))
    out.append(
        Case(
            "arg --model missing",
            lambda d: ["observe", "x.npz", "--model", str(d / "nope.urdf"), "--tips", str(d / "t.toml"), "--out", str(d / "r.npz")],
        )
    )
    out.append(Case("arg no command", lambda d: []))
    out.append(Case("arg unknown command", lambda d: ["frobnicate"]))
    out.append(Case("arg unknown option", ft(["--frobnicate"])))
    for cmd in ("demo", "validate"):
        for v in ["1e300", "-1", "nan", "inf", "abc"]:
            out.append(Case(f"arg {cmd} --noise {v!r}", lambda d, cmd=cmd, v=v: [cmd, "--out", str(d / "o"), "--quick", "--noise", v]))
    out.append(Case("joint log in degrees, --no-plausibility-check", _degrees_flag(ja), False))
    # the result readers of view and plot
    for label, writer in [
        ("missing", lambda p: None),
        ("empty", lambda p: p.write_bytes(b"")),
        ("random", lambda p: p.write_bytes(np.random.default_rng(1).bytes(999))),
        ("a log, not a result", lambda p: _npz(p, fa)),
        (
            "result with NaN",
            lambda p: _npz(p, {"t": fa["t"], "finger_names": fa["finger_names"], "contact_point_tip": np.full((M, 3, 3), np.nan)}),
        ),
        ("result with strings", lambda p: _npz(p, {"t": fa["t"].astype(str), "finger_names": fa["finger_names"]})),
        ("fifo", lambda p: os.mkfifo(p)),
    ]:
        for cmd in ("view", "plot"):
            def build(d, writer=writer, cmd=cmd):
                p = d / "res.npz"
                writer(p)
                if cmd == "view":
                    return ["view", str(p), "--hand", "dlr_hand_ii", "--out", str(d / "v.html")]
                return ["plot", str(p), "--out", str(d / "plots")]

            out.append(Case(f"result {label} [{cmd}]", build, True))
    return out


def _degrees_flag(ja):
    def build(d):
        arrays = dict(ja)
        arrays["q"] = np.degrees(arrays["q"]) * 0 + arrays["q"]  # radians, but ask to skip the checks
        _npz(d / "q.npz", arrays)
        return [
            "observe",
            str(d / "q.npz"),
            "--hand",
            "dlr_hand_ii",
            "--out",
            str(d / "r.npz"),
            "--method",
            "observer",
            "--no-plausibility-check",
        ]

    return build


def output_cases(fa) -> list[Case]:
    """Existing outputs (sentinels) must survive every command without --overwrite, whatever the suffix."""
    out = []

    def with_sentinel(cmd, out_name, sentinel, extra=()):
        def build(d):
            _npz(d / "log.npz", fa)
            (d / "scene.toml").write_text(SCENE)
            ex = list(extra)
            if cmd == "landscape":
                ex += ["--resolution", "5", "--center", "0,60,90,60,180,60"]
            return [cmd, str(d / "log.npz"), "--scene", str(d / "scene.toml"), "--out", str(d / out_name), *ex]

        return Case(f"output {cmd} --out {out_name} with {sentinel} present", build, True, [sentinel])

    out.append(with_sentinel("identify", "r.npz", "r.npz"))
    out.append(with_sentinel("observe", "r.npz", "r.npz"))
    out.append(with_sentinel("landscape", "p.png", "p.png"))
    out.append(with_sentinel("landscape", "L", "L.png"))
    out.append(with_sentinel("landscape", "L.npz", "L.npz"))
    out.append(with_sentinel("landscape", "L.PNG", "L.PNG"))
    out.append(with_sentinel("identify", "log.npz", "log.npz"))  # the output is the input
    out.append(with_sentinel("identify", "scene.toml", "scene.toml"))

    def demo_into_file(d):
        (d / "o").write_text("sentinel")
        return ["demo", "--out", str(d / "o"), "--quick"]

    out.append(Case("output demo --out an existing file", demo_into_file, True, []))
    return out


# --------------------------------------------------------------------------------------------
# runner
# --------------------------------------------------------------------------------------------
class _Timeout(BaseException):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def run_case(case: Case, root: Path, timeout: float) -> tuple[str, str]:
    d = Path(tempfile.mkdtemp(dir=root, prefix="case."))
    try:
        argv = case.build(d)
    except Exception as exc:  # the case itself could not be built here (e.g. no mkfifo)
        return "skipped", f"{type(exc).__name__}: {exc}"
    before = {}
    for s in case.sentinels:
        p = d / s
        if not p.exists():
            p.write_bytes(b"sentinel " + s.encode())
        before[s] = p.read_bytes()
    existing = {p for p in d.rglob("*")} if d.exists() else set()
    err, outs = _io.StringIO(), _io.StringIO()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    t0 = time.time()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(outs):
            code = main(argv)
    except _Timeout:
        return "hang", f"no answer within {timeout:g} s"
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    except BaseException as exc:
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return "traceback", f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]} ({Path(tb.filename).name}:{tb.lineno})"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    elapsed = time.time() - t0
    for s, data in before.items():
        p = d / s
        if not p.exists() or p.read_bytes() != data:
            return "overwritten", f"{s} changed without --overwrite"
    lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("kincontact:")]
    if code == 2:
        new = {p for p in d.rglob("*")} - existing
        left = [p.name for p in new if p.suffix in (".npz", ".png", ".pdf", ".svg") or p.name.endswith(".tmp")]
        if left:
            return "overwritten", f"error but left {left} behind"
        errs = [ln for ln in lines if ln.startswith("kincontact: error:")]
        if len(errs) != 1:
            return "traceback", f"exit 2 without exactly one error line: {err.getvalue()[-300:]!r}"
        return "error", errs[0][len("kincontact: error: "):][:160]
    if code == 0:
        return ("accepted" if case.must_fail else "ok"), f"exit 0 in {elapsed:.1f} s"
    return "traceback", f"exit status {code}: {err.getvalue()[-300:]!r}"


def main_fuzz(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="keep the case folders here (default: a temporary folder, removed)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per input before it counts as a hang")
    ap.add_argument("--only", help="run the cases whose name contains this")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--verbose", action="store_true", help="print every case")
    a = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    all_cases = [c for c in cases() if a.only is None or a.only in c.name]
    if a.list:
        print("\n".join(c.name for c in all_cases))
        return 0
    print(header("fuzz the kincontact command line"))

    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(a.out) if a.out else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        counts: Counter = Counter()
        bad = []
        for i, c in enumerate(all_cases):
            kind, detail = run_case(c, root, a.timeout)
            counts[kind] += 1
            if kind not in ("error", "ok", "skipped") or a.verbose:
                bad.append(f"  {kind:11s} {c.name}: {detail}")
                if a.verbose or kind not in ("error", "ok", "skipped"):
                    print(bad[-1], flush=True)
            for p in root.rglob("*"):  # unreadable cases must not block the clean-up
                if not p.is_symlink():
                    try:
                        p.chmod(0o700 if p.is_dir() else 0o600)
                    except OSError:
                        pass
    print(f"\n{len(all_cases)} inputs in {time.time() - t0:.0f} s: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print(
        f"tracebacks {counts['traceback']}, hangs {counts['hang']}, overwritten "
        f"{counts['overwritten']}, accepted slips {counts['accepted']}"
    )
    return 1 if counts["traceback"] or counts["hang"] or counts["overwritten"] else 0


if __name__ == "__main__":
    raise SystemExit(main_fuzz())
