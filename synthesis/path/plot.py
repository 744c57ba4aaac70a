"""The picture of a path-synthesis answer: the input curve over the coupler curve, linkage drawn."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.fourbar import FourBar
from linkwright.synthesis.path.task import Task


def _reflect(points: FloatArray, x0: float) -> FloatArray:
    out = np.array(points, dtype=np.float64)
    out[..., 0] = 2.0 * x0 - out[..., 0]
    return out


def _draw_linkage(ax: Any, fourbar: FourBar, crank_rad: float, mirror: float | None,
                  alpha: float, labels: bool) -> None:  # fmt: skip
    """The four-bar at one crank angle (and its mirror image about x = ``mirror``)."""
    conf = fourbar.points(np.array([crank_rad]))
    a, b = fourbar.A, fourbar.B
    c, d, e = conf.C[0, 0], conf.D[0, 0], conf.E[0, 0]
    if fourbar.coupler == "general":
        coupler = np.array([c, d, e, c])
    else:
        coupler = np.array([c, e if fourbar.CE > fourbar.CD else d])
    sides = [(0.0, 1.0)] if mirror is None else [(0.0, 1.0), (mirror, 0.55)]
    for k, (x0, fade) in enumerate(sides):

        def put(p: FloatArray, x0: float = x0, k: int = k) -> FloatArray:
            return p if k == 0 else _reflect(p, x0)

        lab = labels and k == 0
        al = alpha * fade
        links = (
            (np.array([a, c]), "tab:blue", "crank AC"),
            (np.array([b, d]), "tab:green", "rocker BD"),
            (coupler, "tab:purple", "coupler CDE"),
        )
        for points, colour, name in links:
            ax.plot(*put(points).T, color=colour, lw=3, alpha=al, label=name if lab else None)
        ax.plot(
            *put(np.array([a, b])).T,
            "^",
            color="k",
            ms=10,
            alpha=al,
            label="ground A, B" if lab else None,
        )
        ax.plot(*put(np.array([c, d])).T, "o", color="k", ms=5, alpha=al)
        ax.plot(*put(e), "o", color="tab:orange", ms=8, alpha=al)
        if lab and alpha == 1.0:
            for name, p in (("A", a), ("B", b), ("C", c), ("D", d), ("E", e)):
                ax.annotate(name, (float(p[0]), float(p[1])), textcoords="offset points",
                            xytext=(5, 5))  # fmt: skip


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (no display: files only). Its import takes
    half a second: a command with a time limit loads it before the search."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fourbar_png(
    curve_points: FloatArray,
    fourbar: FourBar,
    samples: FloatArray | None = None,
    task: Task | None = None,
) -> bytes:
    """PNG bytes: input curve ``(P, 2)`` (mm), coupler curve, the four-bar at crank angle 0.

    With a ``task``: its targets with their tolerance circles, its anchor region, and the
    four-bar at the crank angles of its first and last targets; with ``mirror_x``, the
    mirrored copy beside it (a gripper's pair of jaws).
    """
    plt = pyplot()
    coupler = fourbar.coupler_curve(720)
    coupler = np.vstack([coupler, coupler[:1]])
    mirror = None if task is None else task.mirror_x
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    if len(curve_points):
        closed = np.vstack([curve_points, curve_points[:1]])
        ax.plot(*closed.T, color="0.2", lw=2.5, label="input curve")
    ax.plot(*coupler.T, color="tab:orange", lw=1.4, ls="--", label="coupler curve")
    if mirror is not None:
        ax.plot(*_reflect(coupler, mirror).T, color="tab:orange", lw=1.0, ls="--", alpha=0.5)
        ax.axvline(mirror, color="0.5", lw=0.8, ls=":", label=f"mirror x = {mirror:g} mm")
    if samples is not None and len(samples):
        ax.plot(*np.asarray(samples).T, "x", color="tab:red", ms=7, label="sample points")
    crank = [0.0]
    if task is not None:
        if task.anchor_region is not None:
            region = np.vstack([task.anchor_region, task.anchor_region[:1]])
            ax.fill(*region.T, color="tab:gray", alpha=0.15, label="anchor region")
            ax.plot(*region.T, color="tab:gray", lw=1.0, ls="--")
            if mirror is not None:
                ax.fill(*_reflect(region, mirror).T, color="tab:gray", alpha=0.08)
        rows = {r["constraint"]: r for r in (fourbar.task or {}).get("constraints", [])}
        for i, t in enumerate(task.targets):
            met = rows.get(f"targets[{i}]", {}).get("met", True)
            colour = "tab:red" if not met else "tab:cyan"
            ax.add_patch(plt.Circle(tuple(t.point), t.tolerance, fill=False, color=colour, lw=1.2))
            ax.plot(*t.point, "+", color=colour, ms=9,
                    label="targets (tolerance circles)" if i == 0 else None)  # fmt: skip
            ax.annotate(f"{i}: {t.name}", tuple(t.point), textcoords="offset points",
                        xytext=(6, -12), fontsize=8, color=colour)  # fmt: skip
        angles = [rows[f"targets[{i}]"]["crank_deg"] for i in range(len(task.targets))
                  if f"targets[{i}]" in rows]  # fmt: skip
        if angles:
            crank = [np.radians(angles[0]), np.radians(angles[-1])]
    for k, angle in enumerate(crank):
        last = k == len(crank) - 1
        _draw_linkage(ax, fourbar, float(angle), mirror, 1.0 if last else 0.3, labels=last)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    title = f"{fourbar.result_text()}  ({fourbar.method}: {fourbar.stage}, {fourbar.coupler})"
    if fourbar.bound:
        title += "\n" + fourbar.bound_text().replace(" (e =", "\n(e =")
    ax.set_title(title, fontsize=10)
    if task is not None:  # a task's picture is busy: the legend goes beside it
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    else:
        ax.legend(loc="best", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
