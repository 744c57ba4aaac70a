"""stack.json: the one depth stack that synth writes and verify and fabricate read."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from linkwright import cli
from linkwright.synthesis.design import Design, load_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.layering import (
    NoLayeringError,
    layering_problem,
    solve_layering,
    violations,
)
from linkwright.synthesis.linkage import Linkage, load_linkage, save_linkage
from linkwright.synthesis.stack import (
    STACK_FILE,
    FabParams,
    Stack,
    StackError,
    hubless_settings,
    load_stack,
    plan_stack,
    save_stack,
    stack_for,
)
from tests.conftest import plate_problem

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture
def truck(tmp_path: Path) -> Path:
    folder = tmp_path / "truck"
    folder.mkdir()
    for name in ("design.json", "linkage.json"):
        shutil.copy(EXAMPLES / "garbage-truck" / name, folder / name)
    return folder


def test_a_planned_stack_satisfies_its_ordering_and_survives_the_file(truck: Path) -> None:
    design, linkage = load_design(truck / "design.json"), load_linkage(truck / "linkage.json")
    stack = plan_stack(design, linkage)
    problem = layering_problem(design, linkage, stack.params.layering_settings())
    assert violations(problem.constraints, stack.levels) == []
    for pin in stack.pins:  # bottom-up: each pin rises from its lowest plate
        levels = [stack.levels[c] for c in pin.components]
        assert levels == sorted(levels)
    save_stack(stack, truck / STACK_FILE)
    again = load_stack(truck / STACK_FILE, linkage)
    assert again.digest() == stack.digest()
    assert again.levels == stack.levels and again.params == stack.params
    # Eq. 20: a level's plate lies LD + JD + 2 GP above the one below it.
    p = stack.params
    assert stack.z_mm("link:crank")[0] == pytest.approx(
        p.body_height_mm + p.gap_mm + (stack.levels["link:crank"] - 1) * p.pitch_mm
    )


def test_stack_for_reads_the_file_only_when_it_fits_the_linkage_and_settings(
    truck: Path,
) -> None:
    design, linkage = load_design(truck / "design.json"), load_linkage(truck / "linkage.json")
    assert stack_for(truck, design, linkage)[1] == "planned: no stack.json"
    stack = plan_stack(design, linkage)
    save_stack(stack, truck / STACK_FILE)
    read, why = stack_for(truck, design, linkage)
    assert why == STACK_FILE and read.digest() == stack.digest()
    assert stack_for(truck, design, linkage, FabParams())[1] == STACK_FILE
    wide, why = stack_for(truck, design, linkage, FabParams(gap_mm=0.6))
    assert why == "planned: other print settings" and wide.params.gap_mm == pytest.approx(0.6)
    angles = linkage.pose_angles_deg.copy()
    angles[-1] -= 1.0  # another linkage: the same joints, stopping a degree sooner
    moved = replace(linkage, pose_angles_deg=angles)
    assert stack_for(truck, design, moved)[1] == "planned: stack.json is for another linkage"
    with pytest.raises(StackError, match="another linkage"):
        load_stack(truck / STACK_FILE, moved)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.update(format="linkwright/stack@9"), "format"),
        (lambda d: d["components"][0].update(level=0), "components[0].level"),
        (lambda d: d["components"][1].update(segments=[[0, 0, 1, 1, -2]]), "components[1]"),
        (lambda d: d["components"][1].update(segments=[[0, 0, 1, 1, 1e-300]]), "components[1]"),
        (lambda d: d["params"].update(gap_mm=-1), "params.gap_mm"),
        (lambda d: d["pins"][0].update(components=["nowhere"]), "pins[0].components"),
        (lambda d: d.pop("pins"), None),
        (lambda d: d["components"][0].update(frame="nowhere"), "components[0]"),
        (lambda d: d["components"][2].update(attachment=[1.0]), "components[2].attachment"),
        (lambda d: d["pins"][0].update(joints=["zz"]), "pins[0].joints"),
    ],
)
def test_a_malformed_stack_is_exit_2_naming_the_field(
    truck: Path, capsys: pytest.CaptureFixture[str], edit: object, field: str | None
) -> None:
    design, linkage = load_design(truck / "design.json"), load_linkage(truck / "linkage.json")
    data = plan_stack(design, linkage).to_json()
    edit(data)  # type: ignore[operator]
    (truck / STACK_FILE).write_text(json.dumps(data))
    with pytest.raises(InputError) as error:  # as verify and fabricate read it
        stack_for(truck, design, linkage)
    assert str(truck / STACK_FILE) in str(error.value)
    if field is not None:
        assert error.value.field is not None and error.value.field.startswith(field)
    assert cli.main(["fabricate", str(truck), "--no-render"]) == 2
    assert not (truck / "fabrication.json").exists()
    assert STACK_FILE in capsys.readouterr().err


def test_verify_and_fabricate_read_the_stack_synth_wrote_and_say_when_it_changes(
    truck: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bundled truck's stack, as synth writes it: verify and fabricate both use it (the
    same digest in both records); fabricate with a wider gap prints another stack, writes
    it, and warns that verify checked the old one."""
    design, linkage = load_design(truck / "design.json"), load_linkage(truck / "linkage.json")
    save_stack(plan_stack(design, linkage), truck / STACK_FILE)
    save_linkage(linkage, truck / "linkage.json")
    assert cli.main(["verify", str(truck), "--no-render"]) == 0
    assert cli.main(["fabricate", str(truck), "--no-render"]) == 0
    verified = json.loads((truck / "verify.json").read_text())["stack"]
    printed = json.loads((truck / "fabrication.json").read_text())["stack"]
    assert verified["source"] == printed["source"] == STACK_FILE
    assert verified["sha256"] == printed["sha256"] == load_stack(truck / STACK_FILE).digest()
    capsys.readouterr()
    assert cli.main(["fabricate", str(truck), "--no-render", "--gap", "0.6"]) == 0
    err = capsys.readouterr().err
    assert "verify.json checked another stack" in err and "other print settings" in err
    rewritten = load_stack(truck / STACK_FILE)
    assert rewritten.params.gap_mm == pytest.approx(0.6)
    assert json.loads((truck / "fabrication.json").read_text())["stack"]["sha256"] == (
        rewritten.digest()
    )
    # verify now checks the stack that is printed: its record follows.
    assert cli.main(["verify", str(truck), "--no-render"]) == 0
    assert json.loads((truck / "verify.json").read_text())["stack"]["sha256"] == (
        rewritten.digest()
    )
    assert json.loads((truck / "verify.json").read_text())["clearance"]["gap_mm"] == 0.6


def _hub_blocked() -> tuple[Design, Linkage]:
    """A crank-rocker whose rocker sweeps under the crank's ground pin, where the servo
    horn's hub would stand: the rocker must lie below the crank there, and above the plate's
    connector at the crank's tip, which the crank rises from."""
    xy = {"q0": [0.0, 0.0], "r0": [-3.5, -29.5], "p1": [18.0, 24.0], "q1": [49.2, 83.4]}
    floor = [[-80, -80], [200, -80], [200, -60], [-80, -60]]
    region = [[-60, -50], [150, -50], [150, 120], [-60, 120]]
    first = float(np.degrees(np.arctan2(24.0, 18.0)))
    return plate_problem(xy, [first + 30.0, first + 60.0], floor, region)


def test_a_crank_with_no_room_for_the_hub_is_stacked_without_it_naming_why() -> None:
    design, linkage = _hub_blocked()
    params = FabParams().snapped()
    with pytest.raises(NoLayeringError):
        solve_layering(layering_problem(design, linkage, params.layering_settings()))
    stack = plan_stack(design, linkage)
    assert not stack.servo_hub
    (warning,) = [w for w in stack.warnings if "servo-horn hub" in w]
    # It names the hub's own constraint that cannot hold, not the whole cycle around it.
    assert "link:rocker1 below link:crank (passes under the servo hub" in warning
    bare = layering_problem(design, linkage, hubless_settings())
    assert violations(bare.constraints, stack.levels) == []
    # Synthesis hands over the hub-less sweep it already made: the same stack, not swept
    # again; a sweep made with other footprints is not taken for it.
    again = plan_stack(design, linkage, hubless=bare)
    assert again.levels == stack.levels and again.warnings == stack.warnings
    other = layering_problem(design, linkage, replace(hubless_settings(), link_width_mm=14.0))

    def radii(s: Stack) -> list[float]:
        return [seg.radius_mm for c in s.components for seg in c.segments]

    assert radii(plan_stack(design, linkage, hubless=other)) == radii(stack)
    assert radii(stack) != [r for c in other.components for r in (s.radius_mm for s in c.segments)]


@pytest.mark.parametrize("example", ["hub-blocked", "wall-bed", "sofa-bed", "power-shovel"])
def test_the_hub_sweep_takes_from_the_hubless_one_only_what_the_hub_leaves_alone(
    example: str,
) -> None:
    """The servo hub's sweep, handed the hub-less one (as `plan_stack` is by synthesis),
    makes the very problem it makes alone: the same constraints, their reasons' crank
    angles too. It takes the verdict of every test whose two footprints are the hub-less
    sweep's bit for bit, and measures again those of the crank, which the hub widens (and
    the hub's own): the cases are a crank-rocker the hub blocks, a K = 2 chain, a
    slider-crank (the carriage's tests) and a K = 3 chain."""
    if example == "hub-blocked":
        design, linkage = _hub_blocked()
    else:
        folder = EXAMPLES / example
        design, linkage = load_design(folder / "design.json"), load_linkage(folder / "linkage.json")
    settings = FabParams().snapped().layering_settings()
    assert settings.hub_radius_mm > 0.0
    bare = layering_problem(design, linkage, hubless_settings())
    alone = layering_problem(design, linkage, settings)
    reusing = layering_problem(design, linkage, settings, like=bare)
    assert reusing.constraints == alone.constraints
    assert [c.name for c in reusing.components] == [c.name for c in alone.components]
    assert np.array_equal(reusing.crank_deg, alone.crank_deg)
    assert bare.sweep is not None and reusing.sweep is not None
    crank = f"link:{linkage.crank_link.name}"
    taken = {key for key, hits in reusing.sweep.hits.items() if bare.sweep.hits.get(key) is hits}
    measured = set(reusing.sweep.hits) - taken
    assert taken and measured
    assert all(crank in key or "hub" in key for key in measured), measured
    assert not any(crank in key or "hub" in key for key in taken), taken


@pytest.mark.parametrize("crank_mm", [12.0, 15.0])
def test_the_crank_tips_cap_never_stands_in_the_servo_hub(crank_mm: float) -> None:
    """The crank tops its tip pin, so that pin's snap cap stands on the crank's top face:
    inside the hub's ring (10.75 mm) when the crank is short. Such a crank (the bulldozer's
    seed 2 was 11.6 mm) is stacked without the hub, saying why and what length it needs; a
    crank long enough keeps it. Either way fabricate's solids do not meet."""
    from linkwright.fabrication.assembly import build_assembly
    from linkwright.fabrication.pipeline import check_angles_deg, collisions

    first = 90.0
    xy = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [0.0, crank_mm], "q1": [110.0, 90.0]}
    design, linkage = plate_problem(xy, [first + 30.0, first + 60.0])
    stack = plan_stack(design, linkage)
    room = crank_mm >= FabParams().hub_radius_mm + FabParams().cap_radius_mm + FabParams().gap_mm
    assert stack.servo_hub is room
    hub_warnings = [w for w in stack.warnings if "servo-horn hub" in w]
    if room:
        assert hub_warnings == []
    else:
        (warning,) = hub_warnings
        assert "pin p1's snap cap would stand in the servo hub: 12.00 mm" in warning
        assert "the hub needs 14.25" in warning
    assembly = build_assembly(design, linkage, stack)
    assert collisions(assembly, check_angles_deg(linkage, 5)) == []
