"""Key poses met when there are more than three (issue 28, item 4): the winner's pose errors
on single-body problems of four to six poses, and where the C++ tool's own balance of errors
would put them.

Three sets of problems:

- ``exact``: poses read off a random 4R four-bar or RRRP slider-crank, 4, 5 and 6 poses
  along its motion (three problems of each), the body a 80-140 mm by 30-60 mm rectangle
  with its frame at a corner (as the original tool draws rectangles), carried as the
  coupler; the linkage region a box 20 mm round the joints, a fixed base under the motion.
  The known linkage passes every hard constraint, the depth ordering too (`known_problem`),
  so an exact answer exists.
- ``between``: the original tool's single-body designs (``../shared/original-designs/``)
  with poses added between their three, x, y and theta interpolated (a leg's middle, or
  its thirds): a motion a person might sketch, which no four-bar need follow.
- ``near``: the same designs with poses added along the motion of linkwright's own
  three-pose answer (at commit 5d1ad4a, seed 0, 10,000 samples), each then moved by
  N(0, 3 mm) in position and N(0, 1.5 deg) in angle (``many_poses.json``): near an
  answer, not on one.

Designs whose added poses put the body nearer a fixed body than the printing gap are left
out (synth refuses them).

For each problem and seed, the winner's pose errors from its synthesis record (the body
frame's origin [mm] and angle [deg] at each key pose, at the linkage's pose angles: where
it stops), worst and summed over the poses; and, as the issue measures the C++ tool, at the
pose along the motion that minimises distance + 10 x angle, with distance in the tool's
scene units (10 mm, the importer's default) and angle in radians: 1 deg weighs as 1.75 mm.

    .venv/bin/python benchmarks/many_poses.py [--sets exact between near] [--seeds 0 1 2]
        [--weights default accuracy] [--samples 10000] [--iterations 10] [--jobs 2]
        [--json OUT.json] [--compare BEFORE.json] [--load RUNS.json]

``--json`` keeps every run; ``--compare`` prints each problem's figures beside those of an
earlier ``--json`` file (another commit's, the same options); ``--load`` reports a
``--json`` file's runs instead of running. Each run's table also gives the worst pose
where the linkage would meet it best (`best_stops`, a scan of the crank near its own pose
angle): the part of its error that is only where it stops.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.original_designs import DESIGNS, ORDER
from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.design_xml import load_xml_design
from linkwright.synthesis.errors import DesignError, NoSolutionError
from linkwright.synthesis.geometry import FloatArray, transform_points
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.layering import layerable_sweep
from linkwright.synthesis.linkage import Linkage, chain_linkage, slider_crank_linkage
from linkwright.synthesis.stack import hubless_settings
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.pfo import Scored
from linkwright.synthesis.synth.problem import Problem, make_problem
from linkwright.synthesis.synth.run import build_linkage, check_pose_gaps, families_for, synthesize
from linkwright.synthesis.synth.sampling import Candidates

NEAR = Path(__file__).resolve().with_name("many_poses.json")
SINGLE_BODY = tuple(name for name in ORDER if name != "bed2")
KINDS = ("fourbar", "slider_crank")
POSES = (4, 5, 6)
ACCURACY_ONLY = {"accuracy": 1.0, "smoothness": 0.0, "location": 0.0, "size": 0.0}
GAP_MM = 0.4  # the printing gap synth keeps between bodies
# Where the added poses go: fractions of the first leg (pose 1 to 2) and of the second.
ADDED = {4: ((0.5,), ()), 5: ((0.5,), (0.5,)), 6: ((1 / 3, 2 / 3), (0.5,))}
# The C++ tool's balance of errors: distance [scene units of 10 mm] + 10 x angle [rad].
CPP_MM_PER_UNIT = 10.0
CPP_ANGLE_WEIGHT = 10.0


def known_problem(kind: str, seed: int, n_poses: int) -> tuple[Design, Linkage]:
    """A design whose ``n_poses`` poses are read off a random ``kind`` (`KINDS`) linkage,
    and that linkage, which passes every hard constraint of the design (tries seeded
    draws until one does)."""
    rng = np.random.default_rng([seed, KINDS.index(kind), n_poses])
    for _ in range(5000):
        drawn = _draw(kind, rng, n_poses)
        if drawn is None:
            continue
        data, linkage = drawn
        design = parse_design(data, data["name"])
        if _passes(design, linkage):
            return design, linkage
    raise AssertionError(f"no {kind} with {n_poses} poses from seed {seed}")


def _draw(
    kind: str, rng: np.random.Generator, n_poses: int
) -> tuple[dict[str, Any], Linkage] | None:
    """One random linkage of ``kind`` and the design read off it, None if it moves badly."""
    w, h = rng.uniform(80.0, 140.0), rng.uniform(30.0, 60.0)
    outline = np.array([[0.0, 0.0], [w, 0.0], [w, -h], [0.0, -h]])
    first = np.array([rng.uniform(-50.0, 50.0), rng.uniform(100.0, 200.0), rng.uniform(-0.5, 0.5)])
    on_body = transform_points(first, rng.uniform([0.1 * w, -0.9 * h], [0.9 * w, -0.1 * h], (2, 2)))
    p1, q1 = on_body
    centre = transform_points(first, np.array([[w / 2, -h / 2]]))[0]
    q0 = centre + rng.uniform([-120.0, -170.0], [120.0, -60.0])
    if kind == "fourbar":
        xy = {
            "q0": q0,
            "r0": centre + rng.uniform([-120.0, -170.0], [120.0, -60.0]),
            "p1": p1,
            "q1": q1,
        }
        points = np.array(list(xy.values()))
        apart = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
        if np.min(apart[np.triu_indices(4, 1)]) < 20.0:
            return None
        linkage = chain_linkage(xy, ["body1"])
    else:
        if min(np.hypot(*(p1 - q1)), np.hypot(*(p1 - q0))) < 20.0:
            return None
        phi = rng.uniform(0.0, np.pi)
        linkage = slider_crank_linkage(p1, q0, q1, [np.cos(phi), np.sin(phi)], "body1")
    span = rng.uniform(70.0, 160.0) * rng.choice([-1.0, 1.0])
    start = linkage.first_crank_angle_deg
    plan = compile_plan(linkage)
    crank = np.radians(start + np.linspace(0.0, span, 120))
    conf = solve(plan, linkage.xy, crank, slider_direction(linkage))
    if not conf.valid.all() or np.degrees(conf.worst_transmission_rad()).min() < 30.0:
        return None
    at = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.1, 0.9, n_poses - 2)]))
    if np.min(np.diff(at)) < 0.08:
        return None
    swept = body_poses(plan, conf.joints, first, linkage.xy)[0][:, 0]  # (A, 3)
    reach = np.concatenate(
        [transform_points(swept, outline).reshape(-1, 2), conf.joints[0].reshape(-1, 2)]
    )
    (x0, y0), x1 = reach.min(axis=0), reach.max(axis=0)[0]
    base = [
        [x0 - 20.0, y0 - 40.0],
        [x1 + 20.0, y0 - 40.0],
        [x1 + 20.0, y0 - 15.0],
        [x0 - 20.0, y0 - 15.0],
    ]
    conf = solve(plan, linkage.xy, np.radians(start + span * at), slider_direction(linkage))
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0][:, 0]
    (rx0, ry0), (rx1, ry1) = linkage.xy.min(axis=0) - 20.0, linkage.xy.max(axis=0) + 20.0
    data = {
        "format": "linkwright/design@1",
        "name": f"{kind}-{n_poses}",
        "fixed_bodies": [{"name": "base", "polygon": base}],
        "moving_bodies": [
            {
                "name": "body1",
                "polygon": outline.tolist(),
                "poses": [
                    {"x": p[0], "y": p[1], "theta_deg": float(np.degrees(p[2]))} for p in poses
                ],
                "linkage_region": [[rx0, ry0], [rx1, ry0], [rx1, ry1], [rx0, ry1]],
            }
        ],
        "mechanism": "auto",
    }
    return data, linkage


def known_candidate(design: Design, linkage: Linkage) -> tuple[Problem, Family, Candidates]:
    """The problem of ``design``, the family of ``linkage``'s type, and ``linkage`` as its
    one candidate, fitted to the input poses."""
    problem = make_problem(design)
    topology = "slider-crank" if linkage.slider is not None else "chain"
    (family,) = [f for f in families_for(design) if f.topology == topology]
    xy = np.array([linkage.xy[linkage.joint_index(n)] for n in family.joint_names])
    phi = 0.0
    if linkage.slider is not None:
        phi = float(np.arctan2(linkage.slider.direction[1], linkage.slider.direction[0]))
    poses = np.ascontiguousarray(problem.poses[None])
    return problem, family, Candidates(xy[None], poses, np.array([phi]))


def _passes(design: Design, linkage: Linkage) -> bool:
    """Whether ``linkage`` passes every hard constraint of ``design``, the depth ordering
    too, with its poses where the design's are."""
    try:
        check_pose_gaps(design, GAP_MM)
    except DesignError:
        return False
    problem, family, cand = known_candidate(design, linkage)
    ev = evaluate(problem, family, cand, problem.checks(design.search, design.weights), 1)
    if not ev.valid[0] or np.abs(ev.pose_error).max() > 1e-6:
        return False
    built = build_linkage(problem, family, Scored.from_evaluation(cand, ev))
    return layerable_sweep(design, built, hubless_settings()) is not None


def _with_poses(name: str, n_poses: int, added: list[list[float]]) -> Design | None:
    """Original design ``name`` with ``added`` poses (x, y, theta_deg) put between its
    three as `ADDED` places them; None if synth would refuse it (the printing gap)."""
    design = load_xml_design(DESIGNS / f"{name}.xml")
    data = design.to_json()
    body = data["moving_bodies"][0]
    first, _ = ADDED[n_poses]
    a, b, c = body["poses"]
    extra = [{"x": x, "y": y, "theta_deg": t} for x, y, t in added]
    body["poses"] = [a, *extra[: len(first)], b, *extra[len(first) :], c]
    data["name"] = f"{name}-{n_poses}"
    design = parse_design(data, data["name"])
    try:
        check_pose_gaps(design, GAP_MM)
    except DesignError:
        return None
    return design


def between_problem(name: str, n_poses: int) -> Design | None:
    """Original design ``name`` with poses interpolated between its three (`ADDED`)."""
    poses = load_xml_design(DESIGNS / f"{name}.xml").moving_bodies[0].poses
    a, b, c = (np.array([p.x_mm, p.y_mm, np.degrees(p.theta_rad)]) for p in poses)
    first, second = ADDED[n_poses]
    added = [a + t * (b - a) for t in first] + [b + t * (c - b) for t in second]
    return _with_poses(name, n_poses, [p.tolist() for p in added])


def near_problem(name: str, n_poses: int) -> Design | None:
    """Original design ``name`` with the poses of ``many_poses.json`` added."""
    added = json.loads(NEAR.read_text()).get(name, {}).get(str(n_poses))
    return None if added is None else _with_poses(name, n_poses, added)


def problems(sets: list[str]) -> list[tuple[str, Design]]:
    out: list[tuple[str, Design]] = []
    for which in sets:
        if which == "exact":
            for kind in KINDS:
                for n in POSES:
                    for seed in range(3):
                        design, _ = known_problem(kind, seed, n)
                        out.append((which, replace(design, name=f"{kind}-{n}-{seed}")))
            continue
        make = between_problem if which == "between" else near_problem
        for name in SINGLE_BODY:
            for n in POSES:
                found = make(name, n)
                if found is None:
                    print(f"left out: {which} {name}-{n}", file=sys.stderr)
                else:
                    out.append((which, found))
    return out


def cpp_balance(design: Design, linkage: Linkage) -> tuple[FloatArray, FloatArray]:
    """``(N,)`` mm and ``(N,)`` deg: each key pose's error at the pose along the motion
    (first pose angle to last, 4,000 steps) that minimises the C++ tool's distance + 10 x
    angle (distance in scene units of 10 mm, angle in radians)."""
    plan = compile_plan(linkage)
    a = np.radians(linkage.pose_angles_deg)
    conf = solve(plan, linkage.xy, np.linspace(a[0], a[-1], 4000), slider_direction(linkage))
    first = np.array([design.moving_body(b).poses[0].as_array() for b in plan.bodies])
    got = body_poses(plan, conf.joints, first, linkage.xy)[0][:, 0]  # (A, 3)
    wanted = design.moving_bodies[0].pose_array()
    mm = np.hypot(*(got[None, :, :2] - wanted[:, None, :2]).transpose(2, 0, 1))
    turn = np.abs((got[None, :, 2] - wanted[:, None, 2] + np.pi) % (2 * np.pi) - np.pi)
    cost = np.where(conf.valid[0][None], mm / CPP_MM_PER_UNIT + CPP_ANGLE_WEIGHT * turn, np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(len(wanted))
    return mm[rows, best], np.degrees(turn[rows, best])


def best_stops(design: Design, linkage: Linkage) -> tuple[FloatArray, FloatArray]:
    """``(N,)`` mm and ``(N,)`` deg: each key pose's error with the crank where, within
    20 deg of the linkage's own pose angle (a scan of 0.05 deg steps), the body's outline and
    its link's joints come nearest where the input pose puts them (E_acc's measure)."""
    plan = compile_plan(linkage)
    body = design.moving_bodies[0]
    first = body.poses[0].as_array()[None]
    link = linkage.body_links()[body.name]
    on_body = [linkage.joint_index(j) for j in link.joints]
    c, s = np.cos(first[0, 2]), np.sin(first[0, 2])
    local = (linkage.xy[on_body] - first[0, :2]) @ np.array([[c, -s], [s, c]])
    mm, deg = np.zeros(len(body.poses)), np.zeros(len(body.poses))
    for n, angle in enumerate(np.radians(linkage.pose_angles_deg)):
        crank = angle + np.radians(np.arange(-20.0, 20.0 + 1e-9, 0.05)) if n else np.array([angle])
        conf = solve(plan, linkage.xy, crank, slider_direction(linkage))
        got = body_poses(plan, conf.joints, first, linkage.xy)[0][:, 0]  # (A, 3)
        want = body.poses[n].as_array()
        miss = np.sum(
            (transform_points(got, body.polygon) - transform_points(want, body.polygon)) ** 2,
            axis=(1, 2),
        )
        miss += np.sum(
            (conf.joints[0][:, on_body] - transform_points(want, local)) ** 2, axis=(1, 2)
        )
        i = int(np.argmin(np.where(conf.valid[0], miss, np.inf)))
        mm[n] = np.hypot(*(got[i, :2] - want[:2]))
        deg[n] = abs(np.degrees((got[i, 2] - want[2] + np.pi) % (2 * np.pi) - np.pi))
    return mm, deg


def run_one(design: Design, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """One synthesis of ``design`` at ``seed``: its time, and its winner's pose errors as
    its record gives them and at the C++ tool's balance (`cpp_balance`)."""
    search = replace(
        design.search, samples=args.samples, iterations=args.iterations, particles=100, seed=seed
    )
    weights = design.weights
    if args.weights == "accuracy":
        weights = replace(weights, **ACCURACY_ONLY)
    design = replace(design, search=search, weights=weights)
    start = time.perf_counter()
    try:
        result = synthesize(design, jobs=args.jobs)
    except NoSolutionError as exc:
        return {"seconds": time.perf_counter() - start, "error": str(exc)}
    errors = result.record["pose_errors"]["body1"]
    cpp_mm, cpp_deg = cpp_balance(design, result.linkage)
    stop_mm, stop_deg = best_stops(design, result.linkage)
    return {
        "seconds": time.perf_counter() - start,
        "mechanism": result.record["mechanism"],
        "valid": result.record["counts"]["valid"],
        "mm": [e["position_mm"] for e in errors],
        "deg": [e["angle_deg"] for e in errors],
        "cpp_mm": cpp_mm.tolist(),
        "cpp_deg": cpp_deg.tolist(),
        "stop_mm": stop_mm.tolist(),
        "stop_deg": stop_deg.tolist(),
        "cost": result.record["cost"]["total"],
    }


def _worst(runs: list[dict[str, Any]], mm: str = "mm", deg: str = "deg") -> str:
    """Each seed's worst pose: "a/b/c mm, d/e/f deg" ("-" for no answer)."""
    cells = [
        ("-", "-") if "error" in r else (f"{max(r[mm]):.2f}", f"{max(r[deg]):.2f}") for r in runs
    ]
    return f"{'/'.join(c[0] for c in cells)} mm, {'/'.join(c[1] for c in cells)} deg"


def _summed(runs: list[dict[str, Any]]) -> str:
    """Summed over the poses, each seed: "a/b/c mm, d/e/f deg"."""
    cells = [
        ("-", "-") if "error" in r else (f"{sum(r['mm']):.1f}", f"{sum(r['deg']):.1f}")
        for r in runs
    ]
    return f"{'/'.join(c[0] for c in cells)} mm, {'/'.join(c[1] for c in cells)} deg"


def _totals(rows: dict[str, list[dict[str, Any]]], names: list[str]) -> str:
    """Over ``names`` and their seeds: the worst poses' errors summed, and every pose's."""
    runs = [r for n in names for r in rows[n]]
    worst_mm, worst_deg = sum(max(r["mm"]) for r in runs), sum(max(r["deg"]) for r in runs)
    all_mm, all_deg = sum(sum(r["mm"]) for r in runs), sum(sum(r["deg"]) for r in runs)
    return (
        f"{worst_mm:.1f} mm, {worst_deg:.1f} deg (every pose: {all_mm:.1f} mm, {all_deg:.1f} deg)"
    )


def _missing(rows: dict[str, list[dict[str, Any]]]) -> int:
    return sum("error" in r for runs in rows.values() for r in runs)


def _answered(rows: dict[str, list[dict[str, Any]]]) -> set[str]:
    return {n for n, runs in rows.items() if all("error" not in r for r in runs)}


def _balance(rows: dict[str, list[dict[str, Any]]]) -> str:
    """How often, at the poses missed, the angle outweighs the position in the C++'s
    distance + 10 x angle."""
    runs = [r for runs in rows.values() for r in runs if "error" not in r]
    mm = np.concatenate([r["mm"][1:] for r in runs])
    deg = np.concatenate([r["deg"][1:] for r in runs])
    off = (mm > 0.05) | (deg > 0.05)
    if not off.any():
        return "No pose is missed by more than 0.05 mm or 0.05 deg."
    ratio = CPP_ANGLE_WEIGHT * np.radians(deg[off]) / (mm[off] / CPP_MM_PER_UNIT)
    return (
        f"At the {off.sum()} poses missed by more than 0.05 mm or deg, the angle outweighs the "
        f"position in the C++'s balance at {np.mean(ratio > 1):.0%} (median ratio "
        f"{np.median(ratio):.2f})."
    )


def report(
    found: dict[str, dict[str, list[dict[str, Any]]]], before: dict[str, Any] | None
) -> None:
    """Markdown, one table per set: each problem's errors per seed (beside an earlier
    run's, with ``before``), then totals over the problems answered at every seed."""
    for which, rows in found.items():
        print(f"\n#### {which}\n")
        old = before[which] if before is not None else None
        if old is None:
            print(
                "| problem | worst pose, seeds | over the poses | worst at the best stops "
                "| worst at the C++'s balance |"
            )
            print("|---|---|---|---|---|")
            for name, runs in rows.items():
                stops = _worst(runs, "stop_mm", "stop_deg")
                cpp = _worst(runs, "cpp_mm", "cpp_deg")
                print(f"| {name} | {_worst(runs)} | {_summed(runs)} | {stops} | {cpp} |")
        else:
            print(
                "| problem | worst pose, seeds: before | after | over the poses: before | after |"
            )
            print("|---|---|---|---|---|")
            for name, runs in rows.items():
                a, b = old[name], runs
                print(f"| {name} | {_worst(a)} | {_worst(b)} | {_summed(a)} | {_summed(b)} |")
        names = _answered(rows) & (_answered(old) if old is not None else set(rows))
        print(
            f"\nThe {len(names)} problems answered at every seed: {_totals(rows, sorted(names))}",
            end="",
        )
        if old is not None:
            print(f", before {_totals(old, sorted(names))}", end="")
        print(f". Runs with no answer: {_missing(rows)}", end="")
        print(f" (before {_missing(old)})." if old is not None else ".")
        print(_balance(rows) if old is None else f"Before: {_balance(old)} After: {_balance(rows)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sets",
        nargs="+",
        choices=("exact", "between", "near"),
        default=["exact", "between", "near"],
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--weights", choices=("default", "accuracy"), default="default")
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write every run here")
    parser.add_argument("--compare", type=Path, help="an earlier --json file to print beside")
    parser.add_argument("--load", type=Path, help="report the runs of a --json file, run none")
    args = parser.parse_args()
    found: dict[str, dict[str, list[dict[str, Any]]]] = {}
    if args.load is not None:
        found = json.loads(args.load.read_text())
    for which, design in problems(args.sets) if args.load is None else []:
        runs = [run_one(design, seed, args) for seed in args.seeds]
        found.setdefault(which, {})[design.name] = runs
        print(f"{which} {design.name}: {_worst(runs)}", file=sys.stderr, flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(found))
    before = json.loads(args.compare.read_text()) if args.compare is not None else None
    report(found, before)


if __name__ == "__main__":
    main()
