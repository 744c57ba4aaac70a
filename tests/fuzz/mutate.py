"""Hypothesis strategies that turn a good input file into a hostile one.

A file is mutated as a hostile but realistic user (or a broken editor, a full disk, a
script with a bug) would: a number replaced by an extreme one, a field dropped or
added, a value of the wrong type, a path-like or enormous name, a list grown past its
limit, nesting, and then the bytes themselves: another encoding, a truncation, a
stray byte. `json_file` does it to a decoded JSON document, `xml_file` to the
original tool's XML (attribute values and elements).
"""

from __future__ import annotations

import contextlib
import copy
import json
import re
from typing import Any

from hypothesis import strategies as st

# Values a number is replaced by: the edges of every range the readers state, and the
# edges of float64 and of Python's int-to-string conversion.
EXTREME_NUMBERS: list[Any] = [
    0,
    -0.0,
    1,
    -1,
    2,
    3,
    0.5,
    1e-300,
    5e-324,
    0.01,
    45.0,
    360.0,
    3600.0,
    3601.0,
    1e6,
    1e6 + 1,
    -1e7,
    1e12,
    1e200,
    -1e200,
    1e308,
    -1e308,
    float("inf"),
    float("-inf"),
    float("nan"),
    2**31,
    2**53 + 1,
    2**63,
    -(2**63),
    2**64,
]
# Strings that stand for raw JSON text json.dumps cannot write: an integer of 5000
# digits (Python refuses to convert it) and a 100,000-deep nesting (json.dumps recurses).
_HUGE_INT = "\x01huge-int\x01"
_DEEP = "\x01deep\x01"
_RAW = {
    _HUGE_INT: "9" * 5000,
    _DEEP: "[" * 100_000 + "]" * 100_000,
}
NASTY_STRINGS: list[str] = [
    "",
    " ",
    ".",
    "..",
    "x/../../../../elsewhere/pwned",
    "/etc/passwd",
    "a\x00b",
    "con",
    "-o",
    "é",
    "\U0001f642" * 50,
    "a" * 10_000,
    "\ud800",  # a lone surrogate: not encodable as UTF-8
    _HUGE_INT,
    _DEEP,
]
WRONG_TYPES: list[Any] = [None, True, False, "12", "", [], {}, [[1, 2]], {"a": 1}, [None]]


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every node's path in the document, the root included (as ``()``)."""
    found = [prefix]
    if isinstance(node, dict):
        for key, value in node.items():
            found.extend(_paths(value, (*prefix, key)))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            found.extend(_paths(value, (*prefix, index)))
    return found


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    """``doc`` with the node at ``path`` replaced by ``value`` (the root: ``value``)."""
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _drop(doc: Any, path: tuple[Any, ...]) -> Any:
    if not path:
        return {}
    parent = _get(doc, path[:-1])
    del parent[path[-1]]
    return doc


# Changes to a number that most readers accept: the file stays valid and reaches the
# code behind the reader (the solvers, the physics, the solids) with odd geometry.
_FACTORS = [-1.0, 0.0, 1e-3, 0.1, 0.5, 0.99, 1.01, 2.0, 10.0, 1e3]
_SHIFTS = [1e-9, 1e-3, 1.0, -5.0, 50.0, -500.0]
_KINDS = ["number", "number", "number", "drop", "type", "string", "grow", "nest", "key"]


def _is_number(node: Any) -> bool:
    return isinstance(node, (int, float)) and not isinstance(node, bool)


@st.composite
def mutated_document(
    draw: st.DrawFn, doc: Any, avoid: tuple[str, ...] = (), plausible: float = 0.0
) -> Any:
    """``doc`` (not changed) after one to three mutations of its tree.

    ``avoid``: top-level keys not to touch (a command fuzzed for its geometry keeps its
    search budget, which the readers' own fuzzing covers). ``plausible``: the share of
    mutations that scale or shift a number, leaving the file valid more often than not.
    """
    doc = json.loads(json.dumps(doc))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if not (p and p[0] in avoid)]
        numbers = [p for p in paths if _is_number(_get(doc, p))]
        if numbers and draw(st.floats(0.0, 1.0)) < plausible:
            path = draw(st.sampled_from(numbers))
            value = float(_get(doc, path))
            if draw(st.booleans()):
                value *= draw(st.sampled_from(_FACTORS))
            else:
                value += draw(st.sampled_from(_SHIFTS))
            doc = _set(doc, path, max(-1e6, min(1e6, value)))
            continue
        path = draw(st.sampled_from(paths))
        node = _get(doc, path)
        kind = draw(st.sampled_from(_KINDS))
        if kind == "number":
            doc = _set(doc, path, draw(st.sampled_from(EXTREME_NUMBERS)))
        elif kind == "drop":
            doc = _drop(doc, path)
        elif kind == "type":
            # a copy: the module's lists and objects must not become part of a document
            doc = _set(doc, path, copy.deepcopy(draw(st.sampled_from(WRONG_TYPES))))
        elif kind == "string":
            doc = _set(doc, path, draw(st.sampled_from(NASTY_STRINGS)))
        elif kind == "grow" and isinstance(node, list) and node:
            length = draw(st.sampled_from([len(node) + 1, 2 * len(node), 10_001, 100_001]))
            if length * len(json.dumps(node[0])) > 4_000_000:  # keep a file to a few MB
                length = len(node) + 1
            doc = _set(doc, path, [node[i % len(node)] for i in range(length)])
        elif kind == "nest":
            doc = _set(doc, path, draw(st.sampled_from([[node], [[[node]]], {"value": node}])))
        elif kind == "key" and isinstance(node, dict):
            doc = _set(doc, path, {**node, draw(st.sampled_from(["zzz", "", "format"])): 1})
        doc = json.loads(json.dumps(doc))  # no node shared between two places
    return doc


def to_text(doc: Any) -> str:
    """JSON text of a mutated document, the raw stand-ins written out."""
    text = json.dumps(doc, indent=1)
    for marker, raw in _RAW.items():
        text = text.replace(json.dumps(marker), raw)
    return text


@st.composite
def mutated_bytes(draw: st.DrawFn, text: str) -> bytes:
    """The file's bytes: mostly UTF-8, else another encoding, a cut or a stray byte."""
    kind = draw(st.sampled_from(["utf-8"] * 6 + ["bom", "utf-16", "latin-1", "cut", "byte"]))
    raw = text.encode("utf-8", errors="surrogatepass")
    if kind == "bom":
        return b"\xef\xbb\xbf" + raw
    if kind == "utf-16":
        return text.encode("utf-16", errors="surrogatepass")
    if kind == "latin-1":
        return text.encode("latin-1", errors="replace")
    at = draw(st.integers(0, max(0, len(raw) - 1)))
    if kind == "cut":
        return raw[:at]
    if kind == "byte":
        return raw[:at] + bytes([draw(st.sampled_from([0x00, 0x80, 0xFF, 0x7B, 0x22]))]) + raw[at:]
    return raw


@st.composite
def json_file(
    draw: st.DrawFn, doc: Any, avoid: tuple[str, ...] = (), plausible: float = 0.0
) -> bytes:
    """The bytes of ``doc`` mutated in its tree (`mutated_document`) and, when the tree is
    mutated only in hostile ways, in its encoding too."""
    text = to_text(draw(mutated_document(doc, avoid, plausible)))
    if plausible > 0.0:
        return text.encode("utf-8", errors="surrogatepass")
    return draw(mutated_bytes(text))


_ATTRIBUTE = re.compile(r'(\w+)="([^"]*)"')
_ELEMENT = re.compile(r"<(\w+)[^>]*/>")
_XML_VALUES = [
    "",
    "abc",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e200",
    "1e-300",
    "0",
    "-1",
    "9" * 5000,
    "1" * 400,
    "&amp;",
    "x/../../../../elsewhere/pwned",
]


@st.composite
def xml_file(draw: st.DrawFn, text: str) -> bytes:
    """The original tool's XML with attribute values scaled or replaced and elements
    dropped or repeated, then its bytes mutated."""
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["scale", "scale", "value", "value", "drop", "repeat"]))
        pattern = _ELEMENT if kind in ("drop", "repeat") else _ATTRIBUTE
        matches = list(pattern.finditer(text))
        if not matches:
            continue
        match = draw(st.sampled_from(matches))
        if kind in ("scale", "value"):
            value = draw(st.sampled_from(_XML_VALUES))
            if kind == "scale":
                with contextlib.suppress(ValueError):  # a value that is no number stays
                    value = repr(float(match.group(2)) * draw(st.sampled_from(_FACTORS)))
            start, end = match.span(2)
            text = text[:start] + value + text[end:]
        elif kind == "drop":
            text = text[: match.start()] + text[match.end() :]
        else:
            copies = draw(st.sampled_from([2, 200]))
            text = text[: match.start()] + match.group(0) * copies + text[match.end() :]
    return draw(mutated_bytes(text))
