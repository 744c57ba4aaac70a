"""The mechanism types motion synthesis knows, one module each: a new type is one new file
(its `Mechanism` and defect test) and one entry in `MECHANISMS`.
"""

from __future__ import annotations

from linkwright.synthesis.synth.mechanisms.base import Family, FamilyArrays, Mechanism
from linkwright.synthesis.synth.mechanisms.chain import CHAIN
from linkwright.synthesis.synth.mechanisms.series import SERIES
from linkwright.synthesis.synth.mechanisms.slider_crank import SLIDER_CRANK

# By topology; several topologies may share a design.json spelling (`Mechanism.name`).
MECHANISMS: dict[str, Mechanism] = {m.topology: m for m in (CHAIN, SERIES, SLIDER_CRANK)}

__all__ = ["MECHANISMS", "Family", "FamilyArrays", "Mechanism"]
