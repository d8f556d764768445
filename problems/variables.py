"""A small builder that lays out named blocks of decision variables (with bounds and guess)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from problems.mpcc import Block


class VariableLayout:
    """Collects blocks ``name -> (rows, cols)`` of SX symbols; x is their row-major concatenation."""

    def __init__(self) -> None:
        self.blocks: dict[str, Block] = {}
        self._syms: list[ca.SX] = []
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self._x0: list[np.ndarray] = []
        self._n = 0

    def add(self, name: str, rows: int, cols: int, lb: ArrayLike = -np.inf, ub: ArrayLike = np.inf) -> ca.SX:
        """A (rows x cols) matrix of fresh symbols; element (i, j) is x[start + i*cols + j]."""
        v = ca.SX.sym(name, rows * cols)
        self.blocks[name] = Block(self._n, (rows, cols))
        self._syms.append(v)
        self._lb.append(np.broadcast_to(np.asarray(lb, float), (rows, cols)).ravel().copy())
        self._ub.append(np.broadcast_to(np.asarray(ub, float), (rows, cols)).ravel().copy())
        self._x0.append(np.zeros(rows * cols))
        self._n += rows * cols
        return ca.reshape(v, cols, rows).T

    def bound(self, name: str, index: tuple, lb: ArrayLike, ub: ArrayLike) -> None:
        """Set bounds on a sub-array of a block, e.g. ``bound("X", (0, slice(None)), x0, x0)``."""
        i = list(self.blocks).index(name)
        shape = self.blocks[name].shape
        self._lb[i].reshape(shape)[index] = lb
        self._ub[i].reshape(shape)[index] = ub

    def set_guess(self, name: str, value: ArrayLike) -> None:
        i = list(self.blocks).index(name)
        self._x0[i][:] = np.broadcast_to(np.asarray(value, float), self.blocks[name].shape).ravel()

    @property
    def x(self) -> ca.SX:
        return ca.vertcat(*self._syms)

    @property
    def lbx(self) -> np.ndarray:
        return np.concatenate(self._lb)

    @property
    def ubx(self) -> np.ndarray:
        return np.concatenate(self._ub)

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate(self._x0)
