"""Compiled (numba) contact-presence tests: one call per sample for the per-sample consistency test, the
pooled presence test and the consistent fingers' cost, no Python in between.

:class:`CompiledPresence` is the compiled twin of :mod:`kincontact.presence`'s reference
(:class:`~kincontact.presence.Presence`, :func:`~kincontact.presence.classify_fingers` and
:func:`~kincontact.presence.subset_cost`), for the estimators that test every sample of a log in order
(``tests/test_presence.py`` checks both agree to round-off). The leave-one-out and joining statistics are
costs of finger subsets; within one sample each subset's cost is computed once (a table indexed by the
subset's bit mask), so in the common case (every finger in contact and consistent) the presence test and
the consistent fingers' cost cost no extra solves. A subset's cost ``c − gᵀH⁺g`` is computed by
symmetric-pivoted elimination of ``[H | g]`` instead of the reference's eigen-decomposition: ``g`` lies in
the range of ``H`` by construction, so every generalised inverse gives the same value. The observer's
compiled cycle (:mod:`kincontact.observer_kernels`) uses the same kernels.
The pooled evidence of the last ``span`` seconds lives in a ring buffer and is summed in the reference's
order (oldest first), so the pooled sums are the reference's to the last bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._linalg import chi2_ppf
from .measure import RANK_RTOL

__all__ = [
    "CompiledPresence",
    "presence_step_kernel",
    "subset_cost_kernel",
    "subset_cost_memo",
    "classify_kernel",
    "pooled_presence_kernel",
    "peer_scale_kernel",
    "max_pooled_samples",
    "separation_kernel",
    "eliminate",
]

_jit = njit(cache=True, error_model="numpy")

#: the subset-cost table has 2**n entries: the compiled test serves scenes of at most this many fingers
MAX_FINGERS = 16


@_jit
def eliminate(H, g, c, rtol):
    """``(c − gᵀH⁺g, rank)`` of a symmetric PSD ``H (6, 6)`` with ``g`` in its range, by symmetric-pivoted
    elimination of ``[H | g]`` (both overwritten); a pivot at or below ``rtol`` times the largest diagonal
    entry ends it (the rank)."""
    top = 0.0
    for a in range(6):
        top = max(top, H[a, a])
    tol = rtol * top
    quad = 0.0
    rank = 0
    if top > 0.0:
        for j in range(6):
            piv = j
            for i in range(j + 1, 6):
                if H[i, i] > H[piv, piv]:
                    piv = i
            if not H[piv, piv] > tol:
                break
            if piv != j:  # symmetric swap of row/column j and piv, and of g
                for k in range(6):
                    x = H[j, k]
                    H[j, k] = H[piv, k]
                    H[piv, k] = x
                for k in range(6):
                    x = H[k, j]
                    H[k, j] = H[k, piv]
                    H[k, piv] = x
                x = g[j]
                g[j] = g[piv]
                g[piv] = x
            dj = H[j, j]
            quad += g[j] * g[j] / dj
            for i in range(j + 1, 6):
                li = H[i, j] / dj
                g[i] -= li * g[j]
                for k in range(j + 1, 6):
                    H[i, k] -= li * H[j, k]
            rank += 1
    return c - quad, rank


@_jit
def accumulate(bits, Hf, gf, cf, H, g):
    """The object-twist normal equations of the fingers in the bit mask ``bits``: their ``Hf``, ``gf`` summed into
    ``H (6, 6)``, ``g (6,)`` (overwritten); returns their ``cf`` summed."""
    n = Hf.shape[0]
    for a in range(6):
        g[a] = 0.0
        for b in range(6):
            H[a, b] = 0.0
    c = 0.0
    for i in range(n):
        if (bits >> i) & 1:
            c += cf[i]
            for a in range(6):
                g[a] += gf[i, a]
                for b in range(6):
                    H[a, b] += Hf[i, a, b]
    return c


@_jit
def popcount(bits, n):
    """The number of the ``n`` low bits of ``bits`` that are set."""
    cnt = 0
    for f in range(n):
        cnt += (bits >> f) & 1
    return cnt


@_jit
def subset_cost_memo(bits, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol):
    """Cost and numerical rank of the fingers in the bit mask ``bits`` (memoised per sample): ``c − gᵀH⁺g`` by
    symmetric-pivoted elimination of ``[H | g]``; a pivot at or below ``rtol`` times the largest diagonal entry
    ends it (the rank). ``H (6, 6)``, ``g (6,)``: scratch."""
    if memo_ok[bits]:
        return memo_c[bits], memo_r[bits]
    cost, rank = eliminate(H, g, accumulate(bits, Hf, gf, cf, H, g), rtol)
    memo_c[bits] = cost
    memo_r[bits] = rank
    memo_ok[bits] = True
    return cost, rank


@_jit
def subset_cost_kernel(Hf, gf, cf, keep, rtol):
    """:func:`kincontact.presence.subset_cost` compiled: ``(cost, rank)`` of the fingers ``keep (n,)`` (bool)."""
    n = Hf.shape[0]
    bits = 0
    for i in range(n):
        if keep[i]:
            bits |= 1 << i
    memo_c = np.empty(1 << n)
    memo_r = np.empty(1 << n, dtype=np.int64)
    memo_ok = np.zeros(1 << n, dtype=np.bool_)
    return subset_cost_memo(bits, Hf, gf, cf, memo_c, memo_r, memo_ok, np.empty((6, 6)), np.empty(6), rtol)


@_jit
def classify_kernel(Hf, gf, cf, members, nfree, sigma2, energy, chi_tab, min_inc, rtol, memo_c, memo_r, memo_ok, H, g, sig, st, thr,
              bad, stat, a_join, dof_join):
    """The per-sample part of :func:`kincontact.presence.classify_fingers`: the leave-one-out test among the
    fingers ``members`` in contact (``bad``, ``stat``; :func:`kincontact.presence.leave_one_out`) and each
    finger's joining statistic against the members this sample finds consistent (``a_join``, ``dof_join``;
    :func:`kincontact.presence.join_statistics`). ``chi_tab[k]``: the threshold with ``max(k, 1)`` dof."""
    n = Hf.shape[0]
    for i in range(n):
        bad[i] = not members[i]
        stat[i] = 0.0
    active = 0
    n_in = 0
    for i in range(n):
        if members[i]:
            active |= 1 << i
            n_in += 1
    if n_in >= 2:
        first = True
        while True:
            na = 0
            for i in range(n):
                if (active >> i) & 1:
                    na += 1
            if na < 2:
                break
            c_all, r_all = subset_cost_memo(active, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
            any_sig = False
            for i in range(n):
                sig[i] = False
                if not (active >> i) & 1:
                    continue
                c_m, r_m = subset_cost_memo(active & ~(1 << i), Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
                dof = 6 - nfree[i] - (r_all - r_m)
                st[i] = max(c_all - c_m, 0.0) / sigma2
                if first:
                    stat[i] = st[i]
                thr[i] = chi_tab[max(dof, 1)]
                sig[i] = (st[i] > thr[i]) and (dof > 0)  # significant against the noise
                any_sig = any_sig or sig[i]
            first = False
            if not any_sig:
                break
            if na == 2:  # the two share one inconsistency (equal statistics): both go if either qualifies
                for i in range(n):
                    if (active >> i) & 1 and sig[i] and st[i] * sigma2 > min_inc * energy[i]:
                        active = 0
                        break
                break
            # the most significant finger is the suspect; it goes only if its inconsistency is also a part of
            # its own motion (else nobody: a lesser finger's inconsistency may be the suspect's, seen through it)
            worst = -1
            best = -np.inf
            for i in range(n):
                if (active >> i) & 1 and sig[i] and st[i] / thr[i] > best:
                    best = st[i] / thr[i]
                    worst = i
            if not st[worst] * sigma2 > min_inc * energy[worst]:
                break
            active &= ~(1 << worst)
        for i in range(n):
            if members[i]:
                bad[i] = not ((active >> i) & 1)
    good = 0
    for i in range(n):
        if not bad[i]:
            good |= 1 << i
    for i in range(n):
        a_join[i] = 0.0
        dof_join[i] = 0
        base = good & ~(1 << i)
        if popcount(base, n) < 2:
            continue
        c0, r0 = subset_cost_memo(base, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
        c1, r1 = subset_cost_memo(base | (1 << i), Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
        k = 6 - nfree[i] - (r1 - r0)
        if k > 0:
            a_join[i] = max(c1 - c0, 0.0) / sigma2
            dof_join[i] = k


@_jit
def peer_scale_kernel(bad, Hf, gf, cf, nfree, sigma2, memo_c, memo_r, memo_ok, H, g, rtol):
    """:func:`kincontact.presence.peer_scale` of the fingers not ``bad (n,)``: their cost per degree of
    freedom (σ² units), NaN with fewer than two or no degree of freedom left."""
    n = Hf.shape[0]
    good = 0
    cnt = 0
    free = 0
    for i in range(n):
        if not bad[i]:
            good |= 1 << i
            cnt += 1
            free += 6 - nfree[i]
    if cnt < 2:
        return np.nan
    c, r = subset_cost_memo(good, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
    dim = free - r
    if dim <= 0:
        return np.nan
    return max(c, 0.0) / sigma2 / dim


@_jit
def pooled_presence_kernel(t, a, dof, sigma2, energy, scale, span, rho, ratio, chi_tab, pin, ring_t, ring_f, ring_dof, ring_i):
    """:meth:`kincontact.presence.Presence.update` on a ring buffer: the sample at ``t`` (s) with joining
    statistics ``a (n,)``, their dof ``dof (n,)``, ``sigma2``, energies ``energy (n,)`` and the consistent
    fingers' cost per dof ``scale`` (σ² units; not finite: the previous sample's, 1 before any) added, the
    samples older than ``span`` dropped, and ``pin (n,)`` (on entry 1.0 for the fingers in contact so far, 0.0
    for the others) set to the verdict (``rho`` ρ, ``ratio`` R). ``ring_t (cap, 3)``: time, σ², scale; ``ring_f (cap, n, 3)``: statistic,
    energy, dof × scale; ``ring_dof (cap, n)``; ``ring_i``: head, count. The caller guarantees room for one
    more sample."""
    cap = ring_t.shape[0]
    n = a.shape[0]
    head, count = ring_i[0], ring_i[1]
    if not np.isfinite(scale):
        scale = ring_t[(head + count - 1) % cap, 2] if count > 0 else 1.0
    slot = (head + count) % cap
    ring_t[slot, 0] = t
    ring_t[slot, 1] = sigma2
    ring_t[slot, 2] = scale
    for i in range(n):
        ring_f[slot, i, 0] = a[i]
        ring_f[slot, i, 1] = energy[i]
        ring_f[slot, i, 2] = dof[i] * scale if dof[i] > 0 else 0.0
        ring_dof[slot, i] = dof[i]
    count += 1
    while count > 0 and ring_t[head, 0] <= t - span:
        head = (head + 1) % cap
        count -= 1
    ring_i[0], ring_i[1] = head, count
    first = min(count, cap - head)  # the buffer's samples in time order: [head, head + first), then from 0
    s2_sum = 0.0
    for k in range(count):
        s2_sum += ring_t[head + k if k < first else k - first, 1]
    for i in range(n):
        S = 0.0
        K = 0
        A = 0.0
        Eg = 0.0
        P = 0.0
        for k in range(count):  # (no modulo per sample: an integer division each cost more than the sums)
            b = head + k if k < first else k - first
            S += ring_f[b, i, 0]
            K += ring_dof[b, i]
            A += ring_f[b, i, 0] * ring_t[b, 1]
            Eg += ring_f[b, i, 1]
            P += ring_f[b, i, 2]
        out = K > 0 and S > chi_tab[min(K, chi_tab.shape[0] - 1)] and S > ratio * P and A > rho * Eg
        if not out and pin[i] == 0.0:
            # back in only on evidence of contact: a motion the noise does not explain, and consistent
            # (a finger that is out and still, or an object at rest, fits any contact and says nothing)
            out = Eg * count <= s2_sum * chi_tab[min(6 * count, chi_tab.shape[0] - 1)]
        pin[i] = 0.0 if out else 1.0


@_jit
def presence_step_kernel(t, Hf, gf, cf, nfree, sigma2, energy, chi_tab, min_inc, rtol, span, ratio, in_contact, ring_t, ring_f,
                         ring_dof, ring_i, bad, stat):
    """One sample of :func:`kincontact.presence.classify_fingers` with its pooled test
    (:meth:`kincontact.presence.Presence.update`) on a ring buffer, then the cost of the fingers it keeps.

    ``t`` (s); ``Hf (n, 6, 6)``, ``gf (n, 6)``, ``cf (n,)`` the sample's per-finger normal-equation parts;
    ``nfree (n,)``; ``sigma2``; ``energy (n,)`` each finger's whitened twist energy; ``chi_tab[k]`` the
    threshold with ``max(k, 1)`` dof, at least as long as the largest pooled dof + 1; ``min_inc`` ρ; ``rtol``
    the rank tolerance; ``span`` (s); ``ratio`` R of the pooled test. State, updated in place: ``in_contact
    (n,)`` bool, ``ring_t (cap, 3)`` (time, σ², scale), ``ring_f (cap, n, 3)`` (joining statistic, energy,
    dof × scale), ``ring_dof (cap, n)``, ``ring_i`` (head, count), ``cap`` at least the most samples within
    ``span`` plus one. Output: ``bad (n,)`` (left out of this
    sample: out of contact or inconsistent), ``stat (n,)`` (the leave-one-out statistic for fingers in contact,
    the joining one for the others, σ² units). Returns ``(cost, rank)`` of the fingers kept (``~bad``)."""
    n = Hf.shape[0]
    size = 1 << n
    memo_c = np.empty(size)
    memo_r = np.empty(size, dtype=np.int64)
    memo_ok = np.zeros(size, dtype=np.bool_)
    H = np.empty((6, 6))
    g = np.empty(6)
    sig = np.zeros(n, dtype=np.bool_)
    st = np.zeros(n)
    thr = np.zeros(n)
    a = np.zeros(n)
    dof = np.zeros(n, dtype=np.int64)
    members = in_contact.copy()
    classify_kernel(Hf, gf, cf, members, nfree, sigma2, energy, chi_tab, min_inc, rtol, memo_c, memo_r, memo_ok, H, g, sig, st, thr,
              bad, stat, a, dof)
    # pooled presence test over the last `span` seconds (Presence.update)
    # the consistent fingers' cost per dof, needed only by the peer comparison (ratio > 0)
    scale = peer_scale_kernel(bad, Hf, gf, cf, nfree, sigma2, memo_c, memo_r, memo_ok, H, g, rtol) if ratio > 0.0 else 1.0
    pin = np.empty(n)
    for i in range(n):
        pin[i] = 1.0 if in_contact[i] else 0.0
    pooled_presence_kernel(t, a, dof, sigma2, energy, scale, span, min_inc, ratio, chi_tab, pin, ring_t, ring_f, ring_dof, ring_i)
    for i in range(n):
        in_contact[i] = pin[i] != 0.0
    for i in range(n):
        if not members[i]:
            stat[i] = a[i]
        bad[i] = bad[i] or not in_contact[i]
    keep = 0
    for i in range(n):
        if not bad[i]:
            keep |= 1 << i
    return subset_cost_memo(keep, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)


@_jit
def separation_kernel(Hf, gf, cf, good, a, b, sigma2, rtol, away, dof):
    """:func:`kincontact.presence.separation_statistics` compiled: into ``away (n,)``, ``dof (n,)`` each finger's
    whitened normal velocity away from the object relative to the object twist of the fingers ``good (n,)``
    other than itself (σ units; squared, the cost increase when only its normal row ``a (n, 6)``, ``b (n,)``
    joins them), and its degrees of freedom. The sign comes from the others' object twist (any solution of
    their normal equations: with a degree of freedom the row lies in their range)."""
    n = Hf.shape[0]
    memo_c = np.empty(1 << n)
    memo_r = np.empty(1 << n, dtype=np.int64)
    memo_ok = np.zeros(1 << n, dtype=np.bool_)
    H = np.empty((6, 6))
    g = np.empty(6)
    H0 = np.empty((6, 6))
    g0 = np.empty(6)
    bits = 0
    for i in range(n):
        if good[i]:
            bits |= 1 << i
    for i in range(n):
        away[i] = 0.0
        dof[i] = 0
        base = bits & ~(1 << i)
        if popcount(base, n) < 2:
            continue
        c0, r0 = subset_cost_memo(base, Hf, gf, cf, memo_c, memo_r, memo_ok, H, g, rtol)
        c = accumulate(base, Hf, gf, cf, H0, g0) + b[i] * b[i]
        for p in range(6):
            g[p] = g0[p] + a[i, p] * b[i]
            for q in range(6):
                H[p, q] = H0[p, q] + a[i, p] * a[i, q]
        c1, r1 = eliminate(H, g, c, rtol)
        k = 1 - (r1 - r0)
        if k > 0:
            resid = b[i] - np.dot(a[i], np.linalg.pinv(H0) @ g0)
            away[i] = -np.sign(resid) * np.sqrt(max(c1 - c0, 0.0) / sigma2)
            dof[i] = k


def max_pooled_samples(t: np.ndarray, span: float) -> int:
    """The most samples of the times ``t (m,)`` (s, increasing) that one pooled test holds: within ``(t_j −
    span, t_j]`` for some ``j``."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return 1
    first = np.searchsorted(t, t - span, side="right")
    return int(np.max(np.arange(t.size) - first + 1))


class CompiledPresence:
    """Per-sample consistency and pooled presence test of ``n`` fingers over a log's samples in time order:
    the compiled twin of :class:`kincontact.presence.Presence` with :func:`kincontact.presence.classify_fingers`
    and :func:`kincontact.presence.subset_cost` (module docstring).

    ``span`` (s) and ``false_alarm`` α as in :class:`~kincontact.presence.Presence`, ``min_inconsistency`` ρ
    as in :func:`~kincontact.presence.leave_one_out`, ``ratio`` R of the pooled test; ``n_free (n,)`` the
    contact types' free components; ``max_samples`` the most samples within one ``span``
    (:func:`max_pooled_samples` of the times the test will see).
    """

    def __init__(self, n: int, span: float, false_alarm: float, min_inconsistency: float, n_free, max_samples: int,
                 ratio: float):
        if n > MAX_FINGERS:
            raise ValueError(f"CompiledPresence: at most {MAX_FINGERS} fingers, got {n}")
        self.n = n
        self.span = float(span)
        self.rho = float(min_inconsistency)
        self.ratio = float(ratio)
        self.n_free = np.ascontiguousarray(n_free, dtype=np.int64)
        cap = int(max_samples) + 1
        # thresholds for every dof a test can meet: one sample's (≤ 6 per finger) and the pooled sums
        kmax = max(7 * n, 6 * cap) + 1
        self.chi_tab = np.ascontiguousarray(chi2_ppf(1.0 - float(false_alarm), np.maximum(np.arange(kmax), 1)), dtype=float)
        self.in_contact = np.ones(n, dtype=np.bool_)
        self._ring_t = np.zeros((cap, 3))
        self._ring_f = np.zeros((cap, n, 3))
        self._ring_dof = np.zeros((cap, n), dtype=np.int64)
        self._ring_i = np.zeros(2, dtype=np.int64)

    def step(self, t: float, Hf: np.ndarray, gf: np.ndarray, cf: np.ndarray, sigma2: float, energy: np.ndarray):
        """Test the sample at time ``t`` (s; after the previous one): ``Hf (n, 6, 6)``, ``gf (n, 6)``, ``cf (n,)``
        its per-finger normal-equation parts (:class:`kincontact.measure.Evaluation`), ``sigma2`` the residual
        variance, ``energy (n,)`` each finger's whitened twist energy. Returns ``(left_out (n,), statistic (n,),
        cost, rank)``: as :func:`kincontact.presence.classify_fingers`, then the cost of the fingers not left out
        and its rank as :func:`kincontact.presence.subset_cost`. :attr:`in_contact` is updated."""
        bad = np.empty(self.n, dtype=np.bool_)
        stat = np.empty(self.n)
        cost, rank = presence_step_kernel(
            float(t), Hf, gf, cf, self.n_free, float(sigma2), energy, self.chi_tab, self.rho, RANK_RTOL, self.span, self.ratio,
            self.in_contact,
            self._ring_t, self._ring_f, self._ring_dof, self._ring_i, bad, stat,
        )
        return bad, stat, float(cost), int(rank)

    @property
    def last_scale(self) -> float:
        """As :attr:`kincontact.presence.Presence.last_scale`: the scale the last :meth:`step` pooled."""
        head, count = self._ring_i
        return float(self._ring_t[(head + count - 1) % self._ring_t.shape[0], 2]) if count > 0 else 1.0

    def reinstate(self, i: int) -> None:
        """As :meth:`kincontact.presence.Presence.reinstate`: finger ``i`` in contact, its pooled evidence dropped."""
        self.in_contact[i] = True
        self._ring_f[:, i, :] = 0.0
        self._ring_dof[:, i] = 0
