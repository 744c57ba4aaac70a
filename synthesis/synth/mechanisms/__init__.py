"""The mechanism types motion synthesis knows, one module each: a new type is one new file
(its `Mechanism` and defect test) and one entry in `MECHANISMS`.
"""

from __future__ import annotations

from synthesis.linkage import MechanismName
from synthesis.synth.mechanisms.base import Family, FamilyArrays, Mechanism
from synthesis.synth.mechanisms.chain import CHAIN
from synthesis.synth.mechanisms.slider_crank import SLIDER_CRANK

MECHANISMS: dict[MechanismName, Mechanism] = {m.name: m for m in (CHAIN, SLIDER_CRANK)}

__all__ = ["MECHANISMS", "Family", "FamilyArrays", "Mechanism"]
