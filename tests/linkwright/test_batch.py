"""`linkwright batch` on a real local Dask cluster: one row per job, each row what its
command writes in the job's folder, a failed job a row with its reason that does not stop
the others, a grid of seeds and weights, and a resumed batch that redoes nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from linkwright import cli
from linkwright.batch import RESULTS, SUMMARY, finished_rows, path_jobs, run_batch, synth_jobs
from linkwright.synthesis.design import Design, save_design
from linkwright.synthesis.linkage import Linkage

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
    ],
)
def test_bad_batch_options_are_exit_2(
    argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["batch", *argv, "-o", str(tmp_path / "out")]) == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "out" / RESULTS).exists()


@pytest.mark.alone  # the gripper's SCIP restarts, as in test_path_task.py's gripper test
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
    # is longer than the limit; a fifth more for a load that changes meanwhile.
    least = [sys.executable, "-m", "linkwright", "path", str(curves / "drop.svg"), "--time-limit"]
    t0 = time.monotonic()
    subprocess.run([*least, "0.1", "-o", str(tmp_path / "fixed")], capture_output=True)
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


def test_a_path_batch_runs_on_a_cluster_started_by_dasks_own_commands(tmp_path: Path) -> None:
    """`dask scheduler` and `dask worker` (its worker a daemonic process, as Dask starts it):
    path's SCIP portfolio starts processes of its own there. It died with "daemonic
    processes are not allowed to have children" (issue 26, item 13)."""
    from distributed import Client

    bin_dir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = (tmp_path / "scheduler.log").open("w"), (tmp_path / "worker.log").open("w")
    scheduler = subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard"], stdout=logs[0], stderr=subprocess.STDOUT,
    )  # fmt: skip
    worker = subprocess.Popen(
        [str(bin_dir / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
         "--no-dashboard", "--host", "127.0.0.1"], stdout=logs[1], stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        with Client(address, timeout=120) as client:
            client.wait_for_workers(1, timeout=120)  # minutes of margin on a loaded machine
        curves = tmp_path / "curves"
        curves.mkdir()
        shutil.copy(EXAMPLES / "curves" / "kidney.json", curves / "kidney.json")
        # Any four-bar is an answer (threshold 100 %): the point is that SCIP ran there.
        options = {**PATH_OPTIONS, "method": "global", "time_limit_s": 4.0, "jobs": 2}
        options["threshold_q"] = 100.0
        out = tmp_path / "out"
        rows = run_batch(path_jobs(curves, options), out, scheduler=address).rows
        assert [r["status"] for r in rows] == ["ok"], rows  # was "error" (daemonic)
        # SCIP's models ran in the portfolio's processes (whether or not one of them found
        # the answer in 4 s: on a loaded machine the local fallback may).
        written = json.loads((out / rows[0]["folder"] / "fourbar.json").read_text())
        assert written["scip"]["models"], written["scip"]
    finally:
        for proc in (worker, scheduler):
            proc.terminate()
            proc.wait(timeout=60)
        for log in logs:
            log.close()
