"""The drawn-curve generator of the path benchmark (issue 14, item 4)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmarks.drawn_curves import KINDS, SIZE_MM, drawn_curves, kind_of, write_drawn_set
from linkwright.synthesis.path.curve import parse_curve


def test_the_set_is_reproducible_from_its_seed() -> None:
    a, b, c = drawn_curves(), drawn_curves(), drawn_curves(seed=7)
    assert [x.name for x in a] == [x.name for x in b] == [x.name for x in c]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.points, y.points)
    assert all(not np.allclose(x.points, z.points) for x, z in zip(a, c, strict=True))
    # Each curve has its own generator: the first N curves are the set of N.
    for x, y in zip(drawn_curves(5), a[:5], strict=True):
        np.testing.assert_array_equal(x.points, y.points)


def test_at_least_20_curves_of_at_least_6_kinds_named_uniquely() -> None:
    curves = drawn_curves()
    assert len(curves) >= 20
    kinds = {kind_of(c.name) for c in curves}
    assert kinds <= set(KINDS)
    assert len(kinds) >= 6
    assert len({c.name for c in curves}) == len(curves)


def test_every_curve_round_trips_through_curve_json_within_the_size_range(
    tmp_path: Path,
) -> None:
    curves = drawn_curves()
    paths = write_drawn_set(tmp_path)
    assert [p.stem for p in paths] == [c.name for c in curves]
    for curve, path in zip(curves, paths, strict=True):
        back = parse_curve(json.loads(path.read_text()), str(path))
        assert back.name == curve.name
        np.testing.assert_allclose(back.points, curve.points, atol=1e-9)
        assert 200 <= len(back.points) <= 400
        assert SIZE_MM[0] - 1e-6 <= back.size <= SIZE_MM[1] + 1e-6
        assert 40.0 <= back.size <= 150.0
        # Evenly spaced in arc length: chords of equal arcs differ by well under 2 %.
        step = np.hypot(*np.diff(np.vstack([back.points, back.points[:1]]), axis=0).T)
        assert np.ptp(step) < 0.02 * step.mean()
