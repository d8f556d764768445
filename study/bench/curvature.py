"""Where Ipopt's first stage spends its time and iterations: factorisations, function
evaluations, Hessian regularisation and its sources.

For a few seed-task NLPs (the relaxed MPCC's first stage, scholtes at sigma = 1e-2, from the
default guess, Ipopt as the adapter sets it up) this section reports

* Ipopt's own split of its time between the function evaluations and the rest (the KKT
  factorisations above all), from its timing statistics;
* the iterations, the trial factorisations of the KKT matrix (Ipopt's "Number of trial
  factorizations performed", one per inertia correction tried), and the share of iterations
  whose Hessian Ipopt had to regularise (``lg(rg)`` not ``-``, with its median);
* at a few iterates of that run, for each group of rows (friction links, dynamics, contact,
  outside-the-polygon rows, the relaxed complementarity rows): the largest multiplier and the
  smallest eigenvalue of that group's share of the Lagrangian Hessian,
  ``sum_{i in group} lambda_i grad^2 g_i``.

Ipopt regularises the Hessian (``delta_w``) until the KKT matrix has the right inertia, so the
group with the most negative eigenvalue is the one that sets ``delta_w`` and costs the extra
factorisations.

Then, at the returned plan of ``study.solve`` for the seed task (Euler and collocation, both
friction models), the degeneracy of its branch NLP, the problem the polish solves
(:func:`active_rank`): how many rows and bounds are active there, the rank of their gradients,
and, per group, the ones a pivoted QR of those gradients finds dependent on the others.
Dependent active constraints break LICQ: their multipliers are not unique, and Ipopt then
regularises the constraint block (``delta_c``) and converges slowly near the solution.
"""

from __future__ import annotations

import re
import statistics
import tempfile
from pathlib import Path

import numpy as np

CASES = (("euler", 10), ("euler", 40), ("collocation", 10))
PLANS = (("euler", "seed"), ("euler", "complementarity"), ("collocation", "seed"), ("collocation", "complementarity"))
ACTIVE_TOL = 1e-7  # a row or bound within this of its bound is active (units of the row)
SIGMA = 1e-2
ITERATES = (5, 15, 40)


def _first_stage(transcription: str, knots: int):
    from problems.pushing.transcription import build
    from problems.relaxation import relax
    from problems.scenario import load

    nlp = relax(build(load("seed"), transcription, "seed", knots=knots), "scholtes")
    p = np.array(nlp.p_value, float)
    p[-1] = SIGMA
    return nlp, p


def _ipopt(nlp, p, max_iter: int, log: Path | None = None):
    import casadi as ca

    from solvers.ipopt import DEFAULTS

    opts = {k: v for k, v in DEFAULTS.items() if k != "max_cpu_time"} | {"max_iter": max_iter, "sb": "yes"}
    if log is not None:
        opts |= {"output_file": str(log), "file_print_level": 7, "print_timing_statistics": "yes"}
    solver = ca.nlpsol("first_stage", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g, "p": nlp.p}, {"ipopt": opts})
    out = solver(x0=nlp.x0, p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    return np.asarray(out["x"]).ravel(), np.asarray(out["lam_g"]).ravel(), solver.stats()


def _groups(nlp) -> dict[str, np.ndarray]:
    """Row indices per group: the MPCC's row labels without their indices; the rows the
    relaxation appends are ``complementarity``."""
    labels = [str(label) for label in nlp.meta["row_labels"]]
    labels += ["complementarity"] * (nlp.ng - len(labels))
    names = [re.sub(r"[\[\]\d_,]+$", "", label) for label in labels]
    return {name: np.flatnonzero(np.array(names) == name) for name in dict.fromkeys(names)}


def _group_curvature(nlp, groups):
    """A function (x, p, lam) -> {group: (max |lambda|, smallest eigenvalue of its Hessian share)}."""
    import casadi as ca

    lam = ca.SX.sym("lam", nlp.ng)
    funcs = {}
    for name, rows in groups.items():
        mask = np.zeros(nlp.ng)
        mask[rows] = 1.0
        funcs[name] = ca.Function(name, [nlp.x, nlp.p, lam], [ca.hessian(ca.dot(lam * mask, nlp.g), nlp.x)[0]])

    def evaluate(x, p, lam_g):
        return {
            name: (float(np.max(np.abs(lam_g[groups[name]]))), float(np.linalg.eigvalsh(np.array(f(x, p, lam_g)))[0]))
            for name, f in funcs.items()
        }

    return evaluate


def _seconds(text: str) -> tuple[float, float]:
    """(s in Ipopt without function evaluations, s in function evaluations) from its summary."""

    def value(label: str) -> float:
        match = re.search(re.escape(label) + r"\s*=\s*([0-9.eE+-]+)", text)
        return float(match.group(1)) if match else float("nan")

    ipopt = value("Total seconds in IPOPT (w/o function evaluations)")
    return ipopt, value("Total seconds in NLP function evaluations")


def _log_counts(text: str) -> tuple[int, float, float]:
    """(trial factorisations, share of iterations regularised, median lg(rg) of those)."""
    trials = sum(int(k) for k in re.findall(r"Number of trial factorizations performed: (\d+)", text))
    rg = []
    for line in text.splitlines():
        fields = line.split()
        if len(fields) == 10 and re.fullmatch(r"\d+r?", fields[0]):  # an iteration line
            rg.append(fields[6])
    regularised = [float(v) for v in rg if v != "-"]
    share = len(regularised) / max(len(rg), 1)
    return trials, share, (statistics.median(regularised) if regularised else float("nan"))


def active_rank(mpcc, x: np.ndarray, tol: float = ACTIVE_TOL) -> dict:
    """The degeneracy of the branch NLP that the point ``x`` of ``mpcc`` identifies (each pair's
    smaller side fixed at 0; :class:`problems.relaxation.Branches`): ``active`` rows and bounds
    (equalities, and inequalities and bounds within ``tol`` of a side), the ``rank`` of their
    gradients, and ``dependent``: per group (row label without its index, ``bound:<block>``), the
    constraints a QR with column pivoting of the gradients leaves out of a basis. The count
    ``active - rank`` does not depend on which ones the pivoting leaves out."""
    import scipy.linalg as sla

    from problems.relaxation import Branches

    g, h = mpcc.pair_values(x)
    nlp = Branches(mpcc).nlp(g <= h)
    F = nlp.functions
    gv, J = F.constraints(x, nlp.p_value), F.jacobian(x, nlp.p_value).toarray()
    rows = np.flatnonzero((np.abs(gv - nlp.lbg) <= tol) | (np.abs(gv - nlp.ubg) <= tol))
    bounds = np.flatnonzero((np.abs(x - nlp.lbx) <= tol) | (np.abs(x - nlp.ubx) <= tol))
    A = np.vstack([J[rows], np.eye(nlp.nx)[bounds]])
    labels = [re.sub(r"[\[\]\d_,]+$", "", str(label)) for label in mpcc.meta.get("row_labels", ["row"] * mpcc.ng)]
    labels += ["branch"] * (nlp.ng - len(labels))
    block_of = np.full(nlp.nx, "bound", dtype=object)
    for name, block in mpcc.blocks.items():
        block_of[np.asarray(block.indices).ravel()] = f"bound:{name}"
    names = [labels[r] for r in rows] + [str(block_of[b]) for b in bounds]
    _, R, piv = sla.qr(A.T, pivoting=True, mode="economic")
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > 1e-8 * d[0])) if d.size else 0
    dependent: dict[str, int] = {}
    for i in piv[rank:]:
        dependent[names[i]] = dependent.get(names[i], 0) + 1
    return {"active": len(names), "rank": rank, "variables": nlp.nx, "dependent": dependent}


def _degeneracy_rows() -> list[str]:
    from study import solve

    rows = []
    for transcription, friction in PLANS:
        rec = solve("seed", "ipopt", transcription=transcription, friction=friction, with_fidelity=False)
        info = active_rank(rec.mpcc, rec.x)
        worst = ", ".join(f"{k} {v}" for k, v in sorted(info["dependent"].items(), key=lambda kv: -kv[1]))
        rows.append(
            f"| {transcription} | {friction} | {rec.mpcc.meta['knots']} | {info['variables']} | {info['active']} "
            f"| {info['rank']} | {info['active'] - info['rank']} | {worst or '-'} |"
        )
    return rows


def section() -> list[str]:
    out = [
        "\n## Ipopt's first stage: time, regularisation and the curvature of each group of rows\n",
        "The seed task's first stage (scholtes, sigma = 1e-2, default guess; `study/bench/curvature.py`). "
        "Trial factorisations count the KKT factorisations of Ipopt's inertia correction; `lg(rg)` is "
        "log10 of its Hessian regularisation delta_w. Then, at iterates of the same run, the largest "
        "multiplier and the smallest eigenvalue of each row group's share of the Lagrangian Hessian.\n",
        "| transcription | N | variables | iterations | trial factorisations | per iteration "
        "| iterations regularised | median lg(rg) | Ipopt s | function evaluations s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    curvature_rows = []
    for transcription, knots in CASES:
        nlp, p = _first_stage(transcription, knots)
        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "ipopt.txt"
            _, _, stats = _ipopt(nlp, p, 3000, log)
            text = log.read_text()
            trials, share, median_rg = _log_counts(text)
            ipopt_s, eval_s = _seconds(text)
        its = int(stats["iter_count"])
        out.append(
            f"| {transcription} | {knots} | {nlp.nx} | {its} | {trials} | {trials / max(its, 1):.2f} | "
            f"{share:.0%} | {median_rg:.1f} | {ipopt_s:.3g} | {eval_s:.3g} |"
        )
        groups = _groups(nlp)
        evaluate = _group_curvature(nlp, groups)
        for k in ITERATES:
            x, lam_g, _ = _ipopt(nlp, p, k)
            for name, (lam_max, eig_min) in evaluate(x, p, lam_g).items():
                curvature_rows.append(f"| {transcription} | {knots} | {k} | {name} | {lam_max:.3g} | {eig_min:.3g} |")
    out += [
        "",
        "| transcription | N | iterate | rows | largest multiplier | smallest eigenvalue of their Hessian share |",
        "|---|---|---|---|---|---|",
        *curvature_rows,
        "",
        'The seed task\'s plan (`study.solve("seed", "ipopt", transcription=T, friction=F)`, without refinement) '
        "and the branch NLP it identifies: its active rows and bounds, the rank of their gradients, and the "
        "dependent ones per group (a pivoted QR; `study.bench.curvature.active_rank`).\n",
        "| transcription | friction | N | variables | active | rank | dependent | dependent per group |",
        "|---|---|---|---|---|---|---|---|",
        *_degeneracy_rows(),
    ]
    return out
