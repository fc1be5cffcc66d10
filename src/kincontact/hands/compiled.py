"""Compiled tree kinematics: a hand's fingertip poses, Jacobians and twist derivatives in one numba call.

A backend's kinematics (Pinocchio, the built-in chains) costs tens of microseconds per sample in calls
across the Python boundary; a live tracker pays that at every joint sample. :class:`TreeModel` holds the
hand's kinematic tree as plain arrays, read once from the backend's own model (:func:`tree_model_of`):
per scalar joint its parent, kind (revolute, prismatic, fixed), placement in the parent joint's frame
(the world for a root) and unit axis in its own frame, the affine coupling ``q_all = C q + c0`` from the
hand's independent joints (mimic joints, equalities), and per fingertip its joint and placement. The
kernel (:func:`tree_kernel`) walks the tree once per sample and gives, with the backend's conventions
(``docs/conventions.md``):

* ``R (n, 3, 3)`` world ← tip, ``p (n, 3)`` m;
* ``J (n, 6, nq)`` ``LOCAL_WORLD_ALIGNED`` at the tip origin, (v, ω) = J q̇;
* ``K (n, 6, nq)`` the angle derivative of :meth:`kincontact.hands.base.Hand.kinematics_with_derivatives`
  (``∂(J q̇)/∂q`` minus ``ω × ∂p/∂q`` in the linear rows); for a revolute joint ``k`` with the joints below it
  (towards the tip) contributing ``v_k⁺``, ``ω_k⁺`` to the tip twist: ``K_k = (a_k × v_k⁺ − ω_k⁺ × (a_k × (p − o_k)),
  a_k × ω_k⁺)``; for a prismatic one ``(−ω_k⁺ × a_k, 0)``; columns summed through ``C``.

:meth:`CompiledKinematics.sample` adds what a tracker needs per sample: the twists ``J q̇`` and their
covariance ``J diag(σ²_q̇) Jᵀ + K diag(σ²_q) Kᵀ`` (the rows of :meth:`~kincontact.hands.base.Hand.fingertip_log`).
The backend stays the reference: :func:`tree_model_of` compares the compiled kinematics with the backend's
at random angles and returns None (the caller keeps the backend) when they differ by more than
:data:`CHECK_RTOL` or the model has joints the kernel does not handle (``tests/test_compiled_kinematics.py``).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numba import njit

from .._validate import MAX_MAGNITUDE
from ..kernels import carve_kernel as _carve
from .base import Hand

__all__ = ["TreeModel", "CompiledKinematics", "tree_model_of", "compiled_kinematics", "matches", "tree_kernel", "sample_kernel",
           "pack_model", "sample_sizes", "CHECK_RTOL", "FD_RTOL", "REVOLUTE", "PRISMATIC", "FIXED"]

_jit = njit(cache=True, error_model="numpy")

#: joint kinds of a :class:`TreeModel`
REVOLUTE, PRISMATIC, FIXED = 0, 1, 2
#: largest relative difference to the backend's kinematics (poses, J, K) at which the compiled one is used
CHECK_RTOL = 1e-9
#: ... and to a K the backend takes by central differences (their own error is ~1e-10 relative)
FD_RTOL = 1e-6


@dataclass(frozen=True)
class TreeModel:
    """A hand's kinematic tree as arrays (float64 / int64, C-contiguous); joints in an order where every
    parent comes before its children.

    Lengths in m, angles in rad (prismatic joints in m)."""

    parent: np.ndarray
    """``(nj,)`` the parent joint of each joint, -1: attached to the world."""
    kind: np.ndarray
    """``(nj,)`` :data:`REVOLUTE`, :data:`PRISMATIC` or :data:`FIXED`."""
    R0: np.ndarray
    """``(nj, 3, 3)`` rotation of the joint frame in the parent joint's frame (the world's for a root), at zero angle."""
    p0: np.ndarray
    """``(nj, 3)`` origin of the joint frame in the parent joint's frame (m)."""
    axis: np.ndarray
    """``(nj, 3)`` unit joint axis in the joint frame (zero for a fixed joint)."""
    C: np.ndarray
    """``(nj, nq)`` the joint values are ``C q + c0`` for the hand's independent joints ``q``."""
    c0: np.ndarray
    """``(nj,)`` offsets of the coupling (rad or m)."""
    tip_joint: np.ndarray
    """``(n,)`` the joint each fingertip frame is fixed to (-1: the world)."""
    tip_R: np.ndarray
    """``(n, 3, 3)`` rotation of the tip frame in its joint's frame."""
    tip_p: np.ndarray
    """``(n, 3)`` origin of the tip frame in its joint's frame (m)."""

    @property
    def n(self) -> int:
        return int(self.tip_joint.shape[0])

    @property
    def nq(self) -> int:
        return int(self.C.shape[1])

    def select(self, rows) -> "TreeModel":
        """The same tree with only the fingertips ``rows`` (indices, in that order)."""
        rows = np.asarray(rows, dtype=np.int64)
        f = np.ascontiguousarray
        return TreeModel(self.parent, self.kind, self.R0, self.p0, self.axis, self.C, self.c0, f(self.tip_joint[rows]),
                         f(self.tip_R[rows]), f(self.tip_p[rows]))

    def args(self) -> tuple:
        """The kernel's model arguments, in its order."""
        return (self.parent, self.kind, self.R0, self.p0, self.axis, self.C, self.c0, self.tip_joint, self.tip_R, self.tip_p)


def _model(parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p) -> TreeModel:
    f = np.ascontiguousarray
    return TreeModel(f(parent, dtype=np.int64), f(kind, dtype=np.int64), f(R0, dtype=float), f(p0, dtype=float), f(axis, dtype=float),
                     f(C, dtype=float), f(c0, dtype=float), f(tip_joint, dtype=np.int64), f(tip_R, dtype=float), f(tip_p, dtype=float))


# ---- the kernel -------------------------------------------------------------------------------------------
@_jit
def _tree_pass(q, qd, parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p, need_k, R, p, J, K, Rw, pw, aw, qf, vf):
    """One sample: tip poses into ``R``, ``p``, Jacobians into ``J`` and (``need_k``) derivatives into ``K``.
    ``Rw (nj,3,3)``, ``pw, aw (nj,3)``, ``qf, vf (nj,)``: scratch (child-link poses, world axes, joint values)."""
    nj, nq = C.shape[0], C.shape[1]
    n = tip_joint.shape[0]
    for j in range(nj):
        a0 = c0[j]
        a1 = 0.0
        for c in range(nq):
            cjc = C[j, c]
            if cjc != 0.0:
                a0 += cjc * q[c]
                a1 += cjc * qd[c]
        qf[j], vf[j] = a0, a1
    Rj = np.empty((3, 3))
    Rq = np.empty((3, 3))
    pj = np.empty(3)
    for j in range(nj):
        pa = parent[j]
        if pa < 0:
            for x in range(3):
                pj[x] = p0[j, x]
                for y in range(3):
                    Rj[x, y] = R0[j, x, y]
        else:
            for x in range(3):
                pj[x] = pw[pa, x] + Rw[pa, x, 0] * p0[j, 0] + Rw[pa, x, 1] * p0[j, 1] + Rw[pa, x, 2] * p0[j, 2]
                for y in range(3):
                    Rj[x, y] = Rw[pa, x, 0] * R0[j, 0, y] + Rw[pa, x, 1] * R0[j, 1, y] + Rw[pa, x, 2] * R0[j, 2, y]
        u0, u1, u2 = axis[j, 0], axis[j, 1], axis[j, 2]
        for x in range(3):
            aw[j, x] = Rj[x, 0] * u0 + Rj[x, 1] * u1 + Rj[x, 2] * u2
        k = kind[j]
        if k == REVOLUTE:  # the child frame is the joint frame turned by q about the axis (Rodrigues)
            cs, sn = np.cos(qf[j]), np.sin(qf[j])
            vc = 1.0 - cs
            Rq[0, 0], Rq[0, 1], Rq[0, 2] = cs + vc * u0 * u0, vc * u0 * u1 - sn * u2, vc * u0 * u2 + sn * u1
            Rq[1, 0], Rq[1, 1], Rq[1, 2] = vc * u1 * u0 + sn * u2, cs + vc * u1 * u1, vc * u1 * u2 - sn * u0
            Rq[2, 0], Rq[2, 1], Rq[2, 2] = vc * u2 * u0 - sn * u1, vc * u2 * u1 + sn * u0, cs + vc * u2 * u2
            for x in range(3):
                pw[j, x] = pj[x]
                for y in range(3):
                    Rw[j, x, y] = Rj[x, 0] * Rq[0, y] + Rj[x, 1] * Rq[1, y] + Rj[x, 2] * Rq[2, y]
        else:
            sh = qf[j] if k == PRISMATIC else 0.0
            for x in range(3):
                pw[j, x] = pj[x] + aw[j, x] * sh
                for y in range(3):
                    Rw[j, x, y] = Rj[x, y]
    # per tip: pose, then the chain from the tip's joint to the root, accumulating the twist of the joints below
    jv = np.empty(3)
    jw = np.empty(3)
    kv = np.empty(3)
    kw = np.empty(3)
    dp = np.empty(3)
    for i in range(n):
        j = tip_joint[i]
        if j < 0:
            for x in range(3):
                p[i, x] = tip_p[i, x]
                for y in range(3):
                    R[i, x, y] = tip_R[i, x, y]
        else:
            for x in range(3):
                p[i, x] = pw[j, x] + Rw[j, x, 0] * tip_p[i, 0] + Rw[j, x, 1] * tip_p[i, 1] + Rw[j, x, 2] * tip_p[i, 2]
                for y in range(3):
                    R[i, x, y] = Rw[j, x, 0] * tip_R[i, 0, y] + Rw[j, x, 1] * tip_R[i, 1, y] + Rw[j, x, 2] * tip_R[i, 2, y]
        for r in range(6):
            for c in range(nq):
                J[i, r, c] = 0.0
                if need_k:
                    K[i, r, c] = 0.0
        v0 = v1 = v2 = 0.0  # twist (linear at the tip, angular) of the joints below the current one
        w0 = w1 = w2 = 0.0
        k = j
        while k >= 0:
            kk = kind[k]
            if kk == FIXED:
                k = parent[k]
                continue
            a0, a1, a2 = aw[k, 0], aw[k, 1], aw[k, 2]
            if kk == REVOLUTE:
                r0, r1, r2 = p[i, 0] - pw[k, 0], p[i, 1] - pw[k, 1], p[i, 2] - pw[k, 2]
                jv[0], jv[1], jv[2] = a1 * r2 - a2 * r1, a2 * r0 - a0 * r2, a0 * r1 - a1 * r0
                jw[0], jw[1], jw[2] = a0, a1, a2
            else:
                jv[0], jv[1], jv[2] = a0, a1, a2
                jw[0] = jw[1] = jw[2] = 0.0
            if need_k:
                if kk == REVOLUTE:
                    dp[0], dp[1], dp[2] = jv[0], jv[1], jv[2]
                    kv[0] = (a1 * v2 - a2 * v1) - (w1 * dp[2] - w2 * dp[1])
                    kv[1] = (a2 * v0 - a0 * v2) - (w2 * dp[0] - w0 * dp[2])
                    kv[2] = (a0 * v1 - a1 * v0) - (w0 * dp[1] - w1 * dp[0])
                    kw[0], kw[1], kw[2] = a1 * w2 - a2 * w1, a2 * w0 - a0 * w2, a0 * w1 - a1 * w0
                else:
                    kv[0], kv[1], kv[2] = -(w1 * a2 - w2 * a1), -(w2 * a0 - w0 * a2), -(w0 * a1 - w1 * a0)
                    kw[0] = kw[1] = kw[2] = 0.0
            for c in range(nq):
                ckc = C[k, c]
                if ckc != 0.0:
                    for x in range(3):
                        J[i, x, c] += ckc * jv[x]
                        J[i, 3 + x, c] += ckc * jw[x]
                    if need_k:
                        for x in range(3):
                            K[i, x, c] += ckc * kv[x]
                            K[i, 3 + x, c] += ckc * kw[x]
            vk = vf[k]
            v0 += jv[0] * vk
            v1 += jv[1] * vk
            v2 += jv[2] * vk
            w0 += jw[0] * vk
            w1 += jw[1] * vk
            w2 += jw[2] * vk
            k = parent[k]


@_jit
def tree_kernel(q, qd, parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p, need_k):
    """Tip poses, Jacobians and (``need_k``) twist derivatives for ``m`` samples ``q, qd (m, nq)``: ``R (m,n,3,3)``,
    ``p (m,n,3)`` m, ``J (m,n,6,nq)``, ``K (m,n,6,nq)`` (module docstring; ``qd`` only enters ``K``)."""
    m, nq = q.shape[0], q.shape[1]
    nj = parent.shape[0]
    n = tip_joint.shape[0]
    R = np.empty((m, n, 3, 3))
    p = np.empty((m, n, 3))
    J = np.empty((m, n, 6, nq))
    K = np.zeros((m, n, 6, nq))
    Rw, pw, aw = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    qf, vf = np.empty(nj), np.empty(nj)
    for s in range(m):
        _tree_pass(q[s], qd[s], parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p, need_k, R[s], p[s], J[s], K[s], Rw, pw, aw,
                   qf, vf)
    return R, p, J, K


@_jit
def sample_kernel(q, qd, qd_var, q_var, bound, fmodel, imodel, out, work):
    """One tracker sample in place: tip poses ``R, p``, twists ``V (n, 6) = J qd`` and their covariance ``cov (n, 6, 6)
    = J diag(qd_var) Jᵀ + K diag(q_var) Kᵀ`` (no angle term when ``q_var`` is empty), in that order in ``out``. The
    model and the scratch come packed (:func:`pack_model`, :func:`sample_sizes`; one argument each instead of twenty:
    each array argument costs the call ~60 ns of unboxing): ``cols[i, :ncols[i]]`` the joints that move tip ``i``
    (increasing; the other columns of its J and K are zero and are skipped). Returns False, computing nothing, when
    ``q`` or ``qd`` holds a value that is not finite or not below ``bound`` in magnitude."""
    nq = q.shape[0]
    for c in range(nq):
        if not (abs(q[c]) < bound and abs(qd[c]) < bound):
            return False
    need_k = q_var.shape[0] > 0
    nj, n = imodel[0], imodel[1]
    parent, oi = _carve(imodel, 2, (nj,))
    kind, oi = _carve(imodel, oi, (nj,))
    tip_joint, oi = _carve(imodel, oi, (n,))
    cols, oi = _carve(imodel, oi, (n, nq))
    ncols, oi = _carve(imodel, oi, (n,))
    R0, o = _carve(fmodel, 0, (nj, 3, 3))
    p0, o = _carve(fmodel, o, (nj, 3))
    axis, o = _carve(fmodel, o, (nj, 3))
    C, o = _carve(fmodel, o, (nj, nq))
    c0, o = _carve(fmodel, o, (nj,))
    tip_R, o = _carve(fmodel, o, (n, 3, 3))
    tip_p, o = _carve(fmodel, o, (n, 3))
    R, o = _carve(out, 0, (n, 3, 3))
    p, o = _carve(out, o, (n, 3))
    V, o = _carve(out, o, (n, 6))
    cov, o = _carve(out, o, (n, 6, 6))
    J, o = _carve(work, 0, (n, 6, nq))
    K, o = _carve(work, o, (n, 6, nq))
    Rw, o = _carve(work, o, (nj, 3, 3))
    pw, o = _carve(work, o, (nj, 3))
    aw, o = _carve(work, o, (nj, 3))
    qf, o = _carve(work, o, (nj,))
    vf, o = _carve(work, o, (nj,))
    _tree_pass(q, qd, parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p, need_k, R, p, J, K, Rw, pw, aw, qf, vf)
    for i in range(n):
        nc = ncols[i]
        for r in range(6):
            acc = 0.0
            for x in range(nc):
                c = cols[i, x]
                acc += J[i, r, c] * qd[c]
            V[i, r] = acc
        for r in range(6):
            for s in range(r, 6):
                acc = 0.0
                for x in range(nc):
                    c = cols[i, x]
                    acc += J[i, r, c] * qd_var[c] * J[i, s, c]
                if need_k:
                    for x in range(nc):
                        c = cols[i, x]
                        acc += K[i, r, c] * q_var[c] * K[i, s, c]
                cov[i, r, s] = acc
                cov[i, s, r] = acc
    return True


def pack_model(model: "TreeModel", cols: np.ndarray, ncols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(fmodel, imodel)``: the model's float arrays one after the other (``R0, p0, axis, C, c0, tip_R, tip_p``) and its
    int64 ones after the header ``(nj, n)`` (``parent, kind, tip_joint, cols, ncols``), as :func:`sample_kernel` carves them."""
    f = np.concatenate([a.reshape(-1) for a in (model.R0, model.p0, model.axis, model.C, model.c0, model.tip_R, model.tip_p)])
    i = np.concatenate([np.array([model.parent.shape[0], model.n], dtype=np.int64),
                        *(np.asarray(a, dtype=np.int64).reshape(-1) for a in (model.parent, model.kind, model.tip_joint, cols, ncols))])
    return np.ascontiguousarray(f, dtype=float), np.ascontiguousarray(i, dtype=np.int64)


def sample_sizes(model: "TreeModel") -> tuple[int, int]:
    """The lengths of :func:`sample_kernel`'s ``out`` (``R, p, V, cov``) and ``work`` (``J, K``, link poses, axes, joint values)."""
    nj, n, nq = model.parent.shape[0], model.n, model.nq
    return n * (9 + 3 + 6 + 36), 2 * n * 6 * nq + nj * (9 + 3 + 3 + 1 + 1)


def _out_views(buf: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(R (n,3,3), p (n,3), V (n,6), cov (n,6,6))``: views into a flat ``out`` of :func:`sample_kernel`."""
    a, b, c = 9 * n, 12 * n, 18 * n
    return buf[:a].reshape(n, 3, 3), buf[a:b].reshape(n, 3), buf[b:c].reshape(n, 6), buf[c:].reshape(n, 6, 6)


def tip_columns(model: TreeModel) -> tuple[np.ndarray, np.ndarray]:
    """``(cols (n, nq), ncols (n,))``: per fingertip the independent joints (increasing) that move it, through its
    chain of joints and the coupling ``C``; the rest of ``cols`` is padding."""
    n, nq = model.n, model.nq
    cols = np.zeros((n, nq), dtype=np.int64)
    ncols = np.zeros(n, dtype=np.int64)
    for i in range(n):
        used = np.zeros(nq, dtype=bool)
        k = int(model.tip_joint[i])
        while k >= 0:
            if model.kind[k] != FIXED:
                used |= model.C[k] != 0.0
            k = int(model.parent[k])
        idx = np.flatnonzero(used)
        cols[i, : idx.size] = idx
        ncols[i] = idx.size
    return cols, ncols


# ---- the object a tracker holds ---------------------------------------------------------------------------
class CompiledKinematics:
    """The compiled kinematics of one :class:`TreeModel` with its buffers (module docstring)."""

    def __init__(self, model: TreeModel):
        self.model = model
        self._args = model.args()
        self._packed = pack_model(model, *tip_columns(model))
        n_out, n_work = sample_sizes(model)
        self._n_out = n_out
        self._work = np.zeros(n_work)
        self._none = np.empty(0)
        # the kernels, called with the model's arrays spread (typed loosely: the checker cannot count a spread tuple)
        self._tree: Any = tree_kernel
        self._sample: Any = sample_kernel

    def select(self, rows) -> "CompiledKinematics":
        """The same kinematics for the fingertips ``rows`` only."""
        return CompiledKinematics(self.model.select(rows))

    def kinematics_with_derivatives(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(R, p, J, K)`` of :meth:`kincontact.hands.base.Hand.kinematics_with_derivatives` for ``q, qd (..., nq)``."""
        q = np.asarray(q, dtype=float)
        qd = np.broadcast_to(np.asarray(qd, dtype=float), q.shape)
        lead, nq, n = q.shape[:-1], self.model.nq, self.model.n
        f = np.ascontiguousarray
        R, p, J, K = self._tree(f(q.reshape(-1, nq)), f(qd.reshape(-1, nq)), *self._args, True)
        return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), J.reshape(lead + (n, 6, nq)), K.reshape(lead + (n, 6, nq))

    def sampler(self) -> tuple[Callable[..., bool], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """``(step, (R, p, V, cov))``: a function ``(q, qd, qd_var, q_var) -> bool`` doing :meth:`sample` into the four
        arrays (its own, reused at every call) with the kernel's arguments built once: True when they hold the
        sample, False for a value :meth:`sample` refuses. For a caller that samples at every cycle (a tracker)."""
        out = np.empty(self._n_out)
        kernel, (fm, im), work, none = self._sample, self._packed, self._work, self._none

        def step(q: np.ndarray, qd: np.ndarray, qd_var: np.ndarray, q_var: np.ndarray | None) -> bool:
            return kernel(q, qd, qd_var, none if q_var is None else q_var, MAX_MAGNITUDE, fm, im, out, work)

        return step, _out_views(out, self.model.n)

    def sample(self, q: np.ndarray, qd: np.ndarray, qd_var: np.ndarray, q_var: np.ndarray | None,
               out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """One joint sample (float64 ``(nq,)`` arrays): ``(R (n,3,3), p (n,3), V (n,6), cov (n,6,6))``, in new arrays or
        in ``out`` (four such arrays, overwritten), or None when ``q`` or ``qd`` holds a non-finite or implausibly
        large value (the caller's checks say which)."""
        buf = np.empty(self._n_out)
        fm, im = self._packed
        if not self._sample(q, qd, qd_var, self._none if q_var is None else q_var, MAX_MAGNITUDE, fm, im, buf, self._work):
            return None
        views = _out_views(buf, self.model.n)
        if out is None:
            return views
        for a, b in zip(out, views):
            a[...] = b
        return out


# ---- models from the backends -----------------------------------------------------------------------------
def _chain_model(hand) -> TreeModel | None:
    """The tree of a :class:`~kincontact.hands.chain.ChainHand` (each finger a chain from its base pose)."""
    parent, kind, R0, p0, axis, tip_joint, tip_R, tip_p = [], [], [], [], [], [], [], []
    for f in hand.fingers:
        prev = -1
        for k, jt in enumerate(f.joints):
            parent.append(prev)
            kind.append(REVOLUTE)
            if k == 0:  # the base pose folded into the first joint's placement
                R0.append(f.base_rot @ jt.origin_rot)
                p0.append(f.base_pos + f.base_rot @ jt.origin_pos)
            else:
                R0.append(jt.origin_rot)
                p0.append(jt.origin_pos)
            axis.append(jt.axis)
            prev = len(parent) - 1
        if prev < 0:
            return None
        tip_joint.append(prev)
        tip_R.append(f.tip_rot)
        tip_p.append(f.tip_pos)
    return _model(parent, kind, R0, p0, axis, hand.coupling_matrix, hand.coupling_offset, tip_joint, tip_R, tip_p)


def _pinocchio_model(hand) -> TreeModel | None:
    """The tree of a :class:`~kincontact.hands.adapters.pinocchio_hand.PinocchioHand`: Pinocchio's joint placements
    and parents; each scalar joint's axis from its motion subspace (``getJointJacobian`` in its own frame at the
    neutral configuration); frozen free flyers as fixed joints; the hand's base pose folded into the roots."""
    pin = hand._pin  # noqa: SLF001  # the adapter's own module handle
    m = hand.model
    d = m.createData()
    q0 = pin.neutral(m)
    pin.computeJointJacobians(m, d, q0)
    scalar = {name: k for k, name in enumerate(hand.joint_map.all_names)}
    nq_all = len(hand.joint_map.all_names)
    Rb, pb = hand._R_base, hand._p_base  # noqa: SLF001
    parent, kind, R0, p0, axis, rows = [], [], [], [], [], []
    index = {}  # Pinocchio joint id -> tree index
    for j in range(1, m.njoints):
        jm = m.joints[j]
        name = m.names[j]
        M = m.jointPlacements[j]
        R, p = np.array(M.rotation), np.array(M.translation)
        pa = int(m.parents[j])
        if pa == 0:
            R, p = Rb @ R, Rb @ p + pb
        if jm.nv == 1 and name in scalar:
            S = pin.getJointJacobian(m, d, j, pin.ReferenceFrame.LOCAL)[:, jm.idx_v]
            lin, ang = S[:3], S[3:]
            if np.abs(lin).max() < 1e-12 and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
                kind.append(REVOLUTE)
                axis.append(ang)
            elif np.abs(ang).max() < 1e-12 and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
                kind.append(PRISMATIC)
                axis.append(lin)
            else:
                return None  # e.g. helical
            rows.append(scalar[name])
        elif jm.nv == 6 and jm.nq == 7 and name in hand._frozen:  # noqa: SLF001  # frozen at the neutral configuration
            kind.append(FIXED)
            axis.append(np.zeros(3))
            rows.append(-1)
        else:
            return None
        index[j] = len(parent)
        parent.append(index[pa] if pa > 0 else -1)
        R0.append(R)
        p0.append(p)
    nj = len(parent)
    C = np.zeros((nj, hand.nq))
    c0 = np.zeros(nj)
    for t, r in enumerate(rows):
        if r >= 0:
            C[t], c0[t] = hand.joint_map.C[r], hand.joint_map.c0[r]
    if nq_all != sum(r >= 0 for r in rows):
        return None
    tip_joint, tip_R, tip_p = [], [], []
    for fid in hand._fids:  # noqa: SLF001
        fr = m.frames[fid]
        R, p = np.array(fr.placement.rotation), np.array(fr.placement.translation)
        pj = int(fr.parentJoint)
        if pj == 0:
            R, p = Rb @ R, Rb @ p + pb
        tip_joint.append(index[pj] if pj > 0 else -1)
        tip_R.append(R)
        tip_p.append(p)
    if not parent:
        return None
    return _model(parent, kind, R0, p0, axis, C, c0, tip_joint, tip_R, tip_p)


def matches(hand: Hand, model: TreeModel, seed: int = 0) -> bool:
    """Whether the compiled kinematics of ``model`` equal ``hand``'s own (poses, J and K) at random angles within
    the limits: to :data:`CHECK_RTOL` of each array's largest entry, K to :data:`FD_RTOL` where the backend
    takes it by central differences (the default of :meth:`~kincontact.hands.base.Hand.kinematics_with_derivatives`)."""
    rng = np.random.default_rng(seed)
    nq = hand.nq
    lo = np.maximum(np.nan_to_num(np.asarray(getattr(hand, "lower", -1.0), dtype=float), nan=-1.0), -1.0) * np.ones(nq)
    hi = np.minimum(np.nan_to_num(np.asarray(getattr(hand, "upper", 1.0), dtype=float), nan=1.0), 1.0) * np.ones(nq)
    q = rng.uniform(np.minimum(lo, hi), np.maximum(lo, hi), (3, nq))
    qd = rng.normal(size=(3, nq))
    ref = hand.kinematics_with_derivatives(q, qd)
    got = CompiledKinematics(model).kinematics_with_derivatives(q, qd)
    differences = type(hand).kinematics_with_derivatives is Hand.kinematics_with_derivatives
    for k, (a, b) in enumerate(zip(got, ref)):
        tol = FD_RTOL if (k == 3 and differences) else CHECK_RTOL
        if a.shape != b.shape or not np.all(np.isfinite(a)) or float(np.abs(a - b).max()) > tol * max(float(np.abs(b).max()), 1e-300):
            return False
    return True


def tree_model_of(hand: Hand) -> TreeModel | None:
    """The kinematic tree of ``hand`` (:class:`TreeModel`), or None when its backend is not one this module reads
    (the built-in chains, Pinocchio), its model has joints the kernel does not handle, or the compiled
    kinematics differ from the backend's (:func:`matches`)."""
    from .chain import ChainHand

    model = None
    try:
        if isinstance(hand, ChainHand):
            model = _chain_model(hand)
        elif type(hand).__name__ == "PinocchioHand" and hasattr(hand, "_fids"):
            model = _pinocchio_model(hand)
    except (AttributeError, KeyError, ValueError):  # an adapter of another shape: keep the backend
        return None
    if model is None or not matches(hand, model):
        return None
    return model


_CACHE: "weakref.WeakKeyDictionary[Hand, CompiledKinematics | None]" = weakref.WeakKeyDictionary()


def compiled_kinematics(hand: Hand) -> CompiledKinematics | None:
    """The :class:`CompiledKinematics` of ``hand`` (made once per hand object), or None (:func:`tree_model_of`)."""
    try:
        return _CACHE[hand]
    except KeyError:
        pass
    model = tree_model_of(hand)
    ck = None if model is None else CompiledKinematics(model)
    _CACHE[hand] = ck
    return ck
