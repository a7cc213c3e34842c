"""Running a sweep: every run a lockstep run, spread over worker processes or a Dask cluster.

Each run executes in-process by default (:func:`swarm_runtime.sweep.engine.run_lockstep`, bit-identical to a
``swarm run`` of the same scenario) or, with ``distributed=True``, as a real ``swarm run`` (world,
recorder and agents as processes over Zenoh) whose recording is read back. Runs go to a
:class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method (fresh interpreters, as
every process of this project), or to an existing Dask cluster. Each finished run is appended to
``results.csv`` at once and flushed, so an interrupted sweep keeps every row it finished; ``summary.json``
and the plots are written from the rows there are.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_runtime.scenario import scenario_from_toml
from swarm_runtime.sweep.metrics import COLUMNS, run_row, summarize
from swarm_runtime.sweep.spec import RunSpec, Sweep

__all__ = ["SweepResult", "execute", "run_sweep"]

#: Bound on one distributed run beyond its sim time, s.
DISTRIBUTED_SLACK_S = 300.0


@dataclass
class SweepResult:
    """How a sweep ended.

    Attributes
    ----------
    out_dir : Path
        Where ``results.csv``, ``summary.json`` and the plots are.
    rows : list of dict
        The finished runs' rows, in completion order.
    planned : int
        Runs the sweep asked for.
    interrupted : bool
        Whether Ctrl-C (or SIGTERM) stopped it early.
    wall_time : float
        Wall time of the whole sweep, s.
    """

    out_dir: Path
    rows: list[dict[str, Any]] = field(default_factory=list)
    planned: int = 0
    interrupted: bool = False
    wall_time: float = 0.0

    @property
    def failed(self) -> int:
        """Runs that raised instead of finishing."""
        return sum(1 for r in self.rows if r["status"] != "ok")


# ------------------------------------------------------------------------------------------- one run


def _error_row(spec: RunSpec, engine: str, wall: float, error: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(
        variant=spec.variant, level=spec.level, n=spec.n, seed=spec.seed, status="error", engine=engine
    )
    row.update(wall_time=wall, error=error[:500])
    return row


def _run_inprocess(spec: RunSpec) -> dict[str, Any]:
    from swarm_runtime.sweep.engine import run_lockstep

    scenario = scenario_from_toml(spec.scenario_toml, "<sweep>")
    t0 = time.perf_counter()
    run = run_lockstep(scenario)
    wall = time.perf_counter() - t0
    return run_row(
        run,
        run.scenario,
        variant=spec.variant,
        seed=spec.seed,
        wall_time=wall,
        engine="inprocess",
        level=spec.level,
    )


def _run_distributed(spec: RunSpec) -> dict[str, Any]:
    from swarm_runtime.bag.recording import Recording

    scenario = scenario_from_toml(spec.scenario_toml, "<sweep>")
    with tempfile.TemporaryDirectory(prefix="swarm-sweep-") as tmp:
        path = Path(tmp) / f"{spec.name}.toml"
        path.write_text(spec.scenario_toml, encoding="utf-8")
        out = Path(tmp) / f"{spec.name}.mcap"
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "swarm_runtime.cli", "run", str(path), "--out", str(out), "--json"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=scenario.duration + DISTRIBUTED_SLACK_S,
        )
        wall = time.perf_counter() - t0
        if proc.returncode != 0 or not out.exists():
            tail = (proc.stderr or "").strip().splitlines()[-3:]
            raise RuntimeError(f"swarm run exited {proc.returncode}: {' | '.join(tail)}")
        rec = Recording.open(out)
        return run_row(
            rec,
            scenario,
            variant=spec.variant,
            seed=spec.seed,
            wall_time=wall,
            engine="distributed",
            level=spec.level,
        )


def execute(spec: RunSpec, distributed: bool = False) -> dict[str, Any]:
    """Run one sweep run and return its ``results.csv`` row (a failed run gives a row with ``status = error``).

    Parameters
    ----------
    spec : RunSpec
        The run.
    distributed : bool
        Run it through ``swarm run`` (processes over Zenoh) instead of in this process.

    Returns
    -------
    dict
        Keys :data:`swarm_runtime.sweep.metrics.COLUMNS`.
    """
    engine = "distributed" if distributed else "inprocess"
    t0 = time.perf_counter()
    try:
        return _run_distributed(spec) if distributed else _run_inprocess(spec)
    except Exception as exc:  # one bad run must not sink the sweep: it is reported in its row
        return _error_row(spec, engine, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")


def _worker_init() -> None:
    # Workers leave Ctrl-C to the parent, which stops them; a terminal's SIGINT reaches the whole group.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # And they end with it, however it ends (even SIGKILL): no orphan goes on computing a sweep nobody reads.
    from swarm_runtime.orchestrator import _die_with_parent

    _die_with_parent()


# ------------------------------------------------------------------------------------------- executors


def _pool_results(specs: list[RunSpec], workers: int, distributed: bool) -> Iterator[dict[str, Any]]:
    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    futures = [pool.submit(execute, spec, distributed) for spec in specs]
    try:
        for fut in cf.as_completed(futures):
            yield fut.result()
    finally:
        for fut in futures:
            fut.cancel()
        # On an interrupt the runs in flight are abandoned: their workers are ended (only ours, by PID).
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                if p.is_alive():
                    p.terminate()
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(timeout=5.0)


def _dask_results(specs: list[RunSpec], address: str, distributed: bool) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise RuntimeError("--dask needs the optional extra: pip install 'swarm-runtime[cluster]'") from exc
    client = Client(address, timeout=30)
    try:
        futures = client.map(execute, specs, [distributed] * len(specs), pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


# ------------------------------------------------------------------------------------------- outputs


class _CsvSink:
    """``results.csv``, one row appended and flushed per finished run."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed by close())
        self.writer = csv.DictWriter(self.fh, fieldnames=COLUMNS, extrasaction="ignore")
        self.writer.writeheader()
        self.fh.flush()

    def add(self, row: dict[str, Any]) -> None:
        self.writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in COLUMNS})
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        self.fh.close()


def read_results(path: Path) -> list[dict[str, str]]:
    """The rows of a ``results.csv``, as strings."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_summary(sweep: Sweep, result: SweepResult, *, engine: str, workers: int | str) -> Path:
    """Write ``summary.json`` from the finished rows."""
    body = summarize(result.rows, sweep.safe_distance)
    body.update(
        sweep=sweep.name,
        planned=result.planned,
        finished=len(result.rows),
        failed=result.failed,
        interrupted=result.interrupted,
        wall_time=result.wall_time,
        engine=engine,
        workers=workers,
        duration=sweep.duration,
        dt=sweep.dt,
        counts=list(sweep.counts),
        seeds=[sweep.seeds[0], sweep.seeds[-1]],
        variants=sweep.variants,
    )
    if sweep.levels:
        body.update(levels=sweep.levels, cross=list(sweep.cross))
    if sweep.settings:  # swarm sweep --set: applied to every run
        body.update(overrides=[s.text for s in sweep.settings])
    path = result.out_dir / "summary.json"
    path.write_text(json.dumps(body, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def run_sweep(
    sweep: Sweep,
    out_dir: Path,
    *,
    workers: int | None = None,
    distributed: bool = False,
    dask_address: str | None = None,
    scenarios_dir: Path | None = None,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
    specs: Iterable[RunSpec] | None = None,
) -> SweepResult:
    """Run every run of ``sweep`` and write ``results.csv`` (incrementally) and ``summary.json``.

    Parameters
    ----------
    sweep : Sweep
        The validated sweep.
    out_dir : Path
        Output directory (created).
    workers : int, optional
        Worker processes (default: the number of cores); ignored with ``dask_address``.
    distributed : bool
        Run each through ``swarm run`` instead of in-process.
    dask_address : str, optional
        Send the runs to this Dask scheduler (``tcp://HOST:8786``).
    scenarios_dir : Path, optional
        Write every run's scenario there as ``<variant>[-<level>]-n<N>-s<seed>.toml``.
    on_row : callable, optional
        Called with each finished row, the number done and the number planned.
    specs : iterable of RunSpec, optional
        The runs (default ``sweep.runs()``).

    Returns
    -------
    SweepResult
        ``interrupted`` is set when Ctrl-C stopped the sweep; the rows finished by then are kept.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = list(specs) if specs is not None else sweep.runs()
    if scenarios_dir is not None:
        scenarios_dir = Path(scenarios_dir)
        scenarios_dir.mkdir(parents=True, exist_ok=True)
        for spec in plan:
            (scenarios_dir / f"{spec.name}.toml").write_text(spec.scenario_toml, encoding="utf-8")
    workers = max(1, workers or os.cpu_count() or 1)
    result = SweepResult(out_dir, planned=len(plan))
    sink = _CsvSink(out_dir / "results.csv")
    t0 = time.perf_counter()
    if dask_address:
        rows = _dask_results(plan, dask_address, distributed)
    elif workers == 1:
        rows = (execute(spec, distributed) for spec in plan)
    else:
        rows = _pool_results(plan, workers, distributed)
    try:
        for row in rows:
            result.rows.append(row)
            sink.add(row)
            if on_row is not None:
                on_row(row, len(result.rows), len(plan))
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        with contextlib.suppress(Exception):
            rows.close()  # type: ignore[union-attr]
        sink.close()
        # Ctrl-C may land between a row's append and its write: the file is what was kept.
        del result.rows[len(read_results(sink.path)) :]
        result.wall_time = time.perf_counter() - t0
    engine = "distributed" if distributed else "inprocess"
    write_summary(sweep, result, engine=engine, workers=dask_address or workers)
    return result
