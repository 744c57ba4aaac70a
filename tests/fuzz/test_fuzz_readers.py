"""Every reader, fed files mutated from good ones: it returns, or raises the one error
kind that means "bad input" (`InputError`, exit 2) naming the file. Never anything else.

The long profile: ``make fuzz`` (see conftest.py).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from linkwright.rig.torque import load_predicted_torque
from linkwright.synthesis.design import load_design
from linkwright.synthesis.design_xml import load_xml_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.linkage import load_linkage
from linkwright.synthesis.path.curve import load_curve
from linkwright.synthesis.path.fourbar import load_fourbar
from linkwright.synthesis.stack import load_stack
from tests.fuzz.conftest import EXAMPLES, budget
from tests.fuzz.mutate import json_file, xml_file
from tests.synthesis.test_design_xml import BED

DESIGNS = [json.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*/design.json"))]
LINKAGES = [json.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*/linkage.json"))]
STACKS = [json.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*/stack.json"))]
# A curve, and a task of targets alone (the gripper: targets, order, region, bounds).
CURVES = [
    json.loads((EXAMPLES / "curves" / "kidney.json").read_text()),
    json.loads((EXAMPLES / "gripper" / "curve.json").read_text()),
]


def _read(reader: Callable[[Path], Any], name: str, content: bytes) -> None:
    """Write ``content`` as ``name`` in a folder of its own and read it."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(content)
        try:
            reader(path)
        except InputError as exc:
            assert exc.source == str(path), exc
            assert "\n" not in str(exc), "a message is one line"


@settings(max_examples=budget(150))
@given(st.data())
def test_design_json(data: st.DataObject) -> None:
    doc = data.draw(st.sampled_from(DESIGNS))
    _read(load_design, "design.json", data.draw(json_file(doc)))


@settings(max_examples=budget(150))
@given(st.data())
def test_linkage_json(data: st.DataObject) -> None:
    doc = data.draw(st.sampled_from(LINKAGES))
    _read(load_linkage, "linkage.json", data.draw(json_file(doc)))


@settings(max_examples=budget(100))
@given(st.data())
def test_stack_json(data: st.DataObject) -> None:
    doc = data.draw(st.sampled_from(STACKS))
    _read(load_stack, "stack.json", data.draw(json_file(doc)))


@settings(max_examples=budget(100))
@given(st.data())
def test_curve_json(data: st.DataObject) -> None:
    _read(load_curve, "curve.json", data.draw(json_file(data.draw(st.sampled_from(CURVES)))))


@settings(max_examples=budget(100))
@given(st.data())
def test_original_tool_xml(data: st.DataObject) -> None:
    _read(load_xml_design, "bed.xml", data.draw(xml_file(BED)))


@settings(max_examples=budget(60))
@given(st.data())
def test_verify_json(truck: Path, data: st.DataObject) -> None:
    doc = json.loads((truck / "verify.json").read_text())
    _read(lambda p: load_predicted_torque(p.parent), "verify.json", data.draw(json_file(doc)))


@settings(max_examples=budget(60))
@given(st.data())
def test_fourbar_json(truck: Path, data: st.DataObject) -> None:
    doc = json.loads((truck / "fourbar.json").read_text())
    _read(load_fourbar, "fourbar.json", data.draw(json_file(doc)))
