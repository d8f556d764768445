"""The MacMPEC validation subset (``../shared/macmpec/PROBLEMS.md``), each a few lines on MPCC.

``PROBLEMS[name]()`` builds one problem; its ``meta["f_star"]`` is the best known objective.
Pass criterion of the validation table: feasible and complementary to 1e-6 and
``|f - f*| <= 1e-4 max(1, |f*|)``; feasible but worse is "feasible, not optimal".
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from problems.mpcc import MPCC

inf = np.inf
PROBLEMS: dict[str, Callable[[], MPCC]] = {}


def _problem(name: str, f_star: float):
    def register(build: Callable[[], dict]) -> Callable[[], MPCC]:
        def make() -> MPCC:
            return MPCC(name=name, meta={"kind": "macmpec", "f_star": f_star}, **build())

        PROBLEMS[name] = make
        return make

    return register


def _sym(n: int) -> ca.SX:
    return ca.SX.sym("x", n)


@_problem("bard1", 17.0)
def _bard1():
    v = _sym(5)
    x, y, l1, l2, l3 = (v[i] for i in range(5))
    return dict(
        x=v,
        f=(x - 5) ** 2 + (2 * y + 1) ** 2,
        g=2 * (y - 1) - 1.5 * x + l1 - 0.5 * l2 + l3,
        lbx=0,
        G=ca.vertcat(3 * x - y - 3, -x + 0.5 * y + 4, -x - y + 7),
        H=ca.vertcat(l1, l2, l3),
    )


@_problem("bard3", -12.6787)
def _bard3():
    v = _sym(6)
    x1, x2, y1, y2, l1, l2 = (v[i] for i in range(6))
    return dict(
        x=v,
        f=-(x1**2) - 3 * x2 - 4 * y1 + y2**2,
        g=ca.vertcat(x1**2 + 2 * x2, 2 * y1 + 2 * l1 - 3 * l2, -5 - l1 + 4 * l2),
        lbg=[-inf, 0, 0],
        ubg=[4, 0, 0],
        lbx=0,
        G=ca.vertcat(x1**2 - 2 * x1 + x2**2 - 2 * y1 + y2 + 3, x2 + 3 * y1 - 4 * y2 - 4),
        H=ca.vertcat(l1, l2),
    )


@_problem("desilva", -1.0)
def _desilva():
    v = _sym(6)
    x1, x2, y1, y2, l1, l2 = (v[i] for i in range(6))
    return dict(
        x=v,
        f=x1**2 - 2 * x1 + x2**2 - 2 * x2 + y1**2 + y2**2,
        g=ca.vertcat(2 * y1 - 2 * x1 + 2 * (y1 - 1) * l1, 2 * y2 - 2 * x2 + 2 * (y2 - 1) * l2),
        lbx=[0, 0, -inf, -inf, 0, 0],
        ubx=[2, 2, inf, inf, inf, inf],
        G=ca.vertcat(0.25 - (y1 - 1) ** 2, 0.25 - (y2 - 1) ** 2),
        H=ca.vertcat(l1, l2),
    )


@_problem("df1", 0.0)
def _df1():
    v = _sym(2)
    x, y = v[0], v[1]
    return dict(
        x=v,
        f=(x - 1 - y) ** 2,
        g=ca.vertcat(x**2, (x - 1) ** 2 + (y - 1) ** 2),
        lbg=-inf,
        ubg=[2, 3],
        lbx=[-1, 0],
        ubx=[2, inf],
        G=y - x**2 + 1,
        H=y,
    )


@_problem("gauvin", 20.0)
def _gauvin():
    v = _sym(3)
    x, y, u = v[0], v[1], v[2]
    return dict(
        x=v,
        f=x**2 + (y - 10) ** 2,
        lbx=0,
        ubx=[15, inf, inf],
        G=ca.vertcat(4 * (x + 2 * y - 30) + u, 20 - x - y),
        H=ca.vertcat(y, u),
    )


@_problem("jr1", 0.5)
def _jr1():
    z = _sym(2)
    return dict(x=z, f=(z[0] - 1) ** 2 + z[1] ** 2, lbx=[-inf, 0], G=z[1], H=z[1] - z[0])


@_problem("jr2", 0.5)
def _jr2():
    z = _sym(2)
    return dict(x=z, f=(z[1] - 1) ** 2 + z[0] ** 2, lbx=[-inf, 0], G=z[1], H=z[1] - z[0])


@_problem("kth1", 0.0)
def _kth1():
    z = _sym(2)
    return dict(x=z, f=z[0] + z[1], lbx=0, G=z[0], H=z[1])


@_problem("kth2", 0.0)
def _kth2():
    z = _sym(2)
    return dict(x=z, f=z[0] + (z[1] - 1) ** 2, lbx=0, G=z[0], H=z[1])


@_problem("kth3", 0.5)
def _kth3():
    z = _sym(2)
    return dict(x=z, f=0.5 * (z[0] - 1) ** 2 + (z[1] - 1) ** 2, lbx=0, G=z[0], H=z[1])


@_problem("nash1", 0.0)
def _nash1():
    v = _sym(6)
    x1, x2, y1, y2, l1, l2 = (v[i] for i in range(6))
    return dict(
        x=v,
        f=0.5 * ((x1 - y1) ** 2 + (x2 - y2) ** 2),
        g=ca.vertcat(-34 + 2 * y1 + 8 / 3 * y2 + l1, -24.25 + 1.25 * y1 + 2 * y2 + l2),
        lbx=[0, 0, -inf, -inf, 0, 0],
        ubx=[10, 10, inf, inf, inf, inf],
        G=ca.vertcat(15 - x2 - y1, 15 - x1 - y2),
        H=ca.vertcat(l1, l2),
    )


@_problem("outrata31", 3.2077)
def _outrata31():
    v = _sym(5)
    x1, x2, x3, x4, y = (v[i] for i in range(5))
    F = ca.vertcat(
        (1 + 0.2 * y) * x1 - (3 + 1.333 * y) - 0.333 * x3 + 2 * x1 * x4,
        (1 + 0.1 * y) * x2 - y + x3 + 2 * x2 * x4,
        0.333 * x1 - x2 + 1 - 0.1 * y,
        9 + 0.1 * y - x1**2 - x2**2,
    )
    return dict(x=v, f=0.5 * ((x1 - 3) ** 2 + (x2 - 4) ** 2), lbx=0, ubx=[inf] * 4 + [10], G=F, H=v[0:4])


@_problem("ralph2", 0.0)
def _ralph2():
    v = _sym(2)
    x, y = v[0], v[1]
    return dict(x=v, f=x**2 + y**2 - 4 * x * y, lbx=[0, -inf], G=x, H=y)


@_problem("scholtes1", 2.0)
def _scholtes1():
    v = _sym(3)
    x, y1, y2 = v[0], v[1], v[2]
    return dict(
        x=v, f=(x + 1) ** 2 + (y1 - 2.5) ** 2 + (y2 + 1) ** 2, lbx=[0, -inf, 0], G=-ca.exp(x) + y1 - ca.exp(y2), H=x
    )


@_problem("scholtes3", 0.5)
def _scholtes3():
    v = _sym(2)
    return dict(x=v, f=0.5 * ((v[0] - 1) ** 2 + (v[1] - 1) ** 2), lbx=0, x0=[1e-4, 1e-4], G=v[0], H=v[1])


@_problem("scale1", 1.0)
def _scale1():
    v = _sym(2)
    return dict(x=v, f=(100 * v[0] - 1) ** 2 + (v[1] - 1) ** 2, G=v[0], H=v[1])


@_problem("scale2", 1.0)
def _scale2():
    v = _sym(2)
    return dict(x=v, f=100 * (v[0] - 1) ** 2 + (v[1] - 1) ** 2, G=v[0], H=v[1])


@_problem("stackelberg1", -3266.67)
def _stackelberg1():
    v = _sym(3)
    x, y, lam = v[0], v[1], v[2]
    return dict(
        x=v, f=0.5 * x**2 + 0.5 * x * y - 95 * x, g=2 * y + 0.5 * x - 100 - lam, lbx=0, ubx=[200, inf, inf], G=y, H=lam
    )


@_problem("flp2", 0.0)
def _flp2():
    v = _sym(4)
    x1, x2, y1, y2 = (v[i] for i in range(4))
    return dict(
        x=v,
        f=0.5 * ((x1 + x2 + y1 - 15) ** 2 + (x1 + x2 + y2 - 15) ** 2),
        lbx=0,
        ubx=[10, 10, inf, inf],
        G=ca.vertcat(y1, y2),
        H=ca.vertcat(8 / 3 * x1 + 2 * x2 + 2 * y1 + 8 / 3 * y2 - 36, 2 * x1 + 1.25 * x2 + 1.25 * y1 + 2 * y2 - 25),
    )


@_problem("bilevel1", 0.0)
def _bilevel1():
    v = _sym(10)
    x1, x2, y1, y2 = (v[i] for i in range(4))
    l1, l2, l3, l4, l5, l6 = (v[i] for i in range(4, 10))
    return dict(
        x=v,
        f=2 * x1 + 2 * x2 - 3 * y1 - 3 * y2 - 60,
        g=ca.vertcat(
            x1 + x2 + y1 - 2 * y2, 2 * y1 - 2 * x1 + 40 - (l1 - l2 - 2 * l5), 2 * y2 - 2 * x2 + 40 - (l3 - l4 - 2 * l6)
        ),
        lbg=[-inf, 0, 0],
        ubg=[40, 0, 0],
        lbx=[0, 0, -inf, -inf] + [0] * 6,
        ubx=[50, 50] + [inf] * 8,
        G=ca.vertcat(y1 + 10, 20 - y1, y2 + 10, 20 - y2, x1 - 2 * y1 - 10, x2 - 2 * y2 - 10),
        H=ca.vertcat(l1, l2, l3, l4, l5, l6),
    )


@_problem("ex9.1.4", -37.0)
def _ex914():
    v = _sym(10)
    x, y = v[0], v[1]
    s = [v[2 + i] for i in range(4)]
    lam = [v[6 + i] for i in range(4)]
    return dict(
        x=v,
        f=x - 4 * y,
        g=ca.vertcat(
            -2 * x + y + s[0],
            2 * x + 5 * y + s[1],
            2 * x - 3 * y + s[2],
            -y + s[3],
            lam[0] + 5 * lam[1] - 3 * lam[2] - lam[3] + 1,
        ),
        lbg=[0, 108, -4, 0, 0],
        ubg=[0, 108, -4, 0, 0],
        lbx=0,
        G=ca.vertcat(*lam),
        H=ca.vertcat(*s),
    )


def classify(mpcc: MPCC, x: np.ndarray, objective: float, success: bool) -> str:
    """'solved' (valid and at f*), 'feasible' (valid, worse or better than f*), or 'failed'."""
    if not success:
        return "failed"
    f_star = mpcc.meta["f_star"]
    return "solved" if abs(objective - f_star) <= 1e-4 * max(1.0, abs(f_star)) else "feasible"
