"""Positive definite Hessian models for the SQP's convex QP.

* :class:`ConvexifiedHessian` (``hessian="exact"``, the default): the exact Lagrangian
  Hessian block by block, each small block's eigenvalues mirrored or clipped, optionally
  after adding ``rho_b A_b'A_b`` for the equality rows inside the block
  (:meth:`ConvexifiedHessian.attach_rows`); large components get a Gershgorin or an
  inertia-tested shift.
* :class:`InertiaShift`: ``H + tau I`` with tau chosen by an inertia test in the manner of
  Ipopt (Waechter & Biegler 2006, Alg. IC): try tau = 0, else start from a third of the last
  successful shift (or ``tau_init``) and multiply by ``growth`` until ``H + tau I`` has a
  Cholesky-like factorisation with positive pivots. The test is a sparse LU of the
  symmetric matrix with diagonal pivoting only (SuperLU, ``diag_pivot_thresh = 0``, a
  symmetric fill-reducing ordering): then ``U = D L'`` and the signs of ``diag(U)`` are
  the inertia (Sylvester). A zero or negative pivot means "not positive definite".
* :class:`BlockBFGS` (``hessian="block-bfgs"``): Powell-damped BFGS per small block.
* :class:`DampedBFGS` (``hessian="bfgs"``): Powell-damped BFGS on the Lagrangian gradient
  differences, dense (n x n), so limited to ``max_variables``.
* :class:`AugmentedHessian` (``convexify="augmented"``): ``H + rho J_A'J_A + tau I`` over the
  whole matrix.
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


LARGE_BLOCKS = ("gershgorin", "shift", "elements")  # models for Hessian components larger than block_max


class InertiaShift:
    """``B = H + tau I`` with the smallest tau (on a geometric grid) that makes B positive definite."""

    def __init__(
        self, tau_min: float = 1e-10, tau_init: float = 1e-4, growth: float = 8.0, tau_max: float = 1e20
    ) -> None:
        self.tau_min, self.tau_init, self.growth, self.tau_max = tau_min, tau_init, growth, tau_max
        self.last = 0.0
        self.tests = 0  # factorisations tried (for the trace)

    def shift(self, H: sp.csc_matrix, floor: float = 0.0) -> float:
        """tau >= floor for which H + tau I is positive definite (raises if none below tau_max)."""
        n = H.shape[0]
        eye = sp.identity(n, format="csc")
        self.tests = 0
        tau = floor
        if tau == 0.0:
            self.tests += 1
            if positive_definite(H):
                self.last = 0.0
                return 0.0
            tau = max(self.tau_min, self.last / 3) if self.last > 0 else self.tau_init
        while tau <= self.tau_max:
            self.tests += 1
            if positive_definite(H + tau * eye):
                self.last = tau
                return tau
            tau *= self.growth if self.last > 0 else 100.0 / 8.0 * self.growth
        raise np.linalg.LinAlgError(f"no shift up to {self.tau_max:g} makes the Hessian positive definite")


class DampedBFGS:
    """Dense Powell-damped BFGS approximation of the Lagrangian Hessian (Nocedal & Wright, Proc. 18.2)."""

    def __init__(self, n: int, scale: float = 1.0, max_variables: int = 1500) -> None:
        if n > max_variables:
            raise ValueError(
                f"hessian='bfgs': the dense model has {n} variables > max_variables={max_variables}; "
                "use hessian='exact' (sparse) for this size"
            )
        self.B = scale * np.eye(n)
        self.skipped = 0

    def update(self, s: np.ndarray, y: np.ndarray) -> None:
        Bs = self.B @ s
        sBs = float(s @ Bs)
        if sBs <= 1e-16 or not np.all(np.isfinite(y)):
            self.skipped += 1
            return
        sy = float(s @ y)
        theta = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
        r = theta * y + (1 - theta) * Bs
        self.B += np.outer(r, r) / float(s @ r) - np.outer(Bs, Bs) / sBs


class ElementBlocks:
    """Convexify a large Hessian component element by element (partially separable model).

    The Lagrangian Hessian is a sum of elements, ``grad^2 f + sum_k lam_k grad^2 g_k``, each
    living on the clique of its support (:meth:`problems.mpcc.NLPFunctions.hessian_supports`).
    Constraint rows touching the component are ordered along a reverse Cuthill-McKee
    numbering of the component and packed greedily into groups whose joint support has at
    most ``element_max`` variables (a row with a larger support is a group of its own); the
    objective's own connected components are packed the same way. Groups are coloured so
    that groups of one colour share no variable, and one Hessian evaluation per colour, with
    the multipliers of the other colours' rows set to zero, gives every group's Hessian
    ``H_G`` separately (the objective is one more evaluation, ``sigma = 1, lam = 0``). Each
    ``H_G`` is made positive semidefinite by eigenvalue modification (a negative ``w`` becomes
    ``mirror_scale |w|``, or 0 with ``negative="clip"``) and the model is
    ``sum_G V_G diag(w_G+) V_G' + (floor + tau_floor) I``, positive definite, on the union of
    the groups' dense cliques (the greedy colouring gives 7 colours on the seed task with
    Hermite-Simpson collocation).

    ``evaluations`` lists the ``(sigma, row_mask)`` of the Hessian evaluations a caller makes;
    their sum is the full Lagrangian Hessian, so small components can use it unchanged.
    """

    def __init__(
        self,
        n: int,
        big_index: np.ndarray,
        h_rows: np.ndarray,
        h_cols: np.ndarray,
        row_support: sp.csr_matrix,
        objective_pattern: sp.csc_matrix,
        element_max: int,
    ) -> None:
        from scipy.sparse.csgraph import connected_components, reverse_cuthill_mckee

        big = np.zeros(n, bool)
        big[big_index] = True
        m = row_support.shape[0]
        # ---- order the component's variables along its band (RCM)
        kb = big[h_rows] & big[h_cols]
        loc = -np.ones(n, dtype=np.int64)
        loc[big_index] = np.arange(big_index.size)
        graph = sp.csr_matrix((np.ones(int(kb.sum())), (loc[h_rows[kb]], loc[h_cols[kb]])), shape=(big_index.size,) * 2)
        perm = reverse_cuthill_mckee(graph, symmetric_mode=True)
        pos = np.full(n, np.iinfo(np.int64).max)
        pos[big_index[perm]] = np.arange(perm.size)
        # ---- constraint elements and objective elements (supports restricted to the component)
        S = sp.csr_matrix(row_support, dtype=bool)
        rows_support = [S.indices[S.indptr[k] : S.indptr[k + 1]] for k in range(m)]
        rows_support = [sup[big[sup]] for sup in rows_support]
        elem_rows = [k for k in range(m) if rows_support[k].size]
        elem_rows.sort(key=lambda k: int(pos[rows_support[k]].min()))
        O = sp.csr_matrix(objective_pattern, dtype=bool)
        O = O[big_index][:, big_index]
        ncomp, lab = connected_components(O, directed=False)
        has = np.asarray(O.sum(axis=1)).ravel() > 0
        obj_elems = [big_index[(lab == c) & has] for c in range(ncomp)]
        obj_elems = [e for e in obj_elems if e.size]
        obj_elems.sort(key=lambda e: int(pos[e].min()))

        def pack(supports: list[np.ndarray]) -> list[tuple[list[int], np.ndarray]]:
            groups: list[tuple[list[int], np.ndarray]] = []
            cur: list[int] = []
            cur_sup = np.zeros(0, dtype=np.int64)
            for i, sup in enumerate(supports):
                joint = np.union1d(cur_sup, sup)
                if cur and joint.size > element_max:
                    groups.append((cur, cur_sup))
                    cur, joint = [], np.asarray(sup, dtype=np.int64)
                cur, cur_sup = cur + [i], joint
            if cur:
                groups.append((cur, cur_sup))
            return groups

        con_groups = pack([rows_support[k] for k in elem_rows])
        obj_groups = pack(obj_elems)
        # ---- colour the constraint groups (greedy, in band order): one colour shares no variable
        colours_of_var: dict[int, set[int]] = {}
        colour = []
        for _, sup in con_groups:
            used = set().union(*(colours_of_var.get(v, set()) for v in sup.tolist()))
            c = next(k for k in range(len(used) + 1) if k not in used)
            colour.append(c)
            for v in sup.tolist():
                colours_of_var.setdefault(v, set()).add(c)
        ncol = max(colour, default=-1) + 1
        # ---- evaluations: one per colour (rows of the other colours masked), then the objective
        in_big_group = np.zeros(m, bool)
        masks = [np.zeros(m, bool) for _ in range(ncol)]
        for (members, _), c in zip(con_groups, colour):
            idx = np.asarray([elem_rows[i] for i in members], dtype=np.int64)
            masks[c][idx] = True
            in_big_group[idx] = True
        if ncol == 0:
            masks = [np.zeros(m, bool)]
        masks[0] |= ~in_big_group  # rows of the small components: their entries lie outside every group
        self.evaluations: list[tuple[float, np.ndarray]] = [(0.0, mk) for mk in masks] + [(1.0, np.zeros(m, bool))]
        supports = [sup for _, sup in con_groups] + [sup for _, sup in obj_groups]
        group_eval = colour + [len(masks)] * len(obj_groups)
        self.groups, self.colours = len(supports), ncol
        self.s = s = max((sup.size for sup in supports), default=0)
        # ---- gather maps: H entry k of evaluation e -> slot of its group's padded block
        n_eval = len(self.evaluations)
        gid = -np.ones((n_eval, n), dtype=np.int64)  # group of each variable, per evaluation
        lpos = np.zeros((n_eval, n), dtype=np.int64)  # its place in that group
        for gidx, sup in enumerate(supports):
            gid[group_eval[gidx], sup] = gidx
            lpos[group_eval[gidx], sup] = np.arange(sup.size)
        self.gather: list[tuple[np.ndarray, np.ndarray]] = []
        for ge, le in zip(gid, lpos):
            ke = np.flatnonzero(kb & (ge[h_rows] >= 0) & (ge[h_rows] == ge[h_cols]))
            self.gather.append((ke, ge[h_rows[ke]] * s * s + le[h_rows[ke]] * s + le[h_cols[ke]]))
        self.template = np.zeros((self.groups, s, s))
        for gidx, sup in enumerate(supports):
            pad = np.arange(sup.size, s)
            self.template[gidx, pad, pad] = 1.0
        # ---- scatter: the groups' upper triangles (and every diagonal) onto unique P entries
        src, keys = [], []
        for gidx, sup in enumerate(supports):
            a, b = np.triu_indices(sup.size)
            r, c = np.minimum(sup[a], sup[b]), np.maximum(sup[a], sup[b])
            src.append(gidx * s * s + a * s + b)
            keys.append(r * n + c)
        keys.append(big_index * n + big_index)
        ukeys, inv = np.unique(np.concatenate(keys), return_inverse=True)
        nsrc = int(sum(x.size for x in src))
        self.src = np.concatenate(src) if src else np.zeros(0, dtype=np.int64)
        self.dst = inv[:nsrc]
        self.rows, self.cols = ukeys // n, ukeys % n
        self.diag = np.flatnonzero(self.rows == self.cols)
        self.n_entries = ukeys.size

    def values(
        self, parts: list[np.ndarray], floor: float, tau_floor: float, negative: str, mirror_scale: float
    ) -> np.ndarray:
        """Entries (in ``rows, cols`` order) of ``sum_G V_G diag(w_G+) V_G' + (floor + tau_floor) I``;
        ``parts[e]`` is the Hessian's data (full symmetric pattern) of evaluation ``e``."""
        D = self.template.copy()
        flat = D.reshape(-1)
        for (ke, dest), data in zip(self.gather, parts):
            flat[dest] = data[ke]
        w, V = np.linalg.eigh(D)
        w = np.where(w < 0.0, mirror_scale * np.abs(w) if negative == "mirror" else 0.0, w)
        B = np.einsum("bij,bj,bkj->bik", V, w, V, optimize=True)
        out = np.bincount(self.dst, weights=B.reshape(-1)[self.src], minlength=self.n_entries)
        out[self.diag] += floor + tau_floor
        return out


class ConvexifiedHessian:
    """The exact Lagrangian Hessian made positive definite block by block, with a fixed pattern.

    The Hessian's sparsity graph splits into connected components (for Euler transcription
    of the pushing task: one per knot, <= 42 variables). A component of at most
    ``block_max`` variables is convexified exactly by eigenvalue modification,
    ``V diag(max(|w|, floor)) V'`` (``negative="mirror"``; a negative ``w`` becomes
    ``mirror_scale |w|``) or ``V diag(max(w, floor)) V'`` (``"clip"``) (batched ``eigh`` over
    all such blocks, padded to one size);
    a larger component (collocation couples a whole trajectory) gets, with
    ``large="gershgorin"``, the per-variable shift to diagonal dominance
    ``delta_i = max(0, floor + sum_{j != i} |H_ij| - H_ii)`` (positive definite by
    Gershgorin's theorem, and a row already dominant is untouched), or with ``large="shift"``
    the inertia-tested uniform shift ``tau I`` of :class:`InertiaShift` (seed task, collocation:
    tau rose to 1e3 within 7 iterations and the steps shrank to 3e-3). The P pattern is
    the union of the dense upper triangles of the small blocks, the large components'
    Hessian pattern and the diagonal, computed once. ``large="elements"`` convexifies the
    large components element by element instead (:class:`ElementBlocks`; needs ``supports``).
    """

    def __init__(
        self,
        H: sp.csc_matrix,
        block_max: int = 64,
        floor: float = 1e-8,
        large: str = "shift",
        negative: str = "mirror",
        mirror_scale: float = 1.0,
        supports: tuple[sp.csr_matrix, sp.csc_matrix] | None = None,
        element_max: int | None = None,
    ) -> None:
        from scipy.sparse.csgraph import connected_components

        if large not in LARGE_BLOCKS:
            raise ValueError(f"large: {large!r} is not one of {', '.join(LARGE_BLOCKS)}")
        if large == "elements" and supports is None:
            raise ValueError("large='elements' needs supports=(row supports, objective pattern)")
        if negative not in ("mirror", "clip"):
            raise ValueError(f"negative: {negative!r} is not 'mirror' or 'clip'")
        if not mirror_scale > 0:
            raise ValueError(f"mirror_scale: {mirror_scale!r} must be > 0")
        n = H.shape[0]
        self.n, self.floor, self.large, self.negative = n, floor, large, negative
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
        # ---- large components: Hessian pattern + diagonal, inertia-tested shift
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
        # the large part's full symmetric pattern, in local numbering, for the inertia test
        loc = -np.ones(n, dtype=np.int64)
        loc[self.big_index] = np.arange(self.big_index.size)
        kfull = np.flatnonzero(big[h.row])
        self.big_full_k = kfull
        self.big_full_rc = (loc[h.row[kfull]], loc[h.col[kfull]])
        self.elements: ElementBlocks | None = None
        if large == "elements" and self.big_index.size:
            emax = block_max if element_max is None else int(element_max)
            eb = ElementBlocks(n, self.big_index, h.row, h.col, supports[0], supports[1], emax)
            self.elements = eb
            self.rows = np.r_[self.rows[:n_small_entries], eb.rows]
            self.cols = np.r_[self.cols[:n_small_entries], eb.cols]
        self.shift = InertiaShift()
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
        """``V diag(max(|w|, floor) + tau_floor) V'`` of every small block (batched ``eigh``);
        with ``negative="clip"``, ``max(w, floor)`` instead of ``max(|w|, floor)``.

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
            neg = np.stack(
                [np.minimum(np.linalg.eigvalsh(D + r * AtA), 0.0).sum(axis=1) for r in self.rho_grid]
            )  # (grid, blocks), <= 0
            good = neg >= 2.0 * neg[-1] - 1e-12 * (1.0 + np.abs(neg[-1]))
            rho_b = self.rho_grid[np.argmax(good, axis=0)]
            D = D + rho_b[:, None, None] * AtA
            self.row_rho = np.where(self.row_block >= 0, rho_b[self.row_block], 0.0)
        w, V = np.linalg.eigh(D)
        if self.negative == "mirror":  # a negative w becomes mirror_scale |w| (at least the floor)
            w = np.where(w < 0.0, self.mirror_scale * np.abs(w), w)
        w = np.maximum(w, self.floor) + tau_floor
        return np.einsum("bij,bj,bkj->bik", V, w, V, optimize=True)

    def values(
        self,
        H_data: np.ndarray,
        tau_floor: float = 0.0,
        blocks: np.ndarray | None = None,
        J_data: np.ndarray | None = None,
        parts: list[np.ndarray] | None = None,
    ) -> np.ndarray:
        """P entries (in ``rows, cols`` order) of the convexified Hessian; sets ``self.tau``.

        ``blocks`` (positive definite, padded as :meth:`small_blocks`) replaces the mirrored
        small blocks (the block BFGS model); ``tau_floor`` is added to every diagonal entry;
        ``J_data`` (the Jacobian's values) turns on the row augmentation of :meth:`mirrored`;
        ``parts`` (``large="elements"``) are the Hessian data of :attr:`ElementBlocks.evaluations`.
        """
        out = np.empty(self.rows.size)
        if self.blocks:
            if blocks is None:
                out[: self.n_small_entries] = self.mirrored(H_data, tau_floor, J_data).reshape(-1)[self.entry_flat]
            else:
                out[: self.n_small_entries] = blocks.reshape(-1)[self.entry_flat]
                out[: self.n_small_entries][self.small_diag] += tau_floor
        self.tau = 0.0
        if self.elements is not None:
            if parts is None:
                raise ValueError("large='elements': values() needs the parts of `evaluations`")
            out[self.n_small_entries :] = self.elements.values(
                parts, self.floor, tau_floor, self.negative, self.mirror_scale
            )
        elif self.big_index.size:
            nbg = self.big_index.size
            Hb = sp.csc_matrix((H_data[self.big_full_k], self.big_full_rc), shape=(nbg, nbg))
            vals = np.r_[H_data[self.big_k], np.zeros(self.n_big_entries - self.big_k.size)]
            out[self.n_small_entries :] = vals
            diag_pos = self.big_diag_mask[self.n_small_entries :].nonzero()[0] + self.n_small_entries
            if self.large == "gershgorin":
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
            else:
                self.tau = self.shift.shift(Hb, tau_floor)
                out[diag_pos] += self.tau
        return out


class BlockBFGS:
    """Powell-damped BFGS per small Hessian block (a partitioned quasi-Newton model).

    The Lagrangian of a transcription is partially separable: its Hessian splits into the
    components of :class:`ConvexifiedHessian` (Euler: one per knot). Each small block ``B_b``
    starts as the mirrored exact block ``V |w| V'`` at the first iterate and is then updated
    from its own secant pair ``(s_b, y_b)``, the restriction of ``s = x+ - x`` and
    ``y = grad_x L(x+, lam+) - grad_x L(x, lam+)`` to its variables (exact for a
    block-diagonal Hessian), with Powell's damping (Nocedal & Wright, Proc. 18.2):
    ``r = theta y + (1 - theta) B s``, ``theta = 1`` if ``s'y >= 0.2 s'Bs`` else
    ``0.8 s'Bs / (s'Bs - s'y)``, ``B <- B - Bss'B / s'Bs + rr' / s'r``; every block stays
    positive definite. Large components keep the convexified exact Hessian. This is the
    block-wise update of blockSQP (Janka, Kirches, Sager & Waechter 2016) with BFGS only.
    """

    def __init__(self, conv: ConvexifiedHessian) -> None:
        self.conv = conv
        self.B: np.ndarray | None = None
        self.skipped = 0  # block updates skipped (s_b ~ 0 or non-finite y_b)
        self.damped = 0  # block updates with theta < 1

    @property
    def tau(self) -> float:
        return self.conv.tau

    @property
    def elements(self) -> ElementBlocks | None:
        return self.conv.elements

    def values(self, H_data: np.ndarray, tau_floor: float = 0.0, parts: list[np.ndarray] | None = None) -> np.ndarray:
        if self.B is None and self.conv.blocks:
            self.B = self.conv.mirrored(H_data)
        return self.conv.values(H_data, tau_floor, blocks=self.B, parts=parts)

    def update(self, s: np.ndarray, y: np.ndarray) -> None:
        if self.B is None:
            return
        idx = self.conv.block_index  # (blocks, size), padded with n (a zero entry)
        sb, yb = np.r_[s, 0.0][idx], np.r_[y, 0.0][idx]
        Bs = np.einsum("bij,bj->bi", self.B, sb)
        sBs = np.einsum("bi,bi->b", sb, Bs)
        sy = np.einsum("bi,bi->b", sb, yb)
        ok = (sBs > 1e-14 * np.maximum(1.0, np.einsum("bi,bi->b", sb, sb))) & np.all(np.isfinite(yb), axis=1)
        # theta < 1 only where s'y < 0.2 s'Bs, so s'Bs - s'y > 0 there (the inner where keeps
        # the unused branch finite for the blocks that are skipped)
        theta = np.where(sy >= 0.2 * sBs, 1.0, 0.8 * sBs / np.where(sBs - sy > 0, sBs - sy, 1.0))
        r = theta[:, None] * yb + (1 - theta[:, None]) * Bs
        sr = np.einsum("bi,bi->b", sb, r)
        ok &= sr > 0
        self.skipped += int(np.sum(~ok))
        self.damped += int(np.sum(ok & (theta < 1.0)))
        k = np.flatnonzero(ok)
        if k.size:
            self.B[k] += (
                np.einsum("bi,bj->bij", r[k], r[k]) / sr[k, None, None]
                - np.einsum("bi,bj->bij", Bs[k], Bs[k]) / sBs[k, None, None]
            )


class AugmentedHessian:
    """``B = H + rho J_A' J_A + tau I``: convex without changing the step on the active rows.

    For the rows ``A`` that hold as equalities in the QP (equality rows, and the inequality
    rows predicted active by the last QP), ``d' J_A' J_A d = |J_A d|^2`` is the same for every
    step satisfying them, so adding it to the QP objective leaves the QP solution unchanged
    while adding curvature normal to those rows: only the Hessian reduced to their null
    space must be positive definite (what an inertia test on the KKT matrix checks). rho is
    the smallest value on the grid ``0, rho0 * 100^k`` whose B passes the positive-definite
    test; if none does up to ``rho_max``, the diagonal shift of :class:`InertiaShift` is added.
    The pattern is the union of H's, J'J's (all rows) and the diagonal, computed once, and
    the values are assembled by vectorised scatter-adds.
    """

    def __init__(self, H: sp.csc_matrix, J: sp.csc_matrix, rho0: float = 1e-2, rho_max: float = 1e8) -> None:
        n = H.shape[0]
        self.n, self.rho0, self.rho_max = n, rho0, rho_max
        h = H.tocoo()
        keep = h.row <= h.col
        self.h_k = np.flatnonzero(keep)
        hr, hc = h.row[keep], h.col[keep]
        Jr = J.tocsr()
        Jr.sort_indices()
        jc = J.tocoo()
        # J data positions in CSC order for each CSR entry
        csc_pos = sp.csc_matrix((np.arange(J.nnz, dtype=float) + 1, J.indices, J.indptr), shape=J.shape).tocsr()
        csc_pos.sort_indices()
        pos = csc_pos.data.astype(np.int64) - 1
        rows_of = np.repeat(np.arange(J.shape[0]), np.diff(Jr.indptr))
        pr, pc, pk1, pk2, prow = [], [], [], [], []
        for i in range(J.shape[0]):
            a, b = Jr.indptr[i], Jr.indptr[i + 1]
            cols = Jr.indices[a:b]
            ks = pos[a:b]
            ii, jj = np.triu_indices(cols.size)
            c1, c2 = cols[ii], cols[jj]
            swap = c1 > c2
            r_, c_ = np.where(swap, c2, c1), np.where(swap, c1, c2)
            pr.append(r_)
            pc.append(c_)
            pk1.append(ks[ii])
            pk2.append(ks[jj])
            prow.append(np.full(ii.size, i))
        del rows_of, jc
        pr = np.concatenate(pr) if pr else np.zeros(0, np.int64)
        pc = np.concatenate(pc) if pc else np.zeros(0, np.int64)
        self.jj_k1 = np.concatenate(pk1) if pk1 else np.zeros(0, np.int64)
        self.jj_k2 = np.concatenate(pk2) if pk2 else np.zeros(0, np.int64)
        self.jj_row = np.concatenate(prow) if prow else np.zeros(0, np.int64)
        self.jj_offdiag = pr != pc  # an off-diagonal pair (j1 < j2) appears once in J'J's upper triangle
        # union pattern
        d = np.arange(n)
        allr, allc = np.r_[hr, pr, d], np.r_[hc, pc, d]
        key = allr.astype(np.int64) * n + allc
        uniq, inv = np.unique(key, return_inverse=True)
        self.rows, self.cols = (uniq // n).astype(np.int64), (uniq % n).astype(np.int64)
        self.h_idx = inv[: hr.size]
        self.jj_idx = inv[hr.size : hr.size + pr.size]
        self.diag_idx = inv[hr.size + pr.size :]
        self.full_rows = np.r_[self.rows, self.cols[self.rows != self.cols]]
        self.full_cols = np.r_[self.cols, self.rows[self.rows != self.cols]]
        self.offdiag = self.rows != self.cols
        self.shift = InertiaShift()
        self.rho, self.tau, self.last_rho = 0.0, 0.0, 0.0

    def true_multipliers(self, y_g: np.ndarray, y_x: np.ndarray, Jd: np.ndarray, d: np.ndarray):
        """The QP with ``rho |J_A d|^2`` has ``(B + rho J_A'J_A) d + q + A'y = 0``: the multipliers of
        the unaugmented QP are ``y_g + rho w J d`` and ``y_x + rho a d`` (w, a: the active masks)."""
        return y_g + self.rho * self._w * Jd, y_x + self.rho * self._ax * d

    def _assemble(self, H_data, J_data, weight, rho, tau) -> np.ndarray:
        out = np.zeros(self.rows.size)
        np.add.at(out, self.h_idx, H_data[self.h_k])
        if rho:
            # (J'WJ)_{j1 j2} = sum_i w_i J_{i j1} J_{i j2}; a diagonal pair (j1 = j2) counts once, as does an off-diagonal one
            prod = weight[self.jj_row] * J_data[self.jj_k1] * J_data[self.jj_k2]
            out += rho * np.bincount(self.jj_idx, weights=prod, minlength=self.rows.size)
        out[self.diag_idx] += tau + rho * getattr(self, "_ax", 0.0)
        return out

    def _matrix(self, vals: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((np.r_[vals, vals[self.offdiag]], (self.full_rows, self.full_cols)), shape=(self.n,) * 2)

    def values(self, H_data, J_data, active: np.ndarray, active_x: np.ndarray, tau_floor: float = 0.0) -> np.ndarray:
        """P entries for rows ``active`` (bool, per row) and active variable bounds ``active_x``."""
        weight = active.astype(float)
        self._w = weight
        self._ax = active_x.astype(float)
        grid = [0.0] if self.last_rho == 0 else []
        rho = max(self.last_rho / 100, self.rho0) if self.last_rho else self.rho0
        while rho <= self.rho_max:
            grid.append(rho)
            rho *= 100.0
        self.shift.tests = 0
        for rho in grid:
            vals = self._assemble(H_data, J_data, weight, rho, tau_floor)
            self.shift.tests += 1
            if positive_definite(self._matrix(vals)):
                self.rho, self.tau, self.last_rho = rho, tau_floor, rho
                return vals
        rho = grid[-1]
        base = self._assemble(H_data, J_data, weight, rho, 0.0)
        tau = self.shift.shift(self._matrix(base), max(tau_floor, 0.0))
        self.rho, self.tau, self.last_rho = rho, tau, rho
        base[self.diag_idx] += tau
        return base
