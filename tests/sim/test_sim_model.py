"""The MJCF: it compiles, steps, has the right topology, masses and exclusions, and saves."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import shapely
import simcases
from shapely.geometry import Polygon

from linkwright.fabrication.assembly import build_assembly
from linkwright.sim.model import PLA_DENSITY_KG_M3, ModelOptions, build_model, save_model
from linkwright.sim.servo import SERVOS
from linkwright.sim.shapes import convex_pieces, prism
from linkwright.sim.units import m_to_mm, mm_to_m
from linkwright.synthesis.design import Design, load_design, parse_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.geometry import Pose
from linkwright.synthesis.layering import NoLayeringError
from linkwright.synthesis.linkage import Linkage, chain_linkage, load_linkage
from linkwright.synthesis.stack import FabParams, plan_stack
from tests.conftest import bundled_examples

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BUNDLED = bundled_examples(NoLayeringError)


def _chain(k_bodies: int, seed: int) -> Linkage:
    # Any joint coordinates assemble at the first pose: that is what they are.
    rng = np.random.default_rng(seed)
    n = 3 * k_bodies + 1
    xy = rng.uniform(-100.0, 100.0, size=(n, 2))
    first = float(np.degrees(np.arctan2(*(xy[2] - xy[0])[::-1])))  # q0 -> p1
    names = [f"b{k}" for k in range(k_bodies)]
    return chain_linkage(xy, names, pose_angles_deg=[first, first + 10.0])


def _step(model: mujoco.MjModel, steps: int = 200) -> mujoco.MjData:
    data = mujoco.MjData(model)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    return data


@pytest.mark.parametrize("k_bodies", [1, 2, 3])
def test_chain_models_compile_step_and_keep_one_degree_of_freedom(k_bodies: int) -> None:
    linkage = _chain(k_bodies, seed=k_bodies)
    xy = linkage.xy
    bodies = []
    for k in range(k_bodies):
        p = xy[linkage.joint_index(f"p{k + 1}")]
        bodies.append((f"b{k}", [[0, 0], [20, 0], [20, 10], [0, 10]], Pose(p[0], p[1], 0.3 * k)))
    built = build_model(_multi_design(linkage, bodies), linkage)
    m = built.model
    # Planar count: every tree joint is 1 DOF, every connect removes 2 (its z row is idle).
    assert m.nv - 2 * m.neq == 1
    assert m.neq == k_bodies  # one loop per body of the chain
    assert all(m.eq_type[i] == mujoco.mjtEq.mjEQ_CONNECT for i in range(m.neq))
    data = _step(m)
    # Stepped with the servo holding the first pose: the loops stay shut.
    for loop in built.loops:
        a = data.site_xpos[m.site(built.sites[(loop.joint, loop.body1)]).id]
        b = data.site_xpos[m.site(built.sites[(loop.joint, loop.body2)]).id]
        assert m_to_mm(float(np.linalg.norm(a - b))) < 1e-2


def _multi_design(linkage: Linkage, bodies: list[tuple[str, list[list[float]], Pose]]) -> Design:
    return parse_design(
        {
            "format": "linkwright/design@1",
            "name": "chain",
            "units": "mm",
            "fixed_bodies": [],
            "moving_bodies": [
                {
                    "name": name,
                    "polygon": poly,
                    # the first pose is where the body rides; the second only has to differ
                    "poses": [p.to_json(), {**p.to_json(), "x": p.x_mm + 10.0}],
                    "linkage_region": [[-500, -500], [500, -500], [500, 500], [-500, 500]],
                }
                for name, poly, p in bodies
            ],
        },
        "chain",
    )


@pytest.mark.skipif(not BUNDLED, reason="no bundled example has a linkage.json yet")
@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_example_compiles_steps_and_saves(name: str, tmp_path: Path) -> None:
    design = load_design(EXAMPLES / name / "design.json")
    linkage = load_linkage(EXAMPLES / name / "linkage.json")
    built = build_model(design, linkage)
    _step(built.model, 100)
    path = save_model(built, tmp_path)
    reloaded = mujoco.MjModel.from_xml_path(str(path))
    assert reloaded.nbody == built.model.nbody and reloaded.nmesh == built.model.nmesh


def test_saved_model_loads_alone_from_anywhere(tmp_path: Path) -> None:
    linkage = simcases.fourbar()
    built = build_model(simcases.fourbar_design(linkage), linkage)
    save_model(built, tmp_path / "a")
    moved = tmp_path / "elsewhere"
    shutil.move(tmp_path / "a", moved)  # relative mesh paths: the folder can move
    reloaded = mujoco.MjModel.from_xml_path(str(moved / "model.xml"))
    assert reloaded.nmesh == built.model.nmesh == len(list((moved / "meshes").glob("*.stl")))
    assert np.allclose(reloaded.body_mass, built.model.body_mass, rtol=1e-6)
    assert reloaded.neq == 1 and reloaded.nu == 1
    _step(reloaded)


def test_exclusions_are_exactly_the_parts_on_one_pin() -> None:
    linkage = simcases.fourbar()
    built = build_model(simcases.fourbar_design(linkage), linkage)
    m = built.model
    names = {
        frozenset((m.body(int(s) >> 16).name, m.body(int(s) & 0xFFFF).name))
        for s in m.exclude_signature
    }
    # From the linkage: the parts on each joint (the world for a ground joint); from the
    # stack: the plates on each pin (a link's plate is its link's body, a connector its
    # own), and each connector with the body it stands on.
    expected = {
        frozenset(p)
        for p in [("world", "crank"), ("world", "rocker1"), ("crank", "bed"), ("bed", "rocker1")]
    }
    assert built.stack is not None
    comps = {c.name: c for c in built.stack.components}

    def body(name: str) -> str:
        return comps[name].frame if comps[name].kind == "link" else name  # type: ignore[return-value]

    for pin in built.stack.pins:
        parts = {body(c) for c in pin.components}
        expected |= {frozenset(pair) for pair in itertools.combinations(sorted(parts), 2)}
    for c in comps.values():
        if c.kind == "connector":
            expected.add(frozenset((c.name, c.frame or f"fixed:{c.body}")))
    for owner in ("bed", "floor"):  # the connectors printed with one body
        fused = [c.name for c in comps.values() if c.body == owner]
        expected |= {frozenset(pair) for pair in itertools.combinations(fused, 2)}
    # The servo hub, a body of its own printed on the crank: with the crank, and with the
    # parts on the crank's ground pin, whose cap stands in its bore; not with the tip pin's.
    assert built.stack.servo_hub
    ground = next(p for p in built.stack.pins if linkage.crank.ground in p.joints)
    expected |= {frozenset(("servo-hub", body(c))) for c in ground.components}
    assert names == expected
    tip = next(p for p in built.stack.pins if linkage.crank.tip in p.joints)
    tip_parts = {body(c) for c in tip.components} - {"crank"}
    assert tip_parts and all(frozenset(("servo-hub", b)) not in names for b in tip_parts)
    assert frozenset(("fixed:floor", "crank")) not in names  # the crank can hit the floor
    assert frozenset(("fixed:floor", "bed")) not in names
    # MuJoCo's parent filter is off, so nothing else is silently skipped.
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT


def test_masses_are_pla_at_the_printed_heights() -> None:
    """The crank is one plate: a stadium of the link width, LD tall (no hub, so nothing else
    rides on it: both its pins rise from the connectors below it)."""
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    params = FabParams(link_height_mm=5.0, body_height_mm=8.0, servo_hub=False)
    stack = plan_stack(design, linkage, params)
    built = build_model(design, linkage, ModelOptions(stack=stack))
    m = built.model
    r = 0.5 * params.link_width_mm
    length = float(np.linalg.norm(linkage.xy[2] - linkage.xy[0]))
    stadium = np.pi * r**2 + 2 * r * length  # the printed 48-gons are 0.3 % less
    expected_crank = stadium * 5.0 * 1e-9 * PLA_DENSITY_KG_M3
    assert m.body("crank").mass[0] == pytest.approx(expected_crank, rel=5e-3)
    assert m.body("crank").mass[0] < expected_crank
    # The bed: its slab, 8 mm, and its connectors with their columns and pins.
    slab = Polygon(simcases.BED).area * 8.0 * 1e-9 * PLA_DENSITY_KG_M3
    bed = m.body("bed").mass[0]
    assert slab < bed < 1.5 * slab


@pytest.mark.parametrize("name", ["garbage-truck", "sofa-bed", "wall-bed"])
def test_the_contact_geometry_is_what_fabricate_prints(name: str) -> None:
    """Every printed part (fabricate's solids, from the same stack) and the geoms of the
    MuJoCo body that is that part span the same box at the first pose: the same levels,
    heights and footprints (the holes, which MuJoCo does not model, aside)."""
    design = load_design(EXAMPLES / name / "design.json")
    linkage = load_linkage(EXAMPLES / name / "linkage.json")
    stack = plan_stack(design, linkage)
    built = build_model(design, linkage, ModelOptions(stack=stack))
    assembly = build_assembly(design, linkage, stack)
    m = built.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    body_links = linkage.body_links()
    checked = 0
    for part in assembly.parts:
        if part.kind == "spacer":
            continue
        if part.kind == "carriage":
            body = "slider"
        elif part.kind == "link":
            body = part.frame or part.name
        elif part.frame is None:
            body = f"fixed:{part.name}"
        else:
            body = body_links[part.name].name
        # The part's body and the bodies printed fused to it (its connectors, the guide).
        root = m.body(body).id
        own = {root} | {
            b for b in range(1, m.nbody) if m.body_parentid[b] == root and m.body_jntnum[b] == 0
        }
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in own and m.geom_contype[g]]
        lows, highs = [], []
        for g in geoms:
            name = m.geom(g).name
            if name in built.meshes:  # the mesh's own vertices, in its body's frame
                points = built.meshes[name][0] + data.xpos[m.geom_bodyid[g]]
                lows.append(points.min(axis=0))
                highs.append(points.max(axis=0))
            else:  # an upright cylinder: its box is exact
                lows.append(data.geom_xpos[g] - m.geom_aabb[g, 3:])
                highs.append(data.geom_xpos[g] + m.geom_aabb[g, 3:])
        lo, hi = m_to_mm(np.min(lows, axis=0)), m_to_mm(np.max(highs, axis=0))
        box = part.solid.bounding_box()
        assert np.allclose(lo, box[:3], atol=0.06), (part.name, lo, box[:3])
        assert np.allclose(hi, box[3:], atol=0.06), (part.name, hi, box[3:])
        checked += 1
    assert checked >= len(linkage.links)


def test_each_plate_sits_at_its_level_of_the_stack() -> None:
    linkage = simcases.slider_crank()
    design = simcases.slider_design(linkage)
    stack = plan_stack(design, linkage)
    built = build_model(design, linkage, ModelOptions(stack=stack))
    for c in stack.components:
        zs = {
            built.geom_layers[g]
            for g in range(built.model.ngeom)
            if built.model.geom(g).name.startswith(f"{c.name}#")
        }
        assert zs == {stack.z_mm(c.name)}, c.name
    assert all(z0 > stack.params.body_height_mm for z0, _ in (stack.z_mm(c) for c in stack.levels))


def test_a_stack_of_another_linkage_is_refused() -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    other = simcases.fourbar((90.0, 160.0))
    with pytest.raises(InputError, match="another linkage"):
        build_model(design, linkage, ModelOptions(stack=plan_stack(design, other)))


def test_the_crank_carries_the_servo_and_its_armature() -> None:
    linkage = simcases.fourbar()
    servo = SERVOS["xl430-w250"]
    built = build_model(simcases.fourbar_design(linkage), linkage, ModelOptions(servo=servo))
    m = built.model
    crank = m.joint(built.crank_joint)
    assert m.dof_armature[crank.dofadr[0]] == pytest.approx(servo.rotor_inertia_kg_m2)
    assert m.actuator_trnid[0, 0] == crank.id
    assert m.actuator_forcerange[0].tolist() == [-1.5, 1.5]


def test_unknown_payload_and_gravity_are_input_errors() -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    with pytest.raises(InputError, match=r"--payload.*'sofa'.*allowed: bed"):
        build_model(design, linkage, ModelOptions(payloads_g={"sofa": 10.0}))
    with pytest.raises(InputError, match="--gravity"):
        build_model(design, linkage, ModelOptions(gravity="sideways"))


# Shapes ---------------------------------------------------------------------------


def _star(rng: np.random.Generator, n: int) -> np.ndarray:
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = rng.uniform(20.0, 100.0, n)
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


@pytest.mark.parametrize("seed", range(8))
def test_convex_pieces_tile_a_non_convex_polygon(seed: int) -> None:
    polygon = _star(np.random.default_rng(seed), 12)
    pieces = [Polygon(p) for p in convex_pieces(polygon)]
    whole = Polygon(polygon)
    assert all(abs(p.convex_hull.area - p.area) < 1e-6 * p.area for p in pieces)
    assert sum(p.area for p in pieces) == pytest.approx(whole.area, rel=1e-9)
    assert shapely.union_all(pieces).symmetric_difference(whole).area < 1e-6 * whole.area
    assert len(pieces) < len(polygon) - 2  # merged: fewer pieces than triangles


def test_a_convex_polygon_stays_one_piece_and_an_l_becomes_two() -> None:
    assert len(convex_pieces([[0, 0], [10, 0], [10, 5], [0, 5]])) == 1
    assert len(convex_pieces(simcases.BED)) == 2


def test_prism_is_a_closed_outward_mesh_of_the_right_volume() -> None:
    import trimesh

    vertices, faces = prism([[0, 0], [2, 0], [2, 1], [0, 1]], 0.5, 3.5)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.volume == pytest.approx(6.0)


def test_units_round_trip() -> None:
    assert mm_to_m(1234.5) == pytest.approx(1.2345)
    values = np.array([0.1, 3.0, -7.5])
    assert np.allclose(m_to_mm(mm_to_m(values)), values)


def test_mesh_files_stay_in_meshes_whatever_the_names(tmp_path: Path) -> None:
    """Body names become mesh file names: a name with "/" and ".." writes nothing outside
    OUT/meshes, and names that clean to the same stem stay distinct files."""
    evil = "x/../../../../elsewhere/pwned"
    linkage = chain_linkage(simcases.FOURBAR_XY, [evil], pose_angles_deg=[90.0, 150.0])
    design = simcases.design_for(
        linkage, evil, simcases.BED, simcases.BED_POSE, {"x/floor": simcases.FLOOR}
    )
    built = build_model(design, linkage)
    out = tmp_path / "deep" / "out"
    path = save_model(built, out)
    written = {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()}
    assert all(p.parts[:2] == ("deep", "out") for p in written), written
    meshes = list((out / "meshes").glob("*.stl"))
    assert len(meshes) == built.model.nmesh
    assert all("/" not in m.name and ".." not in m.stem for m in meshes)
    reloaded = mujoco.MjModel.from_xml_path(str(path))
    assert reloaded.nmesh == built.model.nmesh
