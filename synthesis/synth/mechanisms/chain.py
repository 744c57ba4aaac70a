"""The K-body chain of the multi-pose paper's Fig. 3 (K = 1: the 4R four-bar, K = 2: the
Watt-I six-bar): its topology, and its order-independent defect test (Sec. 5.2-5.3).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from linkwright.synthesis.geometry import FloatArray, Pose
from linkwright.synthesis.linkage import Linkage, chain_joint_names, chain_linkage
from linkwright.synthesis.synth.jit import leaf
from linkwright.synthesis.synth.mechanisms.base import DEFECT_CHAIN, Builder, Family, Mechanism


def template_of(make: Callable[..., Linkage]) -> Callable[[Sequence[str]], Linkage]:
    """The template of a chain-like topology built by ``make(xy, body_names, ...)``."""

    def template(body_names: Sequence[str]) -> Linkage:
        names = chain_joint_names(len(body_names))
        # Any non-degenerate coordinates will do: the template only fixes the topology.
        angle = np.linspace(0.0, 2.0 * np.pi, len(names), endpoint=False)
        return make(np.stack([np.cos(angle), np.sin(angle)], axis=1) * 100.0, body_names)

    return template


def _body_of(joint: str) -> int:
    """q0 and r0 are on the ground; p_k, q_k, r_k on body k (index k - 1)."""
    return -1 if joint in ("q0", "r0") else int(joint[1:]) - 1


def _loops(body_names: Sequence[str]) -> list[tuple[str, ...]]:
    """Loop k as (q_{k-1}, p_k, q_k, r_{k-1}): input link, coupler (body k), follower
    (rocker k), frame (the ground or body k - 1)."""
    return [(f"q{k - 1}", f"p{k}", f"q{k}", f"r{k - 1}") for k in range(1, len(body_names) + 1)]


def builder_of(make: Callable[..., Linkage]) -> Builder:
    """A candidate's `Linkage`, for a chain-like topology built by ``make``."""

    def build(
        family: Family,
        xy: FloatArray,
        phi_rad: float,
        stroke_mm: tuple[float, float],
        pose_angles_deg: FloatArray,
        achieved: dict[str, tuple[Pose, ...]],
    ) -> Linkage:
        del phi_rad, stroke_mm
        bodies = [link.body for link in family.template.links if link.body is not None]
        return make(xy, bodies, pose_angles_deg, achieved)

    return build


# Few random chains of K >= 2 bodies pass every loop's checks: each of their pieces that
# completes a check gets this many starts, the next taken when the check fails. An
# attachment, solved from its rocker, has none of its own. A four-bar draws once, as the
# paper does: more starts find more valid four-bars (three starts: the table design's cost
# 20.2 -> 12.6 at 10k samples) but cost what the speed goal does not have (0.61 -> 1.05 s).
CHAIN_TRIES = 8

CHAIN = Mechanism(
    name="multibar",
    topology="chain",
    seed_code=0,
    max_bodies=None,
    template=template_of(chain_linkage),
    body_of=_body_of,
    loops=_loops,
    defect_kind=DEFECT_CHAIN,
    build=builder_of(chain_linkage),
    tries=lambda n_bodies, n_fitted, attached: 1 if attached or n_bodies == 1 else CHAIN_TRIES,
)


@leaf
def _cross_at(carried: FloatArray, loop: np.ndarray, v: int, n: int) -> float:
    """Signed angle sense at vertex v of the loop's quad (joints ``loop (4,)`` of ``carried
    (N, J, 2)``) at pose n: cross(prev, next)."""
    p, x, c = loop[(v + 3) % 4], loop[(v + 1) % 4], loop[v]
    ax, ay = carried[n, p, 0] - carried[n, c, 0], carried[n, p, 1] - carried[n, c, 1]
    bx, by = carried[n, x, 0] - carried[n, c, 0], carried[n, x, 1] - carried[n, c, 1]
    return ax * by - ay * bx


@leaf
def _same_sign(carried: FloatArray, loop: np.ndarray, v: int) -> bool:
    first = _cross_at(carried, loop, v, 0)
    if first == 0.0:
        return False
    for n in range(1, carried.shape[0]):
        if _cross_at(carried, loop, v, n) * first <= 0.0:
            return False
    return True


@leaf
def _edge(carried: FloatArray, loop: np.ndarray, e: int) -> float:
    """Length of edge e (vertex e to e + 1) of the loop's quad at the first pose."""
    a, b = loop[e], loop[(e + 1) % 4]
    dx, dy = carried[0, b, 0] - carried[0, a, 0], carried[0, b, 1] - carried[0, a, 1]
    return math.sqrt(dx * dx + dy * dy)


@leaf
def _sort4(a: float, b: float, c: float, d: float) -> tuple[float, float, float, float]:
    """Four numbers in ascending order (a sorting network: five compare-exchanges)."""
    if b < a:
        a, b = b, a
    if d < c:
        c, d = d, c
    if c < a:
        a, c = c, a
    if d < b:
        b, d = d, b
    if c < b:
        b, c = c, b
    return a, b, c, d


@leaf
def chain_defect(carried: FloatArray, loops: np.ndarray) -> int:
    """0, or 1 for a circuit defect, 2 for a branch defect; carried: ``(N, J, 2)`` joints at
    the poses, loops: ``(K, 4)`` (A, B, C, D) = (q_{k-1}, p_k, q_k, r_{k-1}).

    A Grashof loop (Eq. 6) must keep the sign of the two angles at the ends of the link
    opposite its shortest over the poses, or the poses lie on different circuits. A loop
    that is not Grashof must keep the sign of its transmission angle (at C = q_k), or it
    passes a stationary configuration between poses. A circuit defect in any loop is
    reported before a branch defect in another.
    """
    branch = False
    for k in range(loops.shape[0]):
        loop = loops[k]
        e0, e1 = _edge(carried, loop, 0), _edge(carried, loop, 1)
        e2, e3 = _edge(carried, loop, 2), _edge(carried, loop, 3)
        # The first shortest edge, as np.argmin would pick it.
        shortest, least = 0, e0
        for e, length in ((1, e1), (2, e2), (3, e3)):
            if length < least:
                shortest, least = e, length
        s0, s1, s2, s3 = _sort4(e0, e1, e2, e3)
        if s0 + s3 <= s1 + s2:  # Grashof
            opposite = (shortest + 2) % 4
            if not (
                _same_sign(carried, loop, opposite)
                and _same_sign(carried, loop, (opposite + 1) % 4)
            ):
                return 1
        elif not _same_sign(carried, loop, 2):
            branch = True
    return 2 if branch else 0
