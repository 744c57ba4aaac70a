"""Batched position kinematics of a `Linkage`, dyad by dyad.

`compile_plan` turns the linkage graph into a fixed sequence of steps (the
crank, circle-circle dyads, the circle-line slider, rigid placements: the
symbolic reconstruction of the multi-pose paper's Sec. 8); `solve` runs it for
S candidates of one topology at A crank angles at once, as numpy over the
whole batch, in chunks so memory stays bounded.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.errors import LinkageError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.linkage import Linkage

StepKind = Literal["crank", "dyad", "slider", "rigid"]
T = TypeVar("T")

# Elements per (S_chunk, A) work array: about 2 MB of float64, small enough for
# the ~25 temporaries of a dyad to stay near the caches, large enough that
# numpy's per-call overhead is negligible.
_CHUNK_ELEMENTS = 1 << 18


@dataclass(frozen=True, slots=True)
class Step:
    """Solve joint ``joint`` from already-known joints.

    - ``crank``: ``joint`` = ground ``a`` + |tip - ground| (cos t, sin t).
    - ``dyad``: ``joint`` at fixed distances from ``a`` and ``b`` (two links);
      the branch is the sign of cross(b - a, joint - a) at the first pose.
    - ``slider``: ``joint`` on its guide line at fixed distance from ``a``; the
      branch is the side of the foot of ``a`` on the line at the first pose.
    - ``rigid``: ``joint`` on a link whose joints ``a`` and ``b`` are known.
    """

    kind: StepKind
    joint: int
    a: int
    b: int = -1


@dataclass(frozen=True)
class KinematicPlan:
    """The solve order of one topology; it holds indices only, never coordinates.

    ``loops`` lists, for each dyad or slider step, the index of the joint it
    solves: the transmission angle of that loop is measured there.
    ``bodies`` maps a body name to the two joints of its link that fix its
    rotation.
    """

    joint_names: tuple[str, ...]
    steps: tuple[Step, ...]
    loops: tuple[int, ...]
    bodies: dict[str, tuple[int, int]]
    slider_joint: int  # -1 without a slider

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def loop_names(self) -> tuple[str, ...]:
        return tuple(self.joint_names[i] for i in self.loops)


def compile_plan(linkage: Linkage) -> KinematicPlan:
    """Order the joints so each is found from known ones by one elementary step.

    Rigid placements come first whenever a link has two known joints, then the
    slider, then dyads; ties go to the earlier joint in ``linkage.joints``, so
    the plan (and every result) is deterministic.
    """
    names = linkage.joint_names
    index = {n: i for i, n in enumerate(names)}
    links = [tuple(index[n] for n in link.joints) for link in linkage.links]
    known = {index[n] for n in linkage.ground_joints}
    tip = index[linkage.crank.tip]
    steps = [Step("crank", tip, index[linkage.crank.ground])]
    known.add(tip)
    slider = index[linkage.slider.joint] if linkage.slider is not None else -1
    loops: list[int] = []
    while len(known) < len(names):
        step = _next_step(links, known, slider)
        if step is None:
            missing = ", ".join(names[i] for i in range(len(names)) if i not in known)
            raise LinkageError(
                "linkage",
                "links",
                f"joints {missing} cannot be solved dyad by dyad from the crank",
            )
        steps.append(step)
        if step.kind in ("dyad", "slider"):
            loops.append(step.joint)
        known.add(step.joint)
    bodies = {}
    for link in linkage.links:
        if link.body is not None:
            bodies[link.body] = (index[link.joints[0]], index[link.joints[1]])
    return KinematicPlan(names, tuple(steps), tuple(loops), bodies, slider)


def _next_step(links: list[tuple[int, ...]], known: set[int], slider: int) -> Step | None:
    for link in links:
        have = [j for j in link if j in known]
        if len(have) >= 2:
            for j in link:
                if j not in known:
                    return Step("rigid", j, have[0], have[1])
    if slider >= 0 and slider not in known:
        for link in links:
            have = [j for j in link if j in known]
            if slider in link and len(have) == 1:
                return Step("slider", slider, have[0])
    n_joints = 1 + max(max(link) for link in links)
    for j in range(n_joints):
        if j in known or j == slider:
            continue
        anchors = []
        for link in links:
            if j in link:
                anchors += [a for a in link if a in known]
        distinct = list(dict.fromkeys(anchors))
        if len(distinct) >= 2:
            return Step("dyad", j, distinct[0], distinct[1])
    return None


@dataclass(frozen=True)
class Configuration:
    """The linkage at A crank angles, for S candidates.

    joints: ``(S, A, J, 2) float64`` positions in mm.
    valid: ``(S, A) bool``, false where some loop cannot close (a dyad or the
        slider has no real solution); positions there are meaningless.
    transmission_rad: ``(S, A, L) float64``, for each loop of the plan the angle
        between the two links meeting at its solved joint (for the slider, between
        the coupler and the guide's normal): pi/2 is ideal, 0 and pi are dead
        centres.
    """

    joints: FloatArray
    valid: NDArray[np.bool_]
    transmission_rad: FloatArray

    def worst_transmission_rad(self) -> FloatArray:
        """``(S, A)``: over the loops, the least distance of the angle from a dead centre."""
        mu = self.transmission_rad
        return np.min(np.minimum(mu, np.pi - mu), axis=-1)


def solve(
    plan: KinematicPlan,
    xy0: ArrayLike,
    crank_rad: ArrayLike,
    slider_direction: ArrayLike | None = None,
) -> Configuration:
    """Positions of every joint at every crank angle, for every candidate.

    xy0: ``(S, J, 2)`` or ``(J, 2)`` joint positions at the first pose (mm).
    crank_rad: ``(A,)`` angles shared by all candidates, or ``(S, A)``: the crank
        angle atan2(tip - ground) in radians.
    slider_direction: ``(S, 2)`` or ``(2,)`` unit guide directions, with a slider.
    Returns a `Configuration` with a leading S axis (S = 1 for a single linkage).
    """
    xy0, crank, direction = _coerce(plan, xy0, crank_rad, slider_direction)
    parts = [c for _, c in _chunks(plan, xy0, crank, direction)]
    return Configuration(
        np.concatenate([c.joints for c in parts]),
        np.concatenate([c.valid for c in parts]),
        np.concatenate([c.transmission_rad for c in parts]),
    )


def map_chunks(
    fn: Callable[[slice, Configuration], T],
    plan: KinematicPlan,
    xy0: ArrayLike,
    crank_rad: ArrayLike,
    slider_direction: ArrayLike | None = None,
    jobs: int = 1,
) -> list[T]:
    """Apply ``fn(candidates, configuration)`` to consecutive chunks of candidates.

    For batches too large to hold whole (100,000 candidates x 360 angles is 2 GB
    of four-bar joints), ``fn`` reduces each chunk to what the caller needs.
    numpy releases the GIL in its kernels, so ``jobs`` threads use that many cores.
    Results come back in candidate order.
    """
    xy0, crank, direction = _coerce(plan, xy0, crank_rad, slider_direction)
    chunk = _chunk_size(xy0.shape[0], crank.shape[1], jobs)
    bounds = [slice(i, min(i + chunk, xy0.shape[0])) for i in range(0, xy0.shape[0], chunk)]

    def run(s: slice) -> T:
        d = None if direction is None else direction[s]
        return fn(s, _solve_chunk(plan, xy0[s], crank[s], d))

    if jobs <= 1:
        return [run(s) for s in bounds]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(run, bounds))


def body_poses(
    plan: KinematicPlan, joints: ArrayLike, first_poses: ArrayLike, xy0: ArrayLike
) -> FloatArray:
    """Poses of the plan's bodies, carried rigidly by their links.

    joints: ``(S, A, J, 2)``; first_poses: ``(B, 3)`` or ``(S, B, 3)`` body poses
    (x, y, theta) at the first pose, in ``plan.bodies`` order; xy0: ``(S, J, 2)``
    or ``(J, 2)`` joints at the first pose. Returns ``(S, A, B, 3)``.
    """
    joints = np.asarray(joints, dtype=np.float64)
    n_cand = joints.shape[0]
    xy0 = np.broadcast_to(np.asarray(xy0, dtype=np.float64), (n_cand, plan.n_joints, 2))
    first = np.broadcast_to(
        np.asarray(first_poses, dtype=np.float64), (n_cand, len(plan.bodies), 3)
    )
    out = np.empty((*joints.shape[:2], len(plan.bodies), 3))
    for b, (i0, i1) in enumerate(plan.bodies.values()):
        v0 = xy0[:, i1] - xy0[:, i0]  # (S, 2)
        v = joints[:, :, i1] - joints[:, :, i0]  # (S, A, 2)
        delta = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(v0[:, 1], v0[:, 0])[:, None]
        c, s = np.cos(delta), np.sin(delta)
        rel = first[:, b, :2] - xy0[:, i0]  # body origin relative to the reference joint
        out[:, :, b, 0] = joints[:, :, i0, 0] + c * rel[:, None, 0] - s * rel[:, None, 1]
        out[:, :, b, 1] = joints[:, :, i0, 1] + s * rel[:, None, 0] + c * rel[:, None, 1]
        out[:, :, b, 2] = first[:, None, b, 2] + delta
    return out


def _coerce(
    plan: KinematicPlan, xy0: ArrayLike, crank_rad: ArrayLike, slider_direction: ArrayLike | None
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    xy0 = np.asarray(xy0, dtype=np.float64)
    if xy0.ndim == 2:
        xy0 = xy0[None]
    if xy0.ndim != 3 or xy0.shape[1:] != (plan.n_joints, 2):
        raise ValueError(
            f"xy0 must be (S, {plan.n_joints}, 2) or ({plan.n_joints}, 2), got {xy0.shape}"
        )
    n_cand = xy0.shape[0]
    crank = np.asarray(crank_rad, dtype=np.float64)
    if crank.ndim == 1:
        crank = np.broadcast_to(crank, (n_cand, crank.size))
    if crank.ndim != 2 or crank.shape[0] != n_cand:
        raise ValueError(f"crank_rad must be (A,) or ({n_cand}, A), got {crank.shape}")
    direction = None
    if plan.slider_joint >= 0:
        if slider_direction is None:
            raise ValueError("this plan has a slider: pass slider_direction")
        direction = np.broadcast_to(np.asarray(slider_direction, dtype=np.float64), (n_cand, 2))
        direction = direction / np.hypot(direction[:, 0], direction[:, 1])[:, None]
    return xy0, crank, direction


def _chunk_size(n_cand: int, n_angles: int, jobs: int = 1) -> int:
    chunk = max(1, _CHUNK_ELEMENTS // max(1, n_angles))
    # Give every thread work even when the batch is small.
    return max(1, min(chunk, -(-n_cand // max(1, jobs))))


def _chunks(
    plan: KinematicPlan, xy0: FloatArray, crank: FloatArray, direction: FloatArray | None
) -> Iterator[tuple[slice, Configuration]]:
    chunk = _chunk_size(xy0.shape[0], crank.shape[1])
    for start in range(0, xy0.shape[0], chunk):
        s = slice(start, min(start + chunk, xy0.shape[0]))
        yield s, _solve_chunk(plan, xy0[s], crank[s], None if direction is None else direction[s])


def _solve_chunk(
    plan: KinematicPlan, xy0: FloatArray, crank: FloatArray, direction: FloatArray | None
) -> Configuration:
    """One chunk: xy0 ``(S, J, 2)``, crank ``(S, A)``, direction ``(S, 2)`` or None."""
    n_cand, n_angles = crank.shape
    # Work on separate x and y planes (S, A) per joint, contiguous and cheap to
    # combine; the (S, A, J, 2) result is a transposed view of the same memory.
    planes = np.empty((plan.n_joints, 2, n_cand, n_angles))
    x, y = planes[:, 0], planes[:, 1]
    solved = {step.joint for step in plan.steps}
    for j in range(plan.n_joints):
        if j not in solved:  # ground joints stay where they are
            x[j] = xy0[:, j, 0:1]
            y[j] = xy0[:, j, 1:2]
    valid = np.ones((n_cand, n_angles), dtype=bool)
    mu = np.empty((n_cand, n_angles, len(plan.loops)))
    loop = 0
    x0, y0 = xy0[:, :, 0, None], xy0[:, :, 1, None]  # (S, J, 1): first-pose coordinates
    with np.errstate(divide="ignore", invalid="ignore"):
        for step in plan.steps:
            j, a, b = step.joint, step.a, step.b
            if step.kind == "crank":
                r = np.hypot(x0[:, j] - x0[:, a], y0[:, j] - y0[:, a])
                x[j] = x[a] + r * np.cos(crank)
                y[j] = y[a] + r * np.sin(crank)
            elif step.kind == "rigid":
                # j = a + R (j0 - a0), R the rotation taking b0 - a0 onto b - a:
                # cos and sin from a dot and a cross product, no trigonometry.
                ux, uy = x0[:, b] - x0[:, a], y0[:, b] - y0[:, a]
                n2 = ux * ux + uy * uy
                vx, vy = x[b] - x[a], y[b] - y[a]
                c = (ux * vx + uy * vy) / n2
                s = (ux * vy - uy * vx) / n2
                wx, wy = x0[:, j] - x0[:, a], y0[:, j] - y0[:, a]
                x[j] = x[a] + c * wx - s * wy
                y[j] = y[a] + s * wx + c * wy
            elif step.kind == "dyad":
                ra2 = (x0[:, j] - x0[:, a]) ** 2 + (y0[:, j] - y0[:, a]) ** 2
                rb2 = (x0[:, j] - x0[:, b]) ** 2 + (y0[:, j] - y0[:, b]) ** 2
                branch = np.where(
                    (x0[:, b] - x0[:, a]) * (y0[:, j] - y0[:, a])
                    - (y0[:, b] - y0[:, a]) * (x0[:, j] - x0[:, a])
                    >= 0,
                    1.0,
                    -1.0,
                )
                dx, dy = x[b] - x[a], y[b] - y[a]
                d2 = dx * dx
                d2 += dy * dy
                # In units of |b - a|: the foot of j along a->b, and j's height
                # over it. A zero or non-finite d2 fails the h2 >= 0 test below.
                inv = 1.0 / d2
                along = (0.5 * (ra2 - rb2)) * inv
                along += 0.5
                h2 = ra2 * inv
                h2 -= along * along
                valid &= h2 >= 0.0
                np.maximum(h2, 0.0, out=h2)
                h = np.sqrt(h2, out=h2)
                h *= branch
                x[j] = x[a] + along * dx - h * dy
                y[j] = y[a] + along * dy + h * dx
                cos_mu = np.subtract(ra2 + rb2, d2, out=d2)
                cos_mu *= 0.5 / np.sqrt(ra2 * rb2)
                np.clip(cos_mu, -1.0, 1.0, out=cos_mu)
                mu[:, :, loop] = np.arccos(cos_mu)
                loop += 1
            else:  # slider
                assert direction is not None
                ux, uy = direction[:, 0, None], direction[:, 1, None]
                ox, oy = x0[:, j], y0[:, j]  # the guide passes through j's first position
                ra2 = (x0[:, j] - x0[:, a]) ** 2 + (y0[:, j] - y0[:, a]) ** 2
                t_a0 = (x0[:, a] - ox) * ux + (y0[:, a] - oy) * uy
                branch = np.where(t_a0 <= 0.0, 1.0, -1.0)
                px, py = x[a] - ox, y[a] - oy
                t_a = px * ux + py * uy
                w = ux * py - uy * px  # signed distance of a from the guide
                h2 = ra2 - w * w
                valid &= h2 >= 0.0
                t = t_a + branch * np.sqrt(np.maximum(h2, 0.0))
                x[j] = ox + t * ux
                y[j] = oy + t * uy
                mu[:, :, loop] = np.arccos(np.clip(w / np.sqrt(ra2), -1.0, 1.0))
                loop += 1
    return Configuration(planes.transpose(2, 3, 0, 1), valid, mu)


def slider_direction(linkage: Linkage) -> FloatArray | None:
    """The guide direction ``(2,)`` that `solve` needs for a slider-crank, else None."""
    return None if linkage.slider is None else np.asarray(linkage.slider.direction)
