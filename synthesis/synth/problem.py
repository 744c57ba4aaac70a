"""What synthesis needs of a design, computed once: the `Problem` (the design's arrays) and
the `Scene` and `Checks` the compiled kernels read (packed polygons, distance fields of the
fixed bodies and avoid regions, the bounds of the hard constraints).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import shapely

from linkwright.synthesis.design import Design, SearchSettings, Weights
from linkwright.synthesis.geometry import FloatArray, transform_points
from linkwright.synthesis.hold import END_MARGIN_DEG
from linkwright.synthesis.layering import LayeringSettings
from linkwright.synthesis.linkage import MIN_JOINT_SPACING_MM
from linkwright.synthesis.synth.geom import Field, Polygons, distance_field, pack_polygons
from linkwright.synthesis.synth.polygons import inner_point

# The paper's weights (1, 1, 10, 1) were tuned in its authors' scene units, where a moving
# body's d is about 4 to 8 units (their published designs: the garbage truck's container has
# d = 7.7, the sofa bed's backrest 4.3). Measuring lengths in units of d / 5 keeps the balance
# those weights strike between E_acc (squared) and E_loc, E_size (linear) for any drawing's
# units; with plain "lengths / d" a pose error costs ~25 times less against a link's length.
SCENE_UNITS_PER_D = 5.0
# E_acc alone is measured in units of d / 100. It is squared and the other terms are
# linear, so the unit sets the pose error at which a shorter link and a truer pose break
# even: about (unit of E_acc)^2 / (unit of the others) times the number of poses per
# erroneous one. In d / 5 that is several tenths of d (the old winners missed poses by 5-20
# mm and 5-20 deg on 50 mm bodies). d / 50 held while E_acc was measured where the crank tip
# is carried, which overstates a linkage that does not meet its poses; measured where it
# stops (`accuracy.best_pose_angles`), the winners of 11 of 18 problems of four to six
# poses with an exact answer missed some pose by more than 0.5 mm (up to 2.7 mm) for
# shorter links, and the three-pose excavator's by 0.14 mm (benchmarks/RESULTS.md). In
# d / 100 4 of the 18 do, by at most 1.3 mm (as many as before the stops moved), the
# excavator none: a linkage that can meet the poses mostly does, and one that cannot comes
# as close as the other costs allow.
ACCURACY_UNITS_PER_D = 100.0
# Two pins closer than fabrication's keep-out radius of a pin (with its spacers and cap)
# cannot both be built; the depth ordering judges the rest.
PIN_SPACING_MM = LayeringSettings().joint_radius_mm
# A link shorter than this fraction of d is degenerate whatever the drawing's units.
_MIN_LINK_D = 0.05
# Consecutive poses at crank angles closer than this cannot be told apart (an order defect).
MIN_POSE_STEP_RAD = 1e-3
# The "reach" test: on its branch, every moving joint at each pose angle must lie within this
# many d of where the candidate's (perturbed) poses put it. It separates the other assembly
# branch (off by about a link length) from a merely inexact fit, which E_acc then scores.
REACH_D = 0.5
# The winner must come near every key pose: no body's outline, RMS over its vertices, may
# sit farther than this fraction of the body's extent (its farthest vertex from its
# centroid; not d, which is a few mm for a thin panel) from where its input pose puts it:
# about a 30 deg turn, or a shift by half the body's half-length. It is a floor, not the
# measure of accuracy (E_acc is): the sampled poses drift by sigma * d and E_acc prices
# the drift, but a chain that cannot carry a body through its poses otherwise ends "valid"
# with the body far from them (bed2 as one Watt-I chain, before this test: 405 mm and
# 166 deg from its last pose, 3.4 extents).
POSE_MISS_EXTENT = 0.5
# The continuous collision test may leave a penetration this deep unseen between two crank
# steps; MuJoCo reports contacts from 0.05 mm.
CONTACT_DEPTH_MM = 0.02
# Bisections of a crank step whose two ends cannot prove it free (2**5 = 32 sub-steps).
BISECTIONS = 5
# Edges of a body are halved for the field's cull down to pieces this many field cells
# long: a piece's bound is its midpoint's less half its length.
_PIECE_CELLS = 2.0


class Scene(NamedTuple):
    """The design as the kernels read it (K bodies, N poses; mm and rad).

    poses: ``(K, N, 3)`` input poses; d: ``(K,)`` the paper's d per body; d_ref: their mean;
    centroid: ``(K, 2)`` and extent: ``(K,)`` each body's centroid (body frame) and the
    largest distance of a vertex from it; bodies: body-frame outlines; piece_mm: the
    shortest piece of an edge the fixed field's cull tries before the exact test (a few
    field cells); fixed, avoid: world polygons, with their distance fields, and avoid_owner
    ``(A,)`` the body an avoid region belongs to (-1: every link's);
    regions: the linkage regions (one per body); tol: touching is not colliding below it.
    inset, inset_owner: the parts of each body (body frame) and, fixed_inset and its owner,
    of each fixed body that lie a connector's inset inside it, where connector columns
    stand; plate_half_width_mm, pin_radius_mm, layer_margin_mm, guide_half_width_mm,
    guide_reach_mm: the footprints of `synthesis.layering.LayeringSettings`
    (`synthesis.synth.layers`).
    """

    poses: FloatArray
    d: FloatArray
    d_ref: float
    centroid: FloatArray
    extent: FloatArray
    bodies: Polygons
    piece_mm: float
    fixed: Polygons
    fixed_field: Field
    avoid: Polygons
    avoid_owner: np.ndarray
    avoid_field: Field
    regions: Polygons
    tol: float
    inset: Polygons
    inset_owner: np.ndarray
    fixed_inset: Polygons
    fixed_inset_owner: np.ndarray
    fixed_inset_exact: np.ndarray
    plate_half_width_mm: float
    pin_radius_mm: float
    layer_margin_mm: float
    guide_half_width_mm: float
    guide_reach_mm: float


class Checks(NamedTuple):
    """The bounds of the hard constraints and the cost weights, as the kernels read them.

    step_rad: the crank step of the sweep; min_transmission_rad: Sec. 5.4's bound;
    shortest_mm: least distance between two joints; reach_d, min_pose_step_rad: see the
    module constants; depth_mm, bisections, end_margin_rad: the continuous collision test
    (`synthesis.hold.END_MARGIN_DEG`); units: scene
    units per d, accuracy_units: E_acc's; weights: ``(4,)`` Eq. 14's (accuracy, smoothness,
    location, size).
    """

    step_rad: float
    min_transmission_rad: float
    shortest_mm: float
    reach_d: float
    min_pose_step_rad: float
    depth_mm: float
    bisections: int
    end_margin_rad: float
    units: float
    accuracy_units: float
    weights: FloatArray


@dataclass(frozen=True, eq=False)
class Problem:
    """A design prepared for synthesis (design body order throughout).

    region_scale: how much the linkage regions joints are drawn in are enlarged about the
    centres of their bounding boxes (`sampling_region`), as the original tools enlarge
    them 2x and then 3x when no candidate is found; E_loc is still measured from the
    regions as drawn (the tools' distance map is of those). hold_rule: whether every
    candidate is held to the servo's hold rule as it is evaluated (`synthesis.synth.holding`),
    as a search does again where its elite failed the rule.
    """

    design: Design
    body_names: tuple[str, ...]
    scene: Scene
    region_scale: float = 1.0
    hold_rule: bool = False

    def sampling_region(self, body: int) -> FloatArray:
        """``(R, 2) float64``: body ``body``'s linkage region [mm], enlarged by
        `region_scale` about the centre of its bounding box (``enlargePolygon``)."""
        region = self.design.moving_bodies[body].linkage_region
        # As drawn, bit for bit, at scale 1: the samples of a search that needs no
        # enlargement stay what they were.
        return region if self.region_scale == 1.0 else enlarged_polygon(region, self.region_scale)

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    @property
    def n_poses(self) -> int:
        return int(self.scene.poses.shape[1])

    @property
    def poses(self) -> FloatArray:
        return self.scene.poses

    @property
    def d_mm(self) -> FloatArray:
        return self.scene.d

    @property
    def d_ref_mm(self) -> float:
        """One length scale for terms that mix bodies (E_size, E_rigid): the mean d."""
        return self.scene.d_ref

    def outline_miss_mm(self, achieved: FloatArray) -> FloatArray:
        """``(K, N)``: RMS over each body's outline vertices of how far the poses ``achieved
        (K, N, 3)`` (mm, rad) put them from where the input poses do."""
        bodies = self.scene.bodies
        n_bodies, n_poses = achieved.shape[0], achieved.shape[1]
        miss = np.empty((n_bodies, n_poses))
        for k in range(n_bodies):
            outline = bodies.xy[bodies.start[k] : bodies.start[k + 1]]
            there = transform_points(achieved[k], outline)
            wanted = transform_points(self.poses[k], outline)
            miss[k] = np.sqrt(np.mean(np.sum((there - wanted) ** 2, axis=-1), axis=-1))
        return miss

    def checks(self, search: SearchSettings, weights: Weights) -> Checks:
        return Checks(
            step_rad=float(np.radians(search.step_deg)),
            min_transmission_rad=float(np.radians(search.min_transmission_deg)),
            shortest_mm=max(_MIN_LINK_D * self.d_ref_mm, MIN_JOINT_SPACING_MM, PIN_SPACING_MM),
            reach_d=REACH_D,
            min_pose_step_rad=MIN_POSE_STEP_RAD,
            depth_mm=CONTACT_DEPTH_MM,
            bisections=BISECTIONS,
            end_margin_rad=float(np.radians(END_MARGIN_DEG)),
            units=SCENE_UNITS_PER_D,
            accuracy_units=ACCURACY_UNITS_PER_D,
            weights=np.array(
                [weights.accuracy, weights.smoothness, weights.location, weights.size]
            ),
        )


def enlarged_polygon(polygon: FloatArray, scale: float) -> FloatArray:
    """``(R, 2) float64``: ``polygon (R, 2)`` scaled by ``scale`` about the centre of its
    axis-aligned bounding box."""
    centre = 0.5 * (polygon.min(axis=0) + polygon.max(axis=0))
    return centre + scale * (polygon - centre)


def make_problem(design: Design) -> Problem:
    bodies = design.moving_bodies
    polygons = [b.polygon for b in bodies]
    centroid = np.array(
        [shapely.get_coordinates(shapely.centroid(shapely.polygons(p)))[0] for p in polygons]
    )
    extent = np.array(
        [np.max(np.hypot(*(p - c).T)) for p, c in zip(polygons, centroid, strict=True)]
    )
    poses = np.stack([b.pose_array() for b in bodies])
    world = [transform_points(poses[k], p).reshape(-1, 2) for k, p in enumerate(polygons)]
    everything = np.concatenate(
        [*world, *(b.polygon for b in design.fixed_bodies), *(b.linkage_region for b in bodies)]
    )
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = float(np.max(hi - lo)) + float(np.max(extent))
    # The fields cover where anything can be while the linkage moves it: the scene and a
    # body's size around it (farther, the bound is the distance to the polygons' box).
    scene_box = np.array([*(lo - 2 * extent.max()), *(hi + 2 * extent.max())])
    fixed = pack_polygons(
        [b.polygon for b in design.fixed_bodies],
        [inner_point(b.polygon) for b in design.fixed_bodies],
    )
    # The design's shared avoid regions, then each body's own.
    avoid_list = [(-1, r) for r in design.avoid_regions] + [
        (k, r) for k, b in enumerate(bodies) for r in b.avoid_regions
    ]
    avoid = pack_polygons([r for _, r in avoid_list], [inner_point(r) for _, r in avoid_list])
    fixed_field = distance_field(fixed, scene_box)
    avoid_field = distance_field(avoid, scene_box)
    d = np.array([b.bounding_box_min_side_mm() for b in bodies])
    cells = [f.h for f in (fixed_field, avoid_field) if not f.empty]
    body_polys = pack_polygons(polygons, [inner_point(p) for p in polygons])
    scene = Scene(
        poses=poses,
        d=d,
        d_ref=float(np.mean(d)),
        centroid=centroid,
        extent=extent,
        bodies=body_polys,
        piece_mm=_PIECE_CELLS * min(cells, default=0.1 * float(d.min())),
        fixed=fixed,
        fixed_field=fixed_field,
        avoid=avoid,
        avoid_owner=np.array([k for k, _ in avoid_list], dtype=np.int64),
        avoid_field=avoid_field,
        regions=pack_polygons(
            [b.linkage_region for b in bodies], [inner_point(b.linkage_region) for b in bodies]
        ),
        # Micrometres at a scene of metres: far below drawing precision, far above rounding.
        tol=1e-6 * span,
        **_insets(design),
    )
    return Problem(design, tuple(b.name for b in bodies), scene)


def _insets(design: Design) -> dict[str, Any]:
    """The Scene fields of `synthesis.synth.layers`, from the layering's own settings.

    A body is shrunk where the layering shrinks it, at its first pose in the world (a thin
    body's fallback inset depends on its world bounding box), then taken to its own frame.
    """
    settings = LayeringSettings()
    first = [b.poses[0] for b in design.moving_bodies]
    world = [pose.apply(b.polygon) for pose, b in zip(first, design.moving_bodies, strict=True)]
    inset, owner = _inset_pieces(world, settings.connector_inset_mm)
    local = [
        transform_points(_inverse(first[int(k)].as_array()), inset.xy[lo:hi])
        for k, lo, hi in zip(owner, inset.start[:-1], inset.start[1:], strict=True)
    ]
    inset = pack_polygons(local, [inner_point(piece) for piece in local])
    fixed = [b.polygon for b in design.fixed_bodies]
    fixed_inset, fixed_owner = _inset_pieces(fixed, settings.connector_inset_mm)
    # The slider guide's arm shrinks a fixed body without the thin-body fallback.
    exact = [
        not shapely.make_valid(shapely.polygons(f)).buffer(-settings.connector_inset_mm).is_empty
        for f in fixed
    ]
    return {
        "inset": inset,
        "inset_owner": owner,
        "fixed_inset": fixed_inset,
        "fixed_inset_owner": fixed_owner,
        "fixed_inset_exact": np.array(exact, dtype=np.bool_),
        "plate_half_width_mm": 0.5 * settings.link_width_mm,
        "pin_radius_mm": settings.joint_radius_mm,
        "layer_margin_mm": settings.margin_mm,
        "guide_half_width_mm": 0.5 * settings.guide_width_mm,
        # The guide runs this far past either end of the slider's travel (`layering._guide`).
        "guide_reach_mm": 0.5 * settings.carriage_length_mm + 0.5 * settings.link_width_mm,
    }


def _inverse(pose: FloatArray) -> FloatArray:
    """The pose ``(3,)`` that undoes ``pose``: world to its frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([-(c * pose[0] + s * pose[1]), s * pose[0] - c * pose[1], -pose[2]])


def _inset_pieces(polygons: list[FloatArray], inset_mm: float) -> tuple[Polygons, np.ndarray]:
    """Each polygon shrunk by ``inset_mm`` as `synthesis.layering.connector_attachment`
    shrinks it (a quarter of the smaller side when too thin; a speck at the centroid of a
    sliver), cut into its pieces (their outer rings, in shapely's order), with the index of
    the polygon each piece came from."""
    pieces: list[FloatArray] = []
    owner: list[int] = []
    for k, polygon in enumerate(polygons):
        shape = shapely.make_valid(shapely.polygons(polygon))
        inner = shape.buffer(-inset_mm) if inset_mm > 0 else shape
        if inner.is_empty:
            x0, y0, x1, y1 = shape.bounds
            inner = shape.buffer(-0.25 * min(x1 - x0, y1 - y0))
        if inner.is_empty:
            inner = shape.centroid.buffer(1e-3, quad_segs=1)
        for part in getattr(inner, "geoms", [inner]):
            if part.geom_type != "Polygon" or part.is_empty:
                continue
            # The ring as shapely has it: `synthesis.synth.layers` follows its edge order where
            # the layering's shapely calls do.
            pieces.append(np.asarray(part.exterior.coords, dtype=np.float64)[:-1])
            owner.append(k)
    inner_points = [inner_point(p) for p in pieces]
    return pack_polygons(pieces, inner_points), np.array(owner, dtype=np.int64)


def _pieces(bodies: Polygons, length_mm: float) -> tuple[FloatArray, np.ndarray]:
    """Every edge of every outline cut into equal pieces no longer than ``length_mm``."""
    rows: list[tuple[float, float, float]] = []
    start = [0]
    for k in range(bodies.start.size - 1):
        lo, hi = int(bodies.start[k]), int(bodies.start[k + 1])
        for i in range(lo, hi):
            a = bodies.xy[i]
            b = bodies.xy[i + 1 if i + 1 < hi else lo]
            length = float(np.hypot(*(b - a)))
            n = max(1, int(np.ceil(length / length_mm)))
            for m in range(n):
                mid = a + (b - a) * (m + 0.5) / n
                rows.append((float(mid[0]), float(mid[1]), length / (2 * n)))
            start.append(len(rows))
    return np.array(rows, dtype=np.float64).reshape(-1, 3), np.array(start, dtype=np.int64)
