"""Plots of a verification against the crank angle: torque, clearance, transmission.

The outward and return legs of the motion are drawn in different styles, since the
crank passes every angle twice and gravity helps on one leg and resists on the other.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt
import numpy as np

from linkwright.sim.verify import Verification
from linkwright.synthesis.geometry import FloatArray


def _legs(v: Verification) -> list[tuple[str, np.ndarray]]:
    """Index masks of the outward and return legs (the rests are dropped)."""
    ref = v.trajectory.crank_ref_deg
    rate = np.gradient(ref, v.trajectory.time_s)
    moving = np.abs(rate) > 1e-9
    turn = int(np.argmax(np.abs(ref - ref[0])))
    idx = np.arange(ref.size)
    return [("outward", moving & (idx <= turn)), ("return", moving & (idx > turn))]


# Outward and return in styles that stay apart where the curves coincide: the outward leg
# wide and pale, the return leg narrow and dashed on top of it.
_STYLES = (
    {"color": "tab:blue", "lw": 3.2, "alpha": 0.55},
    {"color": "tab:orange", "lw": 1.3, "ls": (0, (5, 3))},
)


def plot_torque(v: Verification, path: Path) -> Path:
    """Crank torque [N m] against crank angle [deg]: forward, inverse, and the allowance."""
    tr = v.trajectory
    torque = v.record["torque"]
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=110)
    for (name, mask), style in zip(_legs(v), _STYLES, strict=True):
        ax.plot(
            tr.crank_deg[mask],
            tr.torque_nm[mask],
            **style,  # type: ignore[arg-type]
            label=f"forward simulation, {name}",
        )
        ax.plot(
            tr.crank_deg[mask],
            tr.inverse_nm[mask],
            color="k",
            lw=0.9,
            ls="--",
            label="inverse dynamics" if name == "outward" else None,
        )
    allowed = torque["allowed_Nm"]
    for sign in (1, -1):
        label = f"stall / {torque['safety_factor']:g} = {allowed:.2f} N m"
        ax.axhline(
            sign * allowed, color="tab:red", lw=1.0, ls=":", label=label if sign > 0 else None
        )
    peak = max(float(np.nanmax(np.abs(tr.torque_nm))), 1e-3)
    # Keep the allowance in view only when the torque comes near it, or the curve is a flat line.
    span = max(1.15 * peak, 0.0) if peak < 0.5 * allowed else 1.15 * max(peak, allowed)
    ax.set_ylim(-span, span)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("crank angle [deg]")
    ax.set_ylabel("crank torque [N m]")
    servo = v.record["servo"]["name"].upper()
    ax.set_title(
        f"{v.record['design']}: crank torque, {servo} at {v.record['speed_rpm']:g} rpm "
        f"(peak {torque['peak_Nm']:.3f} N m)",
        fontsize=10,
    )
    if peak < 0.5 * allowed:
        ax.text(
            0.01,
            0.02,
            f"allowance ±{allowed:.2f} N m is off the scale",
            fontsize=8,
            transform=ax.transAxes,
            color="tab:red",
        )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_clearance(v: Verification, path: Path) -> Path:
    """Least clearance between parts [mm] and the transmission angle [deg] against crank angle."""
    tr = v.trajectory
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.0, 5.5), dpi=110, sharex=True)
    clearance: FloatArray = np.where(np.isfinite(tr.clearance_mm), tr.clearance_mm, np.nan)
    for (name, mask), style in zip(_legs(v), _STYLES, strict=True):
        top.plot(tr.crank_deg[mask], clearance[mask], **style, label=name)
        bottom.plot(tr.crank_deg[mask], tr.transmission_deg[mask], **style, label=name)
    gap = v.record["clearance"].get("gap_mm")
    if gap is not None:
        top.axhline(gap, color="tab:red", lw=1.0, ls=":", label=f"printing gap {gap:g} mm")
    for near in v.record["clearance"].get("below_gap", []):
        top.plot([near["crank_deg"]], [near["min_mm"]], "x", color="tab:red", ms=7)
        top.annotate(
            f"{near['pair'][0]} / {near['pair'][1]}: {near['min_mm']:.2f} mm",
            (near["crank_deg"], near["min_mm"]),
            fontsize=7,
            color="tab:red",
            xytext=(4, 4),
            textcoords="offset points",
        )
    for c in v.contacts:
        top.axvline(c.crank_deg, color="tab:red", lw=0.8, alpha=0.6)
        top.annotate(
            f"{c.pair[0]} / {c.pair[1]}: {c.depth_mm:.1f} mm",
            (c.crank_deg, 0.0),
            fontsize=7,
            color="tab:red",
            rotation=90,
            va="bottom",
        )
    cl = v.record["clearance"]
    if cl["min_mm"] is None:
        top.text(
            0.5,
            0.5,
            "no parts can meet (different layers, nothing within 1 m)",
            ha="center",
            transform=top.transAxes,
            fontsize=9,
        )
        title = "least clearance between parts"
    else:
        title = (
            f"least clearance {cl['min_mm']:.2f} mm ({cl['pair'][0]} / {cl['pair'][1]} "
            f"at {cl['crank_deg']:.1f} deg)"
        )
    top.set_title(title, fontsize=10)
    top.set_ylabel("clearance [mm]")
    top.grid(alpha=0.3)
    top.legend(fontsize=8)
    required = v.record["transmission"]["required_deg"]
    bottom.axhline(required, color="tab:red", lw=1.0, ls=":", label=f"required {required:g} deg")
    bottom.set_ylim(0.0, 92.0)
    bottom.set_ylabel("transmission angle [deg]")
    bottom.set_xlabel("crank angle [deg]")
    bottom.set_title("worst loop's transmission angle (90 ideal, 0 a dead centre)", fontsize=10)
    bottom.grid(alpha=0.3)
    bottom.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
