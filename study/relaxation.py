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


def _bounded_variable(expr: ca.SX, x: ca.SX, lbx: np.ndarray) -> np.ndarray:
    """For each entry of expr: True when it is a single variable of x with lower bound >= 0."""
    out = np.zeros(expr.numel(), bool)
    if not isinstance(expr, ca.SX) or expr.numel() == 0:
        return out
    jac = ca.Function("j", [x], [ca.jacobian(expr, x)])(np.zeros(x.numel()))
    jac = ca.DM(jac).full() if jac.numel() else np.zeros((expr.numel(), x.numel()))
    for i in range(expr.numel()):
        if expr[i].is_symbolic():
            j = int(np.flatnonzero(jac[i])[0])
            out[i] = lbx[j] >= 0
    return out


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


def branch_nlp(mpcc: MPCC) -> NLP:
    """The MPCC with its pairs as plain rows ``[G; H]``; a branch is chosen through their bounds.

    With bounds ``G_i in [0, 0], H_i >= 0`` (or the other way round) per pair this is the
    tightened NLP of the active branch, an ordinary NLP with sigma = 0 (used by polishing).
    """
    return NLP(
        x=mpcc.x,
        f=mpcc.f,
        g=ca.vertcat(mpcc.g, mpcc.G, mpcc.H),
        lbg=np.r_[mpcc.lbg, np.zeros(2 * mpcc.npairs)],
        ubg=np.r_[mpcc.ubg, np.full(2 * mpcc.npairs, np.inf)],
        lbx=mpcc.lbx,
        ubx=mpcc.ubx,
        x0=mpcc.x0,
        p=mpcc.p,
        p_value=mpcc.p_value,
        name=f"{mpcc.name}/branch",
        blocks=mpcc.blocks,
        meta=mpcc.meta | {"scheme": "branch"},
    )
