"""The positive definite Hessian model of the SQP's convex QP.

:class:`ConvexifiedHessian`: the exact Lagrangian Hessian block by block. Each small block's
negative eigenvalues are mirrored and scaled (``mirror_scale |w|``, at least ``floor``),
optionally after adding ``rho_b A_b'A_b`` for the equality rows inside the block
(:meth:`ConvexifiedHessian.attach_rows`); a large component gets the per-variable Gershgorin
shift to diagonal dominance. :func:`positive_definite` is the inertia test used to check it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def positive_definite(B: sp.csc_matrix, pivot_tol: float = 0.0) -> bool:
    """True when the symmetric sparse B has only positive pivots in an LDL'-like factorisation."""
    try:
        lu = spla.splu(
            B.tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:  # exactly singular pivot
        return False
    if not np.array_equal(lu.perm_r, lu.perm_c):  # an off-diagonal pivot was needed: indefinite or singular
        return False
    d = lu.U.diagonal()
    return bool(np.all(d > pivot_tol * max(1.0, float(np.max(np.abs(d))))))


class ConvexifiedHessian:
    """The exact Lagrangian Hessian made positive definite block by block, with a fixed pattern.

    The Hessian's sparsity graph splits into connected components (for Euler transcription
    of the pushing task: one per knot, <= 42 variables). A component of at most
    ``block_max`` variables is convexified exactly by eigenvalue modification,
    ``V diag(max(w', floor)) V'`` with ``w' = w`` for ``w >= 0`` and ``mirror_scale |w|`` for
    ``w < 0`` (batched ``eigh`` over all such blocks, padded to one size); a larger component
    (collocation couples a whole trajectory) gets the per-variable shift to diagonal
    dominance ``delta_i = max(0, floor + sum_{j != i} |H_ij| - H_ii)`` (positive definite by
    Gershgorin's theorem, and a row already dominant is untouched). The P pattern is the
    union of the dense upper triangles of the small blocks, the large components' Hessian
    pattern and the diagonal, computed once.
    """

    def __init__(
        self,
        H: sp.csc_matrix,
        block_max: int = 64,
        floor: float = 1e-8,
        mirror_scale: float = 0.1,
    ) -> None:
        from scipy.sparse.csgraph import connected_components

        if not mirror_scale > 0:
            raise ValueError(f"mirror_scale: {mirror_scale!r} must be > 0")
        n = H.shape[0]
        self.n, self.floor = n, floor
        self.mirror_scale = float(mirror_scale)
        h = H.tocoo()  # same nonzero order as H.data
        graph = sp.csc_matrix((np.ones(h.nnz), (h.row, h.col)), shape=(n, n))
        ncomp, label = connected_components(graph, directed=False)
        sizes = np.bincount(label, minlength=ncomp)
        small = sizes[label] <= block_max
        # ---- small blocks: batched dense eigen-decomposition
        comp_ids = np.unique(label[small])
        self.s = int(sizes[comp_ids].max()) if comp_ids.size else 0
        block_of = -np.ones(ncomp, dtype=np.int64)
        block_of[comp_ids] = np.arange(comp_ids.size)
        local = np.zeros(n, dtype=np.int64)
        members = [np.flatnonzero(label == c) for c in comp_ids] if comp_ids.size < 5000 else None
        if members is None:  # many components: group by label with a sort
            order = np.argsort(label[small], kind="stable")
            idx_small = np.flatnonzero(small)[order]
            splits = np.flatnonzero(np.diff(label[idx_small])) + 1
            members = np.split(idx_small, splits)
        for mem in members:
            local[mem] = np.arange(mem.size)
        nb, s = len(members), self.s
        self.block_index = np.full((nb, s), n, dtype=np.int64)  # variable of each block slot (n: padding)
        for b, mem in enumerate(members):
            self.block_index[b, : mem.size] = mem
        self.template = np.zeros((nb, s, s))
        for b, mem in enumerate(members):  # padding: identity outside the block's own size
            pad = np.arange(mem.size, s)
            self.template[b, pad, pad] = 1.0
        ks = np.flatnonzero(small[h.row])
        self.small_k = ks
        self.small_flat = block_of[label[h.row[ks]]] * s * s + local[h.row[ks]] * s + local[h.col[ks]]
        rows, cols, self.entry_flat = [], [], []
        for b, mem in enumerate(members):
            i, j = np.triu_indices(mem.size)
            rows.append(mem[i])
            cols.append(mem[j])
            self.entry_flat.append(b * s * s + i * s + j)
        n_small_entries = int(sum(r.size for r in rows))
        self.small_diag = (
            np.concatenate(rows)[:n_small_entries] == np.concatenate(cols)[:n_small_entries]
            if rows
            else np.zeros(0, bool)
        )
        self.entry_flat = np.concatenate(self.entry_flat) if rows else np.zeros(0, dtype=np.int64)
        # ---- large components: Hessian pattern + diagonal, Gershgorin shift
        big = ~small
        self.big_index = np.flatnonzero(big)
        kb = np.flatnonzero(big[h.row] & (h.row <= h.col))
        diag_present = np.zeros(n, bool)
        diag_present[h.row[kb][h.row[kb] == h.col[kb]]] = True
        extra_diag = np.flatnonzero(big & ~diag_present)
        rows += [h.row[kb], extra_diag]
        cols += [h.col[kb], extra_diag]
        self.big_k = kb
        self.rows = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
        self.cols = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
        nbig_entries = kb.size + extra_diag.size
        self.big_diag_mask = np.r_[
            np.zeros(n_small_entries, bool), h.row[kb] == h.col[kb], np.ones(extra_diag.size, bool)
        ]
        self.n_small_entries, self.n_big_entries = n_small_entries, nbig_entries
        # the large part's full symmetric pattern, in local numbering
        loc = -np.ones(n, dtype=np.int64)
        loc[self.big_index] = np.arange(self.big_index.size)
        kfull = np.flatnonzero(big[h.row])
        self.big_full_k = kfull
        self.big_full_rc = (loc[h.row[kfull]], loc[h.col[kfull]])
        self.tau = 0.0
        self.blocks, self.block_size = nb, s
        self.aug_rows = 0  # equality rows per block, set by attach_rows (0: no augmentation)

    def attach_rows(self, J: sp.csc_matrix, rows: np.ndarray, rho_grid=(0.0, 0.1, 1.0, 10.0, 1e2, 1e3, 1e4)) -> None:
        """Augment each small block with the equality rows that lie inside it (see :meth:`mirrored`).

        ``rows`` (bool per constraint row) marks the rows that hold as equalities in every
        QP; a marked row qualifies when all its Jacobian entries fall in one small block.
        """
        m = J.shape[0]
        pos = sp.csc_matrix((np.arange(J.nnz, dtype=float) + 1, J.indices, J.indptr), shape=J.shape).tocoo()
        k = pos.data.astype(np.int64) - 1
        n = self.n
        blk = np.full(n + 1, -1, dtype=np.int64)  # small block of each variable (-1: large component)
        local = np.zeros(n + 1, dtype=np.int64)
        for b in range(self.blocks):
            mem = self.block_index[b][self.block_index[b] < n]
            blk[mem], local[mem] = b, np.arange(mem.size)
        row_min = np.full(m, np.iinfo(np.int64).max)
        row_max = np.full(m, -2)
        np.minimum.at(row_min, pos.row, blk[pos.col])
        np.maximum.at(row_max, pos.row, blk[pos.col])
        ok = np.asarray(rows, bool) & (row_min == row_max) & (row_max >= 0)
        self.row_block = np.where(ok, row_max, -1)
        per_block = np.bincount(self.row_block[ok], minlength=self.blocks) if ok.any() else np.zeros(self.blocks, int)
        self.aug_rows = int(per_block.max(initial=0))
        slot = np.zeros(m, dtype=np.int64)  # the row's index among its block's rows
        for b in np.flatnonzero(per_block):
            slot[self.row_block == b] = np.arange(per_block[b])
        e = np.flatnonzero(ok[pos.row])
        R, s = self.aug_rows, self.s
        self.aug_k = k[e]
        self.aug_flat = self.row_block[pos.row[e]] * R * s + slot[pos.row[e]] * s + local[pos.col[e]]
        self.rho_grid = np.asarray(rho_grid, float)
        self.row_rho = np.zeros(m)

    def small_blocks(self, H_data: np.ndarray) -> np.ndarray:
        """The small components of H as a padded (blocks, s, s) array (identity in the padding)."""
        D = self.template.copy()
        D.reshape(-1)[self.small_flat] = H_data[self.small_k]
        return D

    def mirrored(self, H_data: np.ndarray, tau_floor: float = 0.0, J_data: np.ndarray | None = None) -> np.ndarray:
        """``V diag(max(w', floor) + tau_floor) V'`` of every small block (batched ``eigh``),
        ``w'`` the eigenvalues with the negative ones mirrored and scaled by ``mirror_scale``.

        With rows attached (:meth:`attach_rows`) and ``J_data`` given, the block first gets
        ``rho_b A_b'A_b`` (``A_b``: its equality rows' Jacobian): on every step that keeps
        those rows' linearisation, ``d'A_b'A_b d`` is a constant, so the QP's solution is
        unchanged, and only the block's curvature in their null space is left to modify.
        ``rho_b`` is the smallest value on ``rho_grid`` whose negative eigenvalue mass is
        within twice that of the grid's largest (``row_rho`` records it per row).
        """
        D = self.small_blocks(H_data)
        if J_data is not None and self.aug_rows:
            nb, R, s = self.blocks, self.aug_rows, self.s
            A = np.zeros(nb * R * s)
            A[self.aug_flat] = J_data[self.aug_k]
            A = A.reshape(nb, R, s)
            AtA = np.einsum("bri,brj->bij", A, A)
            rho_b = self._row_weights(D, AtA)
            D = D + rho_b[:, None, None] * AtA
            self.row_rho = np.where(self.row_block >= 0, rho_b[self.row_block], 0.0)
        w, V = np.linalg.eigh(D)
        w = np.where(w < 0.0, self.mirror_scale * np.abs(w), w)  # at least the floor, below
        w = np.maximum(w, self.floor) + tau_floor
        return np.einsum("bij,bj,bkj->bik", V, w, V, optimize=True)

    def _row_weights(self, D: np.ndarray, AtA: np.ndarray) -> np.ndarray:
        """``rho_b`` per block: the smallest value on ``rho_grid`` whose negative eigenvalue mass
        of ``D_b + rho A_b'A_b`` is within twice that at the grid's largest. The grid is walked
        upwards and a block leaves it at its first such value, so only the blocks still looking
        are decomposed (the same values as decomposing every block at every rho)."""

        def negative_mass(M: np.ndarray) -> np.ndarray:  # per block, <= 0
            return np.minimum(np.linalg.eigvalsh(M), 0.0).sum(axis=1)

        grid = self.rho_grid
        top = negative_mass(D + grid[-1] * AtA)
        rho_b = np.full(D.shape[0], grid[-1])
        looking = np.arange(D.shape[0])
        for r in grid[:-1]:
            if not looking.size:
                break
            neg = negative_mass(D[looking] + r * AtA[looking])
            good = neg >= 2.0 * top[looking] - 1e-12 * (1.0 + np.abs(top[looking]))
            rho_b[looking[good]] = r
            looking = looking[~good]
        return rho_b

    def values(self, H_data: np.ndarray, tau_floor: float = 0.0, J_data: np.ndarray | None = None) -> np.ndarray:
        """P entries (in ``rows, cols`` order) of the convexified Hessian; sets ``self.tau``
        (the largest Gershgorin shift). ``tau_floor`` is added to every diagonal entry;
        ``J_data`` (the Jacobian's values) turns on the row augmentation of :meth:`mirrored`.
        """
        out = np.empty(self.rows.size)
        if self.blocks:
            out[: self.n_small_entries] = self.mirrored(H_data, tau_floor, J_data).reshape(-1)[self.entry_flat]
        self.tau = 0.0
        if self.big_index.size:
            nbg = self.big_index.size
            Hb = sp.csc_matrix((H_data[self.big_full_k], self.big_full_rc), shape=(nbg, nbg))
            vals = np.r_[H_data[self.big_k], np.zeros(self.n_big_entries - self.big_k.size)]
            out[self.n_small_entries :] = vals
            diag_pos = self.big_diag_mask[self.n_small_entries :].nonzero()[0] + self.n_small_entries
            # per-variable shift to diagonal dominance: delta_i = max(0, floor + sum_j!=i |H_ij| - H_ii)
            a = abs(Hb).tocsr()
            hd = Hb.diagonal()
            off = np.asarray(a.sum(axis=1)).ravel() - np.abs(hd)
            delta = np.maximum(0.0, self.floor + off - hd) + tau_floor
            self.tau = float(np.max(delta, initial=0.0))
            # diag_pos follows the order of the big diagonal entries: present ones, then the extra ones
            rows_big = self.rows[diag_pos]
            loc = np.searchsorted(self.big_index, rows_big)
            out[diag_pos] += delta[loc]
        return out
