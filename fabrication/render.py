"""Pictures of the printed mechanism: PNG views (top and side) and the SVG assembly sheet.

Views are projections of the solids (manifold3d's ``project``), drawn back to front, so
what a picture shows is exactly what is exported.
"""

from __future__ import annotations

import html
import pathlib
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from manifold3d import Manifold
from matplotlib.patches import PathPatch, Rectangle
from matplotlib.path import Path

from linkwright.fabrication.assembly import Assembly

_COLOURS = ["#8c8c8c", "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]


def _colour(layer: int) -> str:
    return _COLOURS[layer % len(_COLOURS)]


def _outline(solid: Manifold, side: bool) -> list[np.ndarray]:
    """Contours of the solid's projection on xy (top) or on xz (side)."""
    if side:
        solid = solid.rotate((-90.0, 0.0, 0.0))  # (x, y, z) -> (x, z, -y)
    return [np.asarray(p) for p in solid.project().to_polygons()]


def _draw(ax: plt.Axes, items: Sequence[tuple[Manifold, str, str]], side: bool) -> None:
    for solid, colour, _ in items:
        contours = _outline(solid, side)
        if not contours:
            continue
        # One compound path per part, so holes (clockwise contours) stay open.
        vertices = np.concatenate([np.vstack([c, c[:1]]) for c in contours])
        codes = np.concatenate(
            [[Path.MOVETO] + [Path.LINETO] * (len(c) - 1) + [Path.CLOSEPOLY] for c in contours]
        )
        patch = PathPatch(
            Path(vertices, codes), facecolor=colour, edgecolor="black", linewidth=0.4, alpha=0.75
        )
        ax.add_patch(patch)
    ax.autoscale_view()
    ax.set_aspect("equal")


def _extent(solids: Sequence[Manifold]) -> np.ndarray:
    """``(6,)``: the solids' joint bounding box (x0, y0, z0, x1, y1, z1)."""
    boxes = np.array([s.bounding_box() for s in solids])
    return np.concatenate([boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)])


def render_assembly_png(
    assembly: Assembly,
    path: pathlib.Path,
    solids: Sequence[Manifold] | None = None,
    title: str = "",
) -> None:
    """Top view (layers drawn bottom up) and side view of the parts, at the first pose or
    posed. The figure takes the parts' proportions (no empty bands), and the legend lists
    the layers that hold a part."""
    parts = assembly.parts
    solids = [p.solid for p in parts] if solids is None else list(solids)
    order = sorted(range(len(parts)), key=lambda i: solids[i].bounding_box()[5])
    items = [(solids[i], _colour(parts[i].layer), parts[i].name) for i in order]
    x0, y0, z0, x1, y1, z1 = _extent(solids)
    width_in = 8.0
    inches = width_in / max(x1 - x0, 1.0)  # per mm, at the figure's width
    top_in = float(np.clip((y1 - y0) * inches, 2.0, 9.0))
    side_in = float(np.clip((z1 - z0) * inches, 0.8, 3.0))
    fig, (top, side) = plt.subplots(
        2, 1, figsize=(width_in, top_in + side_in + 1.4), height_ratios=[top_in, side_in]
    )
    _draw(top, items, side=False)
    top.set_title(title or "assembly, top view (colour = layer)")
    side_items = sorted(items, key=lambda it: -it[0].bounding_box()[4])  # far (large y) first
    _draw(side, side_items, side=True)
    side.set_title("side view (x, z)")
    for k in sorted({p.layer for p in parts}):
        label = "bodies, connectors" if k == 0 else f"layer {k}"
        top.plot([], [], color=_colour(k), linewidth=6, label=label)
    top.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_plate_png(
    plates: Sequence[tuple[str, int, float, Manifold]], bed_mm: float, path: pathlib.Path
) -> None:
    """The print plates seen from above, each bed outlined; each part named once by its
    file's name, with its count, above it where it is too narrow to hold the name."""
    beds = sorted({(k, off) for _, k, off, _ in plates})
    span = max(off for _, off in beds) + bed_mm
    fig, ax = plt.subplots(figsize=(max(6.0, 5.0 * span / bed_mm), 5.6))
    for k, offset in beds:
        ax.add_patch(
            Rectangle((offset, 0.0), bed_mm, bed_mm, fill=False, linestyle="--", edgecolor="grey")
        )
        ax.text(offset, bed_mm + 4, f"plate {k + 1}", fontsize=8)
    _draw(ax, [(s, "#1f77b4", n) for n, _, _, s in plates], side=False)
    counts: dict[str, int] = {}
    for name, *_ in plates:
        counts[name.split("#")[0]] = counts.get(name.split("#")[0], 0) + 1
    # A character of the 7 pt labels, in mm on the plate: the axes fill about nine tenths
    # of the figure along whichever side the equal aspect makes the limit.
    mm_per_inch = max(
        span / (0.9 * fig.get_figwidth()), (bed_mm + 19.0) / (0.85 * fig.get_figheight())
    )
    mm_per_char = 0.6 * 7 / 72 * mm_per_inch
    named: set[str] = set()
    for name, _, _, solid in plates:
        stem = name.split("#")[0]
        if stem in named:
            continue
        named.add(stem)
        b = solid.bounding_box()
        text = stem + (f" x{counts[stem]}" if counts[stem] > 1 else "")
        inside = len(text) * mm_per_char < 0.8 * (b[3] - b[0]) and b[4] - b[1] > 8.0
        if inside:
            at, va = (0.5 * (b[0] + b[3]), 0.5 * (b[1] + b[4])), "center"
        else:
            at, va = (b[0], b[4] + 1.5), "bottom"
        ax.text(*at, text, fontsize=7, ha="center" if inside else "left", va=va)
    ax.set_ylim(-5.0, bed_mm + 14.0)
    ax.set_title("print plates (top view; each part by its file's name)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def assembly_sheet_svg(assembly: Assembly) -> str:
    """What goes where in which order: a labelled top view and, per pin, its stack bottom up."""
    parts = assembly.parts
    order = sorted(parts, key=lambda p: p.solid.bounding_box()[5])
    boxes = np.array([p.solid.bounding_box() for p in parts])
    x0, y0 = boxes[:, 0].min() - 10, boxes[:, 1].min() - 10
    x1, y1 = boxes[:, 3].max() + 10, boxes[:, 4].max() + 10
    scale = 560.0 / max(x1 - x0, y1 - y0)
    width = 600 + 460

    def pt(x: float, y: float) -> str:
        return f"{(x - x0) * scale + 20:.1f},{(y1 - y) * scale + 40:.1f}"

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="HEIGHT" '
        'font-family="sans-serif" font-size="13">',
        '<rect width="100%" height="100%" fill="white"/>',
        '<text x="20" y="24" font-size="15">Assembly sheet: top view at the first pose</text>',
    ]
    for p in order:
        for contour in _outline(p.solid, side=False):
            points = " ".join(pt(float(x), float(y)) for x, y in contour)
            out.append(
                f'<polygon points="{points}" fill="{_colour(p.layer)}" fill-opacity="0.55" '
                'stroke="black" stroke-width="0.6"/>'
            )
    for p in parts:
        if p.kind in ("body", "link", "carriage"):
            b = p.solid.bounding_box()
            out.append(
                f'<text x="{pt(0.5 * (b[0] + b[3]), 0.5 * (b[1] + b[4])).split(",")[0]}" '
                f'y="{pt(0.5 * (b[0] + b[3]), 0.5 * (b[1] + b[4])).split(",")[1]}" '
                f'text-anchor="middle">{html.escape(p.name)}</text>'
            )
    for pin in assembly.pins:
        x, y = pt(float(pin.xy[0]), float(pin.xy[1])).split(",")
        out.append(
            f'<circle cx="{x}" cy="{y}" r="3" fill="black"/>'
            f'<text x="{float(x) + 5:.1f}" y="{float(y) - 5:.1f}" fill="#a00">'
            f"{html.escape(pin.name)}</text>"
        )
    tx, ty = 640, 40
    out.append(
        f'<text x="{tx}" y="{ty}" font-size="15">Order of assembly, per pin (bottom up)</text>'
    )
    ty += 22
    levels = assembly.stack.levels
    steps = sorted(assembly.pins, key=lambda p: (levels[p.anchor], p.name))
    for k, pin in enumerate(steps, start=1):
        stack = [
            assembly.part_of_component(pin.anchor).name
            + f" (pin rises here, layer {levels[pin.anchor]})"
        ]
        for c in pin.holed:
            name = "carriage in the guide" if c == "guide" else assembly.part_of_component(c).name
            stack.append(f"spacer, then {name} (layer {levels[c]})")
        stack.append("press until the cap clicks" + (" into the carriage" if pin.recessed else ""))
        out.append(
            f'<text x="{tx}" y="{ty}" font-weight="bold" font-size="14">{k}. pin '
            f"{html.escape(pin.name)}</text>"
        )
        ty += 18
        for line in stack:
            out.append(f'<text x="{tx + 14}" y="{ty}">{html.escape(line)}</text>')
            ty += 17
        ty += 6
    ty += 10
    out.append(f'<text x="{tx}" y="{ty}" font-size="13">Layers (Eq. 20 heights, mm)</text>')
    ty += 16
    params = assembly.params
    for level in range(1, assembly.stack.n_layers + 1):
        names = [c for c, v in levels.items() if v == level]
        out.append(
            f'<rect x="{tx}" y="{ty - 10}" width="10" height="10" fill="{_colour(level)}"/>'
            f'<text x="{tx + 16}" y="{ty}">{level}: z {params.level_bottom_mm(level):.1f}-'
            f"{params.level_top_mm(level):.1f}: {html.escape(', '.join(names))}</text>"
        )
        ty += 17
    if assembly.servo_hub:
        ty += 10
        out.append(
            f'<text x="{tx}" y="{ty}">Servo: bolt the horn (HN12-N101) on the crank hub</text>'
            f'<text x="{tx}" y="{ty + 17}">with 8 M2 screws from below.</text>'
        )
        ty += 17
    out.append("</svg>")
    # As tall as the view or the list, whichever is the longer (a K = 3 chain has a dozen
    # pins).
    view = (y1 - y0) * scale + 60.0
    out[0] = out[0].replace('height="HEIGHT"', f'height="{max(view, ty) + 30:.0f}"')
    return "\n".join(out) + "\n"
