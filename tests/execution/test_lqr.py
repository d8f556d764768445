"""The time-varying LQR recursion against closed forms: the infinite-horizon gain of the
discrete Riccati equation (scipy), and the one-step optimum of a scalar problem."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from study.execution.lqr import tvlqr_gains


def double_integrator(h: float = 0.05):
    """A point mass on a line (position, velocity), force input, zero-order hold over h s."""
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[h**2 / 2], [h]])
    return A, B


def test_a_long_horizon_reproduces_the_infinite_horizon_gain():
    A, B = double_integrator()
    Q, R = np.diag([10.0, 1.0]), np.array([[0.1]])
    K, P = tvlqr_gains([A] * 400, [B] * 400, Q, R, Q_final=np.zeros((2, 2)))
    X = solve_discrete_are(A, B, Q, R)
    K_inf = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    np.testing.assert_allclose(K[0], K_inf, rtol=1e-9)
    np.testing.assert_allclose(P[0], X, rtol=1e-9)
    # the closed loop of the infinite-horizon gain is stable, the gain is not trivially zero
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K[0]))) < 1 and np.all(np.abs(K[0]) > 0.1)
    # near the end the gain differs: the final cost is zero, so the last step does nothing
    np.testing.assert_allclose(K[-1], 0.0, atol=1e-12)


def test_one_step_scalar_optimum():
    """min_u q x^2 + r u^2 + qf (a x + b u)^2  ->  u = -qf a b / (r + qf b^2) x."""
    a, b, q, r, qf = 1.3, 0.7, 2.0, 0.5, 4.0
    K, P = tvlqr_gains([np.array([[a]])], [np.array([[b]])], np.array([[q]]), np.array([[r]]), np.array([[qf]]))
    assert K[0, 0, 0] == pytest.approx(qf * a * b / (r + qf * b**2))
    k = K[0, 0, 0]
    assert P[0, 0, 0] == pytest.approx(q + r * k**2 + qf * (a - b * k) ** 2)


def test_time_varying_steps_use_their_own_matrices():
    """A system that only has an input on the last of two steps: the first gain is zero."""
    A = [np.eye(1), np.eye(1)]
    B = [np.zeros((1, 1)), np.ones((1, 1))]
    K, _ = tvlqr_gains(A, B, np.eye(1), np.eye(1), 10 * np.eye(1))
    assert K[0, 0, 0] == 0.0 and K[1, 0, 0] == pytest.approx(10 / 11)


def test_bad_shapes_and_an_indefinite_r_are_refused():
    A, B = double_integrator()
    with pytest.raises(ValueError, match="one matrix per step"):
        tvlqr_gains([A, A], [B], np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="step 0 has A"):
        tvlqr_gains([np.eye(3)], [B], np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="R must be positive definite"):
        tvlqr_gains([A], [B], np.eye(2), np.zeros((1, 1)))
