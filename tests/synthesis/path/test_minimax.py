"""The minimax polish (`synthesis.path.minimax`): its linearisation against finite
differences, a known four-bar recovered from a perturbed one, and never a worse answer."""

from __future__ import annotations

import time

import numpy as np
import pytest

from benchmarks.drawn_curves import drawn_curves
from linkwright.synthesis.path.constraints import Scorer
from linkwright.synthesis.path.curve import Frame, resample_closed
from linkwright.synthesis.path.fourbar import FourBar, grashof_margins
from linkwright.synthesis.path.local import LocalSettings, local_search
from linkwright.synthesis.path.minimax import distances_and_gradients, minimax_polish
from linkwright.synthesis.path.portfolio import PathSettings, synthesize
from linkwright.synthesis.path.task import Task

KIDNEY = FourBar.from_params([0.0, 0.0, 3.0, 0.5, 1.0, 2.5, 3.0, 4.5], 1)
TRIANGLE = FourBar.from_params([0.0, 0.0, 3.0, 0.5, 1.0, 2.5, 3.0, 1.5, 2.0], 1)


def _dense(fb: FourBar) -> np.ndarray:
    return resample_closed(fb.coupler_curve(2000), 1024)


def _drawn(name: str) -> np.ndarray:
    """A curve of the benchmark's drawn set, in the normalised frame, resampled densely."""
    (curve,) = [c for c in drawn_curves() if c.name == name]
    return resample_closed(Frame.for_curve(curve).to_normalised(curve.points), 1024)


@pytest.mark.parametrize("fb", [KIDNEY, TRIANGLE], ids=["collinear", "general"])
def test_the_distances_gradients_match_central_differences(fb: FourBar) -> None:
    """With the closest points found again on each side, a nearest distance changes to
    first order as the fixed pair does (the envelope theorem), away from ties."""
    target = _dense(KIDNEY if fb is TRIANGLE else TRIANGLE)
    d, grad = distances_and_gradients(fb.params, fb.branch, target)
    assert d.shape == (1024 + 720,) and grad.shape == (d.size, fb.params.size)
    rng = np.random.default_rng(3)
    for _ in range(3):
        v = rng.normal(size=fb.params.size)
        v /= np.linalg.norm(v)
        eps = 1e-5
        up, _ = distances_and_gradients(fb.params + eps * v, fb.branch, target)
        down, _ = distances_and_gradients(fb.params - eps * v, fb.branch, target)
        numeric = (up - down) / (2 * eps)
        analytic = grad @ v
        close = np.abs(numeric - analytic) <= 1e-3 * (1.0 + np.abs(analytic))
        # Ties (a point equidistant from two parts of the other curve) are a few at most.
        assert close.mean() > 0.97, close.mean()


@pytest.mark.parametrize("fb", [KIDNEY, TRIANGLE], ids=["collinear", "general"])
def test_a_perturbed_four_bar_is_polished_back_onto_the_known_curve(fb: FourBar) -> None:
    dense = _dense(fb)
    scorer = Scorer(dense, None)
    rng = np.random.default_rng(1)
    for _ in range(3):
        start = fb.params + rng.normal(0.0, 0.03, fb.params.size)
        before = scorer.merit(start, fb.branch)[1]
        out = minimax_polish(start, fb.branch, dense, scorer, time.monotonic() + 20.0)
        assert before > 1.5  # Q [%]: the perturbation is visible
        assert out.merit[1] < 0.25, (before, out.merit)
        assert np.all(grashof_margins(out.params[None]) >= -1e-9)


@pytest.mark.parametrize("general", [False, True], ids=["collinear", "general"])
def test_the_polish_lowers_q_of_a_least_squares_answer_on_a_drawn_curve(general: bool) -> None:
    """A rounded square: no four-bar traces it, and the least-squares fit leaves a few
    points far out. The polish measures every step, so it never does worse; here it must
    also do clearly better (7-10 % lower Q on the benchmark's drawn curves)."""
    dense = _drawn("rounded-square-1")
    settings = LocalSettings(starts=600, refine=32, general=general, seed=2)
    found = local_search(dense, settings, time_limit_s=1.5)
    scorer = Scorer(dense, None)
    before = scorer.merit(found.params, found.branch)
    out = minimax_polish(found.params, found.branch, dense, scorer, time.monotonic() + 20.0)
    assert out.merit <= before
    assert out.merit[1] < 0.97 * before[1], (before, out.merit)
    assert out.kept >= 1 and np.all(grashof_margins(out.params[None]) >= -1e-9)


def test_a_task_met_before_the_polish_is_met_after_it() -> None:
    """The linear program knows nothing of the task; the merit refuses every step that
    breaks it, so a four-bar that met its anchor box still does."""
    fb = KIDNEY
    dense = _dense(TRIANGLE)
    lo, hi = np.array([-0.5, -0.5]), np.array([3.2, 0.8])
    task = Task(anchor_region=np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]))
    scorer = Scorer(dense, task)
    before = scorer.merit(fb.params, fb.branch)
    assert before[0] == 0.0
    out = minimax_polish(fb.params, fb.branch, dense, scorer, time.monotonic() + 20.0, task=task)
    assert out.merit[0] == 0.0 and out.merit[1] < before[1]
    for pivot in (out.params[0:2], out.params[2:4]):
        assert np.all(pivot >= lo - 1e-9) and np.all(pivot <= hi + 1e-9)


def test_auto_ends_with_the_polish_and_keeps_its_answer_only_if_better() -> None:
    curve = drawn_curves()[0]  # a rounded triangle
    res = synthesize(curve, PathSettings("auto", time_limit_s=3.0, threshold_q=1e-3, jobs=1))
    last = res.attempts[-1]
    assert last.stage == "minimax" and last.info["pool"] >= 1
    q, before = res.fourbar.Q, last.info["Q_before"]
    assert q <= before + 1e-12
    assert q == pytest.approx(last.q)
    if q < before:
        assert res.fourbar.stage.endswith("+minimax")
    # The paper's method is left as the paper has it.
    plain = synthesize(curve, PathSettings("global", time_limit_s=2.0, threshold_q=1e-3, jobs=1))
    assert all(a.stage != "minimax" for a in plain.attempts)
