"""Small problems shared by the backend tests, as fixtures (each test gets a fresh NLP)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems import NLP
from problems.macmpec import PROBLEMS


@pytest.fixture
def rosenbrock() -> NLP:
    """Rosenbrock's function from (-1.2, 1); minimum 0 at (1, 1)."""
    y = ca.SX.sym("y", 2)
    return NLP(x=y, f=100 * (y[1] - y[0] ** 2) ** 2 + (1 - y[0]) ** 2, x0=[-1.2, 1.0], name="rosenbrock")


@pytest.fixture
def hs71() -> NLP:
    """Hock-Schittkowski 71 from its standard start (1, 5, 5, 1); f* = 17.0140173."""
    x = ca.SX.sym("x", 4)
    return NLP(
        x=x,
        f=x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
        g=ca.vertcat(x[0] * x[1] * x[2] * x[3], ca.sumsqr(x)),
        lbg=[25, 40],
        ubg=[np.inf, 40],
        lbx=1,
        ubx=5,
        x0=[1, 5, 5, 1],
        name="hs71",
    )


@pytest.fixture
def jr1():
    """MacMPEC's jr1 (an MPCC; f* = 0.5 at (0.5, 0.5))."""
    return PROBLEMS["jr1"]()


def _independent_kkt(nlp: NLP, x: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray) -> float:
    """max |grad f + J' lam_g + lam_x| with derivatives from a fresh CasADi graph (not the solver's)."""
    grad = ca.Function("g", [nlp.x], [ca.gradient(nlp.f, nlp.x)])(x)
    jac = ca.Function("j", [nlp.x], [ca.jacobian(nlp.g, nlp.x)])(x) if nlp.ng else ca.DM(0, nlp.nx)
    r = np.asarray(grad).ravel() + (np.asarray(jac).T @ lam_g if nlp.ng else 0) + lam_x
    return float(np.max(np.abs(r)))


@pytest.fixture
def independent_kkt():
    """The stationarity residual of a point, computed independently of every backend."""
    return _independent_kkt
