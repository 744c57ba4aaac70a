"""Benchmark of path synthesis: the paper's Sec. 5.1 curves, Tables 3 and 4.

100 coupler curves (by default) of random four-bars in the model's search space
(Table 1, Grashof with s = 0.1), each scaled into the 4 x 4 box centred at the
origin, at least 1 unit at its widest, from a fixed seed; each solved by every
method at each time limit; prints a markdown table of Q (mean, variance, median,
MAD) and the number of curves under 5 %. pylinkage 1.3 is not run as a peer:
its ``path_generation`` took 33 s on one 5-point curve here and returned nothing.

    .venv/bin/python benchmarks/path.py --curves 20 --time-limit 5 --methods auto local ga

``--drawn`` (issue 14, item 4) runs instead the drawn curves of `drawn_curves.py`, which
are not coupler curves, with ``auto`` for each coupler model of ``--couplers``, and the
threshold so low that every run uses its time: per curve and coupler the final Q, the
time the best-so-far Q first came within 10 % of it, and SCIP's lower bound on the
sampled-points model's e where the SCIP stage ran; a markdown table and summary, and the
anytime plot (best Q against time) ``benchmarks/path_anytime.png``.

    .venv/bin/python benchmarks/path.py --drawn --time-limit 5 --jobs 2 --couplers collinear general

``--gripper`` (issue 14, item 1) solves the bundled gripper task (the paper's Sec. 5, Fig.
16: four targets in order, low precision on three and high on the grasp, the pivots in a
box) ``--rounds`` times with other seeds, by each of ``--methods`` (auto, global, local),
and as many tasks read off random four-bars of the model's space (targets on their
coupler curves in crank order, the pivots boxed), so that each has an answer: whether the
task was met, the worst target's error relative to its tolerance, the grasp error, time.

    .venv/bin/python benchmarks/path.py --gripper --rounds 10 --time-limit 20 \
        --methods auto global local
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.drawn_curves import drawn_curves, write_drawn_set
from linkwright.synthesis.path.curve import Curve
from linkwright.synthesis.path.fourbar import SECURITY, FourBar, coupler_points, grashof_margins
from linkwright.synthesis.path.portfolio import (
    LOCAL_SHARE,
    LOCAL_SHARE_GENERAL,
    METHODS,
    POLISH_MAX_S,
    POLISH_SHARE,
    PathSettings,
    synthesize,
)


def benchmark_curves(n: int, seed: int = 2016) -> list[tuple[Curve, FourBar]]:
    """``n`` benchmark curves ``(720, 2)`` and the four-bars that drew them (normalised units)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[Curve, FourBar]] = []
    angles = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    while len(out) < n:
        p = np.concatenate([rng.uniform(-10, 10, 4), rng.uniform(0, 10, 4)])
        branch = int(rng.choice([-1, 1]))
        if p[7] > 5 * p[6] or not np.all(grashof_margins(p[None], SECURITY) > 0):
            continue
        e = coupler_points(p[None], [branch], angles).E[0]
        lo, hi = e.min(axis=0), e.max(axis=0)
        if np.max(hi - lo) < 1e-6:
            continue
        width = rng.uniform(1.0, 4.0)
        scale = width / float(np.max(hi - lo))
        q = p.copy()
        q[0:2] = (p[0:2] - (lo + hi) / 2) * scale
        q[2:4] = (p[2:4] - (lo + hi) / 2) * scale
        q[4:8] *= scale
        # The scaled four-bar must stay in the search space, so every curve has a solution.
        if np.any(np.abs(q[:4]) > 10) or np.any(q[4:] > 10) or q[4] < 1e-3:
            continue
        fb = FourBar.from_params(q, branch)
        out.append((Curve(fb.coupler_curve(720), f"bench-{len(out):03d}"), fb))
    return out


def _mad(x: np.ndarray) -> float:
    return float(np.median(np.abs(x - np.median(x))))


def run(n_curves: int, time_limits: Sequence[float], methods: Sequence[str], jobs: int) -> str:
    curves = benchmark_curves(n_curves)
    rows = []
    for limit in time_limits:
        for method in methods:
            qs, times = [], []
            for curve, _ in curves:
                t0 = time.monotonic()
                res = synthesize(curve, PathSettings(method=method, time_limit_s=limit, jobs=jobs))
                q = res.fourbar.Q
                qs.append(q)
                times.append(time.monotonic() - t0)
                print(
                    f"  {method} {limit:g}s {curve.name}: Q={q:.2f}% in {times[-1]:.1f}s",
                    flush=True,
                )
            a = np.array(qs)
            finite = a[np.isfinite(a)]
            rows.append(
                f"| {method} | {limit:g} | {len(a)} | {finite.mean():.2f} | {finite.var():.2f} "
                f"| {np.median(a):.2f} | {_mad(a):.2f} | {int(np.sum(a < 5.0))} "
                f"| {np.mean(times):.1f} |"
            )
    head = (
        "| method | limit (s) | curves | mean Q | var Q | median Q | MAD Q | Q < 5 % "
        "| mean time (s) |\n|---|---|---|---|---|---|---|---|---|"
    )
    return "\n".join([head, *rows])


# The drawn-curve mode ------------------------------------------------------------------------

COUPLERS = ("collinear", "general")
PLOT = Path(__file__).resolve().parent / "path_anytime.png"
WITHIN = 0.10  # "within 10 % of the final Q"


def coupler_supported() -> bool:
    """Whether `PathSettings` has the ``coupler`` field (the general coupler model)."""
    return "coupler" in {f.name for f in dataclasses.fields(PathSettings)}


@dataclasses.dataclass(frozen=True)
class DrawnRun:
    """One drawn curve solved with one coupler model.

    q: final Q [%]; trajectory: (time [s], best Q so far [%], stage) at each improvement;
    t_within: the first time the best Q was within `WITHIN` of the final Q. bound: the
    answer's ``bound`` (`portfolio.proven_bound`: SCIP's lower bound ``e_lower`` on the
    sampled-points model's squared error e, normalised units^2, for the sample number and
    coupler kind it names; not a bound on Q), None when SCIP did not solve both
    configurations of a sample number. best_bound_e: ``scip["best_bound_e"]`` as is (the
    largest dual bound of any one model, one configuration: not a bound on the union).
    """

    curve: str
    coupler: str
    q: float
    time_s: float
    stage: str
    trajectory: list[tuple[float, float, str]]
    t_within: float
    bound: dict[str, Any] | None
    best_bound_e: float | None


def time_within(trajectory: Sequence[tuple[float, float, str]], q: float) -> float:
    """The first time of ``trajectory`` with Q <= (1 + WITHIN) q; nan when there is none."""
    for t, qq, _ in trajectory:
        if qq <= (1.0 + WITHIN) * q:
            return t
    return math.nan


def solve_drawn(
    curve: Curve, coupler: str, time_limit: float, jobs: int, threshold: float
) -> DrawnRun:
    kwargs: dict[str, Any] = {}
    if coupler_supported():
        kwargs["coupler"] = coupler
    elif coupler != "collinear":
        raise SystemExit(f"PathSettings has no coupler field yet: cannot run {coupler!r}")
    settings = PathSettings(
        method="auto", time_limit_s=time_limit, jobs=jobs, threshold_q=threshold, **kwargs
    )
    trajectory: list[tuple[float, float, str]] = []
    t0 = time.monotonic()

    def on_better(q: float, stage: str) -> None:
        trajectory.append((time.monotonic() - t0, q, stage))

    res = synthesize(curve, settings, on_better=on_better)
    elapsed = time.monotonic() - t0
    q = float(res.fourbar.Q)
    scip = res.fourbar.scip
    best_bound_e = None if scip is None else scip.get("best_bound_e")
    return DrawnRun(
        curve.name,
        coupler,
        q,
        elapsed,
        res.fourbar.stage,
        trajectory,
        time_within(trajectory, q),
        getattr(res.fourbar, "bound", None),
        None if best_bound_e is None else float(best_bound_e),
    )


def bound_cell(run: DrawnRun) -> str:
    """SCIP's proven lower bound on the model's e / the best e it found, the sample number,
    and the model's coupler kind where it is not the run's."""
    b = run.bound
    if not b:
        return "-"
    kind = b.get("coupler", "collinear")
    model = f"n={b['n_points']}{'' if kind == run.coupler else ', ' + kind}"
    return f"{b['e_lower']:.3g} / {b['e_found']:.3g} ({model})"


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def drawn_table(runs: Sequence[DrawnRun], couplers: Sequence[str], time_limit: float) -> str:
    """The markdown table per curve and the summary per coupler."""
    by = {(r.curve, r.coupler): r for r in runs}
    names = list(dict.fromkeys(r.curve for r in runs))
    head = ["curve"]
    head += [f"Q {c} (%)" for c in couplers]
    head += [
        f"{c}: SCIP's lower bound / best found, sampled-points model's e (norm. units², not Q)"
        for c in couplers
    ]
    head += [f"time to within 10 % of final Q, {c} (s)" for c in couplers]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        row = [name]
        row += [_fmt(by[name, c].q) for c in couplers]
        row += [bound_cell(by[name, c]) for c in couplers]
        row += [_fmt(by[name, c].t_within, ".1f") for c in couplers]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        f"| coupler | curves | median Q (%) | worst Q (%) | Q < 5 % | SCIP ran | bound > 0 "
        f"| final answer by | median time to within 10 % (s) "
        f"| mean wall time (s), limit {time_limit:g} s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    medians = {}
    for c in couplers:
        rs = [r for r in runs if r.coupler == c]
        qs = [r.q for r in rs]
        medians[c] = statistics.median(qs)
        tw = [r.t_within for r in rs if math.isfinite(r.t_within)]
        lines.append(
            f"| {c} | {len(rs)} | {medians[c]:.2f} | {max(qs):.2f} "
            f"| {sum(q < 5.0 for q in qs)} | {sum(r.best_bound_e is not None for r in rs)} "
            f"| {sum(bool(r.bound and r.bound['e_lower'] > 0.0) for r in rs)} "
            f"| {', '.join(f'{k} {v}' for k, v in Counter(r.stage for r in rs).most_common())} "
            f"| {_fmt(statistics.median(tw) if tw else None, '.1f')} "
            f"| {statistics.mean(r.time_s for r in rs):.1f} |"
        )
    if "collinear" in medians and "general" in medians:
        rel = (medians["collinear"] - medians["general"]) / medians["collinear"]
        lines += [
            "",
            f"Median Q, general against collinear: {100 * rel:.0f} % lower "
            f"(target: at least 30 % lower): {'met' if rel >= 0.30 else 'not met'}.",
        ]
    return "\n".join(lines)


def anytime_plot(
    runs: Sequence[DrawnRun], couplers: Sequence[str], time_limit: float, path: Path
) -> None:
    """Best Q so far (log) against time: each curve thin (a dot where an answer landed),
    the median over curves thick; dashed while some curve has no answer yet (counted as
    infinite Q, so the median there falls as answers arrive, not as they improve)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    t_end = max(r.time_s for r in runs)
    grid = np.linspace(0.0, t_end, 1200)
    colours = {"collinear": "tab:blue", "general": "tab:orange"}
    fig, ax = plt.subplots(figsize=(9.5, 6.0))
    handles = []
    for c in couplers:
        colour = colours.get(c, "tab:green")
        rs = [r for r in runs if r.coupler == c]
        at = np.full((len(rs), len(grid)), np.inf)
        for k, r in enumerate(rs):
            if not r.trajectory:
                continue
            t = np.array([p[0] for p in r.trajectory] + [r.time_s])
            q = np.array([p[1] for p in r.trajectory] + [r.trajectory[-1][1]])
            ax.step(t, q, where="post", color=colour, lw=0.9, alpha=0.45)
            ax.plot(t[:-1], q[:-1], "o", color=colour, ms=2.5, alpha=0.6)
            idx = np.searchsorted(t, grid, side="right") - 1
            at[k] = np.where(idx >= 0, q[np.clip(idx, 0, None)], np.inf)
        median = np.median(at, axis=0)
        median[~np.isfinite(median)] = np.nan
        complete = np.all(np.isfinite(at), axis=0)
        first = int(np.argmax(complete)) if complete.any() else len(grid)
        ax.plot(grid[: first + 1], median[: first + 1], color=colour, lw=2.0, ls="--")
        ax.plot(grid[first:], median[first:], color=colour, lw=3.0)
        handles += [
            Line2D([], [], color=colour, lw=3.0, label=f"{c}: median over {len(rs)} curves"),
            Line2D([], [], color=colour, lw=0.9, alpha=0.6, marker="o", ms=2.5,
                   label=f"{c}: each curve (dot: an answer)"),
        ]  # fmt: skip
    handles.append(
        Line2D([], [], color="grey", lw=2.0, ls="--", label="median while some curve has none")
    )
    ax.set_yscale("log")
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(plain)
    ax.tick_params(axis="y", which="minor", labelsize=7)
    ax.set_xlim(0.0, t_end)
    ax.set_xlabel("time since synthesize() was called (s)")
    ax.set_ylabel("best Q so far (%)  [normalized Hausdorff distance]")
    ax.set_title(
        f"Path synthesis, method auto, on {len({r.curve for r in runs})} drawn curves: "
        f"best Q against time (time limit {time_limit:g} s)"
    )
    ax.axhline(5.0, color="grey", lw=0.8, ls="--")
    ax.text(0.01 * t_end, 5.0, " Q = 5 %", va="bottom", color="grey", fontsize=8)
    search = time_limit - min(POLISH_MAX_S, POLISH_SHARE * time_limit)  # then the polish
    marks = [(search * LOCAL_SHARE, "local stage's share (collinear) ")]
    if "general" in couplers:
        marks.append((search * LOCAL_SHARE_GENERAL, "(general) "))
    marks.append((search, "minimax polish "))
    for k, (x, label) in enumerate((*marks, (time_limit, "limit "))):
        ax.axvline(x, color="grey", lw=0.8, ls=":")
        # Alternate the labels' heights, so that lines close together keep theirs apart.
        y = 0.995 if k % 2 == 0 else 0.965
        ax.text(x, y, label, ha="right", va="top", color="grey", fontsize=8,
                transform=ax.get_xaxis_transform())  # fmt: skip
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(handles=handles, loc="lower left", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def load_runs(path: Path) -> tuple[float, list[DrawnRun]]:
    """The time limit and the runs of a ``--json`` file (for ``--replot``)."""
    record = json.loads(path.read_text())
    out = []
    for d in record["runs"]:
        d["trajectory"] = [(float(t), float(q), str(s)) for t, q, s in d["trajectory"]]
        out.append(DrawnRun(**d))
    return float(record["time_limit_s"]), out


def run_drawn(
    n_curves: int,
    time_limit: float,
    couplers: Sequence[str],
    jobs: int,
    threshold: float,
    plot: Path | None,
    json_out: Path | None,
) -> str:
    runs = []
    for curve in drawn_curves(n_curves):
        for coupler in couplers:
            r = solve_drawn(curve, coupler, time_limit, jobs, threshold)
            runs.append(r)
            print(
                f"  {coupler} {curve.name}: Q={r.q:.2f}% ({r.stage}) in {r.time_s:.1f}s, "
                f"within 10% at {_fmt(r.t_within, '.1f')}s, bound e {bound_cell(r)}, "
                f"{len(r.trajectory)} improvements",
                flush=True,
            )
    if plot is not None:
        anytime_plot(runs, couplers, time_limit, plot)
    if json_out is not None:
        record = {"time_limit_s": time_limit, "runs": [dataclasses.asdict(r) for r in runs]}
        json_out.write_text(json.dumps(record, indent=1))
    return drawn_table(runs, couplers, time_limit)


def run_drawn_batch(
    n_curves: int,
    time_limit: float,
    couplers: Sequence[str],
    jobs: int,
    threshold: float,
    plot: Path | None,
    out: Path,
) -> str:
    """The drawn set through `linkwright batch path` (Dask, one worker so that each job has
    the machine as `run_drawn` gives it): one job per curve and coupler, its rows in
    ``out/results.jsonl`` (a second call resumes), the same table and plot from them."""
    from linkwright.batch import Job, path_jobs, run_batch

    folder = out / "curves"
    write_drawn_set(folder, n_curves)
    batch: list[Job] = []
    for coupler in couplers:
        options = {"method": "auto", "time_limit_s": time_limit, "threshold_q": threshold,
                   "jobs": jobs, "seed": 0, "coupler": coupler}  # fmt: skip
        for job in path_jobs(folder, options):
            batch.append(Job(f"{job.key}--{coupler}", job.kind, job.source, job.options))
    rows = run_batch(batch, out, workers=1).rows
    runs = []
    for row in rows:
        name, coupler = row["job"].rsplit("--", 1)
        if row["status"] not in ("ok", "no answer"):
            print(f"  {row['job']}: {row['status']}: {row['reason']}", flush=True)
            continue
        trajectory = [(float(t), float(q), "") for t, q in row["anytime"]]
        q = float(row["Q"])
        runs.append(
            DrawnRun(
                name,
                coupler,
                q,
                float(row["seconds"]),
                row["stage"],
                trajectory,
                time_within(trajectory, q),
                row.get("bound"),
                row.get("scip_best_bound_e"),
            )
        )
    order = {c.name: i for i, c in enumerate(drawn_curves(n_curves))}
    runs.sort(key=lambda r: (order.get(r.curve, len(order)), couplers.index(r.coupler)))
    if plot is not None:
        anytime_plot(runs, couplers, time_limit, plot)
    return drawn_table(runs, couplers, time_limit)


GRIPPER = Path(__file__).resolve().parents[1] / "linkwright/examples/gripper/curve.json"


def known_tasks(n: int, seed: int = 14) -> list[Curve]:
    """Tasks of targets alone read off ``n`` random four-bars of the model's space: four
    targets on the coupler curve over 0.8-1.6 half turns of the crank, in order, 2 mm
    tolerance on the first three and 0.2 mm on the last; the pivots' box 2-15 mm larger
    than theirs. The four-bar is 20 mm per unit, so its links are 20-160 mm."""
    from linkwright.synthesis.path.task import Target, Task

    rng = np.random.default_rng(seed)
    out: list[Curve] = []
    for _, fb in benchmark_curves(n, seed):
        mm = FourBar.from_params(fb.params * 20.0, fb.branch)
        start, span = rng.uniform(0, 2 * np.pi), rng.uniform(0.8, 1.6) * np.pi
        e = mm.points(start + np.sort(rng.uniform(0, span, 4))).E[0]
        targets = tuple(Target(e[i], 2.0 if i < 3 else 0.2, f"t{i}") for i in range(4))
        lo = np.minimum(mm.A, mm.B) - rng.uniform(2, 15, 2)
        hi = np.maximum(mm.A, mm.B) + rng.uniform(2, 15, 2)
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        out.append(Curve(np.zeros((0, 2)), f"known-{len(out)}", Task(targets, True, box)))
    return out


def run_gripper(rounds: int, time_limit: float, methods: Sequence[str], jobs: int) -> str:
    from linkwright.synthesis.path.curve import load_curve

    gripper = load_curve(GRIPPER)
    sets = {
        "gripper (bundled)": [gripper] * rounds,
        "read off known four-bars": known_tasks(rounds),
    }
    lines = [
        f"Tasks of targets alone, {time_limit:g} s limit, --jobs {jobs}; a run stops once every "
        "target is within 5 % of its tolerance.",
        "",
        "| tasks | method | met | median time (s) | worst time (s) | median worst error / "
        "tolerance | median last-target error (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, curves in sets.items():
        for method in methods:
            if method == "ga":
                continue
            met, times, ratios, last = 0, [], [], []
            for k, curve in enumerate(curves):
                t0 = time.monotonic()
                result = synthesize(curve, PathSettings(method, time_limit, 5.0, jobs, seed=k))
                times.append(time.monotonic() - t0)
                rec = result.fourbar.task
                assert rec is not None
                met += bool(rec["met"])
                ratios.append(rec["worst_ratio"])
                last.append(rec["constraints"][3]["value_mm"])
                print(f"  {label} {method} {k}: met {rec['met']} ratio {rec['worst_ratio']:.3g} "
                      f"{times[-1]:.1f} s", file=sys.stderr, flush=True)  # fmt: skip
            lines.append(
                f"| {label} | {method} | {met}/{len(curves)} | {statistics.median(times):.2f} | "
                f"{max(times):.2f} | {statistics.median(ratios):.2g} | "
                f"{statistics.median(last):.2g} |"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--curves", type=int, help="curves (default 100; --drawn: 24)")
    parser.add_argument(
        "--time-limit", type=float, nargs="+", help="s (default 5 60; --drawn: one, 5)"
    )
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--drawn", action="store_true", help="the drawn curves (issue 14)")
    parser.add_argument("--gripper", action="store_true", help="the gripper tasks (issue 14)")
    parser.add_argument("--rounds", type=int, default=10, help="--gripper: runs per set")
    parser.add_argument("--couplers", nargs="+", default=list(COUPLERS), choices=COUPLERS)
    parser.add_argument("--threshold", type=float, default=1e-3, help="--drawn: Q to stop at")
    parser.add_argument("--plot", type=Path, default=PLOT, help="--drawn: the anytime plot")
    parser.add_argument("--json", type=Path, help="--drawn: write the runs here")
    parser.add_argument(
        "--replot", type=Path, help="--drawn: the table and plot of a --json file, no solving"
    )
    parser.add_argument(
        "--batch", type=Path, help="--drawn: run through `linkwright batch` into this folder"
    )
    args = parser.parse_args(argv)
    t0 = time.monotonic()
    if args.gripper:
        limits = args.time_limit or [20.0]
        methods = [m for m in args.methods if m != "ga"]
        table = run_gripper(args.rounds, limits[0], methods, args.jobs)
    elif args.replot is not None:  # only --drawn runs write the file it reads
        limit, runs = load_runs(args.replot)
        couplers = [c for c in args.couplers if any(r.coupler == c for r in runs)]
        anytime_plot(runs, couplers, limit, args.plot)
        table = drawn_table(runs, couplers, limit)
    elif args.drawn:
        limits = args.time_limit or [5.0]
        if len(limits) != 1:
            parser.error("--drawn takes one --time-limit")
        common = (args.curves or 24, limits[0], args.couplers, args.jobs, args.threshold)
        if args.batch is not None:
            table = run_drawn_batch(*common, args.plot, args.batch)
        else:
            table = run_drawn(*common, args.plot, args.json)
    else:
        table = run(args.curves or 100, args.time_limit or [5.0, 60.0], args.methods, args.jobs)
    print(table)
    print(f"\n(total {time.monotonic() - t0:.0f} s)")


if __name__ == "__main__":
    main()
