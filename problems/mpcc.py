"""Backend-neutral nonlinear programs and MPCCs built from CasADi symbols.

An :class:`NLP` is ::

    min_x  f(x; p)   s.t.  lbg <= g(x; p) <= ubg,   lbx <= x <= ubx

and an :class:`MPCC` adds complementarity pairs ``0 <= G(x; p)  perp  H(x; p) >= 0``
(elementwise ``G >= 0, H >= 0, G * H = 0``). Every backend consumes the compiled
functions of :class:`NLPFunctions` (objective, gradient, sparse constraint Jacobian,
sparse Lagrangian Hessian); none differentiates anything itself.

A user's own problem in a few lines::

    x = casadi.SX.sym("x", 2)
    mpcc = MPCC(x=x, f=(x[0] - 1)**2 + x[1]**2, G=x[1], H=x[1] - x[0],
                lbx=[-inf, 0], ubx=[inf, inf], x0=[0, 0], name="jr1")
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Sym = ca.SX | ca.MX


def _column(e: Any, like: Sym) -> Sym:
    """A CasADi column vector from an expression, list of expressions or None."""
    kind = ca.MX if isinstance(like, ca.MX) else ca.SX
    if e is None:
        return kind(0, 1)
    if isinstance(e, list | tuple):
        e = ca.vertcat(*e) if e else kind(0, 1)
    e = kind(e) if not isinstance(e, ca.SX | ca.MX) else e
    return ca.vec(e)


def _bounds(values: ArrayLike | None, n: int, default: float, what: str) -> Array:
    if values is None:
        return np.full(n, default)
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 1 and n != 1:
        a = np.full(n, float(a[0]))
    if a.size != n:
        raise ValueError(f"{what}: expected {n} values, got {a.size}")
    return a.copy()


@dataclass(frozen=True)
class Block:
    """A named block of variables: ``x[start:start + size]`` reshaped to ``shape`` (row-major),
    or, when ``index`` is given, ``x[index]`` (a block spread over a stage-ordered vector)."""

    start: int
    shape: tuple[int, ...]
    index: tuple[int, ...] | None = None

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def indices(self) -> Array:
        """Positions in x of the block's entries, in row-major order."""
        return np.arange(self.start, self.start + self.size) if self.index is None else np.asarray(self.index)

    def take(self, x: ArrayLike) -> Array:
        return np.asarray(x, dtype=float).ravel()[self.indices].reshape(self.shape)


class Counters(dict):
    """Number of evaluations of each compiled function (pycutest-style)."""

    def bump(self, key: str) -> None:
        self[key] = self.get(key, 0) + 1


class NLPFunctions:
    """Compiled CasADi functions of an NLP, returning numpy arrays and scipy CSC matrices.

    ``jac_g`` and ``hess_lag`` have a fixed sparsity pattern (structural zeros kept), so a
    backend can set up its linear algebra once. ``hess_lag`` is the full symmetric Hessian
    of ``sigma * f + lam_g . g`` with respect to x.
    """

    def __init__(self, nlp: NLP) -> None:
        x, p = nlp.x, nlp.p
        sig = ca.SX.sym("sigma") if isinstance(x, ca.SX) else ca.MX.sym("sigma")
        lam = (ca.SX if isinstance(x, ca.SX) else ca.MX).sym("lam_g", nlp.ng)
        lag = sig * nlp.f + (ca.dot(lam, nlp.g) if nlp.ng else 0)
        self.f = ca.Function("f", [x, p], [nlp.f])
        self.g = ca.Function("g", [x, p], [nlp.g])
        self.grad_f = ca.Function("grad_f", [x, p], [ca.gradient(nlp.f, x)])
        self.jac_g = ca.Function("jac_g", [x, p], [ca.jacobian(nlp.g, x)])
        hess = ca.hessian(lag, x)[0]
        self.hess_lag = ca.Function("hess_lag", [x, p, sig, lam], [hess])
        self.jac_pattern = self.jac_g.sparsity_out(0)
        self.hess_pattern = self.hess_lag.sparsity_out(0)
        self.counters = Counters()
        self._nlp = nlp
        self._supports: tuple[sp.csr_matrix, sp.csc_matrix] | None = None

    def hessian_supports(self) -> tuple[sp.csr_matrix, sp.csc_matrix]:
        """Structural second-order supports, computed once (no numerical evaluation).

        Returns ``(rows, objective)``: ``rows`` (ng x nx, boolean CSR) marks in row k the
        variables on which ``grad^2 g_k`` has a nonzero, i.e. those on which a Jacobian entry
        ``dg_k/dx_i`` depends; ``objective`` (nx x nx, boolean CSC) is the sparsity of
        ``grad^2 f``. The Lagrangian Hessian is ``grad^2 f + sum_k lam_k grad^2 g_k``, a sum
        of elements each living on its support's clique.
        """
        if self._supports is None:
            nlp, n, m = self._nlp, self._nlp.nx, self._nlp.ng
            if m:
                J = ca.jacobian(nlp.g, nlp.x)
                dJ = ca.jacobian_sparsity(J.get_nz(False, ca.Slice()), nlp.x)  # Jacobian entry -> variables
                jr, _ = J.sparsity().get_triplet()
                r, c = dJ.get_triplet()
                row_of_entry = np.asarray(jr, dtype=np.int64)[np.asarray(r, dtype=np.int64)]
                rows = sp.csr_matrix(
                    (np.ones(len(c), bool), (row_of_entry, np.asarray(c, dtype=np.int64))), shape=(m, n)
                )
                rows.sum_duplicates()
                rows.data[:] = True
            else:
                rows = sp.csr_matrix((0, n), dtype=bool)
            hf = ca.hessian(nlp.f, nlp.x)[0].sparsity()
            hr, hc = hf.get_triplet()
            obj = sp.csc_matrix((np.ones(len(hr), bool), (hr, hc)), shape=(n, n))
            self._supports = (rows, obj)
        return self._supports

    @staticmethod
    def _csc(m: ca.DM, pattern: ca.Sparsity) -> sp.csc_matrix:
        nrow, ncol = pattern.size()
        colind = np.array(pattern.colind(), dtype=np.int64)
        row = np.array(pattern.row(), dtype=np.int64)
        return sp.csc_matrix((np.array(m.nonzeros(), dtype=float), row, colind), shape=(nrow, ncol))

    def objective(self, x: ArrayLike, p: ArrayLike) -> float:
        self.counters.bump("f")
        return float(self.f(x, p))

    def gradient(self, x: ArrayLike, p: ArrayLike) -> Array:
        self.counters.bump("grad_f")
        return np.asarray(self.grad_f(x, p), dtype=float).ravel()

    def constraints(self, x: ArrayLike, p: ArrayLike) -> Array:
        self.counters.bump("g")
        return np.asarray(self.g(x, p), dtype=float).ravel()

    def jacobian(self, x: ArrayLike, p: ArrayLike) -> sp.csc_matrix:
        self.counters.bump("jac_g")
        return self._csc(self.jac_g(x, p), self.jac_pattern)

    def hessian(self, x: ArrayLike, p: ArrayLike, sigma: float, lam_g: ArrayLike) -> sp.csc_matrix:
        self.counters.bump("hess_lag")
        return self._csc(self.hess_lag(x, p, sigma, lam_g), self.hess_pattern)


@dataclass
class NLP:
    """``min f(x;p) s.t. lbg <= g(x;p) <= ubg, lbx <= x <= ubx`` with a start point and parameters."""

    x: Sym
    f: Sym
    g: Sym = None
    lbg: ArrayLike | None = None
    ubg: ArrayLike | None = None
    lbx: ArrayLike | None = None
    ubx: ArrayLike | None = None
    x0: ArrayLike | None = None
    p: Sym = None
    p_value: ArrayLike | None = None
    name: str = "nlp"
    blocks: dict[str, Block] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.x = _column(self.x, self.x if isinstance(self.x, ca.SX | ca.MX) else ca.SX())
        if not self.x.is_valid_input():
            raise ValueError("x: must be a vector of pure CasADi symbols")
        self.f = (
            (ca.SX if isinstance(self.x, ca.SX) else ca.MX)(self.f) if not isinstance(self.f, ca.SX | ca.MX) else self.f
        )
        if self.f.numel() != 1:
            raise ValueError(f"f: the objective must be a scalar, got shape {self.f.shape}")
        self.g = _column(self.g, self.x)
        self.p = _column(self.p, self.x)
        n, m = self.nx, self.ng
        self.lbg = _bounds(self.lbg, m, 0.0, "lbg")
        self.ubg = _bounds(self.ubg, m, 0.0, "ubg")
        self.lbx = _bounds(self.lbx, n, -np.inf, "lbx")
        self.ubx = _bounds(self.ubx, n, np.inf, "ubx")
        self.x0 = _bounds(self.x0, n, 0.0, "x0")
        self.p_value = _bounds(self.p_value, self.np, 0.0, "p_value")
        for what, lo, hi in (
            ("lbx/ubx", self.lbx, self.ubx),
            ("lbg/ubg", self.lbg, self.ubg),
        ):
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                raise ValueError(f"{what}: lower bound above upper bound at index {int(bad[0])}")
        self._functions: NLPFunctions | None = None
        self.cache: dict[Any, Any] = {}  # backends keep compiled solvers here, shared by with_bounds copies

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    @property
    def np(self) -> int:
        return int(self.p.numel())

    @property
    def functions(self) -> NLPFunctions:
        """Compiled functions, built on first use and cached."""
        if self._functions is None:  # shared by the copies that share ``cache``
            if "functions" not in self.cache:
                self.cache["functions"] = NLPFunctions(self)
            self._functions = self.cache["functions"]
        return self._functions

    def with_bounds(self, **bounds: ArrayLike) -> NLP:
        """A copy with new ``lbg/ubg/lbx/ubx`` sharing symbols, compiled functions and backend caches."""
        import copy

        other = copy.copy(self)
        for key, value in bounds.items():
            if key not in ("lbg", "ubg", "lbx", "ubx"):
                raise ValueError(f"with_bounds: unknown bound {key!r}")
            setattr(other, key, _bounds(value, getattr(self, key).size, 0.0, key))
        return other

    def unpack(self, x: ArrayLike) -> dict[str, Array]:
        """Named blocks of a point, by the labels given at construction."""
        return {k: b.take(x) for k, b in self.blocks.items()}

    def constraint_violation(self, x: ArrayLike, p: ArrayLike | None = None) -> float:
        """max over rows and variables of the bound violation (same units as g and x)."""
        x = np.asarray(x, dtype=float).ravel()
        pv = self.p_value if p is None else p
        viol = [
            np.max(np.maximum(self.lbx - x, 0), initial=0.0),
            np.max(np.maximum(x - self.ubx, 0), initial=0.0),
        ]
        if self.ng:
            gv = self.functions.constraints(x, pv)
            viol += [
                np.max(np.maximum(self.lbg - gv, 0)),
                np.max(np.maximum(gv - self.ubg, 0)),
            ]
        return float(max(viol))


@dataclass
class MPCC(NLP):
    """An NLP plus complementarity pairs ``0 <= G(x;p) perp H(x;p) >= 0`` (vectors of equal length)."""

    G: Sym = None
    H: Sym = None
    pair_labels: Sequence[str] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self.G = _column(self.G, self.x)
        self.H = _column(self.H, self.x)
        if self.G.numel() != self.H.numel():
            raise ValueError(f"G and H must have equal length, got {self.G.numel()} and {self.H.numel()}")
        self._pair_fn: ca.Function | None = None

    @property
    def npairs(self) -> int:
        return int(self.G.numel())

    def pair_values(self, x: ArrayLike, p: ArrayLike | None = None) -> tuple[Array, Array]:
        """G(x;p) and H(x;p) as numpy arrays."""
        if self._pair_fn is None:
            self._pair_fn = ca.Function("GH", [self.x, self.p], [self.G, self.H])
        g, h = self._pair_fn(np.asarray(x, dtype=float).ravel(), self.p_value if p is None else p)
        return np.asarray(g, dtype=float).ravel(), np.asarray(h, dtype=float).ravel()

    def complementarity_residual(self, x: ArrayLike, p: ArrayLike | None = None) -> dict[str, float]:
        """``min``: max_i min(|G_i|, |H_i|) plus sign violations; ``product``: max_i |G_i H_i|."""
        if not self.npairs:
            return {"min": 0.0, "product": 0.0, "sign": 0.0}
        g, h = self.pair_values(x, p)
        sign = float(max(np.max(np.maximum(-g, 0)), np.max(np.maximum(-h, 0))))
        return {
            "min": float(np.max(np.minimum(np.abs(g), np.abs(h)))),
            "product": float(np.max(np.abs(g * h))),
            "sign": sign,
        }

    def nlp_part(self) -> NLP:
        """The MPCC without its pairs (the pairs' sign conditions are not included)."""
        return NLP(
            x=self.x,
            f=self.f,
            g=self.g,
            lbg=self.lbg,
            ubg=self.ubg,
            lbx=self.lbx,
            ubx=self.ubx,
            x0=self.x0,
            p=self.p,
            p_value=self.p_value,
            name=self.name,
            blocks=self.blocks,
            meta=self.meta,
        )

    def permuted(self, var_order: ArrayLike, row_order: ArrayLike, meta: dict[str, Any] | None = None) -> MPCC:
        """The same MPCC with its variables and rows reordered: new x = x[var_order], new g =
        g[row_order] (pairs keep their order). Blocks follow their variables; ``meta`` is merged in."""
        pv, pr = np.asarray(var_order, int), np.asarray(row_order, int)
        if sorted(pv.tolist()) != list(range(self.nx)) or sorted(pr.tolist()) != list(range(self.ng)):
            raise ValueError("permuted: var_order and row_order must be permutations of the variables and rows")
        where = np.empty(self.nx, int)
        where[pv] = np.arange(self.nx)  # new position of each old variable
        blocks = {name: Block(0, b.shape, tuple(int(i) for i in where[b.indices])) for name, b in self.blocks.items()}
        rows = self.meta.get("row_labels")
        extra = {"row_labels": [rows[i] for i in pr]} if rows is not None else {}
        return MPCC(
            x=self.x[pv.tolist()],
            f=self.f,
            g=self.g[pr.tolist()],
            lbg=self.lbg[pr],
            ubg=self.ubg[pr],
            lbx=self.lbx[pv],
            ubx=self.ubx[pv],
            x0=self.x0[pv],
            p=self.p,
            p_value=self.p_value,
            G=self.G,
            H=self.H,
            pair_labels=self.pair_labels,
            name=self.name,
            blocks=blocks,
            meta=self.meta | extra | dict(meta or {}),
        )
