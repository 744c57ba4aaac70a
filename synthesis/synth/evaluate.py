"""The verdict on a batch of candidates: every hard constraint (Sec. 5) and the soft costs
(Sec. 6), from the compiled kernels of `synthesis.synth.sweep`, cheapest first: the
kinematic pass on every candidate, the collision sweep on its survivors only, and on
theirs, where the problem asks for it (`Problem.hold_rule`), the hold rule
(`synthesis.synth.holding`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.holding import VERDICTS, hold_verdicts
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.problem import Checks, Problem
from linkwright.synthesis.synth.sampling import Candidates
from linkwright.synthesis.synth.sweep import collision_batch, kinematic_batch
from linkwright.synthesis.synth.threads import run_chunks

# `Evaluation.failed` of a candidate left unswept because its cost is not below the bound
# it was evaluated with (`evaluate`'s ``below``): neither valid nor removed by a constraint.
UNSWEPT = -2


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The verdict on S candidates.

    failed: ``(S,) int`` index into `VERDICTS` of the constraint a candidate failed, -1
        when it passed all, `UNSWEPT` when its cost left it out of the collision sweep.
    pose_angles_rad: ``(S, N)`` crank angle at each pose: where the linkage meets the input
        pose best, near the unwrapped atan2 of the crank with the candidate's own poses
        applied to its tip (`accuracy.best_pose_angles`).
    costs: ``(S, 4)`` E_acc, E_smooth, E_loc, E_size (NaN where failed); total: ``(S,)``
        Eq. 14 (inf where failed).
    pose_error: ``(S, K, N, 2)`` the bodies' frame origin error [mm] and angle error [rad]
        against the input poses (NaN where failed).
    min_transmission_rad: ``(S,)`` worst transmission angle of the sweep (NaN unswept).
    hold_fraction: ``(S,)`` how far short of its worst-held pose the servo stands, as a
        fraction of the crank's turn to the nearest other pose (NaN where not weighed: a
        candidate that failed before the hold rule, or a problem without it).
    stroke_mm: ``(S, 2)`` slider travel along its guide from the first pose (zeros).
    seconds: time spent in ``defects`` (the kinematic pass) and ``collision`` (the
        collision sweep, with the layering's necessary condition).
    """

    failed: np.ndarray
    pose_angles_rad: FloatArray
    costs: FloatArray
    total: FloatArray
    pose_error: FloatArray
    min_transmission_rad: FloatArray
    stroke_mm: FloatArray
    hold_fraction: FloatArray
    seconds: dict[str, float]

    @property
    def valid(self) -> np.ndarray:
        return np.asarray(self.failed == -1, dtype=bool)

    def removed(self) -> dict[str, int]:
        """How many candidates each constraint removed."""
        counts = np.bincount(self.failed[self.failed >= 0], minlength=len(VERDICTS))
        return {name: int(c) for name, c in zip(VERDICTS, counts, strict=True)}


def evaluate(
    problem: Problem,
    family: Family,
    cand: Candidates,
    checks: Checks,
    jobs: int,
    below: float = math.inf,
) -> Evaluation:
    """Check S candidates against every hard constraint and score the survivors, on ``jobs``
    threads. A candidate whose Eq. 14 cost, known after the kinematic pass, is not
    ``below`` is not swept for collisions: it is left out as `UNSWEPT`."""
    start = time.perf_counter()
    n, k_bodies, n_poses = len(cand), problem.n_bodies, problem.n_poses
    xy = np.ascontiguousarray(cand.xy, dtype=np.float64)
    phi = np.ascontiguousarray(cand.phi, dtype=np.float64)
    targets = np.ascontiguousarray(cand.targets, dtype=np.float64)
    failed = np.full(n, -1, dtype=np.int64)
    angles = np.zeros((n, n_poses))
    costs = np.full((n, 4), np.nan)
    pose_error = np.full((n, k_bodies, n_poses, 2), np.nan)
    stroke = np.zeros((n, 2))
    worst = np.full(n, np.nan)
    scene, arrays = problem.scene, family.arrays

    def kinematic(lo: int, hi: int) -> None:
        kinematic_batch(
            xy[lo:hi],
            phi[lo:hi],
            targets[lo:hi],
            arrays,
            scene,
            checks,
            failed[lo:hi],
            angles[lo:hi],
            costs[lo:hi],
            pose_error[lo:hi],
            stroke[lo:hi],
            worst[lo:hi],
        )

    run_chunks(kinematic, n, jobs)
    middle = time.perf_counter()
    # Eq. 14 of every candidate the kinematic pass kept (NaN for the rest): the sweep only
    # takes candidates away, so these are the survivors' totals too.
    weighted = costs @ checks.weights
    if below < math.inf:
        failed[(failed < 0) & ~(weighted < below)] = UNSWEPT
    alive = np.flatnonzero(failed == -1)
    if alive.size:
        verdict = np.full(alive.size, -1, dtype=np.int64)
        a_xy, a_phi, a_angles = xy[alive], phi[alive], angles[alive]

        def collision(lo: int, hi: int) -> None:
            collision_batch(
                a_xy[lo:hi],
                a_phi[lo:hi],
                a_angles[lo:hi],
                arrays,
                scene,
                checks,
                verdict[lo:hi],
            )

        # Survivors are few and each is a whole sweep: smaller chunks keep both cores busy.
        run_chunks(collision, alive.size, jobs, chunk=8)
        failed[alive] = verdict
    swept = alive[failed[alive] == -1]
    hold_fraction = np.full(n, np.nan)
    if problem.hold_rule and swept.size:
        failed[swept], hold_fraction[swept] = hold_verdicts(
            problem, family, xy[swept], phi[swept], angles[swept], checks
        )
    done = time.perf_counter()
    valid = failed == -1
    costs[~valid] = np.nan
    pose_error[~valid] = np.nan
    total = np.where(valid, weighted, np.inf)
    return Evaluation(
        failed,
        angles,
        costs,
        total,
        pose_error,
        np.where(valid, worst, np.nan),
        stroke,
        hold_fraction,
        {"defects": middle - start, "collision": done - middle},
    )
