"""Pictures of a design and its linkage as SVG: the animated motion, and stills of it.

Both are one scene: the fixed bodies, the linkage regions and avoid regions, the
input poses' outlines (dashed, numbered), the joint traces, and the mechanism at
chosen crank steps. The animation plays with SMIL (``<animate>``), which every
current browser runs without scripts or network; a viewer without animation
shows the first step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from html import escape  # quotes too (attribute values); xml.sax's imports urllib (30 ms)

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.geometry import FloatArray, transform_points
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.motion import Motion

# One colour per moving body, repeating (Okabe-Ito: distinguishable with colour blindness).
BODY_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
FIXED_COLOUR = "#9a9a9a"
LINK_COLOUR = "#333333"
FRAME_S = 1.0 / 30.0  # seconds per crank step when played


def motion_svg(design: Design, linkage: Linkage, motion: Motion, frame: int | None = None) -> str:
    """The scene animated over every step of ``motion``; ``frame`` gives a still of one step."""
    scene = _Scene(design, linkage, motion)
    if frame is None:
        first, last = motion.crank_deg[0], motion.crank_deg[-1]
        title = f"{design.name}: crank {first:.0f} to {last:.0f} deg"
        mechanism = scene.mechanism(range(motion.crank_deg.size), animate=True)
    else:
        title = f"{design.name}: crank {motion.crank_deg[frame]:.1f} deg"
        mechanism = scene.mechanism([frame], animate=False)
    return scene.svg(mechanism, title)


def poses_svg(design: Design, linkage: Linkage, motion: Motion) -> str:
    """A still of the mechanism at every input pose (later poses drawn more opaque)."""
    scene = _Scene(design, linkage, motion)
    steps = [int(np.argmin(np.abs(motion.crank_deg - a))) for a in linkage.pose_angles_deg]
    layers: list[str] = []
    for i, step in enumerate(steps):
        # Later poses more opaque, so the order of the motion reads from the picture.
        alpha = 0.25 + 0.6 * i / max(1, len(steps) - 1)
        layers += scene.mechanism([step], animate=False, opacity=alpha)
    angles = ", ".join(f"{a:.0f}" for a in linkage.pose_angles_deg)
    return scene.svg(layers, f"{design.name}: {linkage.mechanism}, crank at poses {angles} deg")


def _colour(b: int) -> str:
    return BODY_COLOURS[b % len(BODY_COLOURS)]


def _element(tag: str, attrs: dict[str, str], children: str = "") -> str:
    text = " ".join(f'{k}="{escape(v)}"' for k, v in attrs.items())
    return f"<{tag} {text}>{children}</{tag}>" if children else f"<{tag} {text}/>"


def _pts(poly: FloatArray) -> str:
    return " ".join(f"{x:.2f},{y:.2f}" for x, y in poly)


@dataclass
class _Scene:
    """The drawing's extent and pen, and the parts every picture shares."""

    design: Design
    linkage: Linkage
    motion: Motion

    def __post_init__(self) -> None:
        design, motion = self.design, self.motion
        self.bodies_world = {
            name: transform_points(motion.bodies[:, b], design.moving_body(name).polygon)
            for b, name in enumerate(motion.body_names)
        }  # (A, P, 2) each
        self.outlines = [
            (b, i, pose.apply(body.polygon))
            for b, body in enumerate(design.moving_bodies)
            for i, pose in enumerate(body.poses)
        ]
        extent = [b.polygon for b in design.fixed_bodies] + _all_avoid_regions(design)
        extent += [b.linkage_region for b in design.moving_bodies]
        extent += [poly for _, _, poly in self.outlines] + [motion.joints.reshape(-1, 2)]
        extent += [w.reshape(-1, 2) for w in self.bodies_world.values()]
        lo = np.min([np.min(p, axis=0) for p in extent], axis=0)
        hi = np.max([np.max(p, axis=0) for p in extent], axis=0)
        self.size = float(np.max(hi - lo))
        self.margin = 0.06 * self.size
        self.lo, self.hi = lo - self.margin, hi + self.margin
        self.stroke = self.size / 400.0
        self.index = {n: i for i, n in enumerate(motion.joint_names)}
        self.ground = set(self.linkage.ground_joints)

    def width(self, times: float) -> str:
        return f"{times * self.stroke:.3f}"

    def background(self) -> list[str]:
        """Avoid regions, linkage regions, fixed bodies, joint traces, the slider's guide."""
        design, w = self.design, self.width
        out = [
            _element(
                "polygon",
                {
                    "points": _pts(region),
                    "fill": "#ff000018",
                    "stroke": "#cc0000",
                    "stroke-width": w(1),
                    "stroke-dasharray": w(4),
                },
            )
            for region in _all_avoid_regions(design)
        ]
        out += [
            _element(
                "polygon",
                {
                    "points": _pts(body.linkage_region),
                    "fill": _colour(b) + "10",
                    "stroke": _colour(b),
                    "stroke-width": w(1),
                    "stroke-dasharray": f"{w(2)} {w(2)}",
                },
            )
            for b, body in enumerate(design.moving_bodies)
        ]
        out += [
            _element(
                "polygon",
                {
                    "points": _pts(fixed.polygon),
                    "fill": FIXED_COLOUR,
                    "stroke": "#555555",
                    "stroke-width": w(1),
                },
            )
            for fixed in design.fixed_bodies
        ]
        out += [
            _element(
                "polyline",
                {
                    "points": _pts(self.motion.joints[:, j]),
                    "fill": "none",
                    "stroke": "#888888",
                    "stroke-width": w(0.6),
                },
            )
            for j, name in enumerate(self.motion.joint_names)
            if name not in self.ground
        ]
        slider = self.linkage.slider
        if slider is not None:
            ends = slider.origin + np.outer(slider.stroke_mm, slider.direction)
            out.append(
                _element(
                    "polyline",
                    {
                        "points": _pts(ends),
                        "stroke": "#555555",
                        "stroke-width": w(4),
                        "stroke-linecap": "round",
                        "fill": "none",
                    },
                )
            )
        return out

    def pose_outlines(self) -> list[str]:
        return [
            _element(
                "polygon",
                {
                    "points": _pts(poly),
                    "fill": "none",
                    "stroke": _colour(b),
                    "stroke-width": self.width(1.2),
                    "stroke-dasharray": f"{self.width(5)} {self.width(3)}",
                },
            )
            for b, _, poly in self.outlines
        ]

    def mechanism(self, steps: Sequence[int], animate: bool, opacity: float = 1.0) -> list[str]:
        """Bodies, links and joints at ``steps``: one still, or animated over them."""
        duration = 2 * len(steps) * FRAME_S  # there and back

        def shape(tag: str, attrs: dict[str, str], values: dict[str, list[str]]) -> str:
            static = {**attrs, **{k: v[0] for k, v in values.items()}}
            if not animate:
                return _element(tag, static)
            children = "".join(
                f'<animate attributeName="{k}" dur="{duration:.2f}s" repeatCount="indefinite" '
                f'values="{";".join([*v, *v[-2:0:-1]])}"/>'
                for k, v in values.items()
            )
            return _element(tag, static, children)

        w, a = self.width, f"{opacity:.2f}"
        out = [
            shape(
                "polygon",
                {
                    "fill": _colour(b),
                    "fill-opacity": f"{0.67 * opacity:.2f}",
                    "stroke": _colour(b),
                    "stroke-opacity": a,
                    "stroke-width": w(1),
                },
                {"points": [_pts(self.bodies_world[name][s]) for s in steps]},
            )
            for b, name in enumerate(self.motion.body_names)
        ]
        for link in self.linkage.links:
            ids = [self.index[n] for n in link.joints]
            closed = len(ids) > 2
            out.append(
                shape(
                    "polygon" if closed else "polyline",
                    {
                        "fill": "#33333340" if closed else "none",
                        "stroke": LINK_COLOUR,
                        "stroke-opacity": a,
                        "stroke-width": w(2.5),
                        "stroke-linejoin": "round",
                        "stroke-linecap": "round",
                    },
                    {"points": [_pts(self.motion.joints[s, ids]) for s in steps]},
                )
            )
        for j in range(len(self.motion.joint_names)):
            xy = self.motion.joints[:, j]
            out.append(
                shape(
                    "circle",
                    {
                        "r": w(3),
                        "fill": "white",
                        "stroke": LINK_COLOUR,
                        "stroke-opacity": a,
                        "stroke-width": w(1),
                    },
                    {
                        "cx": [f"{xy[s, 0]:.2f}" for s in steps],
                        "cy": [f"{xy[s, 1]:.2f}" for s in steps],
                    },
                )
            )
        return out

    def ground_marks(self) -> list[str]:
        r = 3.0 * self.stroke
        out = []
        for name in sorted(self.ground):
            x, y = self.motion.joints[0, self.index[name]]
            tri = np.array([[x, y], [x - 2.5 * r, y - 3 * r], [x + 2.5 * r, y - 3 * r]])
            out.append(_element("polygon", {"points": _pts(tri), "fill": "#555555"}))
        return out

    def svg(self, mechanism: list[str], title: str) -> str:
        """The whole picture, y up, with the pose numbers and ``title`` on top."""
        lo, hi = self.lo, self.hi
        width, height = hi - lo
        flip = lo[1] + hi[1]  # y -> flip - y maps the drawing's y up onto SVG's y down
        body = [f'<g transform="translate(0,{flip:.2f}) scale(1,-1)">']
        body += self.background() + self.pose_outlines() + self.ground_marks() + mechanism
        body.append("</g>")
        # Text is drawn unflipped, so it reads the right way up.
        font = 0.028 * self.size
        for b, i, poly in self.outlines:
            cx, cy = np.mean(poly, axis=0)
            body.append(
                f'<text x="{cx:.1f}" y="{flip - cy:.1f}" font-size="{font:.1f}" '
                f'fill="{_colour(b)}" text-anchor="middle" font-family="sans-serif">{i + 1}</text>'
            )
        body.append(
            f'<text x="{lo[0] + self.margin / 2:.1f}" y="{lo[1] + font * 1.2:.1f}" '
            f'font-size="{font:.1f}" font-family="sans-serif" fill="#222222">'
            f"{escape(title)}</text>"
        )
        scale = 800 / max(width, height)
        header = (
            f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="{lo[0]:.2f} {lo[1]:.2f} '
            f'{width:.2f} {height:.2f}" width="{width * scale:.0f}" height="{height * scale:.0f}">'
            f'<rect x="{lo[0]:.2f}" y="{lo[1]:.2f}" width="{width:.2f}" height="{height:.2f}" '
            f'fill="white"/>'
        )
        return header + "".join(body) + "</svg>\n"


def _all_avoid_regions(design: Design) -> list[FloatArray]:
    """The shared avoid regions and every moving body's own (drawn alike)."""
    own = [r for body in design.moving_bodies for r in body.avoid_regions]
    return [*design.avoid_regions, *own]
