"""The synthesis run: sampling in fixed seeded blocks, the particle filter, the polish of
the best linkages to the input poses, the depth-ordering check, the winning `Linkage`, the
``synthesis.json`` record, and the output folder.

Determinism: the samples are cut into blocks of `BLOCK` and block b of mechanism m draws
from ``SeedSequence([seed, m, b])``; every kernel computes each candidate on its own, so
the threads (``--jobs``) only share out the work, and the same seed gives the same
linkage.json for any ``--jobs``.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from linkwright.synthesis import hold
from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import DesignError, NoSolutionError
from linkwright.synthesis.geometry import FloatArray, Pose
from linkwright.synthesis.kinematics import body_poses, solve
from linkwright.synthesis.layering import LayeringProblem, NoLayeringError, layerable_sweep
from linkwright.synthesis.linkage import Linkage, MechanismName
from linkwright.synthesis.stack import FabParams, Stack, hubless_settings, plan_stack
from linkwright.synthesis.synth import jit
from linkwright.synthesis.synth.accuracy import fit_to_poses
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.holding import HOLD, VERDICTS, hold_verdicts
from linkwright.synthesis.synth.mechanisms import MECHANISMS, Family
from linkwright.synthesis.synth.pfo import ELITE, Scored, particle_filter
from linkwright.synthesis.synth.problem import (
    ACCURACY_UNITS_PER_D,
    POSE_MISS_EXTENT,
    SCENE_UNITS_PER_D,
    Problem,
    make_problem,
)
from linkwright.synthesis.synth.regions import REGION_SCALES, outside_record
from linkwright.synthesis.synth.sampling import Candidates, Draws, draw_candidates, fit
from linkwright.synthesis.synth.sweep import COSTS

# Called before a synthesis whose kernels are not all compiled in the cache (a checkout or
# an install that did not compile them): the command line sets it to compile them all
# first, saying so (`linkwright.kernels.ensure_kernels`). A library caller compiles as it
# goes.
cold_start_hook: Callable[[], object] | None = None

BLOCK = 2048  # samples per seeded block
SYNTHESIS_FORMAT = "linkwright/synthesis@1"
_PFO_STREAM = 1 << 30  # a block number no sampling run reaches


class Progress(Protocol):
    """Told where a run stands: the stage, the fraction of it done (0 to 1), and what is
    known so far as keywords: ``samples`` drawn, ``removed`` ({constraint: count}),
    ``valid``, ``iteration`` and ``best_cost`` of the particle filter. Callers that show
    only a bar ignore the keywords."""

    def __call__(self, stage: str, fraction: float, /, **detail: Any) -> None: ...


@dataclass(frozen=True)
class FamilyRun:
    """One mechanism family's search: its winner (or None) and what it took.

    best: the winner; elite: the cheapest distinct valid linkages, cheapest first;
    closest_hold: of the samples the hold rule removed, the least shortfall at a key pose as
    a fraction of the crank's turn to the nearest other pose (NaN: it removed none);
    held_back: how many elite linkages the rule removed after the search; searched_again:
    whether it removed them all, and the family was searched again with the rule on every
    candidate (`_search_family`).
    """

    family: MechanismName
    topology: str
    best: Scored | None
    removed: dict[str, int]
    pfo_removed: dict[str, int]
    samples: int
    redrawn: int
    valid_before_collision: int
    valid: int
    seconds: dict[str, float]
    history: list[float]
    elite: Scored | None = None
    closest_hold: float = math.nan
    held_back: int = 0
    searched_again: bool = False


@dataclass(frozen=True)
class Candidate:
    """One of the cheapest linkages that meet the key poses, for a person to choose from.

    record: its own part of ``synthesis.json`` (mechanism, topology, cost, pose_errors,
    mean_link_mm, min_transmission_deg, layerable); stack: its depth stack with the default
    print settings, None when it has none.
    """

    linkage: Linkage
    record: dict[str, Any]
    stack: Stack | None


@dataclass(frozen=True)
class SynthesisResult:
    """The winning linkage, the runs behind it, and the ``synthesis.json`` record.

    candidates: the winner and the next cheapest distinct linkages that meet the key poses
    (``synthesize(..., candidates=n)``), cheapest first.
    """

    linkage: Linkage
    record: dict[str, Any]
    runs: tuple[FamilyRun, ...]
    # The winner's depth stack with the default print settings (None: it has none).
    stack: Stack | None = None
    candidates: tuple[Candidate, ...] = ()

    def for_candidate(self, i: int) -> SynthesisResult:
        """This result as if candidate ``i`` had won: its linkage, stack and record."""
        c = self.candidates[i]
        record = {**self.record, **c.record, "candidate": i}
        record["stack"] = _stack_summary(c.stack)
        return replace(self, linkage=c.linkage, record=record, stack=c.stack)


def _families_asked(design: Design) -> list[Family]:
    """``mechanism: auto`` asks for every type that can carry the design's bodies."""
    names = tuple(b.name for b in design.moving_bodies)
    kinds = [
        m
        for m in MECHANISMS.values()
        if design.mechanism in ("auto", m.name) and m.supports(len(names))
    ]
    return [m.family(names) for m in kinds]


def families_for(design: Design) -> list[Family]:
    """The families the search runs: those asked for that have every ground pivot the
    design locks, with its locks on them (`skipped_families` says why the others are not).
    `synthesis.design` refuses locks that leave none."""
    locks = design.pivot_locks
    return [f.with_locks(locks) for f in _families_asked(design) if f.lock_refusal(locks) is None]


def skipped_families(design: Design) -> list[dict[str, Any]]:
    """``synthesis.json``'s ``families`` entries of the families asked for that the pivot
    locks rule out, each with its reason."""
    out = []
    for family in _families_asked(design):
        reason = family.lock_refusal(design.pivot_locks)
        if reason is not None:
            out.append({"mechanism": family.name, "topology": family.topology, "skipped": reason})
    return out


def _search_family(
    problem: Problem, family: Family, jobs: int, progress: Progress | None
) -> FamilyRun:
    """The family's search, its elite held to the servo's hold rule (`holding`): the elite
    linkages the servo cannot hold at their key poses, or that collide where it lets them sag
    past an end pose, are removed. Where that removes them all, the family is searched again
    with the rule on every candidate (`Problem.hold_rule`): the filter then refines linkages
    that can be held, where the elite of a search that weighed none had none (the power
    shovel's seeds 1 and 2: none of 64 elites, 3 to 31 of the 66 to 153 valid samples). A
    search whose elite holds is what it was without the rule, bit for bit.

    The search again draws and fits the same samples (their draws are seeded, the rule is
    the last check a candidate meets), so it starts from this search's valid samples with the
    rule applied to them (`_held_samples`) rather than sampling twice."""
    sampled = _sample(problem, family, jobs, progress)
    run = _refine(problem, family, sampled, jobs, progress)
    if run.elite is None:
        return run
    checks = problem.checks(problem.design.search, problem.design.weights)
    elite = run.elite
    verdict, _ = hold_verdicts(
        problem, family, elite.cand.xy, elite.cand.phi, elite.pose_angles_rad, checks
    )
    held = np.flatnonzero(verdict == -1)
    if held.size or problem.hold_rule:
        kept = elite.take(held) if held.size else None
        return replace(
            run,
            elite=kept,
            best=kept.take(np.array([0])) if kept is not None else None,
            held_back=len(elite) - held.size,
        )
    told = _labelled(progress, "(hold rule)")
    ruled = replace(problem, hold_rule=True)
    again = _refine(ruled, family, _held_samples(ruled, family, sampled, checks), jobs, told)
    return replace(
        again,
        seconds={k: run.seconds[k] + again.seconds[k] for k in run.seconds},
        held_back=len(elite),
        searched_again=True,
    )


@dataclass(frozen=True)
class _Sampled:
    """A family's sampling (Sec. 4-5): its valid samples ``scored``, how many each
    constraint removed, the least hold shortfall among those the hold rule removed (NaN:
    none), the perturbations redrawn, and the seconds of its stages."""

    scored: Scored
    removed: dict[str, int]
    closest_hold: float
    redrawn: int
    seconds: dict[str, float]


def _sample(problem: Problem, family: Family, jobs: int, progress: Progress | None) -> _Sampled:
    """The family's samples, drawn and fitted block by block and checked (Sec. 4-5)."""
    search = problem.design.search
    checks = problem.checks(search, problem.design.weights)
    seconds = dict.fromkeys(("sampling", "defects", "collision"), 0.0)
    removed = dict.fromkeys(VERDICTS, 0)
    closest_hold = math.nan
    parts: list[Scored] = []
    redrawn = 0
    n_blocks = math.ceil(search.samples / BLOCK)
    with _Ahead(jobs) as ahead:
        # The first block's draws have nothing to run beside: drawn here, on the calling
        # thread, where a first run's compile of their kernels can be stopped by Ctrl-C.
        draws = _done(_block_draws(problem, family, 0))
        for block in range(n_blocks):
            size = min(BLOCK, search.samples - block * BLOCK)
            t0 = time.perf_counter()
            drawn = draws.result()
            if block + 1 < n_blocks:
                draws = ahead.run(_block_draws, problem, family, block + 1)
            cand, _ = fit(problem, family, drawn.first, jobs, drawn.redraws, checks)
            seconds["sampling"] += time.perf_counter() - t0
            ev = evaluate(problem, family, cand, checks, jobs)
            for name, n in ev.removed().items():
                removed[name] += n
            closest_hold = float(np.fmin(closest_hold, _least(ev.hold_fraction[ev.failed == HOLD])))
            seconds["defects"] += ev.seconds["defects"]
            seconds["collision"] += ev.seconds["collision"]
            redrawn += drawn.redrawn
            parts.append(Scored.from_evaluation(cand, ev))
            if progress is not None:
                progress(
                    f"{family.topology}: sampling",
                    (block + 1) / n_blocks,
                    samples=block * BLOCK + size,
                    removed=dict(removed),
                    valid=sum(len(part) for part in parts),
                )
    return _Sampled(Scored.concat(parts), removed, closest_hold, redrawn, seconds)


def _held_samples(problem: Problem, family: Family, sampled: _Sampled, checks: Any) -> _Sampled:
    """``sampled`` as the sampling of ``problem`` (its `Problem.hold_rule` on) would have
    found it: the hold rule is the last check `evaluate` makes, on the candidates the rest
    kept, so those are the samples that pass it, with what it removed counted. The time it
    took counts as the collision stage's, as in `evaluate`."""
    t0 = time.perf_counter()
    s = sampled.scored
    verdict, fraction = hold_verdicts(
        problem, family, s.cand.xy, s.cand.phi, s.pose_angles_rad, checks
    )
    removed = dict(sampled.removed)
    for code in verdict[verdict >= 0]:
        removed[VERDICTS[code]] += 1
    seconds = dict.fromkeys(sampled.seconds, 0.0)
    seconds["collision"] = time.perf_counter() - t0
    return _Sampled(
        s.take(np.flatnonzero(verdict == -1)),
        removed,
        _least(fraction[verdict == HOLD]),
        sampled.redrawn,
        seconds,
    )


def _refine(
    problem: Problem, family: Family, sampled: _Sampled, jobs: int, progress: Progress | None
) -> FamilyRun:
    """The particle filter and the polish (Sec. 6) of a family's valid samples."""
    search = problem.design.search
    checks = problem.checks(search, problem.design.weights)
    scored = sampled.scored
    t0 = time.perf_counter()
    rng = np.random.default_rng(
        np.random.SeedSequence([search.seed, family.mechanism.seed_code, _PFO_STREAM])
    )
    history: list[float] = []
    pfo_removed: dict[str, int] = {}
    elite: Scored | None = None
    if len(scored):

        def tick(it: int, best_cost: float) -> None:
            if progress is not None:
                progress(
                    f"{family.topology}: particle filter",
                    it / max(1, search.iterations),
                    iteration=it,
                    best_cost=best_cost,
                )

        elite, history, pfo_removed = particle_filter(
            problem, family, scored, rng, search, checks, jobs, tick
        )
        # The filter's elite clusters round its best particle; the sampled elite keeps the
        # variety, and a sample far from its poses can polish to the cheaper linkage
        # (garbage truck, 20,000 samples, seed 10: 11.75 from the filter's, 6.29 from it).
        polished = Scored.concat([elite, scored.ranked(ELITE)]).ranked(2 * ELITE)
        elite = _polish(problem, family, polished, checks, jobs)
        history.append(float(elite.total[0]))
    return FamilyRun(
        family=family.name,
        topology=family.topology,
        best=elite.take(np.array([0])) if elite is not None else None,
        removed=sampled.removed,
        pfo_removed=pfo_removed,
        samples=search.samples,
        redrawn=sampled.redrawn,
        valid_before_collision=len(scored) + sampled.removed["collision"],
        valid=len(scored),
        seconds={**sampled.seconds, "pfo": time.perf_counter() - t0},
        history=history,
        elite=elite,
        closest_hold=sampled.closest_hold,
    )


def _least(values: FloatArray) -> float:
    """The least of ``values``, NaN where there is none."""
    return float(np.min(values)) if values.size else math.nan


def _block_draws(problem: Problem, family: Family, block: int) -> Draws:
    """Sampling block ``block``'s draws, from its own seeded generator: one thread's work
    (`_Ahead` runs it beside the kernels of the block before)."""
    search = problem.design.search
    size = min(BLOCK, search.samples - block * BLOCK)
    rng = np.random.default_rng(
        np.random.SeedSequence([search.seed, family.mechanism.seed_code, block])
    )
    return draw_candidates(problem, family, rng, size, search.sigma)


class _Ahead:
    """Work started ahead on a thread of its own while the calling thread goes on, with
    more than one job; with one, run where it is asked for, when it is asked for.

    A block's draws are numpy on one thread (its seeded generator's order is the draws'
    order), while the fit and the sweep of the block before keep every job's thread busy
    in compiled code that holds no GIL: drawn ahead, the draws no longer leave the other
    cores idle, and they are the same numbers whenever they are drawn.
    """

    def __init__(self, jobs: int) -> None:
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="draws") if jobs > 1 else None

    def __enter__(self) -> _Ahead:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, work: Callable[..., Draws], *args: Any) -> Future[Draws]:
        if self._pool is not None:
            return self._pool.submit(work, *args)
        return _done(work(*args))


def _done(drawn: Draws) -> Future[Draws]:
    """``drawn`` as the result of work already done."""
    future: Future[Draws] = Future()
    future.set_result(drawn)
    return future


# How far the polish moves each elite's poses from its own to the input ones (`_polish`).
POLISH_STEPS = (0.5, 0.75, 1.0)
# An elite is fitted to the input poses by E_acc's measure where the fit to them by E_rigid
# leaves more than RIGID_MET (length changes of 1e-6 d: exact); the cheapest POSE_FIT_STARTS
# of those are.
RIGID_MET = 1e-12
POSE_FIT_STARTS = 32


def _polish(problem: Problem, family: Family, elite: Scored, checks: Any, jobs: int) -> Scored:
    """The elite, and each elite linkage fitted again to poses moved from its own towards
    the input ones: half-way, three quarters of the way, and all the way.

    A particle passes through its own, perturbed poses; fitted to the input poses from
    where it is, it moves little and meets them as closely as its type allows: exactly, for
    a four-bar through up to five poses. Moving that little can still break a hard
    constraint it only just met (most often the depth ordering); the part-way fits, closer
    to the particle, often keep it and still gain most of the accuracy. A chain's ternary
    rockers are also fitted whole to the input poses: they meet three poses exactly only
    at isolated rockers, which that fit reaches from nearby. Whichever costs least stays.
    """
    own = elite.cand.targets
    poses = np.ascontiguousarray(np.broadcast_to(problem.poses, own.shape))
    refits = []
    for t in POLISH_STEPS:
        toward = np.ascontiguousarray(own + t * (poses - own))
        refit, rigid = fit(problem, family, Candidates(elite.cand.xy, toward, elite.cand.phi), jobs)
        refits.append(refit)
    if family.staged:
        # From the elite's own joints and from each staged refit's: the isolated exact
        # rockers have small basins, and the refits start nearer some of them.
        starts = [elite.cand, *refits]
        for n, start in enumerate(starts):
            exact = Candidates(start.xy, poses, start.phi)
            refit, whole = fit(problem, family, exact, jobs, whole=True)
            refits.append(refit)
            rigid = whole if n == 0 else rigid
    # Where even the fit all the way to the input poses leaves E_rigid (more poses than the
    # type meets, or none of its exact answers near), the least E_rigid is not the least
    # pose error: the cheapest such elites are fitted to the input poses by E_acc's own
    # measure, and every linkage on the way is tried.
    missed = np.flatnonzero(rigid > RIGID_MET)[:POSE_FIT_STARTS]
    start, angles = elite.cand.take(missed), elite.pose_angles_rad[missed]
    xy, phi, _ = fit_to_poses(problem.scene, family.arrays, start.xy, start.phi, angles, jobs)
    fitted = np.ascontiguousarray(np.broadcast_to(problem.poses, (len(xy), *own.shape[1:])))
    refits.append(Candidates(xy, fitted, phi))
    refit = Candidates.concat(refits)
    # An elite that is already where its type meets the poses fits to the same linkage from
    # every step, and so do the whole fits of a chain that start there: each linkage is
    # evaluated once (its verdict is its own), and `Scored.ranked` keeps one of equals.
    refit = refit.take(distinct(refit))
    ev = evaluate(problem, family, refit, checks, jobs, below=_entry_cost(elite))
    return Scored.concat([elite, Scored.from_evaluation(refit, ev)]).ranked(ELITE)


def _entry_cost(elite: Scored) -> float:
    """The cost a refit of ``elite`` (distinct, cheapest first) must be under to be among
    the `ELITE` that `_polish` keeps: the cost of its ELITE-th entry (inf when it has
    fewer). Each of the first ELITE entries, distinct, keeps a place at or before its own in
    the ranking of the elite and its refits, and a refit of that cost or more ranks after
    them all (`Scored.ranked` sorts stably, the elite first), so no collision sweep of such a
    refit could change what is kept."""
    return float(elite.total[ELITE - 1]) if len(elite) >= ELITE else math.inf


def distinct(cand: Candidates) -> np.ndarray:
    """``(D,) int``: the first of each set of candidates alike bit for bit (joints, poses and
    guide angle), in their order."""
    n = len(cand)
    rows = np.concatenate(
        [cand.xy.reshape(n, -1), cand.targets.reshape(n, -1), cand.phi.reshape(n, 1)], axis=1
    )
    bits = np.ascontiguousarray(rows, dtype=np.float64).view(np.int64)
    _, first = np.unique(bits, axis=0, return_index=True)
    return np.sort(first)


def check_pose_gaps(design: Design, gap_mm: float) -> None:
    """`DesignError` naming the first key pose at which a moving body comes nearer than
    ``gap_mm`` (the printing gap) to a fixed body or another moving body: the motion must
    keep printed parts that far apart (`synthesis.synth.sweep`), so no linkage can."""
    import shapely

    fixed = [(b.name, shapely.Polygon(b.polygon)) for b in design.fixed_bodies]
    n_poses = len(design.moving_bodies[0].poses) if design.moving_bodies else 0
    for i in range(n_poses):
        placed = [
            (k, b.name, shapely.Polygon(b.poses[i].apply(b.polygon)))
            for k, b in enumerate(design.moving_bodies)
        ]
        for k, name, shape in placed:
            others = fixed + [(n, s) for j, n, s in placed if j < k]
            for other, obstacle in others:
                apart = shape.distance(obstacle)
                if apart < gap_mm:
                    how = "overlaps" if shape.intersects(obstacle) else f"is {apart:.2f} mm from"
                    raise DesignError(
                        "design",
                        f"moving_bodies[{k}].poses[{i}]",
                        f"at this pose {name} {how} {other}, nearer than the printing gap "
                        f"({gap_mm:g} mm) that the motion must keep between printed parts; "
                        "move them apart",
                    )


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def synthesize(
    design: Design,
    samples: int | None = None,
    seed: int | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
    candidates: int = 0,
) -> SynthesisResult:
    """The lowest-cost valid linkage for ``design`` (Sec. 4-6); `NoSolutionError` if none.

    samples, seed override ``design.search``; jobs is the number of threads (default: all
    cores). The result does not depend on jobs. ``candidates`` > 0 also returns that many
    of the cheapest distinct linkages (`DISTINCT_D`) that meet the poses, the winner first.
    """
    start = time.perf_counter()
    search = design.search
    if samples is not None:
        search = replace(search, samples=samples)
    if seed is not None:
        search = replace(search, seed=seed)
    design = replace(design, search=search)
    jobs = max(1, jobs or default_jobs())
    check_pose_gaps(design, FabParams().snapped().gap_mm)
    if cold_start_hook is not None and not jit.ready():
        cold_start_hook()
        start = time.perf_counter()  # the run's times are the run's, not the compile's
    families = families_for(design)
    problem, runs, attempts = _search_regions(make_problem(design), families, jobs, progress)
    winners = [r for r in runs if r.best is not None]
    if not winners:
        raise NoSolutionError(_no_solution_message(design, runs, attempts))
    run, linkage, swept = _pick_layerable(design, problem, families, runs, progress)
    family = _family_of(families, run)
    # The stack verify and fabricate read (stack.json): solved once, here.
    stack = _planned_stack(design, linkage, swept) if swept is not None else None
    layerable = stack is not None
    total = time.perf_counter() - start
    record = _record(design, problem, family, run, runs, jobs, total)
    record["region_enlargement"] = {"scale": problem.region_scale, "attempts": attempts}
    record["layerable"] = layerable
    record["stack"] = _stack_summary(stack)
    chosen: tuple[Candidate, ...] = ()
    if candidates > 0:
        own = _candidate_record(problem, family, run, run.best, layerable)
        winner = Candidate(linkage, own, stack)
        others = _candidates(
            design, problem, families, runs, (run.topology, linkage), candidates - 1
        )
        chosen = (winner, *others)
    return SynthesisResult(linkage, record, runs, stack, chosen)


def _search_regions(
    problem: Problem, families: list[Family], jobs: int, progress: Progress | None
) -> tuple[Problem, tuple[FamilyRun, ...], list[dict[str, Any]]]:
    """Every family's search with the joints drawn in the linkage regions, and while no
    family finds a valid candidate, again in the regions enlarged by each of
    `REGION_SCALES` in turn, as the original tools do. Returns the problem at the scale of
    the last search, its runs, and per search its scale, samples and valid candidates."""
    attempts: list[dict[str, Any]] = []
    for scale in REGION_SCALES:
        scaled = replace(problem, region_scale=scale)
        told = progress if scale == 1.0 else _labelled(progress, f"(regions {scale:g}x)")
        runs = tuple(_search_family(scaled, f, jobs, told) for f in families)
        samples, valid = sum(r.samples for r in runs), sum(r.valid for r in runs)
        attempts.append({"scale": scale, "samples": samples, "valid": valid})
        if any(r.best is not None for r in runs):
            break
    return scaled, runs, attempts


def _labelled(progress: Progress | None, label: str) -> Progress | None:
    """``progress`` with ``label`` after every stage's name."""
    if progress is None:
        return None
    tell = progress

    def labelled(stage: str, fraction: float, /, **detail: Any) -> None:
        tell(f"{stage} {label}", fraction, **detail)

    return labelled


def _stack_summary(stack: Stack | None) -> dict[str, Any] | None:
    return None if stack is None else {"layers": stack.n_layers, "servo_hub": stack.servo_hub}


# Two candidates are distinct when their mechanism types or topologies differ, or when some
# joint of one stands at least DISTINCT_D * d from the same joint of the other at the first
# pose (d: the shorter side of a body's bounding box, the least over the bodies). A tenth of
# d is about a pin's width on the bundled designs (the wall bed's d is 50 mm: 5 mm); linkages
# nearer than that look and move alike, so the next of them tells a designer nothing new.
DISTINCT_D = 0.1


def _candidates(
    design: Design,
    problem: Problem,
    families: list[Family],
    runs: tuple[FamilyRun, ...],
    winner: tuple[str, Linkage],
    n: int,
) -> list[Candidate]:
    """Up to ``n`` elite linkages besides the ``winner`` (its topology and linkage) that
    meet every key pose (`POSE_MISS_EXTENT`) and are distinct (`DISTINCT_D`) from it and
    from each other, cheapest first. Each topology the winner's is not sends its cheapest
    first; the rest of the places go to the cheapest distinct linkages of any topology."""
    apart_mm = DISTINCT_D * float(np.min(problem.d_mm))
    seen: list[tuple[str, Linkage]] = [winner]
    picked: list[tuple[float, FamilyRun, Scored, Linkage]] = []
    elites = _elites_by_cost(runs)
    for other_topologies in (True, False):
        for run, pick in elites:
            if len(picked) >= n:
                break
            shown = {topology for topology, _ in seen}
            if other_topologies and run.topology in shown:
                continue
            linkage = build_linkage(problem, _family_of(families, run), pick)
            if any(_alike(run.topology, linkage, *other, apart_mm) for other in seen):
                continue
            if np.max(_pose_miss(problem, linkage)) > POSE_MISS_EXTENT:
                continue
            seen.append((run.topology, linkage))
            picked.append((float(pick.total[0]), run, pick, linkage))
    out = []
    for _, run, pick, linkage in sorted(picked, key=lambda entry: entry[0]):
        swept = layerable_sweep(design, linkage, hubless_settings())
        stack = _planned_stack(design, linkage, swept) if swept is not None else None
        family = _family_of(families, run)
        record = _candidate_record(problem, family, run, pick, stack is not None)
        out.append(Candidate(linkage, record, stack))
    return out


def _alike(
    topology: str, linkage: Linkage, other_topology: str, other: Linkage, apart_mm: float
) -> bool:
    """Whether two linkages are one to a designer: the same topology and mechanism, and no
    joint of one ``apart_mm`` or more from the same joint of the other."""
    if topology != other_topology or linkage.joint_names != other.joint_names:
        return False
    return bool(np.max(np.linalg.norm(linkage.xy - other.xy, axis=-1)) < apart_mm)


def _elites_by_cost(runs: tuple[FamilyRun, ...]) -> list[tuple[FamilyRun, Scored]]:
    """Every family's elite linkages, one at a time, cheapest first across families."""
    entries = sorted(
        (float(run.elite.total[i]), r, i)
        for r, run in enumerate(runs)
        if run.elite is not None
        for i in range(len(run.elite))
    )
    out = []
    for _, r, i in entries:
        elite = runs[r].elite
        assert elite is not None
        out.append((runs[r], elite.take(np.array([i]))))
    return out


def _family_of(families: list[Family], run: FamilyRun) -> Family:
    return families[[f.topology for f in families].index(run.topology)]


def _planned_stack(
    design: Design, linkage: Linkage, hubless: LayeringProblem | None = None
) -> Stack | None:
    """The linkage's depth stack with the default print settings (``hubless``: its sweep
    without the servo hub, from `layerable_sweep`, not swept again); None when there is no
    ordering."""
    try:
        return plan_stack(design, linkage, hubless=hubless)
    except NoLayeringError:
        return None


def _candidate_record(
    problem: Problem, family: Family, run: FamilyRun, best: Scored | None, layerable: bool
) -> dict[str, Any]:
    """The parts of ``synthesis.json`` that belong to linkage ``best`` of ``run``'s family."""
    assert best is not None
    costs = dict(zip(COSTS, (float(c) for c in best.costs[0]), strict=True))
    return {
        "mechanism": run.family,
        "topology": run.topology,
        "cost": {**costs, "total": float(best.total[0])},
        "pose_errors": _pose_errors(problem, best),
        "mean_link_mm": float(best.costs[0, 3]) * problem.d_ref_mm / SCENE_UNITS_PER_D,
        "min_transmission_deg": float(np.degrees(best.min_transmission_rad[0])),
        "layerable": layerable,
        "outside_regions": outside_record(problem, family, best.cand.xy[0]),
    }


def _pick_layerable(
    design: Design,
    problem: Problem,
    families: list[Family],
    runs: tuple[FamilyRun, ...],
    progress: Progress | None,
) -> tuple[FamilyRun, Linkage, LayeringProblem | None]:
    """The cheapest elite linkage that meets every key pose and has a collision-free depth
    ordering (Sec. 7.2), with its layering sweep without the servo hub (`layerable_sweep`).

    The ordering is an integer program per linkage, too costly for every particle, so it
    is the last hard constraint: checked on the elites of every family in cost order. If
    none passes, the cheapest linkage that meets the poses is returned with None
    (synthesis.json says so, and `fabricate` will name the conflicting parts). A linkage
    that leaves a body farther than `POSE_MISS_EXTENT` of its extent from a key pose is no
    answer at all:
    `NoSolutionError` if every elite does.
    """
    elites = _elites_by_cost(runs)
    chosen: tuple[FamilyRun, Linkage, LayeringProblem | None] | None = None
    closest: tuple[float, str, str, int] | None = None
    for n, (run, pick) in enumerate(elites):
        linkage = build_linkage(problem, _family_of(families, run), pick)
        if progress is not None:
            progress("depth ordering", (n + 1) / len(elites))
        miss = _pose_miss(problem, linkage)
        k, pose = np.unravel_index(int(np.argmax(miss)), miss.shape)
        if miss[k, pose] > POSE_MISS_EXTENT:
            if closest is None or miss[k, pose] < closest[0]:
                closest = (float(miss[k, pose]), run.topology, problem.body_names[k], int(pose))
            continue
        if chosen is None:
            chosen = (replace(run, best=pick), linkage, None)
        swept = layerable_sweep(design, linkage, hubless_settings())
        if swept is not None:
            return replace(run, best=pick), linkage, swept
    if chosen is None:
        assert closest is not None
        raise NoSolutionError(_missed_poses_message(design, problem, runs, closest))
    return chosen


def _pose_miss(problem: Problem, linkage: Linkage) -> FloatArray:
    """``(K, N)``: how far the linkage leaves each body's outline from each key pose, as a
    fraction of the body's extent."""
    achieved = np.array(
        [[p.as_array() for p in linkage.achieved_poses[name]] for name in problem.body_names]
    )
    return problem.outline_miss_mm(achieved) / problem.scene.extent[:, None]


def _missed_poses_message(
    design: Design,
    problem: Problem,
    runs: tuple[FamilyRun, ...],
    closest: tuple[float, str, str, int],
) -> str:
    miss, family, body, pose = closest
    extent = float(problem.scene.extent[problem.body_names.index(body)])
    found = ", ".join(f"{r.topology} {r.valid}" for r in runs if r.valid)
    # How far each body turns against the one before it in the chain, over the poses.
    turn = problem.poses[:, :, 2] - problem.poses[:, :1, 2]
    against = [
        f"{problem.body_names[j]!r} turns {np.degrees(np.max(np.abs(turn[j] - turn[j - 1]))):.0f}"
        f" deg against {problem.body_names[j - 1]!r}"
        for j in range(1, len(problem.body_names))
    ]
    return (
        f"no linkage for {design.name!r} meets its key poses: of the valid linkages found "
        f"({found}), the closest leaves {body!r} {miss * extent:.0f} mm (RMS over its outline) "
        f"from its pose {pose + 1}, more than {POSE_MISS_EXTENT:g} of its extent = "
        f"{POSE_MISS_EXTENT * extent:.0f} mm ({family}{'; ' if against else ''}"
        f"{', '.join(against)}). Try more samples (--samples), larger linkage regions, poses "
        "that turn the bodies less against each other, or one design per body"
    )


def build_linkage(problem: Problem, family: Family, best: Scored) -> Linkage:
    """The `Linkage` of the first entry of ``best``, with its pose angles and achieved poses."""
    xy = best.cand.xy[0]
    angles = best.pose_angles_rad[0]
    phi = float(best.cand.phi[0])
    direction = np.array([np.cos(phi), np.sin(phi)])
    conf = solve(family.plan, xy, angles, direction if family.has_slider else None)
    first = problem.poses[:, 0]
    achieved = body_poses(family.plan, conf.joints, first, xy)[0]  # (N, K, 3)
    poses = {
        name: tuple(Pose.from_array(achieved[i, k]) for i in range(achieved.shape[0]))
        for k, name in enumerate(problem.body_names)
    }
    lo, hi = best.stroke_mm[0]
    return family.linkage(xy, phi, (float(lo), float(hi)), np.degrees(angles), poses)


def _versions() -> dict[str, str]:
    from linkwright import __version__

    return {
        "linkwright": __version__,
        "numpy": np.__version__,
        "numba": jit.numba_version(),
        "python": platform.python_version(),
    }


def _run_record(run: FamilyRun) -> dict[str, Any]:
    out: dict[str, Any] = {
        "mechanism": run.family,
        "topology": run.topology,
        "counts": {
            "samples": run.samples,
            "valid_before_collision": run.valid_before_collision,
            "valid": run.valid,
            "perturbations_redrawn": run.redrawn,
        },
        "rejected": run.removed,
        "pfo_rejected": run.pfo_removed,
        "times_s": {k: round(v, 4) for k, v in run.seconds.items()},
        "best_cost_per_iteration": [round(c, 6) for c in run.history],
    }
    if run.best is not None:
        out["cost"] = float(run.best.total[0])
    return out


def _record(
    design: Design,
    problem: Problem,
    family: Family,
    run: FamilyRun,
    runs: tuple[FamilyRun, ...],
    jobs: int,
    total_s: float,
) -> dict[str, Any]:
    assert run.best is not None
    times = {k: 0.0 for k in ("sampling", "defects", "collision", "pfo")}
    for r in runs:
        for k in times:
            times[k] += r.seconds[k]
    own = _candidate_record(problem, family, run, run.best, layerable=False)  # synthesize sets it
    return {
        "format": SYNTHESIS_FORMAT,
        "design": design.name,
        "mechanism": run.family,
        "topology": run.topology,
        "times_s": {**{k: round(v, 4) for k, v in times.items()}, "total": round(total_s, 4)},
        "counts": {
            "samples": sum(r.samples for r in runs),
            "valid_before_collision": sum(r.valid_before_collision for r in runs),
            "valid": sum(r.valid for r in runs),
        },
        "rejected": {name: sum(r.removed[name] for r in runs) for name in VERDICTS},
        "hold": _hold_record(runs),
        "cost": own["cost"],
        "cost_units": (
            f"lengths in units of d / {SCENE_UNITS_PER_D:g} (the paper's scene units), E_acc's "
            f"in d / {ACCURACY_UNITS_PER_D:g}; d the shorter side of the body's bounding box"
        ),
        "pose_errors": own["pose_errors"],
        "mean_link_mm": own["mean_link_mm"],
        "min_transmission_deg": own["min_transmission_deg"],
        "min_transmission_bound_deg": design.search.min_transmission_deg,
        "outside_regions": own["outside_regions"],
        "search": {
            "samples": design.search.samples,
            "sigma": design.search.sigma,
            "particles": design.search.particles,
            "iterations": design.search.iterations,
            "step_deg": design.search.step_deg,
        },
        "d_mm": {n: float(d) for n, d in zip(problem.body_names, problem.d_mm, strict=True)},
        "families": [_run_record(r) for r in runs] + skipped_families(design),
        "pivot_locks": [lock.to_json() for lock in design.pivot_locks],
        "jobs": jobs,
        "seed": design.search.seed,
        "versions": _versions(),
    }


def _hold_record(runs: tuple[FamilyRun, ...]) -> dict[str, Any]:
    """What the hold rule (`synthesis.synth.holding`) took: how many elite linkages it
    removed after the search, the families it searched again with the rule on every
    candidate, and how many samples and particle filter proposals it removed there; its
    tolerance and the servo's gain."""
    return {
        "elites_rejected": sum(r.held_back for r in runs),
        "searched_again": [r.topology for r in runs if r.searched_again],
        "rejected": sum(r.removed["hold"] for r in runs),
        "pfo_rejected": sum(r.pfo_removed.get("hold", 0) for r in runs),
        "tolerance": hold.HOLD_TOL,
        "gain_Nm_per_rad": hold.POSITION_GAIN_NM_PER_RAD,
    }


def _pose_errors(problem: Problem, best: Scored) -> dict[str, list[dict[str, float]]]:
    """Per body and key pose: how far the winner leaves the body's frame origin [mm] and
    how far it turns it [deg] from the input pose."""
    error = best.pose_error[0]  # (K, N, 2)
    return {
        name: [
            {"position_mm": float(e[0]), "angle_deg": float(np.degrees(abs(e[1])))}
            for e in error[k]
        ]
        for k, name in enumerate(problem.body_names)
    }


# What to relax when a constraint removed the candidates that got furthest (the last, in
# `VERDICTS` order, that removed any).
_RELAX = {
    "degenerate": "larger linkage regions, the fitted joints crowd together",
    "order": "poses spread more evenly along the motion",
    "circuit": "fewer poses, or poses that ask less of one linkage",
    "branch": "fewer poses, or poses that ask less of one linkage",
    "assembly": "larger linkage regions, the loops cannot close between poses",
    "reach": "larger linkage regions, the linkage is on another branch",
    "transmission": "a lower search.min_transmission_deg, or larger linkage regions",
    "collision": "more room between the bodies, the fixed bodies and the avoid regions "
    "along the motion, not only at the poses, or linkage regions away from them",
    "layering": "linkage regions that let the links spread apart, so that a depth "
    "ordering keeps them from colliding",
    "hold": "key poses farther apart along the motion, so that the crank turns more between "
    "them, lighter (smaller) bodies, or linkage regions that give the crank a longer lever",
}


def _no_solution_message(
    design: Design, runs: tuple[FamilyRun, ...], attempts: list[dict[str, Any]]
) -> str:
    parts = []
    removed = dict.fromkeys(VERDICTS, 0)
    for r in runs:
        counts = ", ".join(f"{name} {n}" for name, n in r.removed.items() if n)
        parts.append(f"{r.topology}: {r.samples} samples, removed by {counts or 'nothing'}")
        for name, n in r.removed.items():
            removed[name] += n
    # The last two constraints that removed any: those the candidates that got furthest met.
    late = [name for name in VERDICTS if removed[name]][-2:][::-1]
    if late:
        relax = "; ".join(f"{name}: {_RELAX[name]}" for name in late)
        advice = f"the candidates that got furthest failed {' and, before it, '.join(late)}"
        advice += f" (to relax {relax}); or try more samples (--samples)"
    else:
        advice = "try more samples (--samples)"
    closest = _least(np.array([r.closest_hold for r in runs if np.isfinite(r.closest_hold)]))
    if removed["hold"] and math.isfinite(closest):
        advice = (
            f"the hold rule removed {removed['hold']}: the servo's position loop "
            f"({hold.POSITION_GAIN_NM_PER_RAD:g} N m/rad) would stand short of a key pose by more "
            f"than {100 * hold.HOLD_TOL:g}% of the crank's turn to the nearest other pose, the "
            f"closest by {100 * closest:.0f}%; " + advice
        )
    scales = [f"{a['scale']:g}x" for a in attempts[1:]]
    enlarged = (
        f", nor with the linkage regions enlarged {' and then '.join(scales)} about their "
        "centres, as the original tools enlarge them"
        if scales
        else ""
    )
    return f"no valid linkage for {design.name!r}{enlarged} ({'; '.join(parts)}); {advice}"
