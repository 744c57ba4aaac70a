"""``linkwright batch path|synth DIR -o OUT``: many jobs on Dask (``distributed``).

A batch is a list of jobs, each with a stable key: one per curve for ``path``; one per
design and point of the seed-and-weight grid for ``synth``. Each job runs the library as
its command would, in a Dask worker, and writes its stage folder ``OUT/jobs/KEY``; the
batch appends one row per finished job to ``OUT/results.jsonl`` (flushed as it lands), so
a batch that is interrupted resumes where it stopped, and writes ``OUT/summary.md``. A job
that fails is a row with its reason (and exit status, as the command's) and never stops
the others. By default the jobs run on a local cluster of this machine; ``--scheduler``
sends them to an existing one.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import math
import os
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from linkwright.synthesis.errors import MAX_JOBS, InputError, LinkwrightError, check_option
from linkwright.synthesis.fileio import finite_json, folder_lock, write_text_atomic
from linkwright.synthesis.limits import MAX_SEED

RESULTS = "results.jsonl"
SUMMARY = "summary.md"
WEIGHTS = ("accuracy", "smoothness", "location", "size")
MAX_BATCH = 100_000  # jobs in one batch: a grid must not ask for unbounded work
# How long the batch waits while the cluster has no worker before it stops (--no-workers-timeout;
# Dask's scheduler setting of that name, which a cluster of the user's own may not set), and
# how often it looks.
NO_WORKERS_TIMEOUT_S = 300.0
WORKER_POLL_S = 1.0


class NoWorkersError(LinkwrightError):
    """The cluster had no worker for --no-workers-timeout seconds: the jobs not yet run
    were cancelled (they have no row, and a rerun runs them)."""


@dataclass(frozen=True)
class Job:
    """One job: ``kind`` (path or synth), its input file, its options, and its key (the
    name of its row and of its folder under OUT/jobs)."""

    key: str
    kind: str
    source: str
    options: dict[str, Any] = field(default_factory=dict)


# Finding the jobs -----------------------------------------------------------------------------


def _inputs(folder: Path, suffixes: tuple[str, ...], nested: str | None) -> list[Path]:
    """The input files of a batch folder (sorted): files with one of ``suffixes``, and
    ``SUB/nested`` for each subfolder that holds one. A single file is a batch of one.
    The paths are absolute: a worker of a cluster runs in a folder of its own."""
    folder = folder.absolute()
    if folder.is_file():
        return [folder]
    if not folder.is_dir():
        raise InputError(str(folder), None, "no such folder")
    found = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes]
    if nested is not None:
        found += [p / nested for p in folder.iterdir() if (p / nested).is_file()]
    if not found:
        raise InputError(str(folder), None, f"holds no {' or '.join(suffixes)} file")
    return sorted(found)


def _key(path: Path) -> str:
    name = path.parent.name if path.name == "design.json" else path.stem
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "job"


def _unique(jobs: list[Job]) -> list[Job]:
    """Keys made distinct (two files called the same in different subfolders)."""
    seen: dict[str, int] = {}
    out = []
    for job in jobs:
        n = seen.get(job.key, 0)
        seen[job.key] = n + 1
        out.append(job if n == 0 else Job(f"{job.key}-{n + 1}", job.kind, job.source, job.options))
    return out


def path_jobs(folder: Path, options: dict[str, Any]) -> list[Job]:
    """One ``path`` job per curve (curve.json or SVG) of ``folder``."""
    files = _inputs(folder, (".json", ".svg"), None)
    return _unique([Job(_key(p), "path", str(p), options) for p in files])


def parse_seeds(text: str) -> list[int]:
    """``0,3,7`` or ``0-9`` (both ends in) or a mix: the seeds of a synth grid."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, _, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise InputError(
                "--seeds", None, f"expected seeds like 0,3,7 or 0-9, got {text!r}"
            ) from None
        if not 0 <= first <= last <= MAX_SEED:
            raise InputError("--seeds", None, f"seeds must be 0 to {MAX_SEED}, ascending: {part!r}")
        seeds.extend(range(first, last + 1))
        if len(seeds) > MAX_BATCH:
            raise InputError("--seeds", None, f"more than {MAX_BATCH} seeds")
    return seeds


def parse_weight(text: str) -> tuple[str, list[float]]:
    """``size=0,1,2``: one axis of the weight grid."""
    name, _, values = text.partition("=")
    if name not in WEIGHTS or not values:
        raise InputError(
            "--weight",
            None,
            f"expected NAME=v1,v2 with NAME one of {', '.join(WEIGHTS)}, got {text!r}",
        )
    try:
        numbers = [float(v) for v in values.split(",")]
    except ValueError:
        raise InputError("--weight", None, f"{name}: expected numbers, got {values!r}") from None
    if not all(math.isfinite(v) and 0 <= v <= 1e6 for v in numbers):
        raise InputError("--weight", None, f"{name}: weights must be in [0, 1e6], got {values!r}")
    return name, numbers


def synth_jobs(
    folder: Path,
    seeds: Sequence[int] | None,
    weights: Sequence[tuple[str, list[float]]],
    options: dict[str, Any],
) -> list[Job]:
    """One ``synth`` job per design of ``folder`` and point of the seed-and-weight grid."""
    files = _inputs(folder, (".json", ".xml"), "design.json")
    names = [name for name, _ in weights]
    if len(set(names)) != len(names):
        raise InputError("--weight", None, "each weight may be given once")
    grid = list(itertools.product(*(values for _, values in weights)))
    jobs = []
    for path in files:
        for seed in seeds if seeds is not None else [None]:
            for point in grid:
                key = _key(path)
                if seed is not None:
                    key += f"-seed{seed}"
                key += "".join(f"-{n}{v:g}" for n, v in zip(names, point, strict=True))
                chosen = dict(zip(names, point, strict=True))
                jobs.append(
                    Job(key, "synth", str(path), {**options, "seed": seed, "weights": chosen})
                )
                if len(jobs) > MAX_BATCH:
                    raise InputError("batch", None, f"more than {MAX_BATCH} jobs")
    return _unique(jobs)


# Running one job (in a Dask worker) ---------------------------------------------------------


def run_job(job: Job, out: str) -> dict[str, Any]:
    """Run ``job`` into ``out/jobs/KEY`` and return its row; never raises for the job's
    own failure (bad input, no answer, a bug): the row says what happened. A path job's
    time limit counts from here, as a command's from its start."""
    start = time.perf_counter()
    started = time.monotonic()
    row: dict[str, Any] = {"job": job.key, "kind": job.kind, "input": job.source}
    folder = Path(out) / "jobs" / job.key
    try:
        _clear_temporaries(folder)  # an earlier attempt's, on a worker that was lost
        row.update(_RUNNERS[job.kind](job, folder, started))
        row.update(status="ok", exit=0, reason="")
    except _PartialAnswerError as exc:
        row.update(exc.row)
        row.update(status="no answer", exit=1, reason=str(exc))
    except LinkwrightError as exc:
        row.update(
            status="bad input" if exc.exit_status == 2 else "no answer",
            exit=exc.exit_status,
            reason=str(exc),
        )
    except Exception as exc:
        row.update(
            status="error",
            exit=3,
            reason=f"internal error: {type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(limit=8),
        )
    row["seconds"] = round(time.perf_counter() - start, 3)
    row["folder"] = str(Path("jobs") / job.key)
    return row


def in_dask_worker() -> bool:
    """Whether this runs a task of a Dask worker. Its processes may be daemonic (`dask
    worker` starts them so), which may not have children, and a child process would
    outlive a worker that is lost: a job's parallel parts run on threads there."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def _clear_temporaries(folder: Path) -> None:
    """Remove the temporary folders a stage writer killed mid-write left in ``folder``
    (`write_stage` writes into ``.linkwright-*`` there, then moves the files into place);
    only while no other process writes it (the folder's lock)."""
    if not folder.is_dir():
        return
    with folder_lock(folder):
        for tmp in folder.glob(".linkwright-*"):
            if tmp.is_dir() and not tmp.is_symlink():
                shutil.rmtree(tmp, ignore_errors=True)


def _run_path(job: Job, folder: Path, started: float) -> dict[str, Any]:
    from linkwright.synthesis.path.cli import failure
    from linkwright.synthesis.path.curve import load_curve
    from linkwright.synthesis.path.portfolio import PathSettings, synthesize
    from linkwright.synthesis.path.stage import synthesis_deadline, write_path

    o = job.options
    curve = load_curve(job.source)
    settings = PathSettings(
        o["method"], o["time_limit_s"], o["threshold_q"], o["jobs"], o["seed"],
        coupler=o.get("coupler", "collinear"), threads=in_dask_worker(),
    )  # fmt: skip
    start = time.monotonic()
    anytime: list[list[float]] = []  # (s, best Q so far [%]) each time it improves

    def better(q: float, stage: str) -> None:
        anytime.append([round(time.monotonic() - start, 4), q])

    deadline = synthesis_deadline(started, o["time_limit_s"])
    result = synthesize(curve, settings, on_better=better, deadline=deadline)
    _, note = write_path(curve, result, folder)
    fb = result.fourbar
    row = {
        "Q": fb.Q,
        "met": result.met_threshold,
        "stage": fb.stage,
        "method": fb.method,
        "coupler": fb.coupler,
        "bound": fb.bound,
        "task": None
        if fb.task is None
        else {k: fb.task[k] for k in ("met", "worst_ratio") if k in fb.task},
        # SCIP's largest single-model dual bound (one configuration: not a bound on the
        # model, which `bound` is), None when the global stage did not run.
        "scip_best_bound_e": None if fb.scip is None else fb.scip.get("best_bound_e"),
        "note": note,
        "anytime": anytime,
        # When the best Q so far first came within 10 % of the final one.
        "within_10pct_s": next((t for t, q in anytime if q <= 1.1 * fb.Q), None),
    }
    if not result.met_threshold:
        raise _PartialAnswerError(row, failure(curve, fb, o["threshold_q"], o["time_limit_s"]))
    return row


def _run_synth(job: Job, folder: Path, started: float) -> dict[str, Any]:
    from dataclasses import replace

    from linkwright.synthesis.design import read_design
    from linkwright.synthesis.stage import write_synth
    from linkwright.synthesis.synth.run import synthesize

    o = job.options
    design = read_design(job.source)
    if o.get("weights"):
        design = replace(design, weights=replace(design.weights, **o["weights"]))
    # synth's --jobs are threads of this process (the kernels run without the GIL): it
    # starts no process, inside a Dask worker or not.
    result = synthesize(design, o.get("samples"), o.get("seed"), o.get("jobs"))
    write_synth(design, result, folder, design.search.step_deg)
    record = result.record
    worst_mm = max(e["position_mm"] for errors in record["pose_errors"].values() for e in errors)
    worst_deg = max(e["angle_deg"] for errors in record["pose_errors"].values() for e in errors)
    return {
        "design": design.name,
        "seed": record["seed"],
        "weights": {n: getattr(design.weights, n) for n in WEIGHTS},
        "topology": record["topology"],
        "cost": record["cost"]["total"],
        "worst_pose_mm": worst_mm,
        "worst_pose_deg": worst_deg,
        "layerable": record["layerable"],
        "valid": record["counts"]["valid"],
        "synth_s": record["times_s"]["total"],
    }


class _PartialAnswerError(LinkwrightError):
    """A no-answer whose row still has figures (path: the best Q found)."""

    def __init__(self, row: dict[str, Any], message: str) -> None:
        super().__init__(message)
        self.row = row


_RUNNERS: dict[str, Callable[[Job, Path, float], dict[str, Any]]] = {
    "path": _run_path,
    "synth": _run_synth,
}


# The batch ---------------------------------------------------------------------------------


def finished_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of an earlier run of this batch (a cut last line, from a kill, is dropped).
    A lost job's row (`lost_row`) is among them; `run_batch` runs that job again."""
    path = out / RESULTS
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if isinstance(row, dict) and "job" in row:
                rows.append(row)
    return rows


@dataclass
class BatchResult:
    rows: list[dict[str, Any]]  # every job's, this run's and the earlier ones'
    ran: int  # jobs run by this call
    skipped: int  # jobs an earlier run had finished


def run_batch(
    jobs: Sequence[Job],
    out: Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    no_workers_timeout_s: float = NO_WORKERS_TIMEOUT_S,
) -> BatchResult:
    """Run the jobs not yet in ``out/results.jsonl`` on Dask, appending a row as each
    ends; then write ``out/summary.md``. The jobs an earlier run lost (their workers died)
    run again. With no worker in the cluster for ``no_workers_timeout_s`` (0: wait for one
    however long), the jobs not yet run are cancelled, the summary of those that did is
    written, and `NoWorkersError` says so."""
    from distributed import CancelledError, Client, LocalCluster, as_completed

    out.mkdir(parents=True, exist_ok=True)
    # A lost job's row goes: its job runs again, and its new row takes the place.
    kept = [row for row in finished_rows(out) if not row.get("lost")]
    if (out / RESULTS).is_file():
        # A batch killed mid-line left half a row: the file keeps the whole ones only, so
        # the rows appended now start on a line of their own.
        text = "".join(json.dumps(row) + "\n" for row in kept)
        if (out / RESULTS).read_text() != text:
            write_text_atomic(text, out / RESULTS)
    earlier = {row["job"]: row for row in kept}
    todo = [job for job in jobs if job.key not in earlier]
    rows = [earlier[job.key] for job in jobs if job.key in earlier]
    done = len(rows)
    if todo:
        cluster = None
        if scheduler is None:
            cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # Only a critical log line: a job's failure is its row, and a worker lost
                # is a row too (`lost_row`). Errors at the cluster's close, a worker's
                # heartbeat to a scheduler already gone, would be tracebacks after the
                # batch's last line.
                silence_logs=logging.CRITICAL,
            )
        client = Client(cluster if cluster is not None else scheduler)
        watch = None
        try:
            from linkwright.batch_workers import WarmWorkers

            # Before any job: every worker imports what the jobs will (their time limits
            # count from their start), and a worker that joins later does so as it joins.
            client.register_plugin(WarmWorkers({job.kind for job in todo}))
            # A job whose worker is lost is run again on another by the scheduler itself,
            # until it has lost `distributed.scheduler.allowed-failures` + 1 workers (3 by
            # default; the scheduler's own setting): then it is a row, `lost_row`.
            futures = {
                client.submit(
                    run_job, job, str(out.resolve()), key=f"linkwright-{job.key}", pure=False
                ): job
                for job in todo
            }
            if no_workers_timeout_s > 0:
                watch = _WorkerWatch(client, list(futures), no_workers_timeout_s)
            with (out / RESULTS).open("a") as results:
                for future in as_completed(futures):
                    job = futures[future]
                    try:
                        row = future.result()
                    except CancelledError:
                        if watch is not None and watch.starved.is_set():
                            continue  # not run: no row, so that a rerun runs it
                        raise
                    except Exception as exc:  # the workers died under it
                        row = lost_row(job, exc, out)
                    row = finite_json(row)  # an unbounded figure is null, not a crash
                    results.write(json.dumps(row, allow_nan=False) + "\n")
                    results.flush()
                    os.fsync(results.fileno())
                    rows.append(row)
                    done += 1
                    if progress is not None:
                        progress(done, len(jobs), row)
        finally:
            if watch is not None:
                watch.stop()
            client.close()
            if cluster is not None:
                cluster.close()
    order = {job.key: i for i, job in enumerate(jobs)}
    rows.sort(key=lambda r: order.get(r["job"], len(order)))
    write_text_atomic(summary_table(rows), out / SUMMARY)
    if todo and watch is not None and watch.starved.is_set():
        not_run = len(jobs) - len(rows)
        raise NoWorkersError(
            f"no Dask worker in the cluster{f' at {scheduler}' if scheduler else ''} for "
            f"{no_workers_timeout_s:g} s (--no-workers-timeout): {not_run} of {len(jobs)} "
            f"jobs not run; the {len(rows)} finished are rows in {out / RESULTS}; run the "
            "same command again once workers are back, and it runs the rest"
        )
    return BatchResult(rows, len(todo), len(jobs) - len(todo))


class _WorkerWatch:
    """A thread that looks at the cluster's workers every `WORKER_POLL_S`: once it has had
    none for ``timeout_s`` seconds in a row, it sets ``starved`` and cancels the futures
    not yet done (their jobs never started, or their workers are gone)."""

    def __init__(self, client: Any, futures: list[Any], timeout_s: float) -> None:
        self.starved = threading.Event()
        self._done = threading.Event()
        self._client, self._futures, self._timeout_s = client, futures, timeout_s
        self._thread = threading.Thread(target=self._watch, name="batch-workers", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        since: float | None = None
        while not self._done.wait(WORKER_POLL_S):
            try:
                workers = len(self._client.nthreads())
            except Exception:  # a poll that fails (the scheduler busy) is no verdict
                continue
            if workers:
                since = None
                continue
            since = time.monotonic() if since is None else since
            if time.monotonic() - since >= self._timeout_s:
                self.starved.set()
                self._client.cancel([f for f in self._futures if not f.done()])
                return

    def stop(self) -> None:
        self._done.set()
        self._thread.join()


def lost_row(job: Job, exc: Exception, out: Path) -> dict[str, Any]:
    """The row of a job that never returned one: its worker (each worker that ran it, for
    Dask's `KilledWorker`) died under it, or the task itself failed in Dask. What it had
    written of its folder is removed, so that nothing there looks like a finished job's."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        why = (
            "the worker running it was lost (killed, out of memory, or its machine gone) "
            "as many times as the scheduler allows (distributed.scheduler.allowed-failures)"
        )
    else:
        why = "it failed in Dask before it could report"
    folder = out / "jobs" / job.key
    with contextlib.suppress(OSError, LinkwrightError):
        _discard(folder, _owned_files()[job.kind])
    return {
        "job": job.key,
        "kind": job.kind,
        "input": job.source,
        "status": "error",
        "lost": True,  # a rerun of the batch runs the job again
        "exit": 3,
        "reason": f"{why}: {type(exc).__name__}: {exc}",
        "folder": str(Path("jobs") / job.key),
    }


def _discard(folder: Path, owned: Sequence[str]) -> None:
    """Remove what a job that did not finish wrote in its folder: the stage's temporary
    folders and the files it owns there (a kill between two of its final renames leaves
    some of them); the folder itself when nothing else is left in it."""
    if not folder.is_dir():
        return
    _clear_temporaries(folder)
    with folder_lock(folder):
        for name in owned:
            path = folder / name
            if path.is_file() and not path.is_symlink():
                path.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()


def _owned_files() -> dict[str, tuple[str, ...]]:
    from linkwright.synthesis.path.stage import PATH_FILES
    from linkwright.synthesis.stage import SYNTH_FILES

    return {"path": PATH_FILES, "synth": SYNTH_FILES}


_COLUMNS = {
    "path": ("Q", "met", "task", "stage", "coupler", "within_10pct_s", "seconds"),
    "synth": (
        "seed",
        "weights",
        "topology",
        "cost",
        "worst_pose_mm",
        "worst_pose_deg",
        "layerable",
        "seconds",
    ),
}


def summary_table(rows: Iterable[dict[str, Any]]) -> str:
    """A markdown table, one line a job, and the count of each status."""
    rows = list(rows)
    kinds = sorted({r.get("kind", "") for r in rows})
    columns = [c for kind in kinds for c in _COLUMNS.get(kind, ())]
    columns = list(dict.fromkeys(columns))
    head = ["job", "status", *columns, "reason"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["job"], r.get("status", "")]
        cells += [_cell(r.get(c)) for c in columns]
        cells.append(str(r.get("reason", "")).replace("|", "/")[:160])
        lines.append("| " + " | ".join(cells) + " |")
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.get("status", "")] = counts.get(r.get("status", ""), 0) + 1
    tally = ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
    return f"# Batch: {len(rows)} jobs ({tally})\n\n" + "\n".join(lines) + "\n"


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return " ".join(f"{k}={_cell(v)}" for k, v in value.items())
    return str(value)


# The command line ----------------------------------------------------------------------------


def register(sub: Any) -> None:
    p = sub.add_parser(
        "batch",
        help="run path or synth over a folder (or a grid) on Dask",
        description="Run `path` over a folder of curves, or `synth` over a folder of designs "
        "and a grid of seeds and weights, on Dask: a local cluster by default, or the one at "
        "--scheduler. One row per job in OUT/results.jsonl and a table in OUT/summary.md; a "
        "failed job is a row with its reason; run again to resume.",
    )
    kinds = p.add_subparsers(dest="batch_kind", metavar="KIND", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-o", "--out", type=Path, required=True, help="batch folder")
    common.add_argument("--scheduler", help="address of an existing Dask scheduler")
    common.add_argument("--workers", type=int, help="local cluster's workers (default: cores)")
    common.add_argument("--jobs", type=int, default=1, help="threads/processes per job (default 1)")
    common.add_argument("--json", action="store_true", help="print the rows on stdout")
    common.add_argument(
        "--no-workers-timeout",
        type=float,
        default=NO_WORKERS_TIMEOUT_S,
        metavar="S",
        help="stop when the cluster has had no worker for S seconds; the jobs not run "
        f"have no row, and a rerun runs them (default {NO_WORKERS_TIMEOUT_S:g}; 0: wait)",
    )

    path = kinds.add_parser("path", parents=[common], help="path synthesis over curves")
    path.add_argument("folder", type=Path, help="folder of curve.json / .svg files")
    path.add_argument(
        "--time-limit",
        type=float,
        default=30.0,
        help="seconds a curve, from its job's start, writing included (default 30)",
    )
    path.add_argument("--threshold", type=float, default=5.0, help="Q [%%] to stop at (default 5)")
    path.add_argument("--method", default="auto", help="solver (default auto)")
    path.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    path.add_argument("--coupler", default="collinear", help="collinear (default), general or auto")
    path.set_defaults(handler=_batch_path)

    synth = kinds.add_parser("synth", parents=[common], help="motion synthesis over designs")
    synth.add_argument(
        "folder", type=Path, help="folder of designs (.json, .xml, */design.json) or one design"
    )
    synth.add_argument("--samples", type=int, help="samples per job (default: each design's)")
    synth.add_argument("--seeds", help="seeds of the grid: 0,3,7 or 0-9 (default: each design's)")
    synth.add_argument(
        "--weight",
        action="append",
        default=[],
        metavar="NAME=V1,V2",
        help="one axis of the weight grid, e.g. size=0,1,2 (repeatable)",
    )
    synth.set_defaults(handler=_batch_synth)


def _common(args: argparse.Namespace) -> None:
    from linkwright.synthesis.fileio import check_output_folder

    check_option("--workers", args.workers, 1, MAX_JOBS)
    check_option("--jobs", args.jobs, 1, MAX_JOBS)
    check_option("--no-workers-timeout", args.no_workers_timeout, 0.0, 1e6)
    check_output_folder(args.out)


def _batch_path(args: argparse.Namespace) -> int:
    from linkwright.synthesis.path.cli import MAX_TIME_LIMIT_S
    from linkwright.synthesis.path.options import COUPLERS, METHODS

    _common(args)
    check_option("--time-limit", args.time_limit, 0.1, MAX_TIME_LIMIT_S)
    check_option("--threshold", args.threshold, 1e-6, 100.0)
    check_option("--seed", args.seed, 0, MAX_SEED)
    if args.method not in METHODS:
        raise InputError(
            "--method", None, f"must be one of {', '.join(METHODS)}, got {args.method!r}"
        )
    if args.coupler not in COUPLERS:
        raise InputError(
            "--coupler", None, f"must be one of {', '.join(COUPLERS)}, got {args.coupler!r}"
        )
    options = {
        "coupler": args.coupler,
        "method": args.method,
        "time_limit_s": args.time_limit,
        "threshold_q": args.threshold,
        "jobs": args.jobs,
        "seed": args.seed,
    }
    return _run(args, path_jobs(args.folder, options))


def _batch_synth(args: argparse.Namespace) -> int:
    from linkwright.synthesis.limits import MAX_SAMPLES

    _common(args)
    check_option("--samples", args.samples, 1, MAX_SAMPLES)
    seeds = parse_seeds(args.seeds) if args.seeds else None
    weights = [parse_weight(w) for w in args.weight]
    options = {"samples": args.samples, "jobs": args.jobs}
    jobs = synth_jobs(args.folder, seeds, weights, options)
    from linkwright.kernels import ensure_kernels

    # Here, before the workers start: a local cluster's workers share this machine's cache,
    # so they start warm, and the compile (where the install did not) is said once.
    ensure_kernels()
    return _run(args, jobs)


def _run(args: argparse.Namespace, jobs: list[Job]) -> int:
    def show(done: int, total: int, row: dict[str, Any]) -> None:
        what = row.get("reason") if row["status"] != "ok" else _brief(row)
        print(
            f"[{done}/{total}] {row['job']}: {row['status']}; {what}", file=sys.stderr, flush=True
        )

    result = run_batch(jobs, args.out, args.scheduler, args.workers, show, args.no_workers_timeout)
    if args.json:
        for row in result.rows:
            print(json.dumps(row))
    failed = sum(r["status"] != "ok" for r in result.rows)
    print(
        f"{len(result.rows)} jobs ({result.ran} run now, {result.skipped} finished before), "
        f"{failed} not ok; wrote {args.out / RESULTS}, {args.out / SUMMARY}",
        file=sys.stderr if args.json else sys.stdout,
    )
    return 0


def _brief(row: dict[str, Any]) -> str:
    if row["kind"] == "path":
        task = row.get("task")
        what = [] if row.get("Q") is None else [f"Q {row['Q']:.2f} %"]
        if task:
            what.append("task met" if task.get("met") else "task NOT met")
        return f"{', '.join(what)} by {row['stage']} in {row['seconds']:.1f} s"
    return (
        f"{row['topology']}, cost {row['cost']:.4g}, worst pose {row['worst_pose_mm']:.2f} mm "
        f"in {row['seconds']:.1f} s"
    )
