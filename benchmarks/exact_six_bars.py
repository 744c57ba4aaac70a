"""Where the exact six-bars of a three-pose design are (issues 11 and 28).

In both multibar topologies (the chain, Watt I for K = 2, and four-bars in series, Watt II)
the rocker that drives body k + 1 is a ternary link: its pivot on the frame of loop k (the
ground, or in the chain body k - 1), q_k on body k, p_{k+1} on body k + 1. For it to be
rigid over three poses, the pivot must be the centre of the circle through q_k's three
positions as that frame sees them, and p_{k+1} must be fixed both on the rocker and on
body k + 1: the pole of body k + 1's motion against the rocker from pose 1 to pose 2 and
from pose 1 to pose 3, two points that must coincide. That is two equations in q_k's two
coordinates, so a design has a few isolated exact rockers and nothing in between. (The
crank, and the last body's rocker, are free: any joint on the body has a centre for three
poses.) A K-body design has K - 1 such rockers in each topology, and a linkage meets every
pose exactly only where each of them is one of its exact rockers.

This script finds them by least squares from many seeded starts over a box around the
linkage regions, and prints each with how far its joints lie outside the regions they are
drawn in (`Family.joint_region`). Then, for a two-body design, on each exact
rocker it completes linkages of both topologies with a crank and a second rocker drawn in
the regions (each exact: the centre of its moving joint's three positions) and counts what
the hard constraints of synthesis remove. A design none of whose exact six-bars survives
(or, with more bodies, whose exact rockers all lie far outside the regions) can only be met
approximately by the sampled linkages, however many are drawn.

    .venv/bin/python benchmarks/exact_six_bars.py [--starts 1000] [--completions 5000]
        [--designs NAME ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import shapely
from scipy.optimize import least_squares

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
    "power-shovel": ROOT / "examples" / "power-shovel" / "design.json",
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


def motions(poses: FloatArray, frame: FloatArray | None) -> FloatArray:
    """``(3, 3)``: a body's motions from pose 1 to each pose (``poses (3, 3)``), as the frame
    whose poses are ``frame (3, 3)`` sees them (None: the ground), in world coordinates at
    pose 1."""
    moves = relative_transform(poses, poses[0])
    if frame is None:
        return moves
    own = relative_transform(frame, frame[0])
    return np.array([_compose(_inverse(own[i]), moves[i]) for i in range(len(poses))])


def rocker(
    q: FloatArray, moves_b: FloatArray, moves_c: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The residual (pole 2 - pole 3), the pivot and p for q at pose 1: a ternary on a
    frame, through q on body b and p on body c, whose motions against the frame are
    ``moves_b``, ``moves_c`` (3, 3) (`motions`)."""
    at = transform_points(moves_b, q[None])[:, 0]  # (3, 2)
    pivot = _circle_centre(at[0], at[1], at[2])
    poles = []
    for i in (1, 2):
        turn = np.arctan2(*(at[i] - pivot)[::-1]) - np.arctan2(*(at[0] - pivot)[::-1])
        about = pivot - transform_points(np.array([0.0, 0.0, turn]), pivot[None])[0]
        swing = np.array([about[0], about[1], turn])  # the rocker's motion, pose 1 -> i
        poles.append(_pole(_compose(_inverse(swing), moves_c[i])))
    return poles[0] - poles[1], pivot, poles[0]


def ternaries(topology: str, n_bodies: int) -> list[tuple[str, str, str, int]]:
    """The ternary rockers of a topology for K bodies: (pivot, q, p, the pivot's frame:
    a body index, -1 the ground) of each, in `chain_joint_names`' names."""
    out = []
    for k in range(1, n_bodies):
        frame = k - 2 if topology == "chain" else -1
        out.append((f"r{k - 1}", f"q{k}", f"p{k + 1}", frame))
    return out


def exact_rockers(
    design: Design, starts: int, frame: int = -1, body: int = 0, seed: int = 0
) -> list[dict[str, FloatArray]]:
    """The exact ternary rockers on ``frame`` (a body index, -1 the ground) through bodies
    ``body`` and ``body + 1``: each as its joints at pose 1, ``pivot``, ``q`` (on body) and
    ``p`` (on body + 1)."""
    poses = [np.array([p.as_array() for p in b.poses]) for b in design.moving_bodies]
    seen = poses[frame] if frame >= 0 else None
    moves_b, moves_c = motions(poses[body], seen), motions(poses[body + 1], seen)
    regions = np.concatenate([b.linkage_region for b in design.moving_bodies])
    lo, hi = regions.min(axis=0), regions.max(axis=0)
    pad = np.hypot(*(hi - lo))
    rng = np.random.default_rng(seed)
    found: list[FloatArray] = []
    for start in rng.uniform(lo - pad, hi + pad, (starts, 2)):
        # Levenberg-Marquardt, not plain Newton: the residual has poles where the rocker
        # barely turns, and Newton's steps from most starts jump across them.
        try:
            with np.errstate(all="ignore"):
                fitted = least_squares(
                    lambda x: rocker(x, moves_b, moves_c)[0], start, method="lm", xtol=1e-15
                )
        except (np.linalg.LinAlgError, ValueError):
            continue  # q's three positions collinear, or a rocker that does not turn
        x = fitted.x
        exact = np.all(np.isfinite(x)) and np.linalg.norm(rocker(x, moves_b, moves_c)[0]) < 1e-6
        if exact and not any(np.linalg.norm(x - r) < 1e-3 * pad for r in found):
            found.append(x)
    out = []
    for q in found:
        _, pivot, p = rocker(q, moves_b, moves_c)
        # The rocker is rigid: q carried by body b and p by body c keep their distances to
        # the pivot and to each other over the three poses, as the frame sees them.
        at_q = transform_points(moves_b, q[None])[:, 0]
        at_p = transform_points(moves_c, p[None])[:, 0]
        for bar in (
            np.hypot(*(at_q - pivot).T),
            np.hypot(*(at_p - pivot).T),
            np.hypot(*(at_p - at_q).T),
        ):
            assert np.ptp(bar) < 1e-6 * max(1.0, bar.max()), bar
        out.append({"pivot": pivot, "q": q, "p": p})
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
        for name, key in (("q1", "q"), ("r0", "pivot"), ("p2", "p")):
            xy[:, index[name]] = root[key]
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
    parser.add_argument("--designs", nargs="+", choices=list(DESIGNS), default=list(DESIGNS))
    args = parser.parse_args()
    print(
        "| design | rocker | pivot | q | p | outside regions mm "
        f"| {args.completions} completions: chain | series |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name in args.designs:
        path = DESIGNS[name]
        design = load_xml_design(path) if path.suffix == ".xml" else load_design(path)
        n_bodies, n_poses = len(design.moving_bodies), len(design.moving_bodies[0].poses)
        if n_bodies < 2 or n_poses != 3:
            print(f"| {name} | not a multi-body, three-pose design ({n_poses} poses) |" + " |" * 6)
            continue
        regions = [shapely.Polygon(b.linkage_region) for b in design.moving_bodies]
        for family in families_for(design):
            index = {joint: i for i, joint in enumerate(family.joint_names)}
            for k, (pivot, q, p, frame) in enumerate(ternaries(family.topology, n_bodies)):
                if family.topology == "series" and k == 0:
                    continue  # the chain's first rocker (the same frames), shown once
                label = f"{family.topology} {pivot} {q} {p}" + (" (both)" if k == 0 else "")
                roots = exact_rockers(design, args.starts, frame, k)
                if not roots:
                    print(f"| {name} | {label} | none found |" + " |" * 5)
                for r in roots:
                    gaps = [
                        regions[int(family.joint_region[index[joint]])].distance(
                            shapely.Point(r[key])
                        )
                        for joint, key in ((pivot, "pivot"), (q, "q"), (p, "p"))
                    ]
                    cells = " | ".join(
                        f"({r[key][0]:.0f}, {r[key][1]:.0f})" for key in ("pivot", "q", "p")
                    )
                    shown = " | "
                    if n_bodies == 2:
                        fates = completions(design, r, args.completions)
                        shown = " | ".join(
                            ", ".join(
                                f"{c} {v}"
                                for c, v in sorted(fates[t].items(), key=lambda kv: -kv[1])
                            )
                            for t in ("chain", "series")
                        )
                    gap = " / ".join(f"{g:.0f}" for g in gaps)
                    print(f"| {name} | {label} | {cells} | {gap} | {shown} |")


if __name__ == "__main__":
    main()
