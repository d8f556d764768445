"""Positive definite Hessian models for the SQP's convex QP.

* :class:`InertiaShift` (``hessian="exact"``): the exact Lagrangian Hessian ``H`` plus a
  diagonal shift ``tau I``, with tau chosen by an inertia test in the manner of Ipopt
  (Waechter & Biegler 2006, Alg. IC): try tau = 0, else start from a third of the last
  successful shift (or ``tau_init``) and multiply by ``growth`` until ``H + tau I`` has a
  Cholesky-like factorisation with positive pivots. The test is a sparse LU of the
  symmetric matrix with diagonal pivoting only (SuperLU, ``diag_pivot_thresh = 0``, a
  symmetric fill-reducing ordering): then ``U = D L'`` and the signs of ``diag(U)`` are
  the inertia (Sylvester). A zero or negative pivot means "not positive definite".
* :class:`DampedBFGS` (``hessian="bfgs"``): Powell-damped BFGS on the Lagrangian gradient
  differences, dense (n x n), so limited to ``max_variables``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def positive_definite(B: sp.csc_matrix, pivot_tol: float = 0.0) -> bool:
    """True when the symmetric sparse B has only positive pivots in an LDL'-like factorisation."""
    try:
        lu = spla.splu(
            B.tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:  # exactly singular pivot
        return False
    if not np.array_equal(lu.perm_r, lu.perm_c):  # an off-diagonal pivot was needed: indefinite or singular
        return False
    d = lu.U.diagonal()
    return bool(np.all(d > pivot_tol * max(1.0, float(np.max(np.abs(d))))))


class InertiaShift:
    """``B = H + tau I`` with the smallest tau (on a geometric grid) that makes B positive definite."""

    def __init__(
        self, tau_min: float = 1e-10, tau_init: float = 1e-4, growth: float = 8.0, tau_max: float = 1e20
    ) -> None:
        self.tau_min, self.tau_init, self.growth, self.tau_max = tau_min, tau_init, growth, tau_max
        self.last = 0.0
        self.tests = 0  # factorisations tried (for the trace)

    def shift(self, H: sp.csc_matrix, floor: float = 0.0) -> float:
        """tau >= floor for which H + tau I is positive definite (raises if none below tau_max)."""
        n = H.shape[0]
        eye = sp.identity(n, format="csc")
        self.tests = 0
        tau = floor
        if tau == 0.0:
            self.tests += 1
            if positive_definite(H):
                self.last = 0.0
                return 0.0
            tau = max(self.tau_min, self.last / 3) if self.last > 0 else self.tau_init
        while tau <= self.tau_max:
            self.tests += 1
            if positive_definite(H + tau * eye):
                self.last = tau
                return tau
            tau *= self.growth if self.last > 0 else 100.0 / 8.0 * self.growth
        raise np.linalg.LinAlgError(f"no shift up to {self.tau_max:g} makes the Hessian positive definite")


class DampedBFGS:
    """Dense Powell-damped BFGS approximation of the Lagrangian Hessian (Nocedal & Wright, Proc. 18.2)."""

    def __init__(self, n: int, scale: float = 1.0, max_variables: int = 1500) -> None:
        if n > max_variables:
            raise ValueError(
                f"hessian='bfgs': the dense model has {n} variables > max_variables={max_variables}; "
                "use hessian='exact' (sparse) for this size"
            )
        self.B = scale * np.eye(n)
        self.skipped = 0

    def update(self, s: np.ndarray, y: np.ndarray) -> None:
        Bs = self.B @ s
        sBs = float(s @ Bs)
        if sBs <= 1e-16 or not np.all(np.isfinite(y)):
            self.skipped += 1
            return
        sy = float(s @ y)
        theta = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
        r = theta * y + (1 - theta) * Bs
        self.B += np.outer(r, r) / float(s @ r) - np.outer(Bs, Bs) / sBs
