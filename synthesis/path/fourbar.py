"""The four-bar of path synthesis and its coupler curve, batched.

Eight defining parameters (the paper's Table 1) ``p = (Ax, Ay, Bx, By, AC, BD,
CD, CE)`` and an assembly ``branch`` make the paper's collinear four-bar, its coupler
point E on the line C-D; a ninth, ``CE_normal``, puts E anywhere on the coupler (the
general four-bar, the paper's stated next step): E = C + (CE (D - C) + CE_normal
R90 (D - C)) / CD. `coupler_points` evaluates S of either kind at A crank angles at once.
`FourBar` is the record of ``fourbar.json``; it turns into
the one `Linkage` model (A -> q0, B -> r0, C -> p1, D -> q1) for the later stages.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.errors import CurveError
from linkwright.synthesis.fileio import read_json, write_json_atomic
from linkwright.synthesis.geometry import FloatArray, Pose
from linkwright.synthesis.linkage import Linkage, chain_linkage
from linkwright.synthesis.path.curve import MAX_COORD_MM as MAX_MM

FOURBAR_FORMAT = "linkwright/fourbar@1"
N_PARAMS = 8  # the collinear four-bar's parameters
N_GENERAL = 9  # and the general one's: CE_normal last
COUPLER_BODY = "coupler"
# Grashof security constant of Sec. 4.3, in the normalised frame (curves 4 units wide).
SECURITY = 0.1
_DEG = math.pi / 180.0


def grashof_margins(params: ArrayLike, s: float = SECURITY) -> FloatArray:
    """``(S, 6)``: the Grashof constraints of Table 2 as ``lhs - rhs`` (all >= 0 when met).

    params: ``(S, 8)``. AB is |A - B|. Columns: AB-AC, BD-AC, CD-AC, then the three
    sums with the security constant ``s`` (same units as the lengths).
    """
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    ab = np.hypot(p[:, 0] - p[:, 2], p[:, 1] - p[:, 3])
    ac, bd, cd = p[:, 4], p[:, 5], p[:, 6]
    return np.stack(
        [
            ab - ac,
            bd - ac,
            cd - ac,
            cd + bd - ac - ab - s,
            ab + cd - ac - bd - s,
            ab + bd - ac - cd - s,
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class CouplerPoints:
    """S four-bars at A crank angles.

    C, D, E: ``(S, A, 2) float64`` crank tip, rocker joint and coupler point.
    valid: ``(S, A) bool``, false where the loop does not close (D there is the
    clamped, nearest-to-closing position, so the batch stays differentiable).
    """

    C: FloatArray
    D: FloatArray
    E: FloatArray
    valid: NDArray[np.bool_]


def coupler_points(params: ArrayLike, branch: ArrayLike, crank_rad: ArrayLike) -> CouplerPoints:
    """Positions of S four-bars at crank angles ``(A,)`` or ``(S, A)`` [rad].

    params: ``(S, 8)`` collinear or ``(S, 9)`` general; branch: ``(S,)`` of +1/-1, the
    sign of cross(B - C, D - C).
    """
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    if p.shape[-1] not in (N_PARAMS, N_GENERAL):
        raise ValueError(f"params must be (S, 8) or (S, 9), got {p.shape}")
    k = np.broadcast_to(np.asarray(branch, dtype=np.float64), (p.shape[0],))[:, None]
    t = np.asarray(crank_rad, dtype=np.float64)
    t = np.broadcast_to(t, (p.shape[0], t.shape[-1]))
    ax, ay, bx, by, ac, bd, cd, ce = (p[:, i : i + 1] for i in range(N_PARAMS))
    cx = ax + ac * np.cos(t)
    cy = ay + ac * np.sin(t)
    ux, uy = bx - cx, by - cy
    d2 = np.maximum(ux * ux + uy * uy, 1e-300)
    d = np.sqrt(d2)
    a = (cd * cd - bd * bd + d2) / (2.0 * d)
    h2 = cd * cd - a * a
    h = np.sqrt(np.maximum(h2, 0.0))
    dx = cx + (a * ux - k * h * uy) / d
    dy = cy + (a * uy + k * h * ux) / d
    safe_cd = np.where(np.abs(cd) > 1e-300, cd, 1e-300)
    w = ce / safe_cd
    ex = cx + w * (dx - cx)
    ey = cy + w * (dy - cy)
    if p.shape[-1] == N_GENERAL:
        v = p[:, 8:9] / safe_cd  # E off the line C-D, to the left of C -> D
        ex = ex - v * (dy - cy)
        ey = ey + v * (dx - cx)
    return CouplerPoints(
        np.stack([cx, cy], -1), np.stack([dx, dy], -1), np.stack([ex, ey], -1), h2 >= 0.0
    )


@dataclass(frozen=True)
class FourBar:
    """A four-bar: the record of ``fourbar.json`` (DESIGN.md), lengths in mm.

    ``A``, ``B`` ``(2,)`` ground pivots of the crank and of the rocker; C = A +
    AC (cos t, sin t); D on the side where cross(B - C, D - C) has the sign of
    ``branch``; E = C + (CE/CD)(D - C) + (CE_normal/CD) R90 (D - C): on the line C-D for
    the collinear four-bar (CE_normal 0), to its left for CE_normal > 0. ``Q`` is in
    percent, ``time_s`` the wall time of the run; ``method`` the solver asked for and
    ``stage`` the one whose answer this is; ``scip`` what the global stage proved, if it ran.
    """

    A: FloatArray
    B: FloatArray
    AC: float
    BD: float
    CD: float
    CE: float
    branch: int
    Q: float = math.nan
    time_s: float = 0.0
    method: str = ""
    stage: str = ""
    scip: dict[str, Any] | None = None
    CE_normal: float = 0.0
    # What SCIP proved about the sampled-points model (`portfolio.proven_bound`), if it ran.
    bound: dict[str, Any] | None = None
    # Each task constraint's slack (`constraints.report`), if the curve came with a task.
    task: dict[str, Any] | None = None

    @property
    def coupler(self) -> str:
        return "collinear" if self.CE_normal == 0.0 else "general"

    @property
    def params(self) -> FloatArray:
        """``(8,)`` ``(Ax, Ay, Bx, By, AC, BD, CD, CE)``, and ``CE_normal`` last (``(9,)``)
        for a general four-bar."""
        p = [*self.A, *self.B, self.AC, self.BD, self.CD, self.CE]
        return np.array(p if self.CE_normal == 0.0 else [*p, self.CE_normal], dtype=np.float64)

    @classmethod
    def from_params(cls, params: ArrayLike, branch: int, **extra: Any) -> FourBar:
        """From ``(8,)`` collinear or ``(9,)`` general parameters."""
        p = np.asarray(params, dtype=np.float64).reshape(-1)
        if p.size not in (N_PARAMS, N_GENERAL):
            raise ValueError(f"params must be (8,) or (9,), got {p.shape}")
        ac, bd, cd, ce = (float(v) for v in p[4:8])
        normal = float(p[8]) if p.size == N_GENERAL else 0.0
        return cls(p[0:2].copy(), p[2:4].copy(), ac, bd, cd, ce, int(branch), **extra,
                   CE_normal=normal)  # fmt: skip

    def points(self, crank_rad: ArrayLike) -> CouplerPoints:
        """The linkage at crank angles ``(A,)``, with a leading S = 1 axis."""
        return coupler_points(self.params[None], [self.branch], crank_rad)

    def coupler_curve(self, n: int = 720) -> FloatArray:
        """``(n, 2)``: E over one full crank turn from t = 0."""
        return self.points(np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)).E[0]

    def to_json(self) -> dict[str, Any]:
        record: dict[str, Any] = {
            "format": FOURBAR_FORMAT,
            "A": [float(v) for v in self.A],
            "B": [float(v) for v in self.B],
            "AC": self.AC,
            "BD": self.BD,
            "CD": self.CD,
            "CE": self.CE,
            "CE_normal": self.CE_normal,
            "branch": self.branch,
            "Q": None if math.isnan(self.Q) else self.Q,
            "time_s": self.time_s,
            "method": self.method,
            "stage": self.stage,
        }
        if self.scip is not None:
            record["scip"] = self.scip
        record["bound"] = self.bound
        if self.task is not None:
            record["task"] = self.task
        return record

    def result_text(self) -> str:
        """Q, and whether the task is met ("Q = 1.23 %", "task met, worst target at 0.41 of its
        tolerance", ...)."""
        parts = [] if math.isnan(self.Q) else [f"Q = {self.Q:.2f} %"]
        if self.task is not None:
            state = "task met" if self.task["met"] else "task NOT met"
            ratio = self.task.get("worst_ratio")
            if ratio is not None:
                state += f", worst target at {ratio:.2g} of its tolerance"
            parts.append(state)
        return "; ".join(parts)

    def slack_lines(self) -> list[str]:
        """One line per task constraint: met or not, value, limit and slack (mm)."""
        if self.task is None:
            return []
        lines = []
        for r in self.task["constraints"]:
            mark = "ok  " if r["met"] else "MISS"
            slack = r["slack_mm"]
            tail = "" if slack is None else f": slack {slack:+.3g} mm"
            lines.append(f"{mark} {r['what']}{tail}")
        return lines

    def bound_text(self) -> str:
        """How far from optimal the answer is proven to be, in words ("" without a bound)."""
        b = self.bound
        if not b:
            return ""
        kind = b.get("coupler", "collinear")
        model = (
            f"{b['n_points']}-point sampled model ({kind})"
            if b["n_points"]
            else f"task's model ({kind}, e = worst (error / tolerance)^2)"
        )
        if b["optimal"] or b["gap_percent"] < 1e-6:
            return f"SCIP proved the {model} solved to optimality (e = {b['e_found']:.3g})"
        if b["e_lower"] <= 0.0:
            return (
                f"SCIP proved no lower bound above 0 on the {model}'s error "
                f"(e = {b['e_found']:.3g} found): not proven near optimal"
            )
        return (
            f"SCIP proved the {model}'s best error within "
            f"{b['gap_percent']:.0f} % of the one found (e = {b['e_found']:.3g}, optimum "
            f">= {b['e_lower']:.3g})"
        )

    def to_linkage(self, crank_deg: float = 0.0, n_poses: int = 5) -> Linkage:
        """The same four-bar as the one `Linkage` model, at crank angle ``crank_deg``.

        The coupler link p1-q1 carries body `COUPLER_BODY` (frame: origin at E, x
        along C -> D); ``pose_angles_deg`` are ``n_poses`` angles over one full turn.
        """
        angles_deg = crank_deg + np.linspace(0.0, 360.0, n_poses)
        conf = self.points(np.radians(angles_deg))
        xy = {"q0": self.A, "r0": self.B, "p1": conf.C[0, 0], "q1": conf.D[0, 0]}
        return chain_linkage(
            xy, [COUPLER_BODY], angles_deg, {COUPLER_BODY: self.coupler_poses(angles_deg)}
        )

    def coupler_poses(self, crank_deg: ArrayLike) -> tuple[Pose, ...]:
        """The coupler body frame (origin E, x along C -> D) at crank angles [deg]."""
        conf = self.points(np.radians(np.asarray(crank_deg, dtype=np.float64)))
        v = conf.D[0] - conf.C[0]
        theta = np.arctan2(v[:, 1], v[:, 0])
        return tuple(
            Pose(float(e[0]), float(e[1]), float(t)) for e, t in zip(conf.E[0], theta, strict=True)
        )

    def design_json(self, name: str, crank_deg: float = 0.0, n_poses: int = 5) -> dict[str, Any]:
        """A ``design.json`` whose one moving body rides the coupler, for `simulate` & co.

        The body is a small triangle (5 % of the linkage's size) with its tip on
        the coupler point E; its poses are where the coupler really is at the
        linkage's ``pose_angles_deg``, so the design and the linkage agree exactly.
        The linkage region is the box around the linkage's joints over a turn.
        """
        size = max(self.AC, self.BD, self.CD, math.hypot(self.CE, self.CE_normal),
                   float(np.hypot(*(self.A - self.B))))  # fmt: skip
        r = 0.05 * size
        angles = crank_deg + np.linspace(0.0, 360.0, n_poses)
        conf = self.points(np.radians(np.linspace(0.0, 360.0, 73)))
        every = np.concatenate([conf.C[0], conf.D[0], conf.E[0], [self.A, self.B]])
        lo, hi = every.min(axis=0) - r, every.max(axis=0) + r
        return {
            "format": "linkwright/design@1",
            "name": name,
            "units": "mm",
            "fixed_bodies": [],
            "moving_bodies": [
                {
                    "name": COUPLER_BODY,
                    "polygon": [[0.0, 0.0], [-2 * r, -r], [-2 * r, r]],
                    "poses": [p.to_json() for p in self.coupler_poses(angles)],
                    "linkage_region": [
                        [lo[0], lo[1]],
                        [hi[0], lo[1]],
                        [hi[0], hi[1]],
                        [lo[0], hi[1]],
                    ],
                }
            ],
            "avoid_regions": [],
            "mechanism": "multibar",
        }


def parse_fourbar(data: object, source: str) -> FourBar:
    """Validate decoded ``fourbar.json`` content; `CurveError` names the offending field."""
    required = {"format", "A", "B", "AC", "BD", "CD", "CE", "branch"}
    optional = {"Q", "time_s", "method", "stage", "scip", "CE_normal", "bound", "task"}
    if not isinstance(data, dict):
        raise CurveError(source, None, "expected a JSON object")
    for key in data:
        if key not in required | optional:
            raise CurveError(source, key, "unknown key")
    for key in sorted(required - set(data)):
        raise CurveError(source, key, "missing required key")
    if data["format"] != FOURBAR_FORMAT:
        raise CurveError(source, "format", f"expected {FOURBAR_FORMAT!r}")
    if data["branch"] not in (1, -1) or isinstance(data["branch"], bool):
        raise CurveError(source, "branch", f"expected 1 or -1, got {data['branch']!r}")

    def number(key: str, value: object, low: float, high: float) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CurveError(source, key, f"expected a number, got {value!r:.40}")
        if not low <= value <= high:  # also False for NaN
            raise CurveError(source, key, f"expected a number in [{low:g}, {high:g}], got {value}")
        return float(value)

    def point(key: str) -> FloatArray:
        value = data[key]
        if not isinstance(value, list) or len(value) != 2:
            raise CurveError(source, key, f"expected [x, y], got {value!r:.40}")
        return np.array([number(key, v, -MAX_MM, MAX_MM) for v in value])

    def length(key: str) -> float:
        return number(key, data[key], 0.0, MAX_MM)

    def text(key: str) -> str:
        value = data.get(key, "")
        if not isinstance(value, str):
            raise CurveError(source, key, f"expected a string, got {value!r:.40}")
        return value

    q = data.get("Q")
    scip = data.get("scip")
    if scip is not None and not isinstance(scip, dict):
        raise CurveError(source, "scip", f"expected an object or null, got {scip!r:.40}")
    bound = data.get("bound")
    if bound is not None:
        if not isinstance(bound, dict):
            raise CurveError(source, "bound", f"expected an object or null, got {bound!r:.40}")
        for key in ("n_points", "e_found", "e_lower", "gap_percent"):
            number(f"bound.{key}", bound.get(key), 0.0, math.inf)
        if not isinstance(bound.get("optimal"), bool):
            raise CurveError(source, "bound.optimal", "expected true or false")
    task = data.get("task")
    if task is not None and not isinstance(task, dict):
        raise CurveError(source, "task", f"expected an object or null, got {task!r:.40}")
    return FourBar(
        point("A"),
        point("B"),
        length("AC"),
        length("BD"),
        length("CD"),
        length("CE"),
        int(data["branch"]),
        math.nan if q is None else number("Q", q, 0.0, math.inf),
        number("time_s", data.get("time_s", 0.0), 0.0, math.inf),
        text("method"),
        text("stage"),
        scip,
        number("CE_normal", data.get("CE_normal", 0.0), -MAX_MM, MAX_MM),
        bound,
        task,
    )


def load_fourbar(path: str | os.PathLike[str]) -> FourBar:
    return parse_fourbar(read_json(path, CurveError), str(path))


def save_fourbar(fourbar: FourBar, path: str | os.PathLike[str]) -> None:
    write_json_atomic(fourbar.to_json(), path)


def transform_params(params: ArrayLike, offset: ArrayLike, scale: float) -> FloatArray:
    """``(S, 8)`` or ``(S, 9)``: four-bars mapped by ``x -> offset + scale * x`` (lengths
    scale too)."""
    p = np.array(np.atleast_2d(params), dtype=np.float64)
    off = np.asarray(offset, dtype=np.float64)
    p[:, 0:2] = off + scale * p[:, 0:2]
    p[:, 2:4] = off + scale * p[:, 2:4]
    p[:, 4:] *= scale
    return p
