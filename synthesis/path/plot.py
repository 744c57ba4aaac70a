"""The picture of a path-synthesis answer: the input curve over the coupler curve, linkage drawn."""

from __future__ import annotations

import io

import numpy as np

from synthesis.geometry import FloatArray
from synthesis.path.fourbar import FourBar


def fourbar_png(
    curve_points: FloatArray, fourbar: FourBar, samples: FloatArray | None = None
) -> bytes:
    """PNG bytes: input curve ``(P, 2)`` (mm), coupler curve, the four-bar at crank angle 0."""
    import matplotlib

    matplotlib.use("Agg")  # no display: files only
    import matplotlib.pyplot as plt

    closed = np.vstack([curve_points, curve_points[:1]])
    coupler = fourbar.coupler_curve(720)
    coupler = np.vstack([coupler, coupler[:1]])
    conf = fourbar.points(np.array([0.0]))
    a, b = fourbar.A, fourbar.B
    c, d, e = conf.C[0, 0], conf.D[0, 0], conf.E[0, 0]
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    ax.plot(*closed.T, color="0.2", lw=2.5, label="input curve")
    ax.plot(*coupler.T, color="tab:orange", lw=1.4, ls="--", label="coupler curve")
    if samples is not None and len(samples):
        ax.plot(*np.asarray(samples).T, "x", color="tab:red", ms=7, label="sample points")
    ax.plot([a[0], c[0]], [a[1], c[1]], color="tab:blue", lw=3, label="crank AC")
    ax.plot([b[0], d[0]], [b[1], d[1]], color="tab:green", lw=3, label="rocker BD")
    if fourbar.coupler == "general":
        triangle = np.array([c, d, e, c])
        ax.plot(*triangle.T, color="tab:purple", lw=3, label="coupler CDE")
    else:
        far = e if fourbar.CE > fourbar.CD else d
        ax.plot([c[0], far[0]], [c[1], far[1]], color="tab:purple", lw=3, label="coupler CDE")
    ax.plot(*np.array([a, b]).T, "^", color="k", ms=10, label="ground A, B")
    ax.plot(*np.array([c, d]).T, "o", color="k", ms=5)
    ax.plot(*e, "o", color="tab:orange", ms=8)
    for name, p in (("A", a), ("B", b), ("C", c), ("D", d), ("E", e)):
        ax.annotate(name, (float(p[0]), float(p[1])), textcoords="offset points", xytext=(5, 5))
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    title = f"Q = {fourbar.Q:.2f} %  ({fourbar.method}: {fourbar.stage}, {fourbar.coupler})"
    if fourbar.bound:
        title += "\n" + fourbar.bound_text().replace(" (e =", "\n(e =")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="best", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
