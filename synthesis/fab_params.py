"""`FabParams`, the printing parameters of the parametric linkage model (the multi-pose
paper's Eq. 20), in mm, and the servo horn the crank's hub fits.

Nothing heavy imported, so that ``fabricate --help`` can show the defaults; `stack`
re-exports `FabParams`, `ParamError` and `PARAM_FIELDS`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from linkwright.synthesis.layering import LayeringSettings

# Dynamixel X-series horn HN12-N101 (XL/XM/XH430): 8 x M2 x 0.4 tapped through holes on a
# 16 mm pitch circle, 19.5 mm outside diameter, an 8.2 mm boss/centre-screw clearance
# 2.3 mm deep; centre screw M2.5 x 6. Source: the ROBOTIS HN12-N101 drawing (2019-05-22),
# as transcribed in a public CAD repository's horn-interface table.
HORN_NAME = "Dynamixel HN12-N101 (X430 series)"
HORN_BOLTS = 8
HORN_PCD_MM = 16.0
HORN_OD_MM = 19.5
HORN_BOLT_CLEARANCE_MM = 2.4  # M2 clearance
HORN_BOSS_CLEARANCE_MM = 8.2
HORN_BOSS_DEPTH_MM = 2.3
# M2 socket head: 3.8 mm across, 2 mm tall; the counterbore leaves 0.2 mm around it.
HORN_SCREW_HEAD_MM = 4.2
HORN_SCREW_HEAD_DEPTH_MM = 2.2


# Bounds of the settings: no printed part is a metre long, and a circle of more sides than
# this is finer than any printer (a million sides ran out of memory building the solids).
MAX_LENGTH_MM = 1000.0
MIN_SEGMENTS, MAX_SEGMENTS = 12, 512
# fabricate's smallest printable feature (--min-feature; 0: no check): a wall or a gap
# narrower than this is warned about. Nearly four lines of a 0.4 mm nozzle; a slot of
# 1.8 mm between two bars printed poorly, and narrower ones close up on many printers.
MIN_FEATURE_MM = 1.5
MAX_MIN_FEATURE_MM = 20.0


class ParamError(ValueError):
    """A fabrication setting out of range; ``field`` is the `FabParams` field at fault."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, slots=True)
class FabParams:
    """The parametric model, every length in mm.

    link_height_mm (LD), cap_height_mm (JD) and gap_mm (GP) are the paper's Eq. 20: layer
    k's plate spans ``[body + GP + (k-1)(LD + JD + 2 GP), ... + LD]``. clearance_mm is the
    radial pin/hole and axial cap play; lip_mm how far a snap cap overhangs its hole.
    segments: polygon sides of every circle (holes are enlarged so their inscribed circle
    has the nominal radius).
    """

    link_height_mm: float = 3.0
    cap_height_mm: float = 2.0
    gap_mm: float = 0.4
    link_width_mm: float = 10.0
    clearance_mm: float = 0.2
    layer_height_mm: float = 0.2
    body_height_mm: float = 6.0
    pin_diameter_mm: float = 4.0
    lip_mm: float = 0.4
    segments: int = 48
    bed_size_mm: float = 220.0
    servo_hub: bool = True

    def __post_init__(self) -> None:
        fail = ParamError
        positive = (
            "link_height_mm",
            "cap_height_mm",
            "gap_mm",
            "link_width_mm",
            "clearance_mm",
            "layer_height_mm",
            "body_height_mm",
            "pin_diameter_mm",
            "lip_mm",
            "bed_size_mm",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise fail(name, f"{name} must be a positive number of mm, got {value!r}")
            if value > MAX_LENGTH_MM:
                raise fail(name, f"{name} must be at most {MAX_LENGTH_MM:g} mm, got {value:g}")
        if not MIN_SEGMENTS <= self.segments <= MAX_SEGMENTS:
            raise fail(
                "segments",
                f"segments must be in [{MIN_SEGMENTS}, {MAX_SEGMENTS}], got {self.segments}",
            )
        if self.clearance_mm >= self.gap_mm:
            raise fail(
                "clearance_mm",
                f"clearance_mm ({self.clearance_mm}) must be smaller than gap_mm "
                f"({self.gap_mm}): the snap cap's axial play sits in the gap",
            )
        if self.cap_radius_mm + 0.8 > 0.5 * self.link_width_mm:
            raise fail(
                "link_width_mm",
                f"link_width_mm ({self.link_width_mm}) leaves no wall around a "
                f"{self.pin_diameter_mm} mm pin with its cap; use at least "
                f"{2 * (self.cap_radius_mm + 0.8):.1f}",
            )
        if self.split_width_mm >= self.pin_diameter_mm - 1.0:
            raise fail(
                "lip_mm",
                f"lip_mm ({self.lip_mm}) needs a split wider than the pin can take; "
                f"use a smaller lip or a pin over {self.split_width_mm + 1.0:.1f} mm",
            )

    def snapped(self) -> FabParams:
        """The same parameters with every height a whole number of layers (at least one)."""
        layer = self.layer_height_mm

        def snap(v: float) -> float:
            return round(max(1, round(v / layer)) * layer, 6)

        return replace(
            self,
            link_height_mm=snap(self.link_height_mm),
            cap_height_mm=snap(self.cap_height_mm),
            gap_mm=snap(self.gap_mm),
            body_height_mm=snap(self.body_height_mm),
        )

    # Derived dimensions -------------------------------------------------------------

    @property
    def pin_radius_mm(self) -> float:
        return 0.5 * self.pin_diameter_mm

    @property
    def hole_radius_mm(self) -> float:
        """The nominal (inscribed) radius of every pin hole."""
        return self.pin_radius_mm + self.clearance_mm

    @property
    def split_width_mm(self) -> float:
        """The slot through a snap cap: each half must move in by the lip to pass the hole."""
        return 2.0 * self.lip_mm + 0.2

    @property
    def pitch_mm(self) -> float:
        """Eq. 20's height of one layer: LD + JD + 2 GP."""
        return self.link_height_mm + self.cap_height_mm + 2.0 * self.gap_mm

    @property
    def cap_mm(self) -> float:
        """Height of a snap cap above its axial play: it ends GP / 2 under the next layer's gap."""
        return self.cap_height_mm + 0.5 * self.gap_mm - self.clearance_mm

    @property
    def cap_radius_mm(self) -> float:
        """A snap cap's catch, the widest of it: the hole radius plus the lip."""
        return self.hole_radius_mm + self.lip_mm

    @property
    def spacer_outer_radius_mm(self) -> float:
        return 0.5 * self.link_width_mm - 0.4

    @property
    def hub_radius_mm(self) -> float:
        return 0.5 * HORN_OD_MM + 1.5

    @property
    def hub_height_mm(self) -> float:
        """Tall enough to hold the snap cap and the horn's centre boss clear of each other."""
        return self.clearance_mm + self.cap_mm + HORN_BOSS_DEPTH_MM + 0.6

    @property
    def carriage_width_mm(self) -> float:
        return 2.0 * (self.hole_radius_mm + 1.6)

    @property
    def carriage_flange_width_mm(self) -> float:
        """The flange over the guide's slot that keeps the carriage in it."""
        return self.carriage_width_mm + 5.0

    @property
    def carriage_length_mm(self) -> float:
        return 1.4 * self.link_width_mm

    @property
    def guide_width_mm(self) -> float:
        return self.carriage_width_mm + 2.0 * self.clearance_mm + 2.0 * 0.5 * self.link_width_mm

    def level_bottom_mm(self, level: int) -> float:
        """z of the underside of layer ``level`` (1 = next to the bodies)."""
        return self.body_height_mm + self.gap_mm + (level - 1) * self.pitch_mm

    def level_top_mm(self, level: int) -> float:
        return self.level_bottom_mm(level) + self.link_height_mm

    def layering_settings(self) -> LayeringSettings:
        """The 2D footprints the depth ordering must keep apart, matching the solids built."""
        from linkwright.synthesis.layering import LayeringSettings

        return LayeringSettings(
            link_width_mm=self.link_width_mm,
            joint_radius_mm=0.5 * self.link_width_mm,
            connector_inset_mm=0.5 * self.link_width_mm,
            hub_radius_mm=self.hub_radius_mm if self.servo_hub else 0.0,
            cap_radius_mm=self.cap_radius_mm,
            guide_width_mm=self.guide_width_mm,
            carriage_length_mm=self.carriage_length_mm,
            carriage_width_mm=self.carriage_flange_width_mm,
            margin_mm=self.gap_mm,
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


PARAM_FIELDS = tuple(f.name for f in fields(FabParams))
