"""Transcription accuracy on an ODE with a known solution: the project's Hermite-Simpson
midpoint formulas converge at fourth order. (Euler's first order is seen on the pushing
task itself: its replay drift shrinks as N grows, ``tests/planning/test_solve.py``.)"""

import numpy as np

from problems.pushing.transcription import hermite_midpoint, hermite_midpoint_slope

A = np.array([[0.0, 1.0], [-4.0, -0.2]])  # damped oscillator x'' + 0.2 x' + 4 x = 0


def exact(t):
    from scipy.linalg import expm

    return expm(A * t) @ np.array([1.0, 0.0])


def hermite_simpson(T, N):
    """Solve the HS defect equations step by step (linear ODE: one linear solve per step)."""
    h = T / N
    x = np.array([1.0, 0.0])
    eye = np.eye(2)
    for _ in range(N):
        # unknown y = x_{n+1}; defect: slope_c - A x_c = 0 with x_c, slope_c linear in y
        def defect(y, x=x):
            xc = hermite_midpoint(x, y, A @ x, A @ y, h)
            return hermite_midpoint_slope(x, y, A @ x, A @ y, h) - A @ xc

        b = defect(np.zeros(2))
        M = np.column_stack([defect(e) - b for e in eye])
        x = np.linalg.solve(M, -b)
    return x


def observed_order(method):
    T = 2.0
    errs = [np.linalg.norm(method(T, N) - exact(T)) for N in (20, 40, 80)]
    return np.log2(errs[0] / errs[1]), np.log2(errs[1] / errs[2])


def test_hermite_simpson_is_fourth_order():
    assert all(3.8 < p < 4.2 for p in observed_order(hermite_simpson))
