"""`linkwright batch` on a real local Dask cluster: one row per job, each row what its
command writes in the job's folder, a failed job a row with its reason that does not stop
the others, a grid of seeds and weights, and a resumed batch that redoes nothing. On a
cluster started by Dask's own commands: path and synth jobs, and a worker killed under a
job (run again elsewhere, or a row with the reason), the other jobs' outputs intact."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from linkwright import cli
from linkwright.batch import (
    RESULTS,
    SUMMARY,
    Job,
    NoWorkersError,
    finished_rows,
    lost_row,
    path_jobs,
    run_batch,
    run_job,
    synth_jobs,
)
from linkwright.synthesis.design import Design, save_design
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.stage import SYNTH_FILES

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PATH_OPTIONS = {"method": "local", "time_limit_s": 1.5, "threshold_q": 5.0, "jobs": 1, "seed": 0}

pytestmark = pytest.mark.slow


def test_a_path_batch_writes_a_row_per_curve_and_a_bad_one_does_not_stop_it(
    tmp_path: Path,
) -> None:
    curves = tmp_path / "curves"
    curves.mkdir()
    shutil.copy(EXAMPLES / "curves" / "kidney.json", curves / "kidney.json")
    shutil.copy(EXAMPLES / "curves" / "drop.svg", curves / "drop.svg")
    broken = json.loads((curves / "kidney.json").read_text())
    broken["points"][3] = ["a", 1]
    (curves / "broken.json").write_text(json.dumps(broken))
    out = tmp_path / "out"
    result = run_batch(path_jobs(curves, PATH_OPTIONS), out, workers=2)
    rows = {r["job"]: r for r in result.rows}
    assert sorted(rows) == ["broken", "drop", "kidney"]
    assert (rows["broken"]["status"], rows["broken"]["exit"]) == ("bad input", 2)
    assert "points[3]" in rows["broken"]["reason"]
    for name in ("drop", "kidney"):
        row = rows[name]
        assert row["status"] == "ok", row
        written = json.loads((out / row["folder"] / "fourbar.json").read_text())
        assert row["Q"] == pytest.approx(written["Q"])
        # The anytime record ends at the answer and only ever improves.
        times, qs = zip(*row["anytime"], strict=True)
        assert list(times) == sorted(times) and list(qs) == sorted(qs, reverse=True)
        assert qs[-1] == pytest.approx(row["Q"])
        assert row["within_10pct_s"] in times
    assert len(finished_rows(out)) == 3
    summary = (out / SUMMARY).read_text()
    assert "3 jobs (1 bad input, 2 ok)" in summary
    assert "| broken | bad input |" in summary

    # Interrupted after the first row, with a half-written second one: only the rest runs.
    lines = (out / RESULTS).read_text().splitlines()
    kept = next(line for line in lines if json.loads(line)["status"] == "ok")
    cut = next(line for line in lines if line != kept)[:20]
    (out / RESULTS).write_text(kept + "\n" + cut)
    folder = out / json.loads(kept)["folder"]
    stamp = max(p.stat().st_mtime_ns for p in folder.iterdir())
    again = run_batch(path_jobs(curves, PATH_OPTIONS), out, workers=2)
    assert (again.ran, again.skipped) == (2, 1)
    assert max(p.stat().st_mtime_ns for p in folder.iterdir()) == stamp
    assert sorted(r["job"] for r in finished_rows(out)) == ["broken", "drop", "kidney"]
    done = run_batch(path_jobs(curves, PATH_OPTIONS), out, workers=2)
    assert (done.ran, done.skipped) == (0, 3)


def test_a_synth_grid_gives_each_jobs_synthesis(
    tmp_path: Path, four_bar_problem: Callable[[list[float]], tuple[Design, Linkage]]
) -> None:
    design, _ = four_bar_problem([100.0, 150.0])
    designs = tmp_path / "designs"
    designs.mkdir()
    save_design(design, designs / "plate.json")
    jobs = synth_jobs(designs, [0, 1], [("size", [0.0, 2.0])], {"samples": 1500, "jobs": 1})
    assert [j.key for j in jobs] == [
        "plate-seed0-size0", "plate-seed0-size2", "plate-seed1-size0", "plate-seed1-size2",
    ]  # fmt: skip
    out = tmp_path / "out"
    rows = run_batch(jobs, out, workers=2).rows
    assert [r["status"] for r in rows] == ["ok"] * 4, rows
    for row in rows:
        record = json.loads((out / row["folder"] / "synthesis.json").read_text())
        assert row["cost"] == pytest.approx(record["cost"]["total"])
        assert row["seed"] == record["seed"]
        used = json.loads((out / row["folder"] / "design.json").read_text())
        assert used["weights"]["size"] == row["weights"]["size"]
    # A job is the command: seed 1, size 2 by `linkwright synth` gives the same linkage.
    edited = json.loads((designs / "plate.json").read_text())
    edited["weights"] = {**edited.get("weights", {}), "size": 2.0}
    (tmp_path / "edited.json").write_text(json.dumps(edited))
    alone = tmp_path / "alone"
    args = ["--samples", "1500", "--seed", "1", "--jobs", "1"]
    assert cli.main(["synth", str(tmp_path / "edited.json"), "-o", str(alone), *args]) == 0
    assert json.loads((out / "jobs" / "plate-seed1-size2" / "linkage.json").read_text()) == (
        json.loads((alone / "linkage.json").read_text())
    )


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["synth", "examples/garbage-truck/design.json", "--seeds", "a"], "--seeds"),
        (["synth", "examples/garbage-truck/design.json", "--seeds", "5-2"], "ascending"),
        (["synth", "examples/garbage-truck/design.json", "--weight", "mass=1"], "--weight"),
        (["synth", "examples/garbage-truck/design.json", "--weight", "size=-1"], "[0, 1e6]"),
        (["path", "examples/curves", "--method", "magic"], "--method"),
        (["path", "no/such/folder"], "no such folder"),
        (["path", "examples/curves", "--no-workers-timeout", "-1"], "--no-workers-timeout"),
    ],
)
def test_bad_batch_options_are_exit_2(
    argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["batch", *argv, "-o", str(tmp_path / "out")]) == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "out" / RESULTS).exists()


# Alone: beside the suite's other worker (a browser test), the gripper's SCIP runs missed
# its 30 s once on an otherwise idle machine (a fresh clone's CI, 2026-12-24); alone it
# takes about 13 s.
@pytest.mark.alone
def test_a_path_batch_runs_tasks_and_a_task_that_cannot_be_met_is_its_row(
    tmp_path: Path,
) -> None:
    """The gripper task is met (its row says so, with no Q: there is no curve); the same
    task with 5-15 mm links is a "no answer" row whose reason is what SCIP proved."""
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    gripper = json.loads((EXAMPLES / "gripper" / "curve.json").read_text())
    (tasks / "gripper.json").write_text(json.dumps(gripper))
    gripper["task"]["link_mm"] = [5.0, 15.0]
    (tasks / "short.json").write_text(json.dumps(gripper))
    # 30 s: the gripper's row ends when its task is met (about 2 s idle); the limit is the
    # margin SCIP's heavy-tailed first answer needs on a loaded machine (load 8: a quarter
    # of a core per process). The short task runs it out, its explanation inside it.
    options = {**PATH_OPTIONS, "method": "auto", "time_limit_s": 30.0, "jobs": 2}
    rows = {r["job"]: r for r in run_batch(path_jobs(tasks, options), tmp_path / "out").rows}
    assert rows["gripper"]["status"] == "ok" and rows["gripper"]["task"]["met"]
    assert rows["gripper"]["Q"] is None
    assert rows["short"]["status"] == "no answer"
    assert "SCIP proved" in rows["short"]["reason"] and "link_mm" in rows["short"]["reason"]


@pytest.mark.alone  # times whole jobs against a bound measured beside them
def test_a_path_jobs_time_limit_counts_from_its_start_and_bounds_it(tmp_path: Path) -> None:
    """Each path job ends within its --time-limit (3 s) + 1 s of its own start in its
    worker, imports, search, SCIP's explanation of the unmet gripper and writing included;
    before, 5 s jobs took 7.7-8 s (rows' ``seconds``) on 2 idle cores."""
    curves = tmp_path / "curves"
    curves.mkdir()
    shutil.copy(EXAMPLES / "curves" / "drop.svg", curves / "drop.svg")
    shutil.copy(EXAMPLES / "gripper" / "curve.json", curves / "gripper.json")
    limit = 3.0
    # The work no limit can cut (imports, one quick round, writing), timed now as the path
    # command with the least limit: 2.5-3 s on 2 idle cores, 14 s at load 9, where it alone
    # is longer than the limit; a fifth more for a load that changes meanwhile. Two at once,
    # as the batch runs its two jobs on two workers: one command alone has the cores the
    # two jobs share, and at load 17 the jobs took twice as long as it (40 s against 18).
    least = [sys.executable, "-m", "linkwright", "path", str(curves / "drop.svg"), "--time-limit"]
    t0 = time.monotonic()
    fixed = [
        subprocess.Popen([*least, "0.1", "-o", str(tmp_path / f"fixed-{k}")],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for k in range(2)
    ]  # fmt: skip
    for command in fixed:
        command.wait(timeout=300)
    bound = 1.2 * max(limit, time.monotonic() - t0) + 1.0
    options = {**PATH_OPTIONS, "method": "auto", "time_limit_s": limit, "jobs": 2}
    options["threshold_q"] = 0.01  # never met: each job runs to its limit
    rows = run_batch(path_jobs(curves, options), tmp_path / "out", workers=2).rows
    assert sorted(r["job"] for r in rows) == ["drop", "gripper"]
    for row in rows:
        assert row["status"] in ("ok", "no answer"), row
        assert (tmp_path / "out" / row["folder"] / "fourbar.png").is_file()
        assert row["seconds"] <= bound, (row, bound)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class _DaskCluster:
    """A scheduler and workers started by Dask's own commands, as a user would start them:
    `dask scheduler`, and `dask worker ADDRESS --nworkers 1 --nthreads 1` (a nanny, and
    the worker a daemonic process of it), each in a process group of its own."""

    def __init__(self, logs: Path, workers: int, allowed_failures: int | None = None) -> None:
        self.bin = Path(sys.executable).parent
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.logs = logs
        self.groups: list[subprocess.Popen[bytes]] = []
        env = dict(os.environ)
        if allowed_failures is not None:
            env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = str(allowed_failures)
        try:
            self._start(["scheduler", "--host", "127.0.0.1", "--port", str(port),
                         "--no-dashboard"], "scheduler", env)  # fmt: skip
            self.env = env
            self.add_workers(workers)
        except BaseException:
            self.close()
            raise

    def add_workers(self, n: int) -> None:
        """Start ``n`` more workers, and wait until the scheduler has them all."""
        from distributed import Client

        worker = ["worker", self.address, "--nworkers", "1", "--nthreads", "1"]
        with Client(self.address, timeout=120) as client:
            before = len(client.nthreads())
            for _ in range(n):
                name = f"worker{len(self.groups) - 1}"
                self._start([*worker, "--no-dashboard", "--host", "127.0.0.1"], name, self.env)
            client.wait_for_workers(before + n, timeout=180)  # minutes of margin under load

    def _start(self, argv: list[str], name: str, env: dict[str, str]) -> None:
        with (self.logs / f"{name}.log").open("w") as log:
            self.groups.append(
                subprocess.Popen(
                    [str(self.bin / "dask"), *argv],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                    start_new_session=True,
                    cwd=self.logs,  # not this process's folder, as on another machine
                )
            )

    def kill_worker_under(
        self, key: str, in_portfolio: bool = False
    ) -> tuple[threading.Thread, dict[str, Any]]:
        """A thread that waits until the scheduler has the job ``key`` processing on a
        worker (``in_portfolio``: and until that worker runs path's portfolio on its
        threads), then kills that worker's whole process group (nanny and worker) by
        SIGKILL. The dict it returns gets the worker's address, its portfolio threads and
        child processes at the kill, or the error."""
        happened: dict[str, Any] = {}

        def inside() -> tuple[int, int]:
            # Run in the worker by client.run (pickled by value: a local function).
            import threading
            from pathlib import Path

            threads = sum(t.name.startswith("portfolio-") for t in threading.enumerate())
            tasks = Path("/proc/self/task").glob("*/children")
            return threads, sum(len(p.read_text().split()) for p in tasks)

        def watch() -> None:
            from distributed import Client

            try:
                with Client(self.address, timeout=120) as client:
                    pids = client.run(os.getpid)  # worker address -> its process
                    t0 = time.monotonic()
                    while time.monotonic() - t0 < 600 and "worker" not in happened:
                        for worker, keys in client.processing().items():
                            if f"linkwright-{key}" not in keys:
                                continue
                            threads, children = client.run(inside, workers=[worker])[worker]
                            if in_portfolio and not threads:
                                continue
                            os.killpg(os.getpgid(pids[worker]), signal.SIGKILL)
                            happened.update(worker=worker, threads=threads, children=children)
                        time.sleep(0.05)
            except Exception as exc:
                happened["error"] = repr(exc)

        thread = threading.Thread(target=watch, daemon=True)
        thread.start()
        return thread, happened

    def warm(self) -> None:
        """Import path's stage in every worker, as a cluster that has run jobs has: under
        load the imports alone may take a job's few seconds (its limit counts them)."""
        from distributed import Client

        def imports() -> None:
            import linkwright.synthesis.path.portfolio
            import linkwright.synthesis.path.stage  # noqa: F401

        with Client(self.address, timeout=120) as client:
            client.run(imports)

    def close(self) -> None:
        for proc in reversed(self.groups):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in reversed(self.groups):
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=60)


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[Callable[..., _DaskCluster]]:
    started: list[_DaskCluster] = []

    def start(workers: int, allowed_failures: int | None = None) -> _DaskCluster:
        started.append(_DaskCluster(tmp_path, workers, allowed_failures))
        return started[-1]

    try:
        yield start
    finally:
        for cluster in started:
            cluster.close()


def _stamp(folder: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}


def test_path_and_synth_batches_run_on_dasks_own_cluster_and_a_lost_worker_is_retried(
    tmp_path: Path,
    dask_cluster: Callable[..., _DaskCluster],
    four_bar_problem: Callable[[list[float]], tuple[Design, Linkage]],
) -> None:
    """On workers started by `dask worker` (daemonic processes: path's SCIP portfolio died
    there with "daemonic processes are not allowed to have children", issue 26, item 13),
    the portfolio runs on the worker's threads. The worker running the kidney is killed
    under it (its process group, SIGKILL): the scheduler runs the job again on the other
    worker, which writes its folder whole; then a synth batch (--jobs 2: threads) runs on
    the worker left, and the path batch's folders stay as they were."""
    cluster = dask_cluster(workers=2)
    cluster.warm()
    curves = tmp_path / "curves"
    curves.mkdir()
    shutil.copy(EXAMPLES / "curves" / "kidney.json", curves / "kidney.json")
    shutil.copy(EXAMPLES / "curves" / "drop.svg", curves / "drop.svg")
    # Never met (0.01 %): each job runs SCIP's models to its limit, long enough for the kill
    # to land under it and, on a loaded machine, for the models to report after imports.
    options = {**PATH_OPTIONS, "method": "global", "time_limit_s": 10.0, "jobs": 2}
    options["threshold_q"] = 0.01
    killer, killed = cluster.kill_worker_under("kidney", in_portfolio=True)
    out = tmp_path / "out"
    # Named relative to this process's folder, as a user types it: the workers run elsewhere.
    jobs = path_jobs(Path(os.path.relpath(curves)), options)
    rows = {r["job"]: r for r in run_batch(jobs, out, cluster.address).rows}
    killer.join(timeout=60)
    # Killed with SCIP's models on threads of the worker and no process of its own.
    assert "worker" in killed and killed["threads"] >= 1 and killed["children"] == 0, killed
    for name in ("drop", "kidney"):
        row = rows[name]
        assert row["status"] == "no answer", row  # a finished job: the best Q, not met
        folder = out / row["folder"]
        assert {"fourbar.json", "fourbar.png"} <= {p.name for p in folder.iterdir()}, name
        assert not list(folder.glob(".linkwright-*")), "a half-written attempt was left"
        written = json.loads((folder / "fourbar.json").read_text())
        assert row["Q"] == pytest.approx(written["Q"])
        # SCIP's models ran on the worker's threads, whichever stage won in the time.
        assert written.get("scip", {}).get("models"), (name, row)
    stamps = {name: _stamp(out / "jobs" / name) for name in rows}
    results = (out / RESULTS).read_text()

    design, _ = four_bar_problem([100.0, 150.0])
    designs = tmp_path / "designs"
    designs.mkdir()
    save_design(design, designs / "plate.json")
    jobs = synth_jobs(designs, [0, 1], [], {"samples": 1500, "jobs": 2})
    grid = run_batch(jobs, out / "grid", cluster.address).rows
    assert [r["status"] for r in grid] == ["ok", "ok"], grid
    for row in grid:
        record = json.loads((out / "grid" / row["folder"] / "synthesis.json").read_text())
        assert row["cost"] == pytest.approx(record["cost"]["total"])
    assert {name: _stamp(out / "jobs" / name) for name in rows} == stamps
    assert (out / RESULTS).read_text() == results


def test_a_job_whose_worker_is_lost_past_the_schedulers_allowance_is_a_row_with_the_reason(
    tmp_path: Path,
    dask_cluster: Callable[..., _DaskCluster],
    four_bar_problem: Callable[[list[float]], tuple[Design, Linkage]],
) -> None:
    """A scheduler that allows no failure (allowed-failures 0): the worker killed under the
    long synth job makes it Dask's KilledWorker, a row "error" that says the worker was
    lost; nothing of it is left in its folder, and the short job beside it is done."""
    cluster = dask_cluster(workers=2, allowed_failures=0)
    design, _ = four_bar_problem([100.0, 150.0])
    save_design(design, tmp_path / "plate.json")
    source = str(tmp_path / "plate.json")
    jobs = [
        Job("long", "synth", source, {"samples": 400_000, "jobs": 1, "seed": 0}),
        Job("short", "synth", source, {"samples": 1500, "jobs": 1, "seed": 0}),
    ]
    killer, killed = cluster.kill_worker_under("long")
    out = tmp_path / "out"
    rows = {r["job"]: r for r in run_batch(jobs, out, cluster.address).rows}
    killer.join(timeout=60)
    assert "worker" in killed, killed
    lost = rows["long"]
    assert (lost["status"], lost["exit"]) == ("error", 3), lost
    assert "worker running it was lost" in lost["reason"] and "KilledWorker" in lost["reason"]
    assert not (out / "jobs" / "long").exists() or not any(
        (out / "jobs" / "long" / name).exists() for name in SYNTH_FILES
    )
    assert rows["short"]["status"] == "ok", rows["short"]
    assert (out / rows["short"]["folder"] / "linkage.json").is_file()
    assert sorted(r["job"] for r in finished_rows(out)) == ["long", "short"]
    assert "1 error, 1 ok" in (out / SUMMARY).read_text()

    # Run again: the lost job runs again (here with a budget the worker left finishes), its
    # new row takes the lost one's place; the finished one is not run again.
    short_files = _stamp(out / rows["short"]["folder"])
    jobs[0] = Job("long", "synth", source, {"samples": 1500, "jobs": 1, "seed": 0})
    again = run_batch(jobs, out, cluster.address)
    assert (again.ran, again.skipped) == (1, 1)
    assert [r["job"] for r in finished_rows(out)] == ["short", "long"]
    assert {r["job"]: r["status"] for r in again.rows} == {"long": "ok", "short": "ok"}
    assert _stamp(out / rows["short"]["folder"]) == short_files
    assert "2 ok" in (out / SUMMARY).read_text()


def test_a_batch_whose_cluster_has_no_worker_left_stops_and_a_rerun_runs_the_rest(
    tmp_path: Path,
    dask_cluster: Callable[..., _DaskCluster],
    four_bar_problem: Callable[[list[float]], tuple[Design, Linkage]],
) -> None:
    """The one worker of a cluster killed under a job (its nanny too) of a batch resumed
    after its first job: with no worker for --no-workers-timeout the batch stops with a
    message naming the jobs not run, instead of waiting for ever; the finished job is a row
    and in the summary, the others have none. With a worker back, the same batch runs them
    and not the finished one."""
    cluster = dask_cluster(workers=1)
    design, _ = four_bar_problem([100.0, 150.0])
    save_design(design, tmp_path / "plate.json")
    source = str(tmp_path / "plate.json")
    small = {"samples": 1500, "jobs": 1, "seed": 0}
    jobs = [
        Job("first", "synth", source, small),
        Job("long", "synth", source, {**small, "samples": 400_000}),
        Job("last", "synth", source, small),
    ]
    out = tmp_path / "out"
    run_batch(jobs[:1], out, cluster.address)  # a batch that got as far as its first job
    killer, killed = cluster.kill_worker_under("long")
    with pytest.raises(NoWorkersError) as stopped:
        run_batch(jobs, out, cluster.address, no_workers_timeout_s=2.0)
    killer.join(timeout=60)
    assert "worker" in killed, killed
    message = str(stopped.value)
    assert "no Dask worker" in message and "2 of 3 jobs not run" in message, message
    assert cluster.address in message and "--no-workers-timeout" in message
    assert [r["job"] for r in finished_rows(out)] == ["first"]
    assert "1 jobs (1 ok)" in (out / SUMMARY).read_text()

    cluster.add_workers(1)
    jobs[1] = Job("long", "synth", source, small)
    first_files = _stamp(out / "jobs" / "first")
    again = run_batch(jobs, out, cluster.address, no_workers_timeout_s=2.0)
    assert (again.ran, again.skipped) == (2, 1)
    assert _stamp(out / "jobs" / "first") == first_files
    assert sorted(r["job"] for r in finished_rows(out)) == ["first", "last", "long"]
    assert all(r["status"] == "ok" for r in again.rows), again.rows


def test_a_job_run_again_clears_what_its_lost_attempt_left(tmp_path: Path) -> None:
    """A worker killed mid-write leaves `write_stage`'s temporary folder in the job's
    folder: the job run again (as the scheduler does, elsewhere) removes it and writes
    its files whole."""
    shutil.copy(EXAMPLES / "curves" / "kidney.json", tmp_path / "kidney.json")
    (job,) = path_jobs(tmp_path / "kidney.json", PATH_OPTIONS)
    left = tmp_path / "out" / "jobs" / "kidney" / ".linkwright-k1ll3d"
    left.mkdir(parents=True)
    (left / "fourbar.json").write_text('{"cut": ')
    row = run_job(job, str(tmp_path / "out"))
    assert row["status"] in ("ok", "no answer"), row
    folder = tmp_path / "out" / row["folder"]
    assert not left.exists()
    assert json.loads((folder / "fourbar.json").read_text())["Q"] == pytest.approx(row["Q"])


def test_a_lost_jobs_row_says_why_and_its_partial_files_go(tmp_path: Path) -> None:
    """Killed between two of write_stage's renames: the files it had moved into place go
    with its temporary folder (nothing there looks like a finished job's); a file of the
    user's in the folder stays."""
    (job,) = path_jobs(EXAMPLES / "curves" / "kidney.json", PATH_OPTIONS)
    folder = tmp_path / "jobs" / "kidney"
    (folder / ".linkwright-k1ll3d").mkdir(parents=True)
    (folder / "fourbar.json").write_text("{}")
    (folder / "notes.txt").write_text("mine")
    row = lost_row(job, RuntimeError("the scheduler went away"), tmp_path)
    assert (row["job"], row["status"], row["exit"]) == ("kidney", "error", 3)
    assert "the scheduler went away" in row["reason"]
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]
    (folder / "notes.txt").unlink()
    (folder / "fourbar.png").write_bytes(b"\x89PNG")
    lost_row(job, RuntimeError("again"), tmp_path)
    assert not folder.exists()  # nothing else was in it
