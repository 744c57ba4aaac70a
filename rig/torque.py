"""Measured crank torque against the torque MuJoCo predicted (``OUT/verify.json``).

Owns the reading of the prediction (optional: absent file or keys mean nothing to
compare) and the conversion of the servo's current (or load) to torque.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from linkwright.rig.control_table import ServoModel
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fileio import read_json

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class PredictedTorque:
    """Crank torque against crank angle: both ``(A,) float64``, angles increasing."""

    crank_deg: FloatArray
    torque_nm: FloatArray

    def __post_init__(self) -> None:
        if self.crank_deg.shape != self.torque_nm.shape or self.crank_deg.ndim != 1:
            raise ValueError(
                f"crank_deg {self.crank_deg.shape} and torque_nm {self.torque_nm.shape} "
                "must be equal (A,) arrays"
            )

    def at(self, crank_deg: FloatArray) -> FloatArray:
        """Interpolated prediction at ``(n,)`` crank angles (held flat past the ends)."""
        return np.interp(crank_deg, self.crank_deg, self.torque_nm)


def load_predicted_torque(out_dir: Path) -> PredictedTorque | None:
    """The mechanism's crank torque against crank angle from ``out_dir/verify.json``, if
    present: ``torque.load_Nm`` (the servo's output less its own rotor's share), or
    ``torque.torque_Nm`` from a verify.json written before load_Nm was."""
    path = out_dir / "verify.json"
    if not path.is_file():
        return None
    verify = read_json(path, InputError)  # not UTF-8, too deep, not JSON: exit 2, named
    torque = verify.get("torque") if isinstance(verify, dict) else None
    if not isinstance(torque, dict) or "crank_deg" not in torque or "torque_Nm" not in torque:
        return None  # a verify.json without a torque prediction: nothing to compare
    try:
        crank = np.asarray(torque["crank_deg"], dtype=np.float64)
        values = np.asarray(torque.get("load_Nm", torque["torque_Nm"]), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(str(path), "torque", f"expected lists of numbers: {exc}") from exc
    if crank.ndim != 1 or crank.shape != values.shape or crank.size < 2:
        raise InputError(
            str(path),
            "torque",
            f"crank_deg and torque_Nm must be equal-length lists of >= 2 numbers, "
            f"got {crank.shape} and {values.shape}",
        )
    if not (np.all(np.isfinite(crank)) and np.all(np.isfinite(values))):
        raise InputError(str(path), "torque", "crank_deg and torque_Nm must be finite")
    order = np.argsort(crank)
    return PredictedTorque(crank[order], values[order])


def measured_torque_nm(model: ServoModel, current_a: float | None, load_pct: float | None) -> float:
    """Output torque from the servo's own reading.

    XM430: current times the torque constant (stall torque / stall current from the
    datasheet: 4.1 N m / 2.3 A = 1.78 N m/A at 12 V). XL430: Present Load is a
    percentage of the maximum (stall) torque, 1.5 N m at 11.1 V, computed from the
    motor's output rather than measured, so it is the rougher of the two.
    """
    if current_a is not None:
        return current_a * model.torque_constant_nm_per_a
    if load_pct is not None:
        return load_pct / 100.0 * model.stall_torque_nm
    raise ValueError("need a current or a load reading")


@dataclass(frozen=True, slots=True)
class TorqueComparison:
    """Summary of measured against predicted torque over the samples of a run."""

    samples: int
    rms_predicted_nm: float | None
    rms_measured_nm: float | None
    rms_difference_nm: float | None
    max_abs_difference_nm: float | None

    def describe(self) -> str:
        if self.samples == 0:
            return (
                "crank torque vs verify.json: no reading at constant speed to compare (the "
                "moves are too short for this --speed-rpm and --accel-rpm-per-s)"
            )
        return (
            f"crank torque at constant speed vs verify.json over {self.samples} samples: "
            f"predicted rms "
            f"{self.rms_predicted_nm:.3f} N m, measured rms {self.rms_measured_nm:.3f} N m, "
            f"difference rms {self.rms_difference_nm:.3f} N m "
            f"(max {self.max_abs_difference_nm:.3f})"
        )


def compare(
    prediction: PredictedTorque,
    crank_deg: FloatArray,
    measured_nm: FloatArray,
    cruising: BoolArray | None = None,
) -> TorqueComparison | None:
    """Compare ``(n,)`` measured torques at ``(n,)`` crank angles with the prediction, at
    the readings ``cruising`` marks (`rig.session`: where the servo's rotor takes no
    torque); None without readings, and one of 0 samples when none of them cruise."""
    if cruising is not None:
        crank_deg, measured_nm = crank_deg[cruising], measured_nm[cruising]
        if crank_deg.size == 0:
            return TorqueComparison(0, None, None, None, None)
    if crank_deg.size == 0:
        return None
    predicted = prediction.at(crank_deg)
    difference = measured_nm - predicted
    return TorqueComparison(
        samples=int(crank_deg.size),
        rms_predicted_nm=float(np.sqrt(np.mean(predicted**2))),
        rms_measured_nm=float(np.sqrt(np.mean(measured_nm**2))),
        rms_difference_nm=float(np.sqrt(np.mean(difference**2))),
        max_abs_difference_nm=float(np.max(np.abs(difference))),
    )
