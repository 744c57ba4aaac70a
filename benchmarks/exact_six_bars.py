"""Where the exact six-bars of a two-body, three-pose design are (issue 11).

In both multibar topologies for K = 2 (the chain, Watt I, and four-bars in series, Watt II)
the rocker that drives body 2 is a ternary link: its pivot r0 on the ground, q1 on body 1,
p2 on body 2. For it to be rigid over three poses, r0 must be the centre of the circle
through q1's three positions, and p2 must be fixed both on the rocker and on body 2: the
pole of body 2's motion against the rocker from pose 1 to pose 2 and from pose 1 to pose 3,
two points that must coincide. That is two equations in q1's two coordinates, so a design
has a few isolated exact rockers and nothing in between. (The crank, and body 2's second
rocker, are free: any joint on the body has a centre for three poses.)

This script finds them by Newton's method from many seeded starts over a box around the
linkage regions, and prints each with how far its joints lie outside the regions they are
drawn in (q1 and r0: body 1's; p2: body 2's). Then, on each exact rocker, it completes
linkages of both topologies with a crank and a second rocker drawn in the regions (each
exact: the centre of its moving joint's three positions) and counts what the hard
constraints of synthesis remove. A design none of whose exact six-bars survives can only
be met approximately by the sampled linkages, however many are drawn.

    .venv/bin/python benchmarks/exact_six_bars.py [--starts 1000] [--completions 5000]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import shapely

from linkwright.synthesis.design import Design, load_design
from linkwright.synthesis.design_xml import load_xml_design
from linkwright.synthesis.geometry import FloatArray, relative_transform, transform_points
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.polygons import sample_in_polygon
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.run import families_for
from linkwright.synthesis.synth.sampling import Candidates
from linkwright.synthesis.synth.sweep import CONSTRAINTS

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = {
    "bed2 (original)": ROOT.parent / "shared" / "original-designs" / "bed2.xml",
    "wall-bed": ROOT / "examples" / "wall-bed" / "design.json",
    "wall-chair": ROOT / "examples" / "wall-chair" / "design.json",
    "car-roof-2": ROOT / "examples" / "car-roof-2" / "design.json",
}


def _circle_centre(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    m = 2.0 * np.array([b - a, c - a])
    return np.linalg.solve(m, np.array([b @ b - a @ a, c @ c - a @ a]))


def _pole(motion: FloatArray) -> FloatArray:
    """The fixed point of the rigid motion (x, y, theta)."""
    c, s = np.cos(motion[2]), np.sin(motion[2])
    return np.linalg.solve(np.array([[1.0 - c, s], [-s, 1.0 - c]]), motion[:2])


def _compose(a: FloatArray, b: FloatArray) -> FloatArray:
    """The motion a after b."""
    moved = transform_points(a, b[None, :2])[0]
    return np.array([moved[0], moved[1], a[2] + b[2]])


def _inverse(a: FloatArray) -> FloatArray:
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2]])


def rocker(
    q1: FloatArray, body1: FloatArray, body2: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The residual (pole 2 - pole 3), r0 and p2 for q1 at pose 1; bodies' poses (3, 3)."""
    moves1 = relative_transform(body1, body1[0])
    moves2 = relative_transform(body2, body2[0])
    q = transform_points(moves1, q1[None])[:, 0]  # (3, 2)
    r0 = _circle_centre(q[0], q[1], q[2])
    poles = []
    for i in (1, 2):
        turn = np.arctan2(*(q[i] - r0)[::-1]) - np.arctan2(*(q[0] - r0)[::-1])
        about = r0 - transform_points(np.array([0.0, 0.0, turn]), r0[None])[0]
        swing = np.array([about[0], about[1], turn])  # the rocker's motion, pose 1 -> i
        poles.append(_pole(_compose(_inverse(swing), moves2[i])))
    return poles[0] - poles[1], r0, poles[0]


def exact_rockers(design: Design, starts: int, seed: int = 0) -> list[dict[str, FloatArray]]:
    body1, body2 = (np.array([p.as_array() for p in b.poses]) for b in design.moving_bodies)
    regions = np.concatenate([b.linkage_region for b in design.moving_bodies])
    lo, hi = regions.min(axis=0), regions.max(axis=0)
    pad = np.hypot(*(hi - lo))
    rng = np.random.default_rng(seed)
    found: list[FloatArray] = []
    for start in rng.uniform(lo - pad, hi + pad, (starts, 2)):
        x = start
        try:
            for _ in range(60):
                f = rocker(x, body1, body2)[0]
                if np.linalg.norm(f) < 1e-9:
                    break
                h = 1e-6 * max(1.0, float(np.abs(x).max()))
                jac = np.column_stack(
                    [(rocker(x + h * e, body1, body2)[0] - f) / h for e in np.eye(2)]
                )
                x = x - np.linalg.solve(jac, f)
        except np.linalg.LinAlgError:
            continue
        exact = np.all(np.isfinite(x)) and np.linalg.norm(rocker(x, body1, body2)[0]) < 1e-6
        if exact and not any(np.linalg.norm(x - r) < 1e-3 * pad for r in found):
            found.append(x)
    out = []
    for q1 in found:
        _, r0, p2 = rocker(q1, body1, body2)
        # The rocker is rigid: q1 carried by body 1 and p2 by body 2 keep their distances
        # to r0 and to each other over the three poses.
        q = transform_points(relative_transform(body1, body1[0]), q1[None])[:, 0]
        p = transform_points(relative_transform(body2, body2[0]), p2[None])[:, 0]
        for bar in (np.hypot(*(q - r0).T), np.hypot(*(p - r0).T), np.hypot(*(p - q).T)):
            assert np.ptp(bar) < 1e-6 * max(1.0, bar.max()), bar
        out.append({"q1": q1, "r0": r0, "p2": p2})
    return out


def completions(
    design: Design, root: dict[str, FloatArray], n: int, seed: int = 0
) -> dict[str, dict[str, int]]:
    """Per topology, what the hard constraints make of ``n`` exact six-bars on ``root``:
    counts by the constraint that removed them ("valid" for the survivors)."""
    problem = make_problem(design)
    poses = problem.poses  # (K, N, 3)
    moves = [relative_transform(poses[k], poses[k, 0]) for k in range(2)]
    back = [relative_transform(poses[0, 0], poses[0, i]) for i in range(3)]  # into body 1
    rng = np.random.default_rng(seed)
    p1 = sample_in_polygon(rng, design.moving_bodies[0].linkage_region, n)
    q2 = sample_in_polygon(rng, design.moving_bodies[1].linkage_region, n)
    out = {}
    for family in families_for(design):
        index = {name: i for i, name in enumerate(family.joint_names)}
        xy = np.zeros((n, family.n_joints, 2))
        for name in ("q1", "r0", "p2"):
            xy[:, index[name]] = root[name]
        for s in range(n):
            xy[s, index["p1"]], xy[s, index["q2"]] = p1[s], q2[s]
            xy[s, index["q0"]] = _circle_centre(*transform_points(moves[0], p1[s][None])[:, 0])
            at = transform_points(moves[1], q2[s][None])[:, 0]
            if family.topology == "chain":  # r1 on body 1: q2's circle as body 1 sees it
                at = np.array([transform_points(back[i], at[i][None])[0] for i in range(3)])
            xy[s, index["r1"]] = _circle_centre(*at)
        targets = np.ascontiguousarray(np.broadcast_to(poses, (n, *poses.shape)))
        cand = Candidates(xy, targets, np.zeros(n))
        ev = evaluate(problem, family, cand, problem.checks(design.search, design.weights), 2)
        counts: dict[str, int] = {}
        for k in ev.failed.tolist():
            name = CONSTRAINTS[k] if k >= 0 else "valid"
            counts[name] = counts.get(name, 0) + 1
        out[family.topology] = counts
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=1000)
    parser.add_argument("--completions", type=int, default=5000)
    args = parser.parse_args()
    print(
        "| design | q1 (body 1) | r0 (ground) | p2 (body 2) | outside regions mm "
        f"| {args.completions} completions: chain | series |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, path in DESIGNS.items():
        design = load_xml_design(path) if path.suffix == ".xml" else load_design(path)
        n_poses = len(design.moving_bodies[0].poses)
        if len(design.moving_bodies) != 2 or n_poses != 3:
            print(f"| {name} | not a two-body, three-pose design ({n_poses} poses) | | | | | |")
            continue
        region1, region2 = (shapely.Polygon(b.linkage_region) for b in design.moving_bodies)
        roots = exact_rockers(design, args.starts)
        if not roots:
            print(f"| {name} | none found | | | | | |")
        for r in roots:
            gaps = [
                region1.distance(shapely.Point(r["q1"])),
                region1.distance(shapely.Point(r["r0"])),
                region2.distance(shapely.Point(r["p2"])),
            ]
            cells = " | ".join(f"({v[0]:.0f}, {v[1]:.0f})" for v in (r["q1"], r["r0"], r["p2"]))
            fates = completions(design, r, args.completions)
            shown = " | ".join(
                ", ".join(f"{k} {v}" for k, v in sorted(fates[t].items(), key=lambda kv: -kv[1]))
                for t in ("chain", "series")
            )
            print(f"| {name} | {cells} | {' / '.join(f'{g:.0f}' for g in gaps)} | {shown} |")


if __name__ == "__main__":
    main()
