"""The fast local stage: batched multistart least squares over the 8 defining parameters.

Beyond the paper (issue 8): thousands of random crank-rocker four-bars are
aligned to the curve by its arc-length moments, ranked by a cheap Hausdorff
proxy, and the best few hundred are refined together by Levenberg-Marquardt on
point-to-curve residuals with closest-point correspondences (both directions,
so the coupler curve neither misses part of the input nor overshoots it). The
Grashof constraints with the security constant are penalties, so answers lie
in the global model's search space and can warm-start it.
All arrays are in the normalised frame of `synthesis.path.curve.Frame`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.constraints import (
    Scorer,
    link_lengths,
    nearest_approach,
    span_violation,
    violations,
)
from linkwright.synthesis.path.curve import resample_closed
from linkwright.synthesis.path.fourbar import (
    N_GENERAL,
    N_PARAMS,
    SECURITY,
    coupler_points,
    grashof_margins,
)
from linkwright.synthesis.path.metric import q_batch, squared_distances
from linkwright.synthesis.path.task import Task

# Bounds of the model's search space (Table 1): coordinates, lengths, w = CE/CD.
COORD_BOUND = 10.0
LENGTH_BOUND = 10.0
W_BOUND = 5.0
# Weight of the Grashof penalty residuals against the curve residuals (units of length).
_PENALTY = 3.0
# Weight of a task's hinge residuals (a target's miss beyond its tolerance, a pivot outside
# the anchor region, a length outside its bounds) against the curve residuals.
_TASK_PENALTY = 10.0
# Weight of the tangential part of a point-to-point residual: small, because nearest
# sample correspondences are only as good as the sampling along the curve.
_TANGENTIAL = 0.3
# Starts ranked at once by the proxy (a batch of a few MB).
_CHUNK = 512


@dataclass(frozen=True, slots=True)
class LocalSettings:
    """How hard the local stage searches.

    starts: random four-bars per round; refine: how many of the best are refined
    by LM; iterations: LM iterations per round; angles / targets: crank angles
    and curve points in the residuals; security: Grashof constant s (normalised units).
    """

    starts: int = 3000
    refine: int = 128
    iterations: int = 25
    angles: int = 72
    targets: int = 72
    seed: int = 0
    security: float = SECURITY
    general: bool = False  # the general four-bar (9 parameters) instead of the collinear
    # The best few of each round are refined again on the L_p norm of the distances
    # (``power`` p; 2 or less: not at all), for ``polish_iterations`` LM iterations.
    power: float = 8.0
    polish_iterations: int = 15


@dataclass(frozen=True)
class LocalResult:
    """The best four-bar: ``params`` ``(8,)`` (``(9,)`` general), ``branch`` +-1, ``q`` [%]
    on the dense curve (for a task of targets only, its worst error relative to
    tolerance), ``violation`` of the task's constraints (0: all met; see `Scorer`)."""

    params: FloatArray
    branch: int
    q: float
    rounds: int
    evaluated: int
    violation: float = 0.0

    @property
    def merit(self) -> tuple[float, float]:
        return (self.violation, self.q)


def random_fourbars(
    rng: np.random.Generator, n: int, security: float = SECURITY, general: bool = False
) -> tuple[FloatArray, NDArray[np.int64]]:
    """``(n, 8)`` params and ``(n,)`` branches of crank-rockers with A at 0, B on +x, AC = 1.

    Lengths are log-uniform in [1, 8] AC and w = CE/CD uniform in [0, 3.5]: the
    coupler curves of the model's search space up to a similarity. ``general``: ``(n, 9)``,
    half of them with E off the line C-D by CE_normal / CD uniform in [-1.5, 1.5].
    """
    out: list[FloatArray] = []
    have = 0
    while have < n:
        m = 3 * (n - have) + 16
        ab, bd, cd = np.exp(rng.uniform(0.0, np.log(8.0), (3, m)))
        w = rng.uniform(0.0, 3.5, m)
        p = np.zeros((m, N_GENERAL if general else N_PARAMS))
        p[:, 2], p[:, 4], p[:, 5], p[:, 6], p[:, 7] = ab, 1.0, bd, cd, w * cd
        if general:
            # Half start on the line C-D, where the collinear search starts: the general
            # search then covers the collinear one and moves E off the line where it pays.
            off = rng.uniform(-1.5, 1.5, m) * (rng.random(m) < 0.5)
            p[:, 8] = off * cd
        ok = np.all(grashof_margins(p, security) > 0.0, axis=1)
        out.append(p[ok])
        have += int(ok.sum())
    params = np.concatenate(out)[:n]
    return params, rng.choice(np.array([-1, 1], dtype=np.int64), n)


def _moments(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Arc-length weighted centroid ``(S, 2)``, RMS radius ``(S,)``, principal angle ``(S,)``.

    points: ``(S, A, 2)`` closed polylines. Weighting by segment length makes the
    moments those of the curve, not of where the crank angles put its points.
    """
    nxt = np.roll(points, -1, axis=1)
    mid = 0.5 * (points + nxt)
    length = np.hypot(*(nxt - points).transpose(2, 0, 1)) + 1e-12
    weight = length / length.sum(axis=1, keepdims=True)
    centre = np.einsum("sa,sak->sk", weight, mid)
    rel = mid - centre[:, None]
    sxx = np.einsum("sa,sa->s", weight, rel[..., 0] ** 2)
    syy = np.einsum("sa,sa->s", weight, rel[..., 1] ** 2)
    sxy = np.einsum("sa,sa->s", weight, rel[..., 0] * rel[..., 1])
    return centre, np.sqrt(sxx + syy), 0.5 * np.arctan2(2.0 * sxy, sxx - syy)


def _similarity(
    params: FloatArray,
    centre_from: FloatArray,
    centre_to: FloatArray,
    scale: FloatArray,
    angle: FloatArray,
) -> FloatArray:
    """``(S, 8|9)``: x -> centre_to + scale R(angle) (x - centre_from) applied to each
    four-bar (E's place on the coupler turns with it)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = params.copy()
    for i in (0, 2):
        rel = params[:, i : i + 2] - centre_from
        out[:, i] = centre_to[:, 0] + scale * (c[:, 0] * rel[:, 0] - s[:, 0] * rel[:, 1])
        out[:, i + 1] = centre_to[:, 1] + scale * (s[:, 0] * rel[:, 0] + c[:, 0] * rel[:, 1])
    out[:, 4:] *= scale[:, None]
    return out


def align_to(
    params: FloatArray, branch: NDArray[np.int64], target: FloatArray, angles: FloatArray
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Each four-bar moved, scaled and turned 4 ways onto the target's moments: ``(4S, 8|9)``."""
    curves = coupler_points(params, branch, angles).E
    c_e, r_e, a_e = _moments(curves)
    c_t, r_t, a_t = _moments(target[None])
    scale = r_t[0] / np.maximum(r_e, 1e-12)
    outs = []
    for quarter in range(4):
        angle = a_t[0] - a_e + quarter * np.pi / 2
        outs.append(_similarity(params, c_e, np.broadcast_to(c_t, c_e.shape), scale, angle))
    return np.concatenate(outs), np.tile(branch, 4)


def anchored(params: FloatArray, rng: np.random.Generator, task: Task) -> FloatArray:
    """Four-bars from `random_fourbars` (A at 0, B on +x) moved, turned and scaled so their
    pivots land on points drawn uniformly in the task's anchor region."""
    assert task.anchor_region is not None
    region = task.anchor_region
    lo, hi = region.min(axis=0), region.max(axis=0)
    normal, c = task.half_planes()
    n = params.shape[0]
    pivots = np.zeros((0, 2))
    while len(pivots) < 2 * n:  # rejection sampling from the region's box
        draw = rng.uniform(lo, hi, (4 * n + 16, 2))
        pivots = np.vstack([pivots, draw[np.all(draw @ normal.T <= c, axis=1)]])
    a, b = pivots[:n], pivots[n : 2 * n]
    ab = np.maximum(np.hypot(params[:, 2], params[:, 3]), 1e-12)
    scale = np.maximum(np.hypot(*(b - a).T), 1e-6 * float(np.max(hi - lo))) / ab
    angle = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
    return _similarity(params, np.zeros((n, 2)), a, scale, angle)


def clip_to_space(params: FloatArray, task: Task | None = None) -> FloatArray:
    """Clip to Table 1's box: |coordinates| <= 10, lengths in (0, 10], CE <= 5 CD; and
    for the general four-bar |CE_normal| <= 5 CD too. A task's anchor region replaces the
    coordinates' box by its own, as in the global model."""
    p = params.copy()
    if task is not None and task.has("anchor_region"):
        assert task.anchor_region is not None
        lo, hi = task.anchor_region.min(axis=0), task.anchor_region.max(axis=0)
        p[:, 0:4] = np.clip(p[:, 0:4], np.tile(lo, 2), np.tile(hi, 2))
    else:
        p[:, 0:4] = np.clip(p[:, 0:4], -COORD_BOUND, COORD_BOUND)
    p[:, 4:7] = np.clip(p[:, 4:7], 1e-3, LENGTH_BOUND)
    reach = np.minimum(LENGTH_BOUND, W_BOUND * p[:, 6])
    p[:, 7] = np.clip(p[:, 7], 0.0, reach)
    if p.shape[1] == N_GENERAL:
        p[:, 8] = np.clip(p[:, 8], -reach, reach)
    return p


def _normals(points: FloatArray) -> FloatArray:
    """``(..., A, 2)`` unit normals of closed polylines ``(..., A, 2)`` (central differences)."""
    tangent = np.roll(points, -1, axis=-2) - np.roll(points, 1, axis=-2)
    norm = np.hypot(tangent[..., 0], tangent[..., 1])[..., None] + 1e-12
    return np.stack([-tangent[..., 1], tangent[..., 0]], -1) / norm


@dataclass(frozen=True)
class _Match:
    """Closest-sample correspondences of a batch, fixed during one LM step.

    nearest_e: ``(S, M)`` coupler sample nearest each target point; nearest_t:
    ``(S, A)`` target point nearest each coupler sample; normal_e: ``(S, M, 2)``
    coupler normals at nearest_e; normal_t: ``(S, A, 2)`` target normals at nearest_t;
    task_angle: ``(S, m)`` the crank angle of E's nearest approach to each task target
    (by the envelope theorem, the distance at that fixed angle has the gradient of the
    nearest distance).
    """

    nearest_e: NDArray[np.intp]
    nearest_t: NDArray[np.intp]
    normal_e: FloatArray
    normal_t: FloatArray
    task_angle: FloatArray
    scale: FloatArray  # (S,) the largest distance at matching: the L_p residuals' unit

    def repeat(self, k: int) -> _Match:
        """Each four-bar's correspondences ``k`` times over (for the shifted copies)."""
        return _Match(*(np.repeat(getattr(self, f.name), k, axis=0) for f in fields(self)))


class _Problem:
    """Residuals of S four-bars against one target curve (``target`` ``(M, 2)``, or None
    for a task of targets only) and a task's hinge penalties: ``(S, R)``."""

    def __init__(
        self,
        target: FloatArray | None,
        n_angles: int,
        security: float,
        task: Task | None = None,
        power: float = 2.0,
    ) -> None:
        self.target = target
        self.target_normals = None if target is None else _normals(target)
        self.angles = np.linspace(0.0, 2.0 * np.pi, n_angles, endpoint=False)
        self.security = security
        self.task = task
        self.power = power
        kept = [] if task is None else [t for _, t in task.active_targets()]
        self.task_points = np.array([t.point for t in kept]).reshape(-1, 2)
        tol = np.array([t.tolerance for t in kept])
        self.task_tol = tol
        # For targets only, each error counts relative to its tolerance, in units of
        # the smallest tolerance (so it is a length, comparable with the penalties).
        self.task_weight = tol.min() / tol if tol.size else tol

    def coupler(self, params: FloatArray, branch: NDArray[np.int64]) -> FloatArray:
        return coupler_points(params, branch, self.angles).E

    def match(self, e: FloatArray, params: FloatArray, branch: NDArray[np.int64]) -> _Match:
        s = e.shape[0]
        if self.task_points.size:
            task_angle = nearest_approach(params, branch, self.task_points, 360).angle
        else:
            task_angle = np.zeros((s, 0))
        if self.target is None:
            empty = np.zeros((s, 0), dtype=np.intp)
            return _Match(
                empty, empty, np.zeros((s, 0, 2)), np.zeros((s, 0, 2)), task_angle, np.ones(s)
            )
        assert self.target_normals is not None
        d2 = squared_distances(e, self.target)  # (S, A, M)
        nearest_e = np.argmin(d2, axis=1)
        nearest_t = np.argmin(d2, axis=2)
        normal_e = np.take_along_axis(_normals(e), nearest_e[..., None], axis=1)
        scale = np.ones(s)
        if self.power > 2.0:  # the largest distance either way, at the nearest samples
            d2_e = np.take_along_axis(d2, nearest_e[:, None, :], axis=1)[:, 0]
            d2_t = np.take_along_axis(d2, nearest_t[:, :, None], axis=2)[..., 0]
            scale = np.maximum(np.sqrt(np.maximum(d2_e.max(axis=1), d2_t.max(axis=1))), 1e-9)
        return _Match(
            nearest_e, nearest_t, normal_e, self.target_normals[nearest_t], task_angle, scale
        )

    def residuals(
        self, params: FloatArray, branch: NDArray[np.int64], e: FloatArray, m: _Match
    ) -> FloatArray:
        # Under a task, Grashof outweighs the task's penalties: a four-bar that cannot turn
        # its crank is no answer, one that misses a bound is one (with its slack reported).
        weight = _PENALTY if self.task is None else 3.0 * _TASK_PENALTY
        penalty = weight * np.minimum(grashof_margins(params, self.security), 0.0)
        task_parts = [] if self.task is None else self._task_residuals(params, branch, m)
        if self.target is None:
            return np.concatenate([*task_parts, penalty], axis=1)
        n_t, n_a = self.target.shape[0], self.angles.size
        # Target -> coupler: each input point to the coupler curve near its closest sample.
        diff1 = np.take_along_axis(e, m.nearest_e[..., None], axis=1) - self.target[None]
        # Coupler -> target: each coupler sample to the input curve.
        diff2 = e - self.target[m.nearest_t]
        parts = []
        for diff, normal, count in ((diff1, m.normal_e, n_t), (diff2, m.normal_t, n_a)):
            along_n = np.sum(diff * normal, axis=-1)
            tangent = diff - along_n[..., None] * normal
            across = _TANGENTIAL * np.sum(tangent * normal[..., ::-1] * [-1, 1], -1)
            if self.power > 2.0:
                # The L_p norm of the distances (sum |d|^p as a sum of squares): as p grows
                # it tends to the largest distance, the Hausdorff distance Q measures.
                d = np.hypot(diff[..., 0], diff[..., 1])
                grow = (d / m.scale[:, None]) ** (0.5 * self.power - 1.0)
                along_n, across = along_n * grow, across * grow
            parts.append(along_n / np.sqrt(count))
            parts.append(across / np.sqrt(count))
        return np.concatenate([*parts, *task_parts, penalty], axis=1)

    def _task_residuals(
        self, params: FloatArray, branch: NDArray[np.int64], m: _Match
    ) -> list[FloatArray]:
        """The task's residuals: each target's error (targets only: all of it, relative to
        tolerance; on a curve: the part beyond tolerance), the pivots' and lengths'
        hinges. The order has none: the scorer tests it."""
        task = self.task
        assert task is not None
        parts: list[FloatArray] = []
        if self.task_points.size:
            e = coupler_points(params, branch, m.task_angle).E  # (S, m, 2)
            diff = e - self.task_points[None]
            if self.target is None:
                parts.append((diff * self.task_weight[None, :, None]).reshape(len(params), -1))
            else:
                d = np.hypot(diff[..., 0], diff[..., 1])
                beyond = np.maximum(1.0 - self.task_tol / np.maximum(d, 1e-300), 0.0)
                parts.append(_TASK_PENALTY * (diff * beyond[..., None]).reshape(len(params), -1))
        if task.has("anchor_region"):
            normal, c = task.half_planes()
            for pivot in (params[:, 0:2], params[:, 2:4]):
                parts.append(_TASK_PENALTY * np.maximum(pivot @ normal.T - c, 0.0))
        lengths = link_lengths(params)
        if task.has("link_mm"):
            assert task.link is not None
            lo, hi = task.link
            parts.append(_TASK_PENALTY * np.maximum(lo - lengths[:, 1:4], 0.0))
            parts.append(_TASK_PENALTY * np.maximum(lengths[:, 1:5] - hi, 0.0))
        if task.has("frame_mm"):
            assert task.frame is not None
            parts.append(_TASK_PENALTY * span_violation(lengths[:, :1], task.frame)[:, None])
        return parts

    def cost(self, params: FloatArray, branch: NDArray[np.int64]) -> FloatArray:
        e = self.coupler(params, branch)
        r = self.residuals(params, branch, e, self.match(e, params, branch))
        return np.sum(r * r, axis=1)


def refine(
    params: FloatArray,
    branch: NDArray[np.int64],
    target: FloatArray | None,
    iterations: int,
    n_angles: int = 72,
    security: float = SECURITY,
    deadline: float = np.inf,
    task: Task | None = None,
    power: float = 2.0,
) -> tuple[FloatArray, FloatArray]:
    """Levenberg-Marquardt on S four-bars at once; returns params ``(S, P)`` and costs ``(S,)``.

    P is 8 (collinear) or 9 (general). The Jacobian is by forward differences at fixed
    correspondences: one batched coupler evaluation of (P + 1) S four-bars per iteration.
    """
    prob = _Problem(target, n_angles, security, task, power)
    p = clip_to_space(params, task)
    n, dim = p.shape
    cost = prob.cost(p, branch)
    mu = np.full(n, 1e-2)
    eye = np.eye(dim)
    for _ in range(iterations):
        if time.monotonic() > deadline:
            break
        e = prob.coupler(p, branch)
        m = prob.match(e, p, branch)
        r0 = prob.residuals(p, branch, e, m)
        h = 1e-6 * np.maximum(1.0, np.abs(p))  # (S, P)
        shifted = p[:, None, :] + h[:, :, None] * eye[None]  # (S, P, P)
        flat = shifted.reshape(-1, dim)
        br = np.repeat(branch, dim)
        e_h = prob.coupler(flat, br)
        r_h = prob.residuals(flat, br, e_h, m.repeat(dim)).reshape(n, dim, -1)
        jac = (r_h - r0[:, None, :]) / h[:, :, None]  # (S, P, R): rows are d r / d p_i
        hess = jac @ jac.transpose(0, 2, 1)
        grad = jac @ r0[..., None]
        damp = mu[:, None, None] * (hess * eye + 1e-9 * eye)
        step = -np.linalg.solve(hess + damp, grad)[..., 0]
        trial = clip_to_space(p + step, task)
        trial_cost = prob.cost(trial, branch)
        better = trial_cost < cost
        p[better] = trial[better]
        cost[better] = trial_cost[better]
        mu = np.clip(np.where(better, mu / 3.0, mu * 4.0), 1e-7, 1e7)
    return p, cost


def local_search(
    target_points: ArrayLike,
    settings: LocalSettings = LocalSettings(),
    time_limit_s: float = 5.0,
    threshold_q: float = 0.0,
    seed_params: ArrayLike | None = None,
    seed_branch: ArrayLike | None = None,
    on_better: Callable[[LocalResult], None] | None = None,
    task: Task | None = None,
) -> LocalResult:
    """Multistart rounds until ``time_limit_s`` or Q < ``threshold_q``; the best four-bar.

    target_points: ``(P, 2)`` the closed curve, normalised frame (``(0, 2)`` for a task
    of targets only). ``seed_params`` ``(K, 8)`` / ``seed_branch`` ``(K,)``: extra starts
    (a global answer to polish); for the general four-bar, collinear seeds start with E on
    the line C-D. ``on_better(result)`` is called each round the best four-bar
    improves. ``task`` (normalised frame): its constraints are penalties, and four-bars
    rank by (violation, Q) (`constraints.Scorer`); the search stops early only once every
    constraint is met (and, on a curve, Q is below the threshold).
    """
    dim = N_GENERAL if settings.general else N_PARAMS
    start = time.monotonic()
    deadline = start + time_limit_s
    pts = np.asarray(target_points, dtype=np.float64).reshape(-1, 2)
    traced = pts.shape[0] > 0
    if traced:
        dense: FloatArray | None = resample_closed(pts, 1024)
        shape = resample_closed(pts, settings.targets)
        target: FloatArray | None = shape
    else:
        # Targets only: the starts are aligned to the closed polygon through them.
        assert task is not None and task.targets
        dense = target = None
        shape = resample_closed(_outline(task), settings.targets)
    scorer = Scorer(dense, task)
    angles = np.linspace(0.0, 2.0 * np.pi, settings.angles, endpoint=False)
    rng = np.random.default_rng(settings.seed)
    best: LocalResult | None = None
    fallback: tuple[FloatArray, int] | None = None
    rounds = evaluated = 0
    while True:
        params, branch = random_fourbars(rng, settings.starts, settings.security, settings.general)
        params, branch = align_to(params, branch, shape, angles)
        if task is not None and task.has("anchor_region"):
            # An anchor region far from where aligned four-bars put their pivots: as many
            # starts again with their pivots drawn inside it, their shapes at random.
            more, more_branch = random_fourbars(
                rng, 4 * settings.starts, settings.security, settings.general
            )
            params = np.vstack([params, anchored(more, rng, task)])
            branch = np.concatenate([branch, more_branch])
        # Ranked before clipping into the task's anchor box: clipping an aligned four-bar's
        # pivots would spoil its curve, while the ranking (with the task's violations)
        # puts first the ones that both fit the curve and have their pivots in place.
        params = clip_to_space(params)
        # Ranking all the starts takes most of a round (0.5 s on 2 cores): past the
        # deadline, the first round refines the starts ranked so far, a later one ends.
        proxy = np.full(params.shape[0], np.inf)
        for i in range(0, params.shape[0], _CHUNK):
            if i and time.monotonic() > deadline:
                break
            proxy[i : i + _CHUNK] = _proxy(
                params[i : i + _CHUNK], branch[i : i + _CHUNK], target, angles, task
            )
        if best is not None and time.monotonic() > deadline:
            break
        keep = np.argsort(proxy)[: settings.refine]
        params, branch = clip_to_space(params[keep], task), branch[keep]
        if best is None and fallback is None:
            # The best start that turns its crank, in case a task's penalties pull every
            # refined four-bar out of Grashof: an answer to report the misses of.
            turns = np.flatnonzero(np.all(grashof_margins(params, 0.0) > 0, axis=1))
            if turns.size:
                fallback = (params[turns[0]].copy(), int(branch[turns[0]]))
        if best is not None:
            # Later rounds also restart from jittered copies of the best so far.
            jitter = best.params + rng.normal(0.0, 0.05, (16, dim))
            params = np.vstack([params, best.params[None], jitter])
            branch = np.concatenate([branch, np.full(17, best.branch)])
        if seed_params is not None and seed_branch is not None:
            seeds = np.atleast_2d(np.asarray(seed_params, dtype=np.float64))
            if seeds.shape[1] < dim:
                seeds = np.hstack([seeds, np.zeros((seeds.shape[0], dim - seeds.shape[1]))])
            params = np.vstack([params, seeds[:, :dim]])
            branch = np.concatenate([branch, np.asarray(seed_branch, dtype=np.int64)])
        evaluated += params.shape[0]
        params, cost = refine(
            params,
            branch,
            target,
            settings.iterations,
            settings.angles,
            settings.security,
            deadline,
            task,
        )
        rounds += 1
        feasible = np.all(grashof_margins(params, settings.security) >= -1e-9, axis=1)
        order = np.argsort(np.where(feasible, cost, np.inf))[:8]
        order = order[feasible[order]]
        params, branch = params[order], branch[order]
        if settings.power > 2.0 and traced and len(order):
            # Q is the largest distance, least squares the mean: the best few again, on
            # the L_p norm, which leans on the farthest points; both versions are scored.
            minimax, _ = refine(
                params, branch, target, settings.polish_iterations, settings.angles,
                settings.security, deadline, task, settings.power,
            )  # fmt: skip
            ok = np.all(grashof_margins(minimax, settings.security) >= -1e-9, axis=1)
            params = np.vstack([params, minimax[ok]])
            branch = np.concatenate([branch, branch[ok]])
        for i in range(len(params)):
            merit = scorer.merit(params[i], int(branch[i]))
            if best is None or merit < best.merit:
                best = LocalResult(
                    params[i].copy(), int(branch[i]), merit[1], rounds, evaluated, merit[0]
                )
                if on_better is not None:
                    on_better(best)
        if best is not None:
            best = LocalResult(best.params, best.branch, best.q, rounds, evaluated, best.violation)
        if time.monotonic() > deadline or (
            best is not None and scorer.met(best.merit, threshold_q)
        ):
            break
    if best is None and fallback is not None:
        merit, b = scorer.best_branch(fallback[0])
        if merit[0] < np.inf:
            best = LocalResult(fallback[0], b, merit[1], rounds, evaluated, merit[0])
    if best is None:
        raise NoSolutionError(
            "path: no four-bar that turns its crank (Grashof, with the security margin) "
            "was found" + (": the task's bounds may leave none; relax them" if task else "")
        )
    return best


def _outline(task: Task) -> FloatArray:
    """``(m, 2)``: a closed polygon through the task's targets, in order (with fewer than
    3, a small square round them, so the moments have a size)."""
    pts = np.array([t.point for t in task.targets])
    if len(pts) >= 3:
        return pts
    centre = pts.mean(axis=0)
    r = max(float(np.max(np.ptp(pts, axis=0))) / 2.0, 10.0 * max(t.tolerance for t in task.targets))
    return centre + r * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def _proxy(
    params: FloatArray,
    branch: NDArray[np.int64],
    target: FloatArray | None,
    angles: FloatArray,
    task: Task | None,
) -> FloatArray:
    """``(S,)``: a cheap rank of starts: Q against the curve at half the angles, plus the
    task's violation (targets only: the worst error relative to tolerance too)."""
    out = np.zeros(params.shape[0])
    if target is not None:
        out += q_batch(target[::2], coupler_points(params, branch, angles[::2]).E)
    if task is not None:
        kept = task.active_targets()
        approach = None
        if kept:
            approach = nearest_approach(params, branch, np.array([t.point for _, t in kept]), 90)
        _, v = violations(task, params, branch, approach)
        out += 100.0 * v.sum(axis=1)
        if target is None and approach is not None:
            tol = np.array([t.tolerance for _, t in kept])
            out += np.max(approach.distance / tol, axis=1)
    return out
