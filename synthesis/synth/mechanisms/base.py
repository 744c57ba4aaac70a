"""What a mechanism type gives motion synthesis: its topology as index arrays (`Family`), how
E_rigid splits into small independent fits, its defect test, and how to build its `Linkage`.

A type is one module of this package with one `Mechanism`; the compiled kernels read only
the `FamilyArrays` of a family, so they serve every type.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from linkwright.synthesis.design import PivotLock
from linkwright.synthesis.geometry import FloatArray, Pose
from linkwright.synthesis.kinematics import KinematicPlan, compile_plan
from linkwright.synthesis.linkage import Linkage, MechanismName

IntArray = np.ndarray

# Kinematic steps, as `synthesis.kinematics.Step.kind`; the kernels' plan is the same plan.
STEP_KINDS = {"crank": 0, "rigid": 1, "dyad": 2, "slider": 3}
# Defect tests (Sec. 5.1-5.3), one per mechanism type: `FamilyArrays.defect_kind`.
DEFECT_CHAIN = 0
DEFECT_SLIDER_CRANK = 1
# How the fits hold a joint (`FamilyArrays.lock_kind`): free, at a point, on a segment.
LOCK_FREE = 0
LOCK_POINT = 1
LOCK_SEGMENT = 2


class FamilyArrays(NamedTuple):
    """One topology as the kernels see it: index arrays into its joints (J of them).

    joint_body: ``(J,)`` the moving body (design order) a joint is fixed to, -1 ground.
    steps: ``(S, 4)`` the kinematic plan: (kind, joint, a, b), kinds as `STEP_KINDS`.
    body_ref: ``(K, 2)`` the two joints of each body's link that fix its rotation.
    comp_joints: ``(C, 3)`` the joints of each piece of E_rigid (-1 padded): the first
        ``comp_vars[c]`` are fitted, the rest held where earlier pieces put them.
    comp_vars: ``(C,)`` how many of a piece's joints it fits.
    comp_pairs: ``(C, 3, 2)`` its rigid pairs, as indices into its own joints (-1 padded).
    comp_line: ``(C,)`` the piece's joint (own index) that slides on a line with an unknown
        direction (Eq. 5's second term), -1 for none.
    comp_tries: ``(C,)`` how many starts sampling gives each piece (`fit.fit_candidate`).
    comp_free: ``(C,)`` the body whose intermediate poses a piece's fit may move, -1 none:
        the body of a ternary link's last joint (`synthesis.synth.fit`).
    comp_of: ``(J,)`` the piece each joint is fitted in, -1 for a joint in none (known from
        the start).
    order_ready: the piece after whose fit the crank's order can be checked; loop_ready:
        ``(L,)`` the piece after whose fit each loop's defects can be; loop_step: ``(L,)`` the
        step of ``steps`` that closes each loop (the steps before it place what it needs).
    link_pairs: ``(B, 2)`` every pair of joints of every link: E_size's bars, the segments
        tested against avoid regions, the degenerate test.
    plate_joints: ``(P, 3)`` the joints of each link that is not a body's (the crank, the
        rockers): the plates the depth ordering stacks (-1 padded).
    bar_owner: ``(B,)`` the moving body whose own avoid regions a bar keeps out of: the one
        body all joints of its link are on (or the ground), -2 for a link that joins two
        moving bodies (held to the design's shared avoid regions only).
    loops: ``(L, 4)`` the joints of each loop the defect test reads.
    defect_kind: which defect test (`DEFECT_CHAIN`, `DEFECT_SLIDER_CRANK`).
    crank: ``(2,)`` the crank's ground and tip joints; slider_joint: -1 without a slider.
    moving: ``(M,)`` the joints fixed to moving bodies.
    lock_kind: ``(J,)`` how the design's pivot locks hold each joint (`LOCK_FREE`,
    `LOCK_POINT`, `LOCK_SEGMENT`); lock_xy: ``(J, 2, 2)`` [mm] the point (row 0) or the
    segment's two ends. Every fit moves a held joint only where its lock lets it
    (`synthesis.synth.fit.hold_columns`, `hold_joint`).
    """

    joint_body: IntArray
    steps: IntArray
    body_ref: IntArray
    comp_joints: IntArray
    comp_vars: IntArray
    comp_pairs: IntArray
    comp_line: IntArray
    comp_tries: IntArray
    comp_free: IntArray
    comp_of: IntArray
    order_ready: int
    loop_ready: IntArray
    loop_step: IntArray
    link_pairs: IntArray
    plate_joints: IntArray
    bar_owner: IntArray
    loops: IntArray
    defect_kind: int
    crank: IntArray
    slider_joint: int
    moving: IntArray
    lock_kind: IntArray
    lock_xy: FloatArray


@dataclass(frozen=True, eq=False)
class Family:
    """A mechanism type instantiated for the design's bodies.

    template: the topology as a `Linkage` (placeholder coordinates); arrays: what the kernels
    read, with E_rigid fitted in stages (a ternary's last joint attached to its dyad, its
    body's intermediate poses free: `synthesis.synth.fit`); whole: the same with every
    piece fitted whole and no pose free (to meet the poses themselves where a ternary can);
    joint_region: ``(J,)`` the design body whose linkage_region a joint is drawn in and
    scored by.
    """

    mechanism: Mechanism
    template: Linkage
    plan: KinematicPlan
    arrays: FamilyArrays
    whole: FamilyArrays
    joint_region: IntArray

    @property
    def name(self) -> MechanismName:
        return self.mechanism.name

    @property
    def topology(self) -> str:
        return self.mechanism.topology

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.template.joint_names

    @property
    def n_joints(self) -> int:
        return len(self.template.joints)

    @property
    def has_slider(self) -> bool:
        return self.arrays.slider_joint >= 0

    @property
    def staged(self) -> bool:
        """Whether E_rigid is fitted in stages (it has a ternary: `arrays` != `whole`)."""
        return bool(np.any(self.arrays.comp_free >= 0))

    def linkage(
        self,
        xy: FloatArray,
        phi_rad: float,
        stroke_mm: tuple[float, float],
        pose_angles_deg: FloatArray,
        achieved: dict[str, tuple[Pose, ...]],
    ) -> Linkage:
        """The `Linkage` of one candidate: joints ``(J, 2)`` at the first pose [mm]."""
        return self.mechanism.build(self, xy, phi_rad, stroke_mm, pose_angles_deg, achieved)

    @property
    def locked(self) -> NDArray[np.bool_]:
        """``(J,) bool``: the joints a pivot lock holds."""
        return np.asarray(self.arrays.lock_kind != LOCK_FREE)

    def lock_refusal(self, locks: Sequence[PivotLock]) -> str | None:
        """Why this family cannot take ``locks`` (it lacks a locked ground pivot), or None."""
        ground = [n for n, b in zip(self.joint_names, self.arrays.joint_body, strict=True) if b < 0]
        missing = [lock.joint for lock in locks if lock.joint not in ground]
        if not missing:
            return None
        has = ", ".join(ground)
        return f"no ground pivot {', '.join(missing)} to lock (its ground pivots: {has})"

    def with_locks(self, locks: Sequence[PivotLock]) -> Family:
        """This family with ``locks`` on its ground pivots (each of which it has)."""
        if not locks:
            return self
        kind = np.zeros(self.n_joints, dtype=np.int64)
        where = np.zeros((self.n_joints, 2, 2))
        for lock in locks:
            j = self.joint_names.index(lock.joint)
            kind[j] = LOCK_SEGMENT if lock.on_segment else LOCK_POINT
            where[j] = lock.points  # a point's one row fills both
        arrays = self.arrays._replace(lock_kind=kind, lock_xy=where)
        whole = self.whole._replace(lock_kind=kind, lock_xy=where)
        return replace(self, arrays=arrays, whole=whole)


Builder = Callable[
    [Family, FloatArray, float, tuple[float, float], FloatArray, dict[str, tuple[Pose, ...]]],
    Linkage,
]


@dataclass(frozen=True, eq=False)
class Mechanism:
    """One mechanism type.

    name: its spelling in design.json and linkage.json; topology: its own name among the
    types of that spelling (what synthesis.json and the messages call it); seed_code: its
    stream in the seeds (`SeedSequence([seed, seed_code, block])`); min_bodies, max_bodies:
    how many moving bodies it can carry (None: any); template: the topology for the design's
    body names; body_of: the moving body (design order) a joint is fixed to, -1 the ground;
    region_of: the body whose linkage region a joint is drawn in (default: its own, and
    body 1's for a ground joint); build: a candidate's `Linkage`; defect_kind: its defect
    test in the kernels.
    """

    name: MechanismName
    topology: str
    seed_code: int
    max_bodies: int | None
    template: Callable[[Sequence[str]], Linkage]
    body_of: Callable[[str], int]
    loops: Callable[[Sequence[str]], list[tuple[str, ...]]]
    defect_kind: int
    build: Builder
    min_bodies: int = 1
    region_of: Callable[[str], int] | None = None
    line_joint: str | None = None  # the joint on a guide line of unknown direction
    # Starts sampling gives a piece of E_rigid, for a design of K bodies, a piece fitting so
    # many joints, and whether it attaches to held ones (see `FamilyArrays.comp_tries`):
    # 1 draws once, as the paper does.
    tries: Callable[[int, int, bool], int] = lambda n_bodies, n_fitted, attached: 1

    def supports(self, n_bodies: int) -> bool:
        return n_bodies >= self.min_bodies and (
            self.max_bodies is None or n_bodies <= self.max_bodies
        )

    def family(self, body_names: Sequence[str]) -> Family:
        """The family of this type for the design's moving bodies (in design order)."""
        template = self.template(body_names)
        names = template.joint_names
        index = {n: i for i, n in enumerate(names)}
        joint_body = np.array([self.body_of(n) for n in names], dtype=np.int64)
        plan = compile_plan(template)
        steps = np.array(
            [(STEP_KINDS[s.kind], s.joint, s.a, s.b) for s in plan.steps], dtype=np.int64
        )
        body_ref = np.array([plan.bodies[b] for b in body_names], dtype=np.int64)
        rigid: list[tuple[int, int]] = []
        bars: list[tuple[int, int]] = []
        owners: list[int] = []
        for link in template.links:
            ids = [index[n] for n in link.joints]
            on = {int(joint_body[i]) for i in ids} - {-1}
            owner = on.pop() if len(on) == 1 else (0 if not on else -2)
            for a in range(len(ids)):
                for b in range(a + 1, len(ids)):
                    bars.append((ids[a], ids[b]))
                    owners.append(owner)
                    if joint_body[ids[a]] != joint_body[ids[b]]:
                        rigid.append((ids[a], ids[b]))
        line = index[self.line_joint] if self.line_joint is not None else -1
        components = _components(len(names), rigid, line)
        loops = np.array(
            [[index[n] for n in loop] for loop in self.loops(body_names)], dtype=np.int64
        ).reshape(-1, 4)
        # Loop l is closed by the l-th dyad (or slider) step, which solves its third joint.
        closing = [k for k, step in enumerate(plan.steps) if step.kind in ("dyad", "slider")]
        if [plan.steps[k].joint for k in closing] != [int(loop[2]) for loop in loops]:
            raise ValueError(f"{self.name}: the loops are not closed in the plan's order")
        slider = template.slider
        crank = [index[template.crank.ground], index[template.crank.tip]]
        plates = [[index[n] for n in link.joints] for link in template.links if link.body is None]
        plate_joints = np.full((len(plates), 3), -1, dtype=np.int64)
        for k, members in enumerate(plates):
            plate_joints[k, : len(members)] = members
        common: dict[str, Any] = {
            "joint_body": joint_body,
            "plate_joints": plate_joints,
            "steps": steps,
            "body_ref": body_ref,
            "loop_step": np.array(closing, dtype=np.int64),
            "link_pairs": np.array(bars, dtype=np.int64).reshape(-1, 2),
            "bar_owner": np.array(owners, dtype=np.int64),
            "loops": loops,
            "defect_kind": self.defect_kind,
            "crank": np.array(crank, dtype=np.int64),
            "slider_joint": index[slider.joint] if slider is not None else -1,
            "moving": np.flatnonzero(joint_body >= 0).astype(np.int64),
            "lock_kind": np.zeros(len(names), dtype=np.int64),
            "lock_xy": np.zeros((len(names), 2, 2)),
        }

        def arrays_of(pieces: list[tuple[list[int], list[int]]]) -> FamilyArrays:
            return FamilyArrays(
                **common,
                **_piece_arrays(pieces, rigid, line, joint_body, len(names), crank, loops),
                comp_tries=np.array(
                    [self.tries(len(body_names), len(f), bool(h)) for f, h in pieces],
                    dtype=np.int64,
                ),
            )

        staged = arrays_of(_pieces(components, joint_body))
        whole = arrays_of([(joints, []) for joints in components])
        # By default a moving joint is drawn in its own body's region, the ground joints in
        # body 1's: they anchor the first loop, which drives body 1, and a design has no
        # ground region.
        if self.region_of is None:
            region = np.maximum(joint_body, 0)
        else:
            region = np.array([self.region_of(n) for n in names], dtype=np.int64)
        return Family(self, template, plan, staged, whole, region)


def _piece_arrays(
    pieces: list[tuple[list[int], list[int]]],
    rigid: list[tuple[int, int]],
    line: int,
    joint_body: IntArray,
    n_joints: int,
    crank: list[int],
    loops: IntArray,
) -> dict[str, Any]:
    """The ``comp_*`` and ``*_ready`` fields of `FamilyArrays` for these pieces."""
    comp_joints = np.full((len(pieces), 3), -1, dtype=np.int64)
    comp_vars = np.zeros(len(pieces), dtype=np.int64)
    comp_pairs = np.full((len(pieces), 3, 2), -1, dtype=np.int64)
    comp_line = np.full(len(pieces), -1, dtype=np.int64)
    comp_free = np.full(len(pieces), -1, dtype=np.int64)
    for c, (fitted, held) in enumerate(pieces):
        joints = fitted + held
        local = {j: i for i, j in enumerate(joints)}
        comp_joints[c, : len(joints)] = joints
        comp_vars[c] = len(fitted)
        pairs = [
            (local[a], local[b])
            for a, b in rigid
            if a in local and b in local and (a in fitted or b in fitted)
        ]
        if pairs:
            comp_pairs[c, : len(pairs)] = pairs
        if line in local:
            comp_line[c] = local[line]
        if held:  # the attachment of a ternary's last joint: its body follows
            comp_free[c] = int(joint_body[fitted[0]])
    piece_of = {j: c for c, (fitted, _) in enumerate(pieces) for j in fitted}
    return {
        "comp_joints": comp_joints,
        "comp_vars": comp_vars,
        "comp_pairs": comp_pairs,
        "comp_line": comp_line,
        "comp_free": comp_free,
        "comp_of": np.array([piece_of.get(j, -1) for j in range(n_joints)], dtype=np.int64),
        # A joint in no piece (a ground joint of no link between bodies) is known from the
        # start: it is ready before any piece.
        "order_ready": max(piece_of.get(j, -1) for j in crank),
        "loop_ready": np.array(
            [max(piece_of.get(int(j), -1) for j in loop) for loop in loops], dtype=np.int64
        ),
    }


def _components(n_joints: int, rigid: list[tuple[int, int]], line: int) -> list[list[int]]:
    """The joints of each independent piece of E_rigid, each sorted.

    E_rigid is a sum over links, and in these mechanisms every joint is a variable of
    exactly one link that is not a body (the crank, a rocker, the slider): joints joined by a
    term share a piece, and a joint held by its guide term alone is a piece by itself.
    """
    parent = list(range(n_joints))

    def root(j: int) -> int:
        while parent[j] != j:
            parent[j] = parent[parent[j]]
            j = parent[j]
        return j

    for a, b in rigid:
        parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for j in range(n_joints):
        groups.setdefault(root(j), []).append(j)
    pieces = [g for g in groups.values() if len(g) > 1 or g[0] == line]
    for piece in pieces:
        if len(piece) > 3:
            raise ValueError(f"an E_rigid piece of {len(piece)} joints; the kernels take 3")
    return pieces


def _pieces(components: list[list[int]], joint_body: IntArray) -> list[tuple[list[int], list[int]]]:
    """The fits, in order, as (fitted joints, held joints).

    A component whose joints sit on three frames (a ternary rocker of the chain: the ground
    or body k - 1, body k, body k + 1) is fitted in two stages: first the dyad of its two
    lower frames, a rocker of loop k like any four-bar's, then its joint on the top frame
    with the dyad held (`synthesis.synth.fit`). Fits go frame by frame, lowest first, and a
    body's attachment before the pieces that fit other joints on that body, so that each
    fit reads the poses the one before may have moved.
    """
    out: list[tuple[list[int], list[int]]] = []
    for joints in components:
        frames = sorted({int(joint_body[j]) for j in joints})
        if len(frames) < 3:
            out.append((joints, []))
            continue
        top = [j for j in joints if joint_body[j] == frames[-1]]
        rest = [j for j in joints if joint_body[j] != frames[-1]]
        out.append((rest, []))
        out.append((top, rest))

    def key(piece: tuple[list[int], list[int]]) -> tuple[int, int, int]:
        fitted, held = piece
        top = max(int(joint_body[j]) for j in fitted)
        return (top, 0 if held else 1, min(fitted))

    return sorted(out, key=key)
