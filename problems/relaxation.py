"""Complementarity relaxation schemes: an MPCC and a scheme give one NLP with parameter sigma.

Each scheme rewrites every pair ``0 <= G_i perp H_i >= 0``; ``sigma`` is the last entry
of the relaxed NLP's parameter vector, so a schedule changes it without a rebuild.

=====================  ===========================================================
scheme                 rows per pair (sigma >= 0)
=====================  ===========================================================
exact                  G >= 0, H >= 0, G H <= 0   (no relaxation; sigma unused)
seed                   G >= 0, H >= 0, 0 <= G H <= sigma   (the seed's box, VI.B)
scholtes               G >= 0, H >= 0, G H <= sigma       (Scholtes 2001)
smoothing              G >= 0, H >= 0, G H = sigma
fischer-burmeister     G + H - sqrt(G^2 + H^2 + sigma^2) = 0
penalty                G >= 0, H >= 0; objective + (1/sigma) sum_i G_i H_i
elastic-inf            G >= 0, H >= 0, G H <= s; one slack s in [0, s_max],
                       objective + s / sigma  (Anitescu's elastic mode)
kadrani                G >= -sigma, H >= -sigma, (G - sigma)(H - sigma) <= 0
                       (Kadrani, Dussault, Benchakroun 2009)
lin-fukushima          G H <= sigma^2, (G + sigma)(H + sigma) >= sigma^2
                       (Lin, Fukushima 2005)
=====================  ===========================================================

A sign row ``G_i >= 0`` whose G_i is a single variable already bounded below by 0 is left
to the variable bound (interior-point and SQP backends treat bounds better than rows).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from problems.mpcc import MPCC, NLP

SCHEMES = (
    "exact",
    "seed",
    "scholtes",
    "smoothing",
    "fischer-burmeister",
    "penalty",
    "elastic-inf",
    "kadrani",
    "lin-fukushima",
)


def _variable_index(expr: ca.SX, x: ca.SX) -> np.ndarray:
    """For each entry of expr: the index in x of the single variable it is, else -1."""
    out = np.full(expr.numel(), -1)
    if not isinstance(expr, ca.SX) or expr.numel() == 0:
        return out
    jac = ca.DM(ca.Function("j", [x], [ca.jacobian(expr, x)])(np.zeros(x.numel()))).full()
    for i in range(expr.numel()):
        if expr[i].is_symbolic():
            out[i] = int(np.flatnonzero(jac[i])[0])
    return out


def _bounded_variable(expr: ca.SX, x: ca.SX, lbx: np.ndarray) -> np.ndarray:
    """For each entry of expr: True when it is a single variable of x with lower bound >= 0."""
    idx = _variable_index(expr, x)
    return (idx >= 0) & (lbx[np.maximum(idx, 0)] >= 0)


def relax(mpcc: MPCC, scheme: str, s_max: float = 1e3) -> NLP:
    """The relaxed NLP of ``mpcc`` under ``scheme``; its last parameter is sigma."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: {scheme!r} is not one of {', '.join(SCHEMES)}")
    sigma = ca.SX.sym("sigma")
    G, H, x = mpcc.G, mpcc.H, mpcc.x
    n = mpcc.npairs
    rows, lo, hi = [mpcc.g], [mpcc.lbg], [mpcc.ubg]
    f = mpcc.f
    lbx, ubx, x0 = mpcc.lbx, mpcc.ubx, mpcc.x0
    xs = x

    def add(e: ca.SX, lower: float, upper: float) -> None:
        rows.append(e)
        lo.append(np.full(e.numel(), lower))
        hi.append(np.full(e.numel(), upper))

    def signs() -> None:
        for e in (G, H):
            keep = np.flatnonzero(~_bounded_variable(e, x, lbx))
            if keep.size:
                add(e[keep.tolist()], 0.0, np.inf)

    if n:
        prod = G * H
        if scheme == "exact":
            signs()
            add(prod, -np.inf, 0.0)
        elif scheme == "seed":
            signs()
            add(prod - sigma, -np.inf, 0.0)
            add(prod, 0.0, np.inf)
        elif scheme == "scholtes":
            signs()
            add(prod - sigma, -np.inf, 0.0)
        elif scheme == "smoothing":
            signs()
            add(prod - sigma, 0.0, 0.0)
        elif scheme == "fischer-burmeister":
            add(G + H - ca.sqrt(G**2 + H**2 + sigma**2), 0.0, 0.0)
        elif scheme == "penalty":
            signs()
            f = f + ca.sum1(prod) / sigma
        elif scheme == "elastic-inf":
            s = ca.SX.sym("elastic_s")
            xs = ca.vertcat(x, s)
            lbx, ubx, x0 = np.r_[lbx, 0.0], np.r_[ubx, s_max], np.r_[x0, 0.0]
            signs()
            add(prod - s, -np.inf, 0.0)
            f = f + s / sigma
        elif scheme == "kadrani":
            add(G + sigma, 0.0, np.inf)
            add(H + sigma, 0.0, np.inf)
            add((G - sigma) * (H - sigma), -np.inf, 0.0)
        elif scheme == "lin-fukushima":
            add(prod - sigma**2, -np.inf, 0.0)
            add((G + sigma) * (H + sigma) - sigma**2, 0.0, np.inf)
    return NLP(
        x=xs,
        f=f,
        g=ca.vertcat(*rows),
        lbg=np.concatenate(lo),
        ubg=np.concatenate(hi),
        lbx=lbx,
        ubx=ubx,
        x0=x0,
        p=ca.vertcat(mpcc.p, sigma),
        p_value=np.r_[mpcc.p_value, 1.0],
        name=f"{mpcc.name}/{scheme}",
        blocks=mpcc.blocks,
        meta=mpcc.meta | {"scheme": scheme, "base_nx": mpcc.nx},
    )


class Branches:
    """The MPCC's branch NLPs: ``G_i = 0, H_i >= 0`` or ``G_i >= 0, H_i = 0`` per pair, an
    ordinary NLP with sigma = 0 (used by polishing).

    A side that is a single variable with lower bound 0 (a force, a gap or slip slack, a
    speed) is fixed through that variable's upper bound, the others are rows ``[G; H]``
    whose bounds choose the branch. Bounds instead of rows matter: a variable shared by
    several pairs (a collocation knot force pairs with the gaps of its knot and of both
    adjacent midpoints) would otherwise be fixed by several identical rows, a rank-deficient
    Jacobian on which the interior point spends many factorisations per iteration.
    """

    def __init__(self, mpcc: MPCC) -> None:
        self.mpcc = mpcc
        # a side that is a variable with lower bound exactly 0 is fixed through its upper bound
        self.g_var, self.h_var = (
            np.where((i >= 0) & (mpcc.lbx[np.maximum(i, 0)] == 0), i, -1)
            for i in (_variable_index(mpcc.G, mpcc.x), _variable_index(mpcc.H, mpcc.x))
        )
        self.g_rows = np.flatnonzero(self.g_var < 0)
        self.h_rows = np.flatnonzero(self.h_var < 0)
        k = self.g_rows.size + self.h_rows.size
        self.base = NLP(
            x=mpcc.x,
            f=mpcc.f,
            g=ca.vertcat(mpcc.g, *(e[r.tolist()] for e, r in ((mpcc.G, self.g_rows), (mpcc.H, self.h_rows)) if r.size)),
            lbg=np.r_[mpcc.lbg, np.zeros(k)],
            ubg=np.r_[mpcc.ubg, np.full(k, np.inf)],
            lbx=mpcc.lbx,
            ubx=mpcc.ubx,
            x0=mpcc.x0,
            p=mpcc.p,
            p_value=mpcc.p_value,
            name=f"{mpcc.name}/branch",
            blocks=mpcc.blocks,
            meta=mpcc.meta | {"scheme": "branch"},
        )

    def nlp(self, on_g: np.ndarray) -> NLP:
        """The branch with ``G_i = 0`` where ``on_g[i]`` and ``H_i = 0`` elsewhere."""
        on_g = np.asarray(on_g, bool).ravel()
        if on_g.size != self.mpcc.npairs:
            raise ValueError(f"on_g: {on_g.size} values for {self.mpcc.npairs} pairs")
        ubx = self.base.ubx.copy()
        ubx[self.g_var[on_g & (self.g_var >= 0)]] = 0.0
        ubx[self.h_var[~on_g & (self.h_var >= 0)]] = 0.0
        m = self.mpcc.ng
        ubg = self.base.ubg.copy()
        ubg[m : m + self.g_rows.size][on_g[self.g_rows]] = 0.0
        ubg[m + self.g_rows.size :][~on_g[self.h_rows]] = 0.0
        return self.base.with_bounds(ubg=ubg, ubx=ubx)
