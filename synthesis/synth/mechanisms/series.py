"""Four-bars in series (K = 2: the Watt-II six-bar): the chain's joints and rockers with
every loop on the ground, for K >= 2 bodies that turn against each other.

In the paper's chain (`synthesis.synth.mechanisms.chain`) body k is the coupler of a loop
whose frame is body k - 1, and opposite links of a four-bar turn against each other fully
only when one of the other two is the shortest: a body that turns 180 deg against the one
before it (the original tool's two-body wall bed) is then out of reach of nearly every
random chain. Here loop k's frame is the ground and its input link rocker k - 1, so body k
turns against the ground, as the coupler of any four-bar does. Same joints, same pieces of
E_rigid (rocker k - 1's third joint attached to the body it drives), same defect test.
"""

from __future__ import annotations

from collections.abc import Sequence

from linkwright.synthesis.linkage import series_linkage
from linkwright.synthesis.synth.mechanisms.base import DEFECT_CHAIN, Mechanism
from linkwright.synthesis.synth.mechanisms.chain import CHAIN_TRIES, builder_of, template_of


def _body_of(joint: str) -> int:
    """q0 and every r_k are on the ground; p_k and q_k on body k (index k - 1)."""
    return -1 if joint == "q0" or joint[0] == "r" else int(joint[1:]) - 1


def _region_of(joint: str) -> int:
    """A ground pivot is drawn in the region of the body whose loop it anchors: q0 and r0
    in body 1's, r_k in body k + 1's."""
    if joint == "q0":
        return 0
    return int(joint[1:]) - (0 if joint[0] == "r" else 1)


def _loops(body_names: Sequence[str]) -> list[tuple[str, ...]]:
    """Loop k as (input pivot, p_k, q_k, r_{k-1}): the crank's pivot q0 for k = 1, rocker
    k - 1's pivot r_{k-2} after; coupler body k, follower rocker k, frame the ground."""
    return [
        ("q0" if k == 1 else f"r{k - 2}", f"p{k}", f"q{k}", f"r{k - 1}")
        for k in range(1, len(body_names) + 1)
    ]


SERIES = Mechanism(
    name="multibar",
    topology="series",
    seed_code=2,
    min_bodies=2,  # one body: the chain's four-bar
    max_bodies=None,
    template=template_of(series_linkage),
    body_of=_body_of,
    region_of=_region_of,
    loops=_loops,
    defect_kind=DEFECT_CHAIN,
    build=builder_of(series_linkage),
    tries=lambda n_bodies, n_fitted, attached: 1 if attached else CHAIN_TRIES,
)
