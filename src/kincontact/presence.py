"""Contact presence: which listed fingers touch the object, sample by sample, from the joint log alone.

The per-sample consistency test (:func:`leave_one_out`) asks whether one sample's
motion of a finger is explained by the others' object twist at the finger's estimated contact. A finger
that does not touch the object often passes it on a single sample (its motion is small, or noise covers
the mismatch), and a touching finger fails it now and then (noise, a short slip). Presence pools the
evidence over a short span instead: with ``a_ij`` the cost increase (in units of the residual variance
σ²) when finger ``i`` joins the others at sample ``j``, ``k_ij`` its degrees of freedom and ``τ_j`` the
cost per degree of freedom of the fingers that sample finds consistent (:func:`peer_scale`, σ² units), the
finger is **out of contact** when over the last ``span`` seconds all of

* ``Σ_j a_ij > χ²_{1-α}(Σ_j k_ij)`` — the mismatch is statistically significant against the noise,
* ``Σ_j a_ij > R Σ_j k_ij τ_j`` — it is ``R`` times what the touching fingers show (model errors of the
  object, of soft contacts, of the noise model are in every finger's statistics and count against none),
* ``Σ_j a_ij σ_j² > ρ Σ_j e_ij`` — it is a part ``ρ`` of the finger's own measured motion (energy
  ``e_ij``): model errors of its own (tip shape, kinematics) grow with its motion;

and **in contact** otherwise. A finger out of contact is back in when the pooled test passes at its
estimated contact *and* its own motion over the span is more than the noise explains (``Σ_j e_ij >
χ²_{1-α}(6 N) · mean σ²`` over the span's ``N`` samples), or when the estimator, refitting its contact,
finds it consistent again (:meth:`Presence.reinstate`). Without the motion condition a finger that is out
and still passes the test whenever the object is nearly at rest (a reversal of its motion): any contact
explains no motion, which is no evidence of contact.

**Slip or separation** (:class:`Separation`). A finger the pooled test finds inconsistent is left out of the
object-motion estimate, but it is reported out of contact only if its inconsistency is also a separation:
a tip that lifts off moves away from the object along the contact normal, steadily, while a tip that slips
violates the rolling constraint along the tangent plane and stays on the surface (what reaches the normal
of a slip, through a contact estimate a little off, or of a soft contact's changing penetration, changes
sign and does not add up to a gap). With ``r_ij`` the whitened normal velocity of finger ``i`` away from
the object at sample ``j`` relative to the consistent fingers' object twist (:func:`separation_statistics`,
σ units, ``r_ij²`` the cost increase when only that component joins them; ``l_ij`` ∈ {0, 1} its degrees of
freedom), the finger is separated when over the last ``span`` seconds ``Σ_j r_ij > 0`` and
``(Σ_j r_ij)² > χ²_{1-α}(1) Σ_j l_ij`` and ``(Σ_j r_ij)² > R Σ_j l_ij τ_j``: the mean normal velocity
points away from the object, more than the noise and ``R`` times more than the consistent fingers' model
errors explain (under either, ``Σ_j r_ij`` has the variance ``Σ_j l_ij`` resp. ``Σ_j l_ij τ_j``). It stays
separated (out of contact) until the pooled test takes it back in. An inconsistent finger that is not
separated is *slipping*: reported in contact, left out of the fits. Where the normal component is not
testable over the span (``Σ_j l_ij = 0``: the other fingers leave an object motion along it free, e.g. two
rolling-twist contacts) nothing tells a slip from a separation, and the finger is out of contact as without
this test. A mean normal velocity *into* the object by the same criteria (``Σ_j r_ij < 0``) is a tip pressed
into a soft contact for a while; for ``span`` seconds without a break it is an object that moves through
where the tip would be, a finger that is not in contact (an idle finger beside a moving object), and out.
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache

import numpy as np

from ._linalg import chi2_ppf
from .measure import pinv_sym

__all__ = [
    "Presence",
    "Separation",
    "join_statistics",
    "leave_one_out",
    "classify_fingers",
    "subset_cost",
    "peer_scale",
    "separation_rows",
    "separation_statistics",
]


@lru_cache(maxsize=None)
def _threshold(alpha: float, dof: int) -> float:
    """The χ² quantile ``1 − alpha`` with ``dof`` (at least 1) degrees of freedom of the pooled tests, computed once
    per pair (the tests ask for the same few at every sample)."""
    return float(chi2_ppf(1.0 - alpha, max(dof, 1)))


class Presence:
    """Pooled contact-presence test over the samples of the last ``span`` seconds for ``n`` fingers
    (module docstring): ``false_alarm`` α of the significance test, ``ratio`` R of the comparison with the
    consistent fingers, ``min_inconsistency`` ρ of the comparison with the finger's own motion.
    """

    def __init__(self, n: int, span: float, false_alarm: float, ratio: float, min_inconsistency: float):
        self.n = n
        self.span = float(span)
        self.alpha = float(false_alarm)
        self.ratio = float(ratio)
        self.rho = float(min_inconsistency)
        self._buf: deque = deque()
        self.in_contact = np.ones(n, dtype=bool)

    def update(self, t: float, stat: np.ndarray, dof: np.ndarray, sigma2: float, energy: np.ndarray, scale: float) -> np.ndarray:
        """Add the per-finger statistics of the sample at time ``t`` (s) and return the fingers in contact ``(n,)``.

        ``stat (n,)``: cost increase when each finger joins the others, units of σ²; ``dof (n,)``: its
        degrees of freedom (0: not testable at this sample); ``sigma2``: the residual variance used;
        ``energy (n,)``: each finger's whitened twist energy; ``scale``: the consistent fingers' cost per
        degree of freedom at this sample, units of σ² (:func:`peer_scale`; not finite: the previous sample's,
        1 before any).
        """
        if not np.isfinite(scale):
            scale = self._buf[-1][5] if self._buf else 1.0
        self._buf.append((float(t), np.array(stat, dtype=float), np.array(dof, dtype=int), float(sigma2),
                          np.asarray(energy, dtype=float), float(scale)))
        while self._buf[0][0] <= t - self.span:
            self._buf.popleft()
        S = np.zeros(self.n)
        K = np.zeros(self.n, dtype=int)
        A = np.zeros(self.n)
        Eg = np.zeros(self.n)
        P = np.zeros(self.n)
        for _, st, k, s2, e, sc in self._buf:
            S += st
            K += k
            A += st * s2
            Eg += e
            P += np.where(k > 0, k * sc, 0.0)
        out = np.array([K[i] > 0 and S[i] > _threshold(self.alpha, int(K[i])) and S[i] > self.ratio * P[i] and A[i] > self.rho * Eg[i]
                        for i in range(self.n)])
        # back in only on evidence of contact: a motion the noise does not explain (module docstring)
        count = len(self._buf)
        still = Eg * count <= sum(b[3] for b in self._buf) * _threshold(self.alpha, 6 * count)
        out |= ~self.in_contact & still
        self.in_contact = ~out
        return self.in_contact.copy()

    @property
    def last_scale(self) -> float:
        """The consistent fingers' cost per degree of freedom the last :meth:`update` used (σ² units; 1 before any)."""
        return self._buf[-1][5] if self._buf else 1.0

    def reinstate(self, i: int) -> None:
        """Finger ``i`` is in contact again (found consistent at a refitted contact): its pooled evidence,
        gathered at the contact it had, is dropped."""
        self.in_contact[i] = True
        for _, st, k, *_ in self._buf:
            st[i] = 0.0
            k[i] = 0


class Separation:
    """Slip or separation of the fingers a :class:`Presence` test finds inconsistent (module docstring): the
    normal-velocity evidence of the last ``span`` seconds pooled for ``n`` fingers, ``false_alarm`` α and
    ``ratio`` R as in :class:`Presence`. :attr:`separated` ``(n,)``: out of contact (latched until the
    presence test takes the finger back in).
    """

    def __init__(self, n: int, span: float, false_alarm: float, ratio: float):
        self.n = n
        self.span = float(span)
        self.alpha = float(false_alarm)
        self.ratio = float(ratio)
        self._buf: deque = deque()
        self.separated = np.zeros(n, dtype=bool)
        self._since = np.full(n, np.inf)  # since when each slipping finger's normal velocity points into the object (s)

    def update(self, t: float, away: np.ndarray, dof: np.ndarray, scale: float, in_contact: np.ndarray) -> np.ndarray:
        """Add the sample at time ``t`` (s) and return the fingers in contact ``(n,)`` bool: those the presence
        test has in contact (``in_contact (n,)``, after its update for this sample) and those it has out whose
        pooled normal evidence is no separation (slipping).

        ``away (n,)``, ``dof (n,)``: :func:`separation_statistics` of the sample (σ units); ``scale``: the
        consistent fingers' cost per degree of freedom (σ² units, :attr:`Presence.last_scale`).
        """
        self._buf.append((float(t), np.array(away, dtype=float), np.array(dof, dtype=int), float(scale)))
        while self._buf[0][0] <= t - self.span:
            self._buf.popleft()
        inc = np.asarray(in_contact, dtype=bool)
        self.separated &= ~inc
        thr = _threshold(self.alpha, 1)
        for i in np.flatnonzero(~inc & ~self.separated):  # the pooled sums only where the verdict needs them
            S = P = 0.0
            K = 0
            for _, r, k, sc in self._buf:
                S += r[i]
                K += k[i]
                P += k[i] * sc
            coherent = K > 0 and S * S > thr * K and S * S > self.ratio * P
            if not (coherent and S < 0.0):
                self._since[i] = np.inf
            else:  # pressing in: for a while (a soft contact), not for longer than the span
                self._since[i] = min(self._since[i], float(t))
            # untestable (the others leave the normal free: no evidence either way): out, as without this test
            self.separated[i] = K == 0 or (coherent and S > 0.0) or t - self._since[i] >= self.span
        self._since[inc | self.separated] = np.inf
        return ~self.separated


def separation_rows(W: np.ndarray, A: np.ndarray, z: np.ndarray, d: np.ndarray, normal: np.ndarray):
    """The whitened normal-velocity constraint of each finger of one sample: ``(a (n, 6), b (n,))`` such that
    ``(b − aᵀ V)²`` is the squared whitened normal component of the finger's contact velocity relative to an
    object twist ``V``.

    ``W``, ``A (n, 6, 6)``, ``z (n, 6)``: whitening, whitened change of reference point and whitened measured
    twists (:class:`kincontact.measure.Problem`, robust weights applied); ``d (n, 3)`` contact point minus tip
    origin and ``normal (n, 3)`` the outward tip normal (world axes). The normal component of the relative
    twist ``x = (v, ω)`` (``LOCAL_WORLD_ALIGNED`` at the tip origin) is ``cᵀ x`` with ``c = (n, d × n)``; the
    whitened residual is ``W x``, so the constraint's unit whitened direction is ``u = W⁻ᵀ c / |W⁻ᵀ c|``,
    orthogonal to every whitened free direction of the contact types (their contact velocity is
    tangential): the normal part is one component of the full residual. ``a = Aᵀ u``, ``b = uᵀ z``.
    """
    c = np.concatenate([normal, np.cross(d, normal)], axis=-1)
    u = np.linalg.solve(np.swapaxes(W, -1, -2), c[..., None])[..., 0]
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return np.einsum("...ba,...b->...a", A, u), np.einsum("...a,...a->...", u, z)


def separation_statistics(Hf, gf, cf, good, a, b, sigma2: float):
    """Per finger, the whitened normal velocity away from the object relative to the object twist of the fingers
    ``good (n,)`` other than itself (σ units; its square is the increase of the sample's cost when only that
    component of the finger's contact velocity, :func:`separation_rows` ``a (n, 6)``, ``b (n,)``, joins them,
    object twist re-fitted), and its degrees of freedom (1, or 0 where the others fix nothing along it or
    are fewer than two). Other arguments as :func:`join_statistics`.

    With ``V₀`` the others' object twist the normal residual is ``b − aᵀV₀``; ``b`` is the tip's component along
    the whitened outward tip normal, so a tip that leaves the object has ``b − aᵀV₀ < 0``."""
    n = Hf.shape[0]
    away = np.zeros(n)
    dof = np.zeros(n, dtype=int)
    for i in range(n):
        base = np.asarray(good, dtype=bool).copy()
        base[i] = False
        if base.sum() < 2:
            continue
        c0, r0 = subset_cost(Hf, gf, cf, base)
        H0, g0 = Hf[base].sum(0), gf[base].sum(0)
        H = H0 + np.outer(a[i], a[i])
        g = g0 + a[i] * b[i]
        Hp, r1 = pinv_sym(H)
        k = 1 - (int(r1) - r0)
        if k > 0:
            inc = max(float(cf[base].sum() + b[i] ** 2 - g @ Hp @ g) - c0, 0.0) / sigma2
            resid = b[i] - a[i] @ (pinv_sym(H0)[0] @ g0)
            away[i] = -np.sign(resid) * np.sqrt(inc)
            dof[i] = k
    return away, dof


def subset_cost(Hf: np.ndarray, gf: np.ndarray, cf: np.ndarray, keep: np.ndarray) -> tuple[float, int]:
    """One sample's inconsistency over the fingers ``keep`` (object twist re-fitted), from the per-finger
    parts ``Hf (n, 6, 6)``, ``gf (n, 6)``, ``cf (n,)`` of :class:`kincontact.measure.Evaluation`, and the
    rank of that object-twist normal matrix."""
    H, g = Hf[keep].sum(0), gf[keep].sum(0)
    Hp, rank = pinv_sym(H)
    return float(cf[keep].sum() - g @ Hp @ g), int(rank)


def peer_scale(Hf: np.ndarray, gf: np.ndarray, cf: np.ndarray, good: np.ndarray, n_free: np.ndarray, sigma2: float) -> float:
    """One sample's cost per degree of freedom (units of σ²) over the fingers ``good (n,)`` bool (object twist
    re-fitted): the inconsistency that fingers in contact show, model errors included; NaN with fewer than
    two such fingers or no degree of freedom left. Arguments as :func:`join_statistics`."""
    if good.sum() < 2:
        return float("nan")
    c, r = subset_cost(Hf, gf, cf, good)
    dim = int(np.sum(6 - np.asarray(n_free)[good])) - r
    return max(c, 0.0) / sigma2 / dim if dim > 0 else float("nan")


def join_statistics(Hf: np.ndarray, gf: np.ndarray, cf: np.ndarray, members: np.ndarray, n_free: np.ndarray, sigma2: float):
    """Per finger, the increase of one sample's cost when it joins the other ``members`` (in σ² units) and
    its degrees of freedom; fingers whose other members are fewer than two get ``(0, 0)`` (not testable).

    ``Hf (n, 6, 6)``, ``gf (n, 6)``, ``cf (n,)``: per-finger parts of the object-twist normal equations
    (:class:`kincontact.measure.Evaluation`); ``members (n,)`` bool; ``n_free (n,)`` free contact components.
    """
    n = Hf.shape[0]
    stat = np.zeros(n)
    dof = np.zeros(n, dtype=int)
    for i in range(n):
        base = members.copy()
        base[i] = False
        if base.sum() < 2:
            continue
        c0, r0 = subset_cost(Hf, gf, cf, base)
        with_i = base.copy()
        with_i[i] = True
        c1, r1 = subset_cost(Hf, gf, cf, with_i)
        k = 6 - int(n_free[i]) - (r1 - r0)
        if k > 0:
            stat[i] = max(c1 - c0, 0.0) / sigma2
            dof[i] = k
    return stat, dof


def leave_one_out(Hf, gf, cf, sigma2: float, energy_f, n_free, chi_table, min_inconsistency: float):
    """Greedy leave-one-out consistency test of one sample's fingers.

    ``Hf (n, 6, 6)``, ``gf (n, 6)``, ``cf (n,)``: per-finger parts of the object-twist normal equations and
    of the whitened data energy (:class:`kincontact.measure.Evaluation`), ``sigma2`` the residual scale,
    ``energy_f (n,)`` each finger's whitened twist energy, ``n_free (n,)`` the contact types' free
    components, ``chi_table[k-1]`` the chi-square threshold with ``k`` degrees of freedom.
    Repeatedly: for every finger still taking part, the increase of the fit's cost when it joins the
    others (exact); the finger whose increase is the most significant (over its χ² threshold) is flagged if
    that increase also exceeds ``min_inconsistency`` of its own motion's energy, and the test stops
    otherwise (a lesser finger's inconsistency may be the suspect's, seen through the object twist it
    drags: flagging it instead left a lifting finger in and a touching one out). With two fingers left an
    inconsistency cannot be attributed and both are flagged. Returns (flags ``(n,)``, statistics in units of σ²).
    """
    n = Hf.shape[0]
    k = np.asarray(n_free)
    active = np.ones(n, dtype=bool)
    stat_out = np.zeros(n)
    while active.sum() >= 2:
        idx = np.flatnonzero(active)
        H, g, c = Hf[idx].sum(0), gf[idx].sum(0), cf[idx].sum()
        Hall = np.concatenate([H[None], H[None] - Hf[idx]])
        gall = np.concatenate([g[None], g[None] - gf[idx]])
        call = np.concatenate([[c], c - cf[idx]])
        Hp, rk = pinv_sym(Hall)
        cost = call - np.einsum("fi,fij,fj->f", gall, Hp, gall)
        na = len(idx)
        dim_all = 6 * na - k[idx].sum() - int(rk[0])
        dim_m = 6 * (na - 1) - (k[idx].sum() - k[idx]) - rk[1:]
        dof = (dim_all - dim_m).astype(int)
        stat = np.maximum(cost[0] - cost[1:], 0.0) / sigma2
        if na == n:
            stat_out[idx] = stat
        thr = np.array([chi_table[max(d, 1) - 1] for d in dof])
        sig = (stat > thr) & (dof > 0)  # significant against the noise
        if not sig.any():
            break
        part = stat * sigma2 > min_inconsistency * energy_f[idx]  # a part of the finger's own motion
        if na == 2:  # the two share one inconsistency (equal statistics): both go if either qualifies
            if np.any(sig & part):
                active[idx] = False
            break
        # the most significant finger is the suspect; it goes only if its inconsistency is also a part of its own
        # motion (else nobody: a lesser finger's inconsistency may be the suspect's, seen through it)
        w = int(np.argmax(np.where(sig, stat / thr, -np.inf)))
        if not part[w]:
            break
        active[idx[w]] = False
    return ~active, stat_out


def classify_fingers(t: float, Hf, gf, cf, presence: Presence, n_free, sigma2: float, energy, chi_table, min_inconsistency: float):
    """The verdict on each finger of the sample at time ``t`` (s): ``(left_out (n,), statistic (n,))``.

    First the per-sample test (:func:`leave_one_out`) among the fingers in contact; then each finger's
    presence evidence (:func:`join_statistics`) against the fingers in contact that this sample finds
    consistent, pooled by ``presence`` (updated in place). A finger is left out of this sample's estimate
    when it is out of contact or inconsistent here. ``statistic``: the leave-one-out increase for fingers
    in contact, the joining increase for the others (units of σ²).
    """
    n = Hf.shape[0]
    members = presence.in_contact.copy()
    bad = ~members
    ii = np.flatnonzero(members)
    stat = np.zeros(n)
    if len(ii) >= 2:
        b_in, s_in = leave_one_out(Hf[ii], gf[ii], cf[ii], sigma2, energy[ii], np.asarray(n_free)[ii], chi_table, min_inconsistency)
        bad[ii] = b_in
        stat[ii] = s_in
    a, dof = join_statistics(Hf, gf, cf, ~bad, n_free, sigma2)
    scale = peer_scale(Hf, gf, cf, ~bad, n_free, sigma2) if presence.ratio > 0 else 1.0  # only the peer comparison needs it
    inc = presence.update(t, a, dof, sigma2, energy, scale)
    out = ~members
    stat[out] = a[out]
    return bad | ~inc, stat
