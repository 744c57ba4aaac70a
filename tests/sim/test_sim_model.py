"""The MJCF: it compiles, steps, has the right topology, masses and exclusions, and saves."""

from __future__ import annotations

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import shapely
import simcases
from shapely.geometry import Polygon

from sim.model import PLA_DENSITY_KG_M3, Fabrication, ModelOptions, build_model, save_model
from sim.servo import SERVOS
from sim.shapes import convex_pieces, link_outline, prism
from sim.units import m_to_mm, mm_to_m
from synthesis.design import Design, load_design, parse_design
from synthesis.errors import InputError
from synthesis.geometry import Pose
from synthesis.linkage import Linkage, chain_linkage, load_linkage

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BUNDLED = sorted(p.parent.name for p in EXAMPLES.glob("*/linkage.json"))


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


def test_exclusions_are_exactly_the_pairs_that_share_a_joint() -> None:
    linkage = simcases.fourbar()
    built = build_model(simcases.fourbar_design(linkage), linkage)
    m = built.model
    names = {
        frozenset((m.body(int(s) >> 16).name, m.body(int(s) & 0xFFFF).name))
        for s in m.exclude_signature
    }
    expected = {
        frozenset(p)
        for p in [("world", "crank"), ("world", "rocker1"), ("crank", "bed"), ("bed", "rocker1")]
    }
    assert names == expected
    # MuJoCo's parent filter is off, so nothing else is silently skipped.
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT


def test_masses_are_pla_at_the_printed_thickness() -> None:
    linkage = simcases.fourbar()
    fab = Fabrication(link_thickness_mm=5.0, body_thickness_mm=8.0)
    design = simcases.fourbar_design(linkage)
    built = build_model(design, linkage, ModelOptions(fabrication=fab))
    m = built.model
    crank_outline = link_outline(linkage.xy[[0, 2]], 0.5 * fab.link_width_mm)
    expected_crank = Polygon(crank_outline).area * 5.0 * 1e-9 * PLA_DENSITY_KG_M3
    assert m.body("crank").mass[0] == pytest.approx(expected_crank, rel=1e-6)
    bed_link = Polygon(link_outline(linkage.xy[[2, 3]], 5.0)).area * 5.0
    bed_body = Polygon(simcases.BED).area * 8.0
    expected_bed = (bed_link + bed_body) * 1e-9 * PLA_DENSITY_KG_M3
    assert m.body("bed").mass[0] == pytest.approx(expected_bed, rel=1e-6)


def test_default_layers_put_every_link_on_its_own_depth() -> None:
    linkage = simcases.slider_crank()
    built = build_model(simcases.slider_design(linkage), linkage)
    link_layers = [
        built.geom_layers[g]
        for g, lab in enumerate(built.geom_labels)
        if built.model.geom(g).name.startswith(("link:", "slider"))
    ]
    assert len(link_layers) == len(set(link_layers)) == 3  # crank, coupler, block
    body_top = Fabrication().body_thickness_mm
    assert all(z0 > body_top for z0, _ in link_layers)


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
