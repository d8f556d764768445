"""Run a study: every cell in an isolated worker process, its limit counted in CPU time, with a
generous wall-time backstop.

* Isolation. Each run executes in a child process (forked from the local runner, or a fresh
  ``python -m study.campaign.runner`` subprocess under Dask). The child has the spec's ``time_limit``
  in CPU seconds of its own process (no stage starts after it, backends get the remaining
  CPU time), so a verdict does not depend on what else the machine runs; the parent kills it
  at a wall time of ``hard_limit(spec) = 3 time_limit + 60 s``, a backstop against hangs that
  leaves room for a loaded machine. A killed child is a ``timeout``
  row, a child that dies (exception outside the solve, segfault, out of memory) an
  ``error`` row with its exit code: the study goes on.
* Storage. Each finished run is written at once to ``OUT/runs/<key>.json`` (atomic rename),
  keyed by the hash of its canonical configuration and code version (``study.campaign.config``).
  A later invocation skips keys already present, except failed runs with
  ``rerun_failed`` and timeouts with ``rerun_timeouts``; an interrupted study loses no
  finished run and is completed without duplicates.
* Executors: ``local`` (``workers`` concurrent children, default one per core, each limited
  to one native thread) or Dask (``dask="local"`` starts a ``LocalCluster``, else the
  scheduler address); the record of a cell does not depend on the executor.
"""

from __future__ import annotations

import datetime as dt
import json
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import asdict
from multiprocessing import connection as mp_connection
from pathlib import Path
from typing import Any

from study.campaign.config import RunSpec, StudyConfig, expand
from study.io import atomic_write, jsonable
from study.verdict import failures

HARD_FACTOR, HARD_GRACE = 3.0, 60.0  # wall-time backstop = HARD_FACTOR * time_limit + HARD_GRACE (s)


def hard_limit(spec: RunSpec | dict) -> float:
    t = spec.time_limit if isinstance(spec, RunSpec) else spec["time_limit"]
    return HARD_FACTOR * float(t) + HARD_GRACE


def environment() -> dict[str, Any]:
    """Package versions, CPU, thread settings, git revision and date of this process."""
    from importlib.metadata import PackageNotFoundError, version

    from study.campaign.config import code_version
    from study.campaign.parallel import thread_settings

    pkgs = {}
    for name in ("casadi", "osqp", "cvxpy", "clarabel", "scipy", "numpy", "pandas", "matplotlib", "dask", "drake"):
        try:
            pkgs[name] = version(name)
        except PackageNotFoundError:
            pass
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "packages": pkgs,
        "python": platform.python_version(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "threads": thread_settings(),
        "git": code_version(),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
    }


def execute(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one cell in this process and return its record (never raises for solver failures)."""
    from problems import Scenario
    from solvers import MISSING
    from study.planning.api import solve

    base = {"key": spec["key"], "config": spec}
    if spec["solver"] in MISSING:
        return base | {"status": "skipped", "raw_status": f"not installed: {MISSING[spec['solver']]}", "success": False}
    t0 = time.perf_counter()
    try:
        scenario = Scenario.from_dict(spec["scenario_data"])
        rec = solve(
            scenario,
            solver=spec["solver"],
            schedule=spec["schedule"],
            transcription=spec["transcription"],
            friction=spec["friction"],
            knots=spec["knots"],
            options=spec["solver_options"] or None,
            time_limit=spec["time_limit"],
        )
    except Exception as exc:  # a bug outside the backend: still a row
        return base | {
            "status": "error",
            "raw_status": f"{type(exc).__name__}: {exc}",
            "success": False,
            "traceback": traceback.format_exc(limit=5),
            "wall_time": time.perf_counter() - t0,
        }
    return base | record_of(rec)


def record_of(rec) -> dict[str, Any]:
    """The stored fields of a :class:`study.planning.api.RunRecord` (without key and configuration)."""
    m = rec.metrics
    return {
        "status": rec.status,
        "raw_status": rec.raw_status,
        "success": rec.success,
        "faithful": rec.faithful,
        "objective": rec.objective,
        "iterations": rec.iterations,
        "build_time": rec.build_time,
        "solve_time": rec.solve_time,
        "wall_time": rec.wall_time,
        "cpu_time": rec.cpu_time,
        "evaluations": rec.evaluations,
        "metrics": {k: v for k, v in m.items() if k not in ("replay",)},
        "stages": rec.stages,
        "trace": rec.trace,
        "x": rec.x,
        "plan": _plan_columns(rec) if rec.success else None,
    }


def _plan_columns(rec) -> dict[str, list[float]]:
    """A valid plan's ``trajectory.csv`` columns (:func:`study.campaign.outputs.trajectory_frame`), for
    the study's execution axis."""
    from study.campaign.outputs import trajectory_frame

    frame = trajectory_frame(rec).drop(columns="point")
    return {c: frame[c].astype(float).tolist() for c in frame.columns}


def _child(spec: dict[str, Any], out: str) -> None:
    import faulthandler

    from study.campaign.parallel import worker_init

    faulthandler.disable()  # a crash is reported by the parent as a row, not as a dump
    worker_init()
    rec = execute(spec)
    rec["environment"] = environment()
    Path(out).write_text(json.dumps(jsonable(rec)))


def _failure(spec: dict[str, Any], status: str, raw: str, wall: float) -> dict[str, Any]:
    return {
        "key": spec["key"],
        "config": spec,
        "status": status,
        "raw_status": raw,
        "success": False,
        "wall_time": wall,
    }


def run_isolated(spec: dict[str, Any], use_subprocess: bool = True) -> dict[str, Any]:
    """Run one cell in a fresh subprocess with the hard limit (used by the Dask executor)."""
    with tempfile.TemporaryDirectory(prefix="pushstudy-") as tmp:
        sfile, ofile = Path(tmp) / "spec.json", Path(tmp) / "record.json"
        sfile.write_text(json.dumps(spec))
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "study.campaign.runner", str(sfile), str(ofile)],
                capture_output=True,
                text=True,
                timeout=hard_limit(spec),
            )
        except subprocess.TimeoutExpired:
            return _failure(
                spec, "timeout", f"killed at the hard limit {hard_limit(spec):g} s", time.perf_counter() - t0
            )
        if proc.returncode != 0 or not ofile.exists():
            tail = (proc.stderr.strip().splitlines() or [""])[-1][:300]
            return _failure(
                spec, "error", f"worker died (exit {proc.returncode}) {tail}".strip(), time.perf_counter() - t0
            )
        return json.loads(ofile.read_text())


class Store:
    """The run records of one study folder: ``runs/<key>.json``."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.runs = self.out / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.runs / f"{key}.json"

    def load(self, key: str) -> dict[str, Any] | None:
        p = self.path(key)
        if not p.exists():
            return None
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:  # cannot happen with atomic writes; treat as missing
            return None

    def save(self, rec: dict[str, Any]) -> None:
        """Write a record, with its failure category and the full message of its last solve."""
        rec = rec | {"category": failures.category(rec), "message": failures.message(rec)}
        atomic_write(self.path(rec["key"]), json.dumps(jsonable(rec)).encode())

    def records(self, keys: list[str] | None = None) -> list[dict[str, Any]]:
        """The readable records; one that cannot be read (e.g. edited by hand) is skipped with
        a warning naming its file, and listed in ``self.unreadable``."""
        paths = [self.path(k) for k in keys] if keys is not None else sorted(self.runs.glob("*.json"))
        out = []
        self.unreadable: list[str] = []
        for p in paths:
            if not p.exists():
                continue
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
                if not isinstance(rec, dict) or "key" not in rec:
                    raise ValueError("not a run record")
            except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
                print(f"pushstudy: warning: skipped {p}: {str(exc)[:120]}", file=sys.stderr)
                self.unreadable.append(str(p))
                continue
            out.append(rec)
        return out


def todo(specs: list[RunSpec], store: Store, rerun_failed: bool, rerun_timeouts: bool) -> list[RunSpec]:
    out = []
    for s in specs:
        rec = store.load(s.key)
        if rec is None:
            out.append(s)
        elif rec["status"] == "timeout" and rerun_timeouts:
            out.append(s)
        elif rerun_failed and not rec.get("success") and rec["status"] not in ("timeout", "skipped"):
            out.append(s)
    return out


class Progress:
    """Counts of succeeded / failed / skipped with an ETA (tqdm bar, or nothing when quiet)."""

    def __init__(self, total: int, done: int, quiet: bool) -> None:
        self.counts = {"succeeded": 0, "failed": 0, "skipped": 0}
        self.quiet = quiet
        self.bar = None
        if not quiet and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=0, unit="run", dynamic_ncols=True, desc=f"({done} done before)")

    def update(self, rec: dict[str, Any]) -> None:
        k = "skipped" if rec["status"] == "skipped" else "succeeded" if rec.get("success") else "failed"
        self.counts[k] += 1
        if self.bar is not None:
            self.bar.set_postfix(self.counts, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run_local(specs: list[dict[str, Any]], workers: int, store: Store, progress: Progress) -> None:
    ctx = mp.get_context("fork")
    pending = list(specs)
    running: dict[Any, tuple[mp.Process, dict, str, float]] = {}
    tmpdir = Path(tempfile.mkdtemp(prefix="pushstudy-runs-"))
    try:
        while pending or running:
            while pending and len(running) < workers:
                spec = pending.pop(0)
                out = str(tmpdir / f"{spec['key']}.json")
                proc = ctx.Process(target=_child, args=(spec, out), daemon=True)
                proc.start()
                running[proc.sentinel] = (proc, spec, out, time.perf_counter())
            ready = mp_connection.wait(list(running), timeout=0.5)
            now = time.perf_counter()
            for sentinel in list(running):
                proc, spec, out, t0 = running[sentinel]
                if sentinel in ready:
                    proc.join()
                    if proc.exitcode == 0 and Path(out).exists():
                        rec = json.loads(Path(out).read_text())
                    else:
                        rec = _failure(spec, "error", f"worker died (exit {proc.exitcode})", now - t0)
                elif now - t0 > hard_limit(spec):
                    proc.kill()
                    proc.join()
                    rec = _failure(spec, "timeout", f"killed at the hard limit {hard_limit(spec):g} s", now - t0)
                else:
                    continue
                rec.setdefault("environment", environment())
                store.save(rec)
                progress.update(rec)
                del running[sentinel]
    finally:
        for proc, *_ in running.values():  # interrupted: stop the children, keep what finished
            proc.kill()
        for f in tmpdir.glob("*"):
            f.unlink()
        tmpdir.rmdir()


DASK_CONNECT_TIMEOUT = 5.0  # s to reach a Dask scheduler


class DaskUnreachable(RuntimeError):
    """The Dask scheduler at the given address did not answer."""


def _dask_client(address: str, workers: int):
    """(client, cluster or None); a scheduler that does not answer within
    ``DASK_CONNECT_TIMEOUT`` is a :class:`DaskUnreachable` naming the address."""
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.worker.daemon": False, "distributed.logging.distributed": "error"}):
        if address == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            return Client(cluster), cluster
        try:
            return Client(address, timeout=DASK_CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise DaskUnreachable(
                f"--dask: no Dask scheduler answered at {address!r} within {DASK_CONNECT_TIMEOUT:g} s "
                f"({type(exc).__name__}); start one (dask scheduler) or use --dask local"
            ) from None


def _run_dask(specs: list[dict[str, Any]], client, cluster, store: Store, progress: Progress) -> None:
    import dask
    from distributed import as_completed

    with dask.config.set({"distributed.worker.daemon": False, "distributed.logging.distributed": "error"}):
        try:
            futures = [client.submit(run_isolated, s, key=f"run-{s['key']}", pure=False) for s in specs]
            for fut in as_completed(futures):
                try:
                    rec = fut.result()
                except Exception as exc:  # a worker lost: still a row
                    spec = specs[futures.index(fut)]
                    rec = _failure(spec, "error", f"dask: {type(exc).__name__}: {exc}"[:300], 0.0)
                rec.setdefault("environment", environment())
                store.save(rec)
                progress.update(rec)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def run_study(
    cfg: StudyConfig,
    out: Path,
    workers: int | None = None,
    dask: str | None = None,
    rerun_failed: bool = False,
    rerun_timeouts: bool = False,
    quiet: bool = False,
    shard: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Run what is not done yet; returns counts. The tables and report are built by ``study.report``.

    ``shard = (k, m)`` keeps the cells whose position in run-key order is k modulo m: a slice
    of a large study that does not depend on the grid's order, and m shards cover it once."""
    specs = expand(cfg)
    if shard is not None:
        k, m = shard
        specs = [s for i, s in enumerate(sorted(specs, key=lambda s: s.key)) if i % m == k]
    workers = workers or os.cpu_count() or 1
    client = cluster = None
    if dask:  # reach the cluster before anything is written
        client, cluster = _dask_client(dask, workers)
    store = Store(out)
    atomic_write(
        Path(out) / "study.json",
        json.dumps(jsonable({"config": asdict(cfg), "keys": [s.key for s in specs]}), indent=1).encode(),
    )
    work = todo(specs, store, rerun_failed, rerun_timeouts)
    progress = Progress(len(work), len(specs) - len(work), quiet)
    payload = [asdict(s) for s in work]
    # long runs first (collocation, larger N), so the pool is not left waiting on one at the end
    payload.sort(key=lambda s: (s["transcription"] != "collocation", -s["knots"], -s["time_limit"]))
    try:
        if dask:
            _run_dask(payload, client, cluster, store, progress)
        else:
            _run_local(payload, workers, store, progress)
    finally:
        progress.close()
    counts = {"cells": len(specs), "ran": len(work), **progress.counts}
    if cfg.execution is not None:
        from study.campaign.config import code_version
        from study.campaign.execution_grid import run_executions

        records = store.records([s.key for s in specs])
        done = run_executions(records, cfg.execution, out, code_version(), workers=workers, quiet=quiet)
        counts["executions"] = {k: v for k, v in done.items() if k != "keys"}
        study_doc = json.loads((Path(out) / "study.json").read_text())
        study_doc["execution_keys"] = done["keys"]
        atomic_write(Path(out) / "study.json", json.dumps(jsonable(study_doc), indent=1).encode())
    return counts


if __name__ == "__main__":  # python -m study.campaign.runner SPEC.json OUT.json (one isolated run)
    _child(json.loads(Path(sys.argv[1]).read_text()), sys.argv[2])
