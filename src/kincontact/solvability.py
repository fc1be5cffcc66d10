"""Solvability of the contact equation (paper Table 1) and the rank-based count for given data.

The paper counts equations and unknowns: with ``n`` fingers and ``l`` constrained contact-velocity
components per finger, eq. 6 has ``6(n−1)`` equations in ``(6−l)n`` contact velocities and ``2n`` contact
parameters. Case 1 (``l n ≥ 6 + 2n``) is determined from one sample, case 2 (``6 < l n < 6 + 2n``) needs
several samples, case 3 (``l n ≤ 6``) is "generally underdetermined".

The counting ignores structure. What the data actually constrain is the rank of the residual's
Jacobian with respect to the contact parameters, which :func:`structural_constraints` computes on a
generic configuration:

- rolling with twist: ``3n − 6`` scalar constraints per sample for ``n ≥ 3``, and **1** for ``n = 2``
  (the distance between the two contact points is kept; the rotation about the line through both contacts
  is invisible). The paper's counting calls ``n = 2`` (``l n = 6``) case 3, yet with several samples from
  varied configurations both contacts are determined (from a single configuration only up to the mirror of
  each contact along the line through both);
- plain rolling: ``4n − 6``;
- sliding: ``max(n − 3, 0)``: nothing for ``n ≤ 3``, and for ``n ≥ 4`` only the normals, up to sign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import ContactType
from .errors import InputError
from .scene import Scene

__all__ = ["paper_case", "expected_constraints", "structural_constraints", "Solvability", "solvability"]

PAPER_CASE_TEXT = {
    1: "generally (over-)determined from one sample",
    2: "overdetermined in the contact velocities; several samples needed",
    3: "generally underdetermined",
}


def paper_case(n: int, l: int) -> int:  # noqa: E741 - l is the paper's symbol (Table 1) and a keyword of this public function
    """The paper's Table 1 case (1, 2 or 3) for ``n`` fingers with ``l`` contact conditions each."""
    if n < 1 or not 0 <= l <= 6:
        raise InputError(f"paper_case: expected n >= 1 and 0 <= l <= 6, got n={n}, l={l}")
    if l * n >= 6 + 2 * n:
        return 1
    if l * n > 6:
        return 2
    return 3


def expected_constraints(n: int, contact: ContactType | str) -> int:
    """Scalar constraints on the contacts per sample for ``n`` fingers of one contact type (closed form)."""
    ct = ContactType.parse(contact)
    if n < 2:
        return 0
    if ct is ContactType.ROLLING_TWIST:
        return 1 if n == 2 else 3 * n - 6
    if ct is ContactType.ROLLING:
        return 4 * n - 6
    return max(n - 3, 0)


def structural_constraints(scene: Scene, rng: int = 0, m: int = 8) -> tuple[int, int]:
    """``(per_sample, total)``: rank of one sample's Jacobian and of ``m`` stacked generic samples.

    Computed numerically at generic contacts and motions, so it covers mixed contact types.
    """
    from .measure import Problem, evaluate
    from .synthetic import synthetic_log

    g = np.random.default_rng(rng)
    u = np.stack([g.uniform(-np.pi, np.pi, scene.n), g.uniform(0.3, 1.2, scene.n)], axis=-1)
    log, truth = synthetic_log(scene, u, m=m, rng=g)
    pb = Problem.from_log(log, scene)
    ev = evaluate(pb, truth["s"][None], full_jacobian=True, exact_rank=True)
    J = ev.J[0].reshape(m, 6 * scene.n, 2 * scene.n)
    sv = np.linalg.svd(J, compute_uv=False)
    tol = 1e-8 * max(np.sqrt(pb.energy / m), 1e-300)
    per = int(np.max(np.sum(sv > tol, axis=-1)))
    total = int(np.sum(np.linalg.svd(J.reshape(-1, 2 * scene.n), compute_uv=False) > tol * np.sqrt(m)))
    return per, total


@dataclass(frozen=True)
class Solvability:
    """Paper's counting next to the structural rank for a scene."""

    n: int
    l: tuple[int, ...]  # noqa: E741 - the paper's symbol (Table 1); a public field
    paper_case: int | None
    paper_text: str
    per_sample: int
    determined: int
    unknowns: int

    def summary(self) -> str:
        pc = "mixed contact types" if self.paper_case is None else f"case {self.paper_case} ({self.paper_text})"
        return (
            f"n = {self.n}, l = {self.l}: paper's Table 1: {pc}; structural rank: {self.per_sample} constraint(s) "
            f"per sample, {self.determined} of {self.unknowns} contact parameters determined by generic data"
        )


def solvability(scene: Scene) -> Solvability:
    """Table 1's case and the structural counts for ``scene``."""
    ls = tuple(ct.n_constraints for ct in scene.contact_types)
    case = paper_case(scene.n, ls[0]) if len(set(ls)) == 1 else None
    per, total = structural_constraints(scene)
    return Solvability(scene.n, ls, case, "" if case is None else PAPER_CASE_TEXT.get(case, ""), per, total, 2 * scene.n)
