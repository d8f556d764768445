"""Time-varying LQR about a trajectory: the backward Riccati recursion of discrete time.

For the linearised deviations ``dx_{n+1} = A_n dx_n + B_n du_n`` (n = 0..N-1) and the cost
``sum_n (dx_n' Q dx_n + du_n' R du_n) + dx_N' Q_N dx_N``, the optimal feedback is
``du_n = -K_n dx_n`` with, from ``P_N = Q_N`` backwards::

    K_n = (R + B_n' P_{n+1} B_n)^{-1} B_n' P_{n+1} A_n
    P_n = Q + A_n' P_{n+1} (A_n - B_n K_n)

(symmetrised at every step). For constant ``A, B`` and a long horizon ``K_0`` tends to the
infinite-horizon gain of the discrete algebraic Riccati equation
(``tests/execution/test_lqr.py`` compares it with :func:`scipy.linalg.solve_discrete_are`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def tvlqr_gains(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    Q: np.ndarray,
    R: np.ndarray,
    Q_final: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``K`` (N x m x n) and cost-to-go matrices ``P`` (N+1 x n x n) of the recursion above.

    ``A[n]`` is n_x x n_x and ``B[n]`` n_x x n_u for each of the N steps; ``Q`` (n_x x n_x) is
    positive semidefinite, ``R`` (n_u x n_u) positive definite, ``Q_final`` defaults to ``Q``.
    """
    A = [np.asarray(a, float) for a in A]
    B = [np.asarray(b, float) for b in B]
    if len(A) != len(B) or not A:
        raise ValueError(f"tvlqr: A and B need one matrix per step, got {len(A)} and {len(B)}")
    nx, nu = B[0].shape
    Q, R = np.asarray(Q, float), np.asarray(R, float)
    Qf = Q if Q_final is None else np.asarray(Q_final, float)
    for n, (a, b) in enumerate(zip(A, B, strict=True)):
        if a.shape != (nx, nx) or b.shape != (nx, nu):
            raise ValueError(f"tvlqr: step {n} has A {a.shape} and B {b.shape}, expected {(nx, nx)} and {(nx, nu)}")
    if Q.shape != (nx, nx) or Qf.shape != (nx, nx) or R.shape != (nu, nu):
        raise ValueError(f"tvlqr: Q, Q_final must be {nx} x {nx} and R {nu} x {nu}")
    if np.any(np.linalg.eigvalsh((R + R.T) / 2) <= 0):
        raise ValueError("tvlqr: R must be positive definite")
    N = len(A)
    K = np.zeros((N, nu, nx))
    P = np.zeros((N + 1, nx, nx))
    P[N] = Qf
    for n in range(N - 1, -1, -1):
        a, b, p = A[n], B[n], P[n + 1]
        K[n] = np.linalg.solve(R + b.T @ p @ b, b.T @ p @ a)
        pn = Q + a.T @ p @ (a - b @ K[n])
        P[n] = (pn + pn.T) / 2
    return K, P


__all__ = ["tvlqr_gains"]
