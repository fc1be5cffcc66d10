"""A 3-D view of a ``RESULT.npz`` as one self-contained HTML file (``kincontact view``).

The page (:func:`write_view`) draws, for every sample on a time slider: the fingertip surfaces posed in
the world, the fingers as lines between their joint axes and the palm between the finger bases, the
model's link geometry where the backend gives it (:func:`links_from_log`: capsules and boxes), the
contact points with their 95 % uncertainty ellipses (from ``point_cov_tip``) and their paths, the
contact normals, the contact polygon and the object twist (arrows at the polygon's centroid), each
finger coloured by its state (:func:`kincontact.app.resultplots.finger_states`: grey not in contact, green
consistent, orange inconsistent). It needs no library and no network: the renderer is about 170 lines of
plain JavaScript on a 2-D canvas (no WebGL), embedded with the data, so the file opens offline in any
browser and in headless browsers without a GPU.

Where the tips are: the result holds each contact in tip and in world coordinates but not the tip
poses. With the log the result came from (``log=``: a joint log, whose angles the hand turns into tip
poses and finger chains, or a fingertip log) the view shows the hand as it moved. Without it each tip is
placed from its contact alone (:func:`tip_poses_from_contacts`): the surface touches the estimated world
contact point with the estimated normal, its spin about the normal is unknown, and no finger chains are
drawn.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..hands.base import Hand
from ..rotations import min_rotation
from .resultplots import STATE_COLORS, STATE_NAMES, finger_states, load_result

if TYPE_CHECKING:
    from ..logs import FingertipLog, JointLog
    from ..surfaces import Surface

__all__ = [
    "ViewOptions",
    "render_view",
    "view_data",
    "write_view",
    "tip_poses_from_contacts",
    "tip_poses_from_log",
    "finger_chains",
    "links_from_log",
    "ellipse_axes",
]

@dataclass(frozen=True)
class ViewOptions:
    """What the 3-D view shows and how densely."""

    level: float = 0.95
    """Probability of the drawn uncertainty ellipses (2-D, in the plane of the covariance's two largest axes)."""
    max_frames: int = 400
    """At most this many samples on the time slider (evenly spaced; longer results are subsampled)."""
    surface_resolution: int = 12
    """Tip surfaces are drawn as a grid of this many colatitude rings times twice as many meridians."""
    normal_length: float | None = None
    """Length of the drawn normals (m); None: 1.5 times the largest tip radius."""
    title: str | None = None
    """Page title; None: the result file's name."""


# ------------------------------------------------------------------------------------------------
# geometry
# ------------------------------------------------------------------------------------------------
def ellipse_axes(cov: np.ndarray, level: float = 0.95) -> np.ndarray:
    """Semi-axes ``(..., 2, 3)`` of the ``level`` uncertainty ellipse of 3-D point covariances ``cov (..., 3, 3)``.

    The ellipse lies in the plane of the two largest principal axes (the contact covariance is that of a
    point on a surface: nearly singular along the normal); a point with Gaussian error in that plane lies
    inside ``{c + cos(θ) a1 + sin(θ) a2}`` with probability ``level``. Units: those of ``sqrt(cov)``.
    """
    if not 0 < level < 1:
        raise InputError(f"level: expected a probability in (0, 1), got {level!r}")
    cov = np.asarray(cov, dtype=float)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    k = np.sqrt(-2.0 * np.log1p(-level))  # chi-square(2) quantile, closed form
    sd = np.sqrt(np.clip(w[..., 1:], 0, None))  # two largest, ascending
    return np.swapaxes(V[..., :, 1:] * (k * sd)[..., None, :], -1, -2)[..., ::-1, :]


def tip_poses_from_contacts(surfaces: Sequence[Surface], result: dict) -> tuple[np.ndarray, np.ndarray]:
    """Tip poses ``R_world_tip (m, n, 3, 3)``, ``p_world_tip (m, n, 3)`` (m) completed from the contacts alone.

    Each tip is turned by the least rotation that takes its outward normal at ``contact_point_tip`` to
    ``normal_world`` and moved so that the contact point lands on ``contact_point_world``. The rotation
    about the normal is not observable from a result file; for a sphere tip centred at its frame origin
    the posed surface is nevertheless exact.
    """
    cpt, cpw, nw = result["contact_point_tip"], result["contact_point_world"], result["normal_world"]
    if len(surfaces) != cpt.shape[1]:
        raise InputError(f"tip_poses_from_contacts: {len(surfaces)} surfaces for {cpt.shape[1]} fingers")
    nt = np.stack([surf.normal(cpt[:, i]) for i, surf in enumerate(surfaces)], axis=1)
    nt = nt / np.linalg.norm(nt, axis=-1, keepdims=True)
    nw = nw / np.linalg.norm(nw, axis=-1, keepdims=True)
    R = min_rotation(nt, nw)
    p = cpw - np.einsum("...ij,...j->...i", R, cpt)
    return R, p


def _axis_lines(hand: Hand, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint axes seen from each tip: unit axes ``a (m, n, nq, 3)``, the axis points nearest the tip
    ``o (m, n, nq, 3)``, ``|ω|² (m, n, nq)`` of the columns and the tip positions ``(m, n, 3)``.

    Column ``j`` of a ``LOCAL_WORLD_ALIGNED`` tip Jacobian is ``(ω × (p_tip − o), ω)`` for a revolute joint
    with axis ``ω`` through ``o``, so ``o = p_tip + ω × v / |ω|²`` is the axis point nearest the tip.
    """
    _R, p = hand.tip_poses(q)
    J = hand.tip_jacobians(q)  # (m, n, 6, nq)
    v, w = np.swapaxes(J[..., :3, :], -1, -2), np.swapaxes(J[..., 3:, :], -1, -2)  # (m, n, nq, 3)
    w2 = np.sum(w * w, axis=-1)
    safe = np.where(w2 > 1e-12, w2, 1.0)
    a = w / np.sqrt(safe)[..., None]
    o = p[..., None, :] + np.cross(w, v) / safe[..., None]
    return a, o, w2, p


def finger_chains(hand: Hand, q: np.ndarray) -> list[np.ndarray]:
    """Points along each finger, base to tip, ``(m, k_i + 1, 3)`` world (m), for joint angles ``q (m, nq)``.

    Computed from the tip Jacobians alone, so it works for every backend (:func:`_axis_lines` gives each
    joint's axis line). The joints of a finger are ordered base to tip by which axes move when a joint
    turns (a joint moves the axes after it, never those before), found once at the first sample. Each
    joint is drawn at the foot of the common perpendicular with the next joint's axis (the intersection
    for a two-axis knuckle), or at the axis point nearest the tip when the axes are parallel or it is the
    last joint; the tip origin ends the chain. Prismatic joints (no angular part) are skipped; a coupled
    pair shares one column and is drawn as one joint (on the line through the pair's weighted mean).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    a, o, w2, p = _axis_lines(hand, q)
    # which joint moves which axis line (Plücker coordinates a, o × a), at the first sample
    h = 1e-4
    a0, o0, _, _ = _axis_lines(hand, q[:1])
    moved = np.zeros((hand.n, hand.nq, hand.nq), dtype=bool)  # [finger, j, k]: turning j moves axis k
    for j in range(hand.nq):
        dq = np.zeros(hand.nq)
        dq[j] = h
        a1, o1, _, _ = _axis_lines(hand, q[:1] + dq)
        da = np.linalg.norm(a1[0] - a0[0], axis=-1)
        dm = np.linalg.norm(np.cross(o1[0], a1[0]) - np.cross(o0[0], a0[0]), axis=-1)
        moved[:, j, :] = (da + dm) > 1e-9 * h / 1e-4
    chains = []
    for i in range(hand.n):
        cols = [j for j in range(hand.nq) if np.all(w2[:, i, j] > 1e-12)]
        pt = p[:, i]
        if not cols:
            chains.append(pt[:, None, :])
            continue
        before = {k: sum(moved[i, j, k] for j in cols if j != k) for k in cols}
        cols.sort(key=lambda k: before[k])  # base first: moved by the fewest other joints
        ai, oi = a[:, i, cols], o[:, i, cols]
        pts = oi.copy()
        for k in range(len(cols) - 1):
            a1, a2, d = ai[:, k], ai[:, k + 1], oi[:, k + 1] - oi[:, k]
            c = np.sum(a1 * a2, axis=-1)
            den = 1.0 - c * c
            ok = den > 1e-4  # not parallel
            s = (np.sum(d * a1, axis=-1) - c * np.sum(d * a2, axis=-1)) / np.where(ok, den, 1.0)
            pts[:, k] = np.where(ok[:, None], oi[:, k] + s[:, None] * a1, oi[:, k])
        chains.append(np.concatenate([pts, pt[:, None, :]], axis=1))
    return chains


def _angles_at(hand: Hand, log: JointLog, t: np.ndarray) -> np.ndarray:
    """The hand's joint angles ``(m, nq)`` at times ``t (m,)`` s, interpolated linearly in the joint log."""
    idx = [log.joint_names.index(j) for j in hand.joint_names]
    qs = log.q[:, idx]
    return np.stack([np.interp(t, np.asarray(log.t, dtype=float), qs[:, j]) for j in range(qs.shape[1])], axis=-1)


def links_from_log(hand: Hand, log: JointLog | FingertipLog | None, t: np.ndarray) -> dict | None:
    """The hand's link geometry at times ``t (m,)`` s, if the hand's model gives it (backends with a
    ``link_geometry(q)`` method: MuJoCo, :meth:`kincontact.hands.adapters.mujoco_hand.MujocoHand.link_geometry`)
    and ``log`` is the joint log; else None."""
    from ..logs import JointLog

    geometry = getattr(hand, "link_geometry", None)
    if geometry is None or not isinstance(log, JointLog):
        return None
    g = geometry(_angles_at(hand, log, np.asarray(t, dtype=float)))
    return g if len(g["r"]) or g["box"].shape[1] else None


def tip_poses_from_log(
    hand: Hand, log: JointLog | FingertipLog, t: np.ndarray, fingers: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray] | None]:
    """Tip poses of ``fingers`` at times ``t (m,)`` s from the log a result came from, and finger chains.

    ``log``: a :class:`~kincontact.logs.JointLog` (angles interpolated linearly at ``t``, poses and chains
    from ``hand``: :func:`finger_chains`) or a :class:`~kincontact.logs.FingertipLog` (the nearest sample's
    poses; no chains). Returns ``R (m, n, 3, 3)``, ``p (m, n, 3)`` (m) and the chains (or None).
    Raises :class:`~kincontact.errors.InputError` if the log does not cover ``t`` or lacks a finger / joint.
    """
    from ..logs import FingertipLog, JointLog

    t = np.asarray(t, dtype=float)
    tl = np.asarray(log.t, dtype=float)
    span = max(float(tl[-1] - tl[0]), 1e-9)
    if t[0] < tl[0] - 1e-6 * span or t[-1] > tl[-1] + 1e-6 * span:
        raise InputError(
            f"--log: the log covers {tl[0]:.3f}..{tl[-1]:.3f} s, the result {t[0]:.3f}..{t[-1]:.3f} s; give the log the result came from"
        )
    fingers = list(fingers)
    if isinstance(log, FingertipLog):
        missing = [f for f in fingers if f not in log.finger_names]
        if missing:
            raise InputError(f"--log: finger(s) {missing} of the result are not in the log (it has {list(log.finger_names)})")
        sel = log.select(fingers)
        k = np.clip(np.searchsorted(tl, t), 1, len(tl) - 1) if len(tl) > 1 else np.zeros(len(t), int)
        if len(tl) > 1:
            k = np.where(np.abs(tl[k - 1] - t) <= np.abs(tl[k] - t), k - 1, k)
        return sel.tip_rot[k], sel.tip_pos[k], None
    if not isinstance(log, JointLog):
        raise InputError(f"--log: expected a joint log or a fingertip log, got {type(log).__name__}")
    missing = [j for j in hand.joint_names if j not in log.joint_names]
    if missing:
        raise InputError(f"--log: joints of the hand missing from the log: {missing} (log has {list(log.joint_names)})")
    missing = [f for f in fingers if f not in hand.finger_names]
    if missing:
        raise InputError(f"finger(s) {missing} of the result are not fingers of the hand ({', '.join(hand.finger_names)})")
    q = _angles_at(hand, log, t)
    R, p = hand.tip_poses(q)
    fi = [hand.finger_names.index(f) for f in fingers]
    chains = finger_chains(hand, q)
    return R[:, fi], p[:, fi], [chains[i] for i in fi]


def _surface_mesh(surface: Surface, rings: int) -> tuple[np.ndarray, list[list[int]]]:
    """Vertices ``(k, 3)`` (tip coordinates, m) and quads of a surface over a (colatitude, longitude) grid."""
    from ..surfaces import direction_from_params

    rings = max(int(rings), 3)
    col = np.linspace(0, np.pi, rings + 1)
    lon = np.linspace(0, 2 * np.pi, 2 * rings, endpoint=False)
    L, C = np.meshgrid(lon, col)
    verts = surface.point(direction_from_params(np.stack([L, C], axis=-1))).reshape(-1, 3)
    nl = len(lon)
    quads = [[r * nl + j, r * nl + (j + 1) % nl, (r + 1) * nl + (j + 1) % nl, (r + 1) * nl + j] for r in range(rings) for j in range(nl)]
    return verts, quads


# ------------------------------------------------------------------------------------------------
# page data
# ------------------------------------------------------------------------------------------------
def _r(x, digits: int = 6) -> list:
    """A rounded nested list (JSON size); non-finite entries (nothing to draw) become 0."""
    return np.round(np.nan_to_num(np.asarray(x, dtype=float), nan=0.0, posinf=0.0, neginf=0.0), digits).tolist()


def view_data(result: dict, hand: Hand, log: JointLog | FingertipLog | None = None, options: ViewOptions | None = None) -> dict:
    """The JSON-ready content of the view: everything :func:`write_view` draws, world coordinates (m).

    ``result``: from :func:`kincontact.app.resultplots.load_result`; its fingers must be fingers of ``hand``
    (whose surfaces are drawn); ``log``: optional source log (:func:`tip_poses_from_log`).
    """
    opt = options or ViewOptions()
    if not (isinstance(opt.max_frames, int) and opt.max_frames >= 1):
        raise InputError(f"max_frames: expected a positive integer, got {opt.max_frames!r}")
    names = [str(x) for x in result["finger_names"]]
    missing = [f for f in names if f not in hand.finger_names]
    if missing:
        raise InputError(
            f"finger(s) {missing} of the result are not fingers of the hand "
            f"({', '.join(hand.finger_names)}); give the hand the result came from"
        )
    surfaces = [hand.surfaces[hand.finger_names.index(f)] for f in names]
    m, n = result["contact_point_world"].shape[:2]
    keep = np.unique(np.linspace(0, m - 1, min(m, opt.max_frames)).round().astype(int))
    sub = {
        k: (v[keep] if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == m and k != "finger_names" else v)
        for k, v in result.items()
    }
    t = np.asarray(sub["t"], dtype=float)
    if log is not None:
        R, p, chains = tip_poses_from_log(hand, log, t, names)
        links = links_from_log(hand, log, t)
        placed = "from the log"
    else:
        R, p = tip_poses_from_contacts(surfaces, sub)
        chains = links = None
        placed = "from the contacts (no --log: spin about the normal unknown, no finger chains)"
    cw, nw = sub["contact_point_world"], sub["normal_world"]
    nw = nw / np.linalg.norm(nw, axis=-1, keepdims=True)
    cov = np.asarray(sub["point_cov_tip"], dtype=float)
    known = np.all(np.isfinite(cov), axis=(-1, -2))  # a non-finite covariance: no ellipse, std "n/a"
    cov_w = np.einsum("...ij,...jk,...lk->...il", R, np.where(known[..., None, None], cov, 0.0), R)
    axes = ellipse_axes(cov_w, opt.level)
    std_mm = np.sqrt(np.clip(np.linalg.eigvalsh(0.5 * (cov_w + np.swapaxes(cov_w, -1, -2)))[..., -1], 0, None)) * 1e3
    std_mm = np.where(known, std_mm, -1.0)
    state = finger_states(sub)
    radius = max(float(np.max(np.linalg.norm(_surface_mesh(s, 6)[0], axis=-1))) for s in surfaces)
    nlen = opt.normal_length if opt.normal_length is not None else 1.5 * radius
    # the object twist at the centroid of the contacts in touch (linear part moved there from the world origin)
    touching = state > 0
    cnt = np.maximum(touching.sum(axis=1), 1)
    centroid = np.where(touching.any(axis=1, keepdims=True), np.einsum("mn,mni->mi", touching, cw) / cnt[:, None], cw.mean(axis=1))
    twist = None
    if "object_lin_vel" in sub and "object_ang_vel" in sub:
        w = sub["object_ang_vel"]
        v = sub["object_lin_vel"] + np.cross(w, centroid)
        extent = float(np.ptp(cw.reshape(-1, 3), axis=0).max() + 2 * radius)
        vmax, wmax = float(np.nanmax(np.linalg.norm(v, axis=-1), initial=0.0)), float(np.nanmax(np.linalg.norm(w, axis=-1), initial=0.0))
        # arrows: the longest is half the scene's extent
        sv = 0.5 * extent / vmax if vmax > 0 else 0.0
        sw = 0.5 * extent / wmax if wmax > 0 else 0.0
        twist = {"v": _r(v * sv), "w": _r(w * sw), "v_raw": _r(v, 5), "w_raw": _r(w, 4), "v_scale": sv, "w_scale": sw}
    meshes = [_surface_mesh(s, opt.surface_resolution) for s in surfaces]
    u_deg = np.degrees(sub["u"]) if "u" in sub else None
    return {
        "title": opt.title or "kincontact result",
        "placed": placed,
        "level": opt.level,
        "fingers": [{"name": nm, "verts": _r(vv), "quads": qq} for nm, (vv, qq) in zip(names, meshes, strict=True)],
        "t": _r(t, 4),
        "samples": int(m),
        "state": state.tolist(),
        "state_names": list(STATE_NAMES),
        "state_colors": list(STATE_COLORS),
        "has_in_contact": "in_contact" in result,
        "R": _r(R.reshape(len(t), n, 9)),
        "p": _r(p),
        "c": _r(cw),
        "n": _r(nw * nlen),
        "e": _r(axes),
        "std_mm": _r(std_mm, 3),
        "u_deg": None if u_deg is None else _r(u_deg, 2),
        "chains": None if chains is None else [[_r(ch[k]) for ch in chains] for k in range(len(t))],
        "links": None if links is None else {"r": _r(links["r"]), "ab": _r(np.stack([links["a"], links["b"]], axis=2)), "box": _r(links["box"])},
        "centroid": _r(centroid),
        "twist": twist,
    }


# ------------------------------------------------------------------------------------------------
# the page
# ------------------------------------------------------------------------------------------------
_PAGE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>__TITLE__</title>
<style>
 html,body{margin:0;height:100%;background:#fbfbfb;font:13px system-ui,sans-serif;color:#222;overflow:hidden}
 #cv{position:absolute;left:0;top:0;width:100%;height:100%;cursor:grab}
 #panel{position:absolute;left:10px;top:8px;background:rgba(255,255,255,.88);padding:6px 10px;border:1px solid #ddd;border-radius:6px;max-width:560px}
 #panel table{border-collapse:collapse;margin-top:4px} #panel td,#panel th{padding:1px 6px;text-align:right;font-size:12px}
 #panel th{font-weight:600} .sw{display:inline-block;width:10px;height:10px;border-radius:5px;margin-right:4px;vertical-align:middle}
 #bar{position:absolute;left:10px;right:10px;bottom:8px;display:flex;gap:8px;align-items:center;background:rgba(255,255,255,.88);padding:4px 8px;border:1px solid #ddd;border-radius:6px}
 #slider{flex:1} .small{font-size:11px;color:#555}
</style></head><body>
<canvas id="cv"></canvas>
<div id="panel"><b id="ttl"></b><div class="small" id="sub"></div><table id="tab"></table><div class="small" id="leg"></div></div>
<div id="bar"><button id="play">play</button><input id="slider" type="range" min="0" value="0" step="1"><span id="tlab"></span></div>
<script id="kc-data" type="application/json">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("kc-data").textContent);
const cv = document.getElementById("cv"), ctx = cv.getContext("2d");
const N = D.t.length, F = D.fingers.length;
let frame = 0, playing = false, yaw = -2.2, pitch = 0.45, zoom = 1.0, pan = [0, 0];
// scene centre and size from every tip and contact over time
let lo = [1e9, 1e9, 1e9], hi = [-1e9, -1e9, -1e9];
function grow(q) { for (let k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], q[k]); hi[k] = Math.max(hi[k], q[k]); } }
for (let i = 0; i < N; i++) for (let f = 0; f < F; f++) { grow(D.p[i][f]); grow(D.c[i][f]); if (D.chains) for (const q of D.chains[i][f]) grow(q); }
if (D.links) for (let i = 0; i < N; i++) { for (const ab of D.links.ab[i]) { grow(ab[0]); grow(ab[1]); } for (const bx of D.links.box[i]) for (const q of bx) grow(q); }
const centre = [0, 1, 2].map(k => 0.5 * (lo[k] + hi[k]));
const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-3);
function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
function mul(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
function rot(R, v) { return [R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2], R[6] * v[0] + R[7] * v[1] + R[8] * v[2]]; }
function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
// camera: orbit about the world z axis (the hand's up), perspective
let W = 0, H = 0, cam = null;
function setCam() {
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  const back = [cp * cy, cp * sy, sp];            // from the centre towards the eye
  const right = [-sy, cy, 0];
  const up = cross(back, right);
  // fit the scene between the panel and the slider bar (perspective magnifies the near half by up to 1.4)
  const top = document.getElementById("panel").offsetHeight + 8, bottom = document.getElementById("bar").offsetHeight + 8;
  cam = {back, right, up, dist: 3.0 * size, f: zoom * 0.7 * Math.min(W, Math.max(H - top - bottom, 0.4 * H)) / size};
}
function proj(q) {   // world -> [x_px, y_px, depth]
  const d = [q[0] - centre[0], q[1] - centre[1], q[2] - centre[2]];
  const x = d[0] * cam.right[0] + d[1] * cam.right[1] + d[2] * cam.right[2];
  const y = d[0] * cam.up[0] + d[1] * cam.up[1] + d[2] * cam.up[2];
  const z = cam.dist - (d[0] * cam.back[0] + d[1] * cam.back[1] + d[2] * cam.back[2]);
  const s = cam.f * cam.dist / Math.max(z, 1e-3 * size);   // px per m
  return [W / 2 + pan[0] + s * x, H / 2 + pan[1] - s * y, z];
}
function rgba(hex, a) { const v = parseInt(hex.slice(1), 16); return `rgba(${v >> 16},${(v >> 8) & 255},${v & 255},${a})`; }
function shade(hex, k) { const v = parseInt(hex.slice(1), 16); const c = [v >> 16, (v >> 8) & 255, v & 255].map(x => Math.round(Math.min(255, x * k))); return `rgb(${c})`; }
const light = [0.4, -0.3, 0.87];
function draw() {
  const dpr = window.devicePixelRatio || 1;
  W = cv.clientWidth; H = cv.clientHeight;
  if (cv.width !== Math.round(W * dpr) || cv.height !== Math.round(H * dpr)) { cv.width = Math.round(W * dpr); cv.height = Math.round(H * dpr); }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = "#fbfbfb"; ctx.fillRect(0, 0, W, H);
  setCam();
  const i = frame, prims = [];   // [depth, kind, data]
  const st = D.state[i];
  // tip surfaces
  for (let f = 0; f < F; f++) {
    const R = D.R[i][f], p = D.p[i][f], col = D.state_colors[st[f]];
    const V = D.fingers[f].verts.map(v => add(rot(R, v), p)), P = V.map(proj);
    for (const q of D.fingers[f].quads) {
      const a = V[q[0]], b = V[q[1]], c = V[q[2]], d = V[q[3]];
      let nrm = cross([c[0] - a[0], c[1] - a[1], c[2] - a[2]], [d[0] - b[0], d[1] - b[1], d[2] - b[2]]);
      const L = Math.hypot(nrm[0], nrm[1], nrm[2]); if (L < 1e-14) continue;
      nrm = mul(nrm, 1 / L);
      const facing = nrm[0] * cam.back[0] + nrm[1] * cam.back[1] + nrm[2] * cam.back[2];
      const lit = 0.45 + 0.55 * Math.abs(nrm[0] * light[0] + nrm[1] * light[1] + nrm[2] * light[2]);
      const z = 0.25 * (P[q[0]][2] + P[q[1]][2] + P[q[2]][2] + P[q[3]][2]);
      prims.push([z, "poly", [q.map(k => P[k]), shade("#c8b49a", lit), facing > 0 ? 0.55 : 0.25, rgba(col, 0.35)]]);
    }
  }
  // link geometry of the model: capsules (a segment as wide as the capsule at its depth) and boxes (faces)
  if (D.links) {
    for (let g = 0; g < D.links.r.length; g++) {
      const a = proj(D.links.ab[i][g][0]), b = proj(D.links.ab[i][g][1]), z = 0.5 * (a[2] + b[2]);
      const w = 2 * D.links.r[g] * cam.f * cam.dist / Math.max(z, 1e-3 * size);
      prims.push([z + D.links.r[g], "seg", [a, b, "rgba(140,140,150,0.35)", Math.max(1, w)]]);
    }
    const faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]];
    for (const bx of D.links.box[i]) {
      const P = bx.map(proj);
      for (const fc of faces) prims.push([0.25 * fc.reduce((s, k) => s + P[k][2], 0), "poly", [fc.map(k => P[k]), "#9a9aa5", 0.18, "rgba(120,120,130,0.5)"]]);
    }
  }
  // finger chains and palm
  if (D.chains) {
    const bases = [];
    for (let f = 0; f < F; f++) {
      const ch = D.chains[i][f].map(proj); bases.push(D.chains[i][f][0]);
      for (let k = 0; k + 1 < ch.length; k++) prims.push([0.5 * (ch[k][2] + ch[k + 1][2]), "seg", [ch[k], ch[k + 1], "#6d6d6d", 5]]);
      for (let k = 0; k + 1 < ch.length; k++) prims.push([ch[k][2] - 1e-4 * size, "dot", [ch[k], "#444", 3.5]]);
    }
    if (bases.length >= 3) { const P = bases.map(proj); prims.push([Math.max(...P.map(q => q[2])), "poly", [P, "#d9d9d9", 0.6, "#aaa"]]); }
  }
  // contact paths (all samples, faint), contacts, ellipses, normals
  for (let f = 0; f < F; f++) {
    const col = D.state_colors[st[f]];
    const path = D.c.map(r => proj(r[f]));
    for (let k = 0; k + 1 < N; k++) prims.push([0.5 * (path[k][2] + path[k + 1][2]), "seg", [path[k], path[k + 1], "rgba(60,90,200,0.35)", 1.2]]);
    const c = D.c[i][f], e = D.e[i][f], pc = proj(c), bias = 2e-3 * size;
    const ring = []; for (let k = 0; k <= 36; k++) { const th = 2 * Math.PI * k / 36; ring.push(proj(add(c, add(mul(e[0], Math.cos(th)), mul(e[1], Math.sin(th)))))); }
    prims.push([pc[2] - bias, "line", [ring, col, 2]]);
    const pn = proj(add(c, D.n[i][f]));
    prims.push([0.5 * (pc[2] + pn[2]) - bias, "arrow", [pc, pn, "#1f4fbf", 2]]);
    prims.push([pc[2] - 2 * bias, "dot", [pc, col, 5, "#222"]]);
  }
  // contact polygon and object twist at its centroid
  const touch = []; for (let f = 0; f < F; f++) if (st[f] > 0) touch.push(proj(D.c[i][f]));
  if (touch.length >= 2) prims.push([Math.max(...touch.map(q => q[2])) + size, "poly", [touch, "rgba(90,120,220,0.18)", 1, "rgba(90,120,220,0.6)"]]);
  if (D.twist) {
    const g = D.centroid[i], pg = proj(g);
    const pv = proj(add(g, D.twist.v[i])), pw = proj(add(g, D.twist.w[i]));
    prims.push([pg[2] - 3e-3 * size, "arrow", [pg, pv, "#c0392b", 3]]);
    prims.push([pg[2] - 3e-3 * size, "arrow", [pg, pw, "#8e44ad", 3]]);
  }
  // world axes at the origin (x red, y green, z blue), 20 % of the scene
  const o = proj([0, 0, 0]);
  [["#d33", [1, 0, 0]], ["#3a3", [0, 1, 0]], ["#33d", [0, 0, 1]]].forEach(([c, a]) => { const q = proj(mul(a, 0.2 * size)); prims.push([o[2], "seg", [o, q, c, 1.5]]); });
  prims.sort((a, b) => b[0] - a[0]);   // far first
  for (const [, kind, d] of prims) {
    if (kind === "poly") {
      ctx.beginPath(); ctx.moveTo(d[0][0][0], d[0][0][1]); for (const q of d[0].slice(1)) ctx.lineTo(q[0], q[1]); ctx.closePath();
      ctx.globalAlpha = d[2]; ctx.fillStyle = d[1]; ctx.fill(); ctx.globalAlpha = 1; ctx.strokeStyle = d[3]; ctx.lineWidth = 0.6; ctx.stroke();
    } else if (kind === "seg" || kind === "arrow") {
      ctx.strokeStyle = d[2]; ctx.lineWidth = d[3]; ctx.lineCap = "round";
      ctx.beginPath(); ctx.moveTo(d[0][0], d[0][1]); ctx.lineTo(d[1][0], d[1][1]); ctx.stroke();
      if (kind === "arrow") {
        const dx = d[1][0] - d[0][0], dy = d[1][1] - d[0][1], L = Math.hypot(dx, dy);
        if (L > 4) { const ux = dx / L, uy = dy / L, h = Math.min(9, 0.4 * L);
          ctx.beginPath(); ctx.moveTo(d[1][0], d[1][1]); ctx.lineTo(d[1][0] - h * ux + 0.5 * h * uy, d[1][1] - h * uy - 0.5 * h * ux);
          ctx.lineTo(d[1][0] - h * ux - 0.5 * h * uy, d[1][1] - h * uy + 0.5 * h * ux); ctx.closePath(); ctx.fillStyle = d[2]; ctx.fill(); }
      }
    } else if (kind === "line") {
      ctx.strokeStyle = d[1]; ctx.lineWidth = d[2]; ctx.beginPath(); ctx.moveTo(d[0][0][0], d[0][0][1]);
      for (const q of d[0].slice(1)) ctx.lineTo(q[0], q[1]); ctx.stroke();
    } else if (kind === "dot") {
      ctx.beginPath(); ctx.arc(d[0][0], d[0][1], d[2], 0, 2 * Math.PI); ctx.fillStyle = d[1]; ctx.fill();
      if (d[3]) { ctx.strokeStyle = d[3]; ctx.lineWidth = 1; ctx.stroke(); }
    }
  }
  panel();
  document.body.dataset.ready = "1";
}
function fmt(x, k) { return x === null || x === undefined ? "" : Number(x).toFixed(k); }
function panel() {
  const i = frame;
  document.getElementById("tlab").textContent = `t = ${fmt(D.t[i], 3)} s  (${i + 1}/${N})`;
  let h = "<tr><th style='text-align:left'>finger</th><th>state</th><th>lon°</th><th>colat°</th><th>std mm</th></tr>";
  for (let f = 0; f < F; f++) {
    const s = D.state[i][f], u = D.u_deg ? D.u_deg[i][f] : [null, null];
    h += `<tr><td style='text-align:left'><span class='sw' style='background:${D.state_colors[s]}'></span>${D.fingers[f].name}</td>` +
         `<td>${D.state_names[s]}</td><td>${fmt(u[0], 1)}</td><td>${fmt(u[1], 1)}</td><td>${D.std_mm[i][f] < 0 ? "n/a" : fmt(D.std_mm[i][f], 2)}</td></tr>`;
  }
  document.getElementById("tab").innerHTML = h;
  let leg = `ellipses: ${Math.round(100 * D.level)} % of the contact point; blue: normals, contact polygon, contact paths.`;
  if (D.twist) {
    const v = D.twist.v_raw[i], w = D.twist.w_raw[i];
    leg += `<br><span style='color:#c0392b'>red</span>: object velocity at the centroid [${v.map(x => fmt(x, 4))}] m/s (arrow ${fmt(D.twist.v_scale, 2)} s); ` +
           `<span style='color:#8e44ad'>purple</span>: ω [${w.map(x => fmt(x, 3))}] rad/s (arrow ${fmt(D.twist.w_scale, 4)} m per rad/s).`;
  }
  leg += "<br>drag: rotate · shift+drag: pan · wheel: zoom · space: play";
  document.getElementById("leg").innerHTML = leg;
}
document.getElementById("ttl").textContent = D.title;
document.getElementById("sub").textContent = `${D.samples} samples (${N} shown); tips placed ${D.placed}` + (D.has_in_contact ? "" : "; state from 'consistent' (no in_contact)");
const slider = document.getElementById("slider"); slider.max = String(N - 1);
slider.addEventListener("input", () => { frame = Number(slider.value); draw(); });
const btn = document.getElementById("play");
let last = 0;
function tick(ts) {
  if (!playing) return;
  if (ts - last > 40) { last = ts; frame = (frame + 1) % N; slider.value = String(frame); draw(); }
  requestAnimationFrame(tick);
}
function toggle() { playing = !playing; btn.textContent = playing ? "pause" : "play"; if (playing) requestAnimationFrame(tick); }
btn.addEventListener("click", toggle);
window.addEventListener("keydown", ev => { if (ev.code === "Space") { ev.preventDefault(); toggle(); } });
let drag = null;
cv.addEventListener("mousedown", ev => { drag = [ev.clientX, ev.clientY, ev.shiftKey]; });
window.addEventListener("mouseup", () => { drag = null; });
window.addEventListener("mousemove", ev => {
  if (!drag) return;
  const dx = ev.clientX - drag[0], dy = ev.clientY - drag[1]; drag[0] = ev.clientX; drag[1] = ev.clientY;
  if (drag[2]) { pan[0] += dx; pan[1] += dy; } else { yaw -= 0.01 * dx; pitch = Math.max(-1.5, Math.min(1.5, pitch + 0.01 * dy)); }
  draw();
});
cv.addEventListener("wheel", ev => { ev.preventDefault(); zoom *= Math.exp(-0.001 * ev.deltaY); draw(); }, {passive: false});
window.addEventListener("resize", draw);
pan = [0, 0.5 * (document.getElementById("panel").offsetHeight - document.getElementById("bar").offsetHeight)];   // below the panel
const hashFrame = Number((location.hash.match(/frame=(\d+)/) || [])[1]);
if (Number.isFinite(hashFrame)) { frame = Math.max(0, Math.min(N - 1, hashFrame)); slider.value = String(frame); }
draw();
</script></body></html>
"""


def write_view(path: str | Path, data: dict, overwrite: bool = False) -> Path:
    """Write the self-contained HTML page of ``data`` (:func:`view_data`) to ``path``; returns the path.

    Refuses to replace an existing file unless ``overwrite``. The page loads nothing from the network.
    Open it at ``VIEW.html#frame=K`` to start at sample ``K`` of the slider.
    """
    import html

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a file path")
    if p.exists() and not overwrite:
        raise InputError(f"{p} exists; pass --overwrite")
    # JSON inside <script>: "</" and "<!--" must not appear literally
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/").replace("<!--", "<\\!--")
    page = _PAGE.replace("__TITLE__", html.escape(str(data.get("title", "kincontact")))).replace("__DATA__", text)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(p)
    return p


def render_view(
    result_path: str | Path | dict,
    out: str | Path,
    hand: Hand,
    log: str | Path | JointLog | FingertipLog | None = None,
    overwrite: bool = False,
    options: ViewOptions | None = None,
) -> str:
    """Write the 3-D view (HTML) of a ``RESULT.npz`` (a path, or its arrays from :func:`load_result`) to ``out``;
    returns a one-line summary.

    ``log``: optional log the result came from (a path, or a loaded joint / fingertip log) for the tip
    poses and finger chains (:func:`tip_poses_from_log`).
    """
    out = Path(out)
    if out.exists() and not overwrite:  # before the work
        raise InputError(f"{out} exists; pass --overwrite")
    result = result_path if isinstance(result_path, dict) else load_result(result_path)
    name = "result" if isinstance(result_path, dict) else Path(result_path).name
    if isinstance(log, (str, Path)):
        from ..io.log_files import load_log

        log = load_log(log)
    opt = options or ViewOptions()
    if opt.title is None:
        opt = replace(opt, title=f"kincontact: {name}")
    data = view_data(result, hand, log, opt)
    write_view(out, data, overwrite=overwrite)
    return f"view: {out} ({out.stat().st_size / 1e6:.2f} MB, {len(data['t'])} of {data['samples']} samples, tips placed {data['placed']})"
