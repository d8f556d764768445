"""Stage-ordered layout of an optimal-control NLP, the form structure-exploiting solvers read.

Stage k (k = 0..K) holds its states x_k (first) and its other variables u_k; the variables
are ordered ``x_0, u_0, x_1, u_1, ..., x_K, u_K``. Each row of g is either

* a *dynamics* row of stage k < K: it involves stage k's variables and stage k+1's states
  only, ``x_{k+1} - F(x_k, u_k)``; or
* a *path* row of stage k: it involves stage k's variables only.

and the rows are ordered ``dyn_0, path_0, dyn_1, path_1, ..., path_K`` (FATROP's order,
https://github.com/meco-group/fatrop). :func:`variable_order` and :func:`row_order` compute
the two permutations; a row that fits neither kind is a ``ValueError`` naming it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Stages:
    """Where the stages of a stage-ordered variable vector begin, and their state sizes."""

    starts: tuple[int, ...]  # index of x_k's first entry, k = 0..K
    states: tuple[int, ...]  # dim x_k
    size: int  # number of variables the stages cover

    def __post_init__(self) -> None:
        if len(self.starts) != len(self.states) or not self.starts or self.starts[0] != 0:
            raise ValueError("Stages: one start and one state size per stage, the first stage starting at 0")
        if any(b <= a for a, b in zip(self.starts, (*self.starts[1:], self.size), strict=True)):
            raise ValueError("Stages: starts must increase and lie below size")

    @property
    def controls(self) -> tuple[int, ...]:
        """dim u_k: the stage's variables that are not states."""
        ends = (*self.starts[1:], self.size)
        return tuple(e - s - nx for s, e, nx in zip(self.starts, ends, self.states, strict=True))

    def stage_of(self, index: NDArray[np.int_]) -> NDArray[np.int_]:
        return np.searchsorted(np.asarray(self.starts), index, side="right") - 1


def variable_order(stage: ArrayLike, state: ArrayLike) -> tuple[NDArray[np.int_], Stages]:
    """The permutation putting variable i (of stage ``stage[i]``, a state when ``state[i]``)
    into stage order, states first within a stage, ties kept in their order; and the stages."""
    stage, state = np.asarray(stage, int), np.asarray(state, bool)
    order = np.lexsort((np.arange(stage.size), ~state, stage))
    ks = np.unique(stage)
    if not np.array_equal(ks, np.arange(ks.size)):
        raise ValueError("variable_order: the stages must be numbered 0..K without gaps")
    counts = np.bincount(stage)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    states = np.bincount(stage, weights=state).astype(int)
    return order, Stages(tuple(int(s) for s in starts), tuple(int(s) for s in states), int(stage.size))


def row_order(
    g: ca.SX, x: ca.SX, stages: Stages, labels: list[str] | None = None
) -> tuple[NDArray[np.int_], NDArray[np.int_]]:
    """The permutation of the rows of ``g(x)`` (x stage-ordered by ``stages``) into
    ``dyn_0, path_0, ..., path_K``, and the number of path rows of each stage."""
    if x.numel() != stages.size:
        raise ValueError(
            f"row_order: x has {x.numel()} variables, the stages cover {stages.size}; "
            "a variable outside the stages (such as an elastic slack shared by all of them) breaks the stage form"
        )
    jac = ca.jacobian_sparsity(g, x).get_crs()  # (row pointers, columns)
    ptr, cols = np.asarray(jac[0]), np.asarray(jac[1])
    starts, nxs = np.asarray(stages.starts), np.asarray(stages.states)
    K = len(starts) - 1
    key = np.empty(g.numel(), int)  # 2k: dynamics row of stage k, 2k + 1: path row of stage k
    for r in range(g.numel()):
        c = cols[ptr[r] : ptr[r + 1]]
        if c.size == 0:
            key[r] = 1
            continue
        ks = stages.stage_of(c)
        lo, hi = int(ks.min()), int(ks.max())
        if lo == hi:
            key[r] = 2 * lo + 1
        elif hi == lo + 1 and lo < K and np.all(c[ks == hi] < starts[hi] + nxs[hi]):
            key[r] = 2 * lo
        else:
            what = f" ({labels[r]})" if labels is not None else ""
            raise ValueError(
                f"row_order: row {r}{what} involves stages {lo} and {hi} beyond the next stage's states; "
                "it is neither a dynamics row x_{k+1} - F(x_k, u_k) nor a path row of one stage"
            )
    # a dynamics row x_{k+1,i} - F_i(x_k, u_k) involves one entry of x_{k+1}, each entry one row
    for k in range(K):
        dyn = np.flatnonzero(key == 2 * k)
        nxt = [cols[ptr[r] : ptr[r + 1]] for r in dyn]
        nxt = [c[c >= starts[k + 1]] for c in nxt]
        bad = next((r for r, c in zip(dyn, nxt, strict=True) if c.size != 1), None)
        if bad is None and (len(dyn) != nxs[k + 1] or len({int(c[0]) for c in nxt}) != len(dyn)):
            bad = dyn[0] if len(dyn) else None
        if bad is not None or len(dyn) != nxs[k + 1]:
            what = f" ({labels[bad]})" if labels is not None and bad is not None else ""
            raise ValueError(
                f"row_order: stage {k} has {len(dyn)} rows in x_{{k+1}} for {nxs[k + 1]} states; row {bad}{what} "
                "is not a dynamics row x_{k+1,i} - F_i(x_k, u_k) (one entry of x_{k+1} per row, one row per entry)"
            )
    order = np.argsort(key, kind="stable")
    paths = np.bincount(key[key % 2 == 1] // 2, minlength=K + 1)
    return order, paths
