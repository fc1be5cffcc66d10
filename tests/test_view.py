"""kincontact view / plot: the geometry they draw, the files they write, and the page in a real browser."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kincontact.app.cli import main
from kincontact.app.resultplots import PLOT_FILES, STATE_COLORS, finger_states, load_result
from kincontact.app.view import (
    ViewOptions,
    ellipse_axes,
    finger_chains,
    tip_poses_from_contacts,
    tip_poses_from_log,
    view_data,
    write_view,
)
from kincontact.errors import InputError
from kincontact.hands.chain import ChainHand, dlr_hand_ii
from kincontact.io import save_arrays
from kincontact.logs import FingertipLog, JointLog
from kincontact.surfaces import Ellipsoid, direction_from_params


# ------------------------------------------------------------------------------------------------
# a result made from the hand's own kinematics (ground truth known, no estimator run)
# ------------------------------------------------------------------------------------------------
def joint_motion(hand, m=60, dt=0.05, seed=0):
    """A smooth joint trajectory ``q (m, nq)`` inside the hand's limits and its times."""
    rng = np.random.default_rng(seed)
    t = dt * np.arange(m)
    lo, hi = (hand.lower, hand.upper) if isinstance(hand, ChainHand) else (-0.3 * np.ones(hand.nq), 0.8 * np.ones(hand.nq))
    mid, amp = 0.5 * (lo + hi), 0.2 * (hi - lo)
    ph = rng.uniform(0, 2 * np.pi, hand.nq)
    return t, mid + amp * np.sin(0.7 * t[:, None] + ph)


def synthetic_result(hand, t, q, consistent=None, seed=0):
    """RESULT arrays for contacts at drifting chart parameters on the hand's tips at joint angles q."""
    rng = np.random.default_rng(seed)
    m, n = len(t), hand.n
    R, p = hand.tip_poses(q)
    u = np.stack([np.broadcast_to(rng.uniform(-1, 1, n), (m, n)) + 0.2 * np.sin(t)[:, None],
                  np.broadcast_to(rng.uniform(0.6, 1.4, n), (m, n)) + 0.1 * np.cos(t)[:, None]], axis=-1)
    s = direction_from_params(u)
    cpt = np.stack([hand.surfaces[i].point(s[:, i]) for i in range(n)], axis=1)
    nt = np.stack([hand.surfaces[i].normal(cpt[:, i]) for i in range(n)], axis=1)
    nt /= np.linalg.norm(nt, axis=-1, keepdims=True)
    cov = np.empty((m, n, 3, 3))
    for i in range(n):
        e = np.linalg.svd(np.eye(3) - nt[:, i, :, None] * nt[:, i, None, :])[0][..., :2]  # tangent basis
        cov[:, i] = 1e-6 * (e[..., :1] @ np.swapaxes(e[..., :1], -1, -2) + 0.3 * e[..., 1:] @ np.swapaxes(e[..., 1:], -1, -2))
    cons = np.ones((m, n), bool) if consistent is None else consistent
    return {
        "finger_names": np.array(hand.finger_names),
        "t": t,
        "s": s,
        "u": u,
        "contact_point_tip": cpt,
        "contact_point_world": np.einsum("mnij,mnj->mni", R, cpt) + p,
        "normal_world": np.einsum("mnij,mnj->mni", R, nt),
        "point_cov_tip": cov,
        "object_lin_vel": 0.01 * np.stack([np.sin(t), np.cos(t), 0 * t], -1),
        "object_ang_vel": 0.3 * np.stack([0 * t, np.sin(t), np.cos(t)], -1),
        "consistent": cons,
        "inconsistency": rng.uniform(0, 2, (m, n)),
        "iterations": np.ones(m, int),
        "curvature": np.full((m, n), 1 / 0.035),
        "chi2": np.ones(m),
        "cycle_time": np.full(m, 1e-4),
    }


@pytest.fixture(scope="module")
def dlr_case(tmp_path_factory):
    hand = dlr_hand_ii()
    t, q = joint_motion(hand)
    d = tmp_path_factory.mktemp("view")
    res = synthetic_result(hand, t, q)
    save_arrays(d / "result.npz", res)
    save_arrays(d / "log.npz", {"t": t, "joint_names": np.array(hand.joint_names), "q": q})
    return hand, t, q, res, d


# ------------------------------------------------------------------------------------------------
# geometry
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("level", [0.5, 0.95])
def test_ellipse_contains_the_point_as_often_as_it_claims(level):
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 2))
    C = A @ A.T * 1e-6 + 1e-16 * np.eye(3)  # a point error in a plane (tip tangent plane), mm scale
    ax = ellipse_axes(C, level)  # (2, 3)
    assert np.all(np.linalg.norm(ax, axis=-1) > 0)
    x = rng.multivariate_normal(np.zeros(3), C, size=40000)
    coef = np.linalg.lstsq(ax.T, x.T, rcond=None)[0]  # coordinates in the semi-axes
    inside = np.mean(np.sum(coef**2, axis=0) <= 1.0)
    assert abs(inside - level) < 0.01
    with pytest.raises(InputError):
        ellipse_axes(C, 1.0)


def test_tip_poses_from_contacts_put_the_contact_on_the_estimate(dlr_case):
    hand, t, q, res, _ = dlr_case
    R_true, p_true = hand.tip_poses(q)
    R, p = tip_poses_from_contacts(hand.surfaces, res)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    # sphere tips centred at the frame origin: the placed tip is the true one
    assert np.abs(p - p_true).max() < 1e-12
    # any surface: contact point and normal land on the world estimate
    surf = Ellipsoid([0.012, 0.009, 0.015])
    res2 = synthetic_result(ChainHand([replace(f, surface=surf) for f in hand.fingers]), t, q)
    R2, p2 = tip_poses_from_contacts([surf] * 3, res2)
    cw = np.einsum("mnij,mnj->mni", R2, res2["contact_point_tip"]) + p2
    assert np.abs(cw - res2["contact_point_world"]).max() < 1e-12
    nt = surf.normal(res2["contact_point_tip"])
    nw = np.einsum("mnij,mnj->mni", R2, nt / np.linalg.norm(nt, axis=-1, keepdims=True))
    assert np.abs(nw - res2["normal_world"]).max() < 1e-9


def true_axes(hand: ChainHand, q):
    """Joint origins and axes (world) of every finger from the chain's own description (one sample)."""
    qa = hand.full_q(q)
    out, col = [], 0
    for f in hand.fingers:
        R, p, axes = f.base_rot, f.base_pos, []
        for j in f.joints:
            p = p + R @ j.origin_pos
            R = R @ j.origin_rot
            axes.append((p.copy(), R @ j.axis))
            c, s = np.cos(qa[col]), np.sin(qa[col])
            k = j.axis / np.linalg.norm(j.axis)
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            R = R @ (np.eye(3) + s * K + (1 - c) * K @ K)
            col += 1
        out.append(axes)
    return out


def test_finger_chains_follow_the_joints():
    hand = ChainHand([replace(f, couplings=()) for f in dlr_hand_ii().fingers])  # every joint its own column
    t, q = joint_motion(hand, m=5)
    chains = finger_chains(hand, q)
    R, p = hand.tip_poses(q)
    for k in range(len(t)):
        for i, axes in enumerate(true_axes(hand, q[k])):
            ch = chains[i][k]
            assert ch.shape == (len(axes) + 1, 3)
            assert np.abs(ch[-1] - p[k, i]).max() < 1e-12  # ends at the tip
            # base to tip: each point lies on the matching joint's axis, the knuckle at the finger base
            for pt, (o, a) in zip(ch[:-1], axes, strict=True):
                assert np.linalg.norm(np.cross(pt - o, a)) < 1e-9
            assert np.abs(ch[0] - hand.fingers[i].base_pos).max() < 1e-9


def test_finger_chains_agree_across_backends():
    pytest.importorskip("pinocchio")
    pytest.importorskip("mujoco")
    from kincontact.hands.models import load_hand

    hp, hm = load_hand("allegro_right", backend="pinocchio"), load_hand("allegro_right", backend="mujoco")
    _, q = joint_motion(hp, m=4)
    for a, b in zip(finger_chains(hp, q), finger_chains(hm, q), strict=True):
        assert a.shape == (4, 5, 3)  # four joints and the tip per Allegro finger
        assert np.abs(a - b).max() < 1e-12


def test_tip_poses_from_log(dlr_case):
    hand, t, q, res, _ = dlr_case
    # a denser log than the result: angles interpolated
    tl = np.linspace(t[0], t[-1], 4 * len(t) - 3)
    ql = np.stack([np.interp(tl, t, q[:, j]) for j in range(hand.nq)], -1)
    log = JointLog(tl, hand.joint_names, ql)
    R, p, chains = tip_poses_from_log(hand, log, t[::3], ["index_tip", "thumb_tip"])
    R0, p0 = hand.tip_poses(q[::3])
    assert np.abs(p - p0[:, [1, 0]]).max() < 1e-12 and np.abs(R - R0[:, [1, 0]]).max() < 1e-12
    assert len(chains) == 2 and np.abs(chains[0][:, -1] - p0[:, 1]).max() < 1e-12
    Ra, pa = hand.tip_poses(q)
    flog = FingertipLog(t, pa, Ra, np.zeros_like(pa), np.zeros_like(pa), hand.finger_names)
    R2, p2, ch2 = tip_poses_from_log(hand, flog, t[:-1] + 0.01, ["middle_tip"])  # the nearest sample's pose
    assert ch2 is None and np.abs(p2[:, 0] - pa[:-1, 2]).max() < 1e-12 and np.abs(R2[:, 0] - Ra[:-1, 2]).max() < 1e-12
    with pytest.raises(InputError, match="covers"):
        tip_poses_from_log(hand, log, t + 1.0, ["index_tip"])
    with pytest.raises(InputError, match="missing"):
        tip_poses_from_log(hand, JointLog(tl, tuple(f"x{j}" for j in range(hand.nq)), ql), t, ["index_tip"])


def test_states_and_result_checks(dlr_case, tmp_path):
    hand, t, q, res, d = dlr_case
    r = load_result(d / "result.npz")
    assert set(res) == set(r)
    cons = np.ones((len(t), 3), bool)
    cons[5:9, 1] = False
    inc = np.ones_like(cons)
    inc[20:, 2] = False
    assert np.array_equal(finger_states({"consistent": cons}), np.where(cons, 1, 2))
    st = finger_states({"consistent": cons, "in_contact": inc})
    assert (st[20:, 2] == 0).all() and (st[5:9, 1] == 2).all() and (st[:5] == 1).all()
    bad = dict(res)
    bad["point_cov_tip"] = bad["point_cov_tip"][:, :2]
    save_arrays(tmp_path / "bad.npz", bad)
    with pytest.raises(InputError, match="point_cov_tip"):
        load_result(tmp_path / "bad.npz")
    del bad["normal_world"]
    save_arrays(tmp_path / "bad2.npz", bad, overwrite=True)
    with pytest.raises(InputError, match="missing normal_world"):
        load_result(tmp_path / "bad2.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not a readable"):
        load_result(tmp_path / "text.npz")


def test_view_data_subsamples_and_refuses_other_hands(dlr_case, tmp_path):
    hand, t, q, res, _ = dlr_case
    data = view_data(res, hand, None, ViewOptions(max_frames=25))
    assert len(data["t"]) == 25 and data["t"][0] == round(t[0], 4) and data["t"][-1] == round(t[-1], 4)
    assert data["chains"] is None and data["samples"] == len(t)
    # a sample without covariance and a single-sample result still make a page (no NaN in its JSON)
    bad = dict(res)
    bad["point_cov_tip"] = res["point_cov_tip"].copy()
    bad["point_cov_tip"][3, 1] = np.nan
    data = view_data(bad, hand)
    assert data["std_mm"][3][1] == -1 and data["std_mm"][3][0] > 0
    one = {k: (v[:1] if k != "finger_names" and isinstance(v, np.ndarray) and v.shape[:1] == (len(t),) else v) for k, v in res.items()}
    assert write_view(tmp_path / "one.html", view_data(one, hand)).stat().st_size > 0
    other = ChainHand([replace(f, name=f.name + "x", tip_name=None) for f in hand.fingers])
    with pytest.raises(InputError, match="not fingers of the hand"):
        view_data(res, other)


# ------------------------------------------------------------------------------------------------
# files and the command line
# ------------------------------------------------------------------------------------------------
def test_cli_view_and_plot(dlr_case, tmp_path, capsys):
    hand, t, q, res, d = dlr_case
    out = tmp_path / "view.html"
    assert main(["view", str(d / "result.npz"), "--hand", "dlr_hand_ii", "--log", str(d / "log.npz"), "--out", str(out)]) == 0
    page = out.read_text()
    assert "<script src" not in page and not re.search(r"https?://", page)  # nothing to fetch
    assert main(["view", str(d / "result.npz"), "--hand", "dlr_hand_ii", "--out", str(out)]) == 2  # no overwrite
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main(["view", str(d / "log.npz"), "--hand", "dlr_hand_ii", "--out", str(tmp_path / "v2.html")]) == 2
    assert "not a result file" in capsys.readouterr().err
    assert main(["view", str(d / "result.npz"), "--hand", "dlr_hand_ii", "--topic", "x", "--out", str(tmp_path / "v3.html")]) == 2
    assert main(["plot", str(d / "result.npz"), "--out", str(tmp_path / "plots")]) == 0
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(PLOT_FILES)
    assert main(["plot", str(d / "result.npz"), "--out", str(tmp_path / "plots")]) == 2  # no overwrite
    assert "exists; pass --overwrite" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------
# the page in a real (headless) browser
# ------------------------------------------------------------------------------------------------
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BACKGROUND = np.array([0xFB, 0xFB, 0xFB]) / 255


def screenshot(html: Path, png: Path, size=(1000, 700), frame: int | None = None) -> str:
    """Render ``html`` in headless Chromium into ``png``; returns the browser's console lines."""
    with tempfile.TemporaryDirectory() as prof:
        url = html.resolve().as_uri() + ("" if frame is None else f"#frame={frame}")
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars",
               f"--user-data-dir={prof}", "--enable-logging=stderr", "--v=0", f"--window-size={size[0]},{size[1]}",
               f"--screenshot={png}", url]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env={**os.environ, "HOME": prof})
    assert png.is_file(), f"no screenshot: {r.stderr[-2000:]}"
    return "\n".join(line for line in r.stderr.splitlines() if ":CONSOLE" in line or "Uncaught" in line)


def colour_pixels(img, hex_colour: str, tol: float = 0.06) -> int:
    c = np.array([int(hex_colour[k : k + 2], 16) for k in (1, 3, 5)]) / 255
    return int(np.sum(np.all(np.abs(img[..., :3] - c) < tol, axis=-1)))


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium) - the browser test needs it")
def test_view_in_headless_chromium(dlr_case, tmp_path):
    import matplotlib.image as mpimg

    hand, t, q, res, d = dlr_case
    # the test's own check works: a page with a script error is caught
    (tmp_path / "broken.html").write_text("<html><body><script>undefined_function();</script></body></html>")
    assert "Uncaught" in screenshot(tmp_path / "broken.html", tmp_path / "broken.png", (300, 200))

    html = write_view(tmp_path / "view.html", view_data(res, hand, JointLog(t, hand.joint_names, q)))
    png = tmp_path / "view.png"
    console = screenshot(html, png, frame=len(t) // 2)
    assert console == "", f"console messages: {console}"
    img = mpimg.imread(png)
    assert img.shape[:2] == (700, 1000)
    drawn = np.mean(np.any(np.abs(img[..., :3] - BACKGROUND) > 0.05, axis=-1))
    assert 0.02 < drawn < 0.8, f"{drawn:.1%} of the pixels drawn"  # about 4 % here
    green, orange = colour_pixels(img, STATE_COLORS[1]), colour_pixels(img, STATE_COLORS[2])
    assert green > 150 and orange == 0  # every finger consistent: green marks (about 90 pixels a finger), no orange
    # the hand's links (grey chains) are there
    assert colour_pixels(img, "#6d6d6d", 0.03) > 1000  # about 2500 here
    # the time slider moves the hand: another sample draws another picture
    assert screenshot(html, tmp_path / "last.png", frame=len(t) - 1) == ""
    changed = np.mean(np.any(np.abs(mpimg.imread(tmp_path / "last.png")[..., :3] - img[..., :3]) > 0.05, axis=-1))
    assert changed > 0.002, f"{changed:.2%} of the pixels changed"  # about 2.4 % here; 0 for the same sample

    # a finger left out: its marks turn orange
    cons = np.ones((len(t), 3), bool)
    cons[:, 1] = False
    html2 = write_view(tmp_path / "view2.html", view_data(synthetic_result(hand, t, q, cons), hand, None))
    console = screenshot(html2, tmp_path / "view2.png", frame=0)
    assert console == "", f"console messages: {console}"
    img2 = mpimg.imread(tmp_path / "view2.png")
    assert colour_pixels(img2, STATE_COLORS[2]) > 50 and colour_pixels(img2, STATE_COLORS[1]) > 100


# ------------------------------------------------------------------------------------------------
# link geometry of a model (MuJoCo backend): Menagerie-style test hand with boxes, a mesh and capsule tips
# ------------------------------------------------------------------------------------------------
CAPSULE_HAND = Path(__file__).parent / "data" / "hands" / "capsule_hand" / "tips.toml"


@pytest.fixture(scope="module")
def capsule_case():
    pytest.importorskip("mujoco")
    from kincontact.hands.models import load_hand

    hand = load_hand(tips=CAPSULE_HAND, backend="mujoco")
    t = 0.05 * np.arange(40)
    lo, hi = hand.model.jnt_range[[hand.model.joint(j).id for j in hand.joint_names]].T  # the model's joint limits
    q = 0.5 * (lo + hi) + 0.2 * (hi - lo) * np.sin(0.7 * t[:, None] + np.arange(hand.nq))
    return hand, t, q


def test_link_geometry_holds_the_tip_capsules_and_the_boxes(capsule_case):
    """Every capsule fingertip (read by the adapter as the tip surface, its frame moved to the capsule's
    centre) is one of the link capsules (read from MuJoCo's posed geoms), at every sample; every box geom
    is a link box with its size; the mesh is a box too; the floor plane (on the world body) is not a link."""
    import mujoco

    hand, t, q = capsule_case
    g = hand.link_geometry(q)
    a, b, r, box = g["a"], g["b"], g["r"], g["box"]
    m, T = hand.model, mujoco.mjtGeom
    on_hand = [k for k in range(m.ngeom) if m.geom_bodyid[k] != 0]
    kinds = [int(m.geom_type[k]) for k in on_hand]
    assert int(T.mjGEOM_PLANE) in [int(x) for x in m.geom_type] and int(T.mjGEOM_PLANE) not in kinds
    n_caps = kinds.count(int(T.mjGEOM_CAPSULE))
    n_box = kinds.count(int(T.mjGEOM_BOX)) + kinds.count(int(T.mjGEOM_MESH))
    assert n_caps == hand.n and kinds.count(int(T.mjGEOM_MESH)) == 1
    assert a.shape == b.shape == (len(t), n_caps, 3) and r.shape == (n_caps,) and box.shape == (len(t), n_box, 8, 3)
    R, p = hand.tip_poses(q)
    for i, s in enumerate(hand.surfaces):
        assert type(s).__name__ == "Capsule"
        mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=-1)
        match = (np.abs(r - s.radius) < 1e-12) & np.all(np.linalg.norm(mid - p[:, i, None], axis=-1) < 1e-9, axis=0)
        assert match.sum() == 1, (hand.finger_names[i], match.sum())
        np.testing.assert_allclose(half[:, match][:, 0], s.half_length, atol=1e-12)
    # the boxes: their edges have the lengths of the geoms' sizes, in the geoms' order
    sizes = [np.sort(2 * m.geom_size[k]) for k in on_hand if int(m.geom_type[k]) == int(T.mjGEOM_BOX)]
    edges = [np.sort([np.linalg.norm(bx[1] - bx[0]), np.linalg.norm(bx[2] - bx[0]), np.linalg.norm(bx[4] - bx[0])]) for bx in box[7]]
    boxes = [e for e, k in zip(edges, [k for k in on_hand if int(m.geom_type[k]) != int(T.mjGEOM_CAPSULE)])
             if int(m.geom_type[k]) == int(T.mjGEOM_BOX)]
    np.testing.assert_allclose(boxes, sizes, atol=1e-12)


def test_view_data_carries_the_links_with_a_joint_log(capsule_case):
    hand, t, q = capsule_case
    res = synthetic_result(hand, t, q)
    with_log = view_data(res, hand, JointLog(t, hand.joint_names, q))
    G = len(with_log["links"]["r"])
    assert np.shape(with_log["links"]["ab"]) == (len(t), G, 2, 3) and G == hand.n
    assert np.shape(with_log["links"]["box"])[:1] == (len(t),) and np.shape(with_log["links"]["box"])[2:] == (8, 3)
    assert view_data(res, hand, None)["links"] is None  # no log: no hand pose, no links


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium) - the browser test needs it")
def test_links_in_headless_chromium(capsule_case, tmp_path):
    import matplotlib.image as mpimg

    hand, t, q = capsule_case
    data = view_data(synthetic_result(hand, t, q), hand, JointLog(t, hand.joint_names, q))
    drawn = {}
    for key, d in (("links", data), ("none", {**data, "links": None})):
        html = write_view(tmp_path / f"{key}.html", d)
        console = screenshot(html, tmp_path / f"{key}.png", frame=0)
        assert console == "", f"console messages: {console}"
        img = mpimg.imread(tmp_path / f"{key}.png")
        drawn[key] = np.mean(np.any(np.abs(img[..., :3] - BACKGROUND) > 0.05, axis=-1))
    assert drawn["links"] > drawn["none"] + 0.01, drawn  # the links cover pixels the tips and contacts do not
