"""Physics verification: drive the MuJoCo model's crank with the servo through the motion.

The crank goes from the first to the last pose angle and back; the record says how
well the loops stay closed, how far the bodies stray from our kinematics, which
parts touch that must not, how close the bodies come, the crank torque (forward
simulation, cross-checked by inverse dynamics) against the servo, and the
transmission angle. `passed` is false with the reasons in `failures`.
"""

from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
from numpy.typing import NDArray

from linkwright.sim import model as sim_model
from linkwright.sim.model import WORLD, BuiltModel, ModelOptions, build_model
from linkwright.sim.servo import SERVOS, ServoRating, get_servo
from linkwright.sim.settings import DEFAULT_SAFETY_FACTOR as DEFAULT_SAFETY_FACTOR
from linkwright.sim.settings import DEFAULT_SPEED_RPM as DEFAULT_SPEED_RPM
from linkwright.sim.settings import MAX_PAYLOAD_G as MAX_PAYLOAD_G
from linkwright.sim.settings import (
    MAX_SAFETY_FACTOR,
    MAX_SIMULATED_S,
    VerificationError,
    VerifySettings,
)
from linkwright.sim.units import m_to_mm, mm_to_m
from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import (
    AssemblyError,
    InputError,
    LinkageError,
    check_option,
)
from linkwright.synthesis.geometry import FloatArray, Pose, wrap_angle
from linkwright.synthesis.hold import HOLD_TOL, held_short
from linkwright.synthesis.kinematics import (
    KinematicPlan,
    body_poses,
    compile_plan,
    slider_direction,
    solve,
)
from linkwright.synthesis.layering import NoLayeringError
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.stack import STACK_FILE, Stack, linkage_digest, plan_stack, stack_for
from linkwright.synthesis.stage import read_stage

VERIFY_FORMAT = "linkwright/verify@1"

# Pass thresholds. A printed pin has ~0.1 mm of play, so a model error below a tenth
# of that is invisible on the bench; a body's is measured at its pins (`_pose_errors`).
LOOP_TOL_MM = 0.01
POSE_TOL_MM = 0.01
# Two parts closer than this are touching (mesh contacts report ~1e-9 m at rest).
CONTACT_TOL_MM = 0.05
# The servo has lost the planned motion when it lags by more than this.
TRACKING_TOL_DEG = 5.0
# The inverse-dynamics torque must match the forward one to this fraction of the peak.
TORQUE_AGREEMENT_TOL = 0.05
# The loop closure, the bodies' stray and the torque agreement measure the simulation's
# own error, which falls with its step (the stray as its square, the torque agreement
# about linearly): a motion whose parts turn fast for the step exceeds them with a sound
# linkage (power_shovel's seed 1, 0.013 mm at 0.5 ms and 0.003 mm at 0.25 ms). Where
# one of them fails, the physics is run again at half the step, up to this many times,
# and judged on the finest run; what still fails there is not the step's.
MAX_STEP_REFINEMENTS = 2
# Refinement stops before a run of more steps than this (a few seconds of physics), and
# where half the step left more than this fraction of the error: a simulation's step error
# falls to a quarter (the stray) or a half (the torque) at half the step.
_MAX_REFINED_STEPS = 200_000
_CONVERGING = 0.75
# Rests before, between and after the two legs of the motion: the servo settles under
# gravity before it moves, and the turn-around is a clean stop.
_REST_S = 0.25
# Finite-difference step on the crank for the velocity ratios dq/dtheta [rad].
_FD_RAD = 1e-4
# Outputs are sampled every this many seconds (the physics runs at the model timestep).
_SAMPLE_S = 0.01
# Clearance is measured up to this distance [m]; farther is "clear".
_CLEARANCE_MAX_M = 1.0


@dataclass(frozen=True)
class Trajectory:
    """What the physics did, sampled every `_SAMPLE_S`.

    time_s, crank_deg (simulated), crank_ref_deg (planned) ``(T,)``; torque_nm forward,
    inverse_nm from inverse dynamics ``(T,)``; clearance_mm ``(T,)`` (inf when nothing
    is near); transmission_deg ``(T,)``; qpos ``(T, nq)`` for rendering.
    """

    time_s: FloatArray
    crank_deg: FloatArray
    crank_ref_deg: FloatArray
    torque_nm: FloatArray
    inverse_nm: FloatArray
    clearance_mm: FloatArray
    transmission_deg: FloatArray
    qpos: FloatArray


@dataclass(frozen=True)
class Contact:
    """A contact between two parts that must never touch: the first touch and the deepest."""

    pair: tuple[str, str]
    crank_deg: float
    time_s: float
    depth_mm: float

    def to_json(self) -> dict[str, Any]:
        return {
            "pair": list(self.pair),
            "crank_deg": round(self.crank_deg, 3),
            "time_s": round(self.time_s, 4),
            "depth_mm": round(self.depth_mm, 4),
        }


@dataclass(frozen=True)
class Verification:
    """The answer of `verify`; `to_json` is ``verify.json``."""

    passed: bool
    failures: tuple[str, ...]
    record: dict[str, Any]
    built: BuiltModel
    trajectory: Trajectory
    contacts: tuple[Contact, ...]

    def to_json(self) -> dict[str, Any]:
        return self.record


def verify(
    design: Design,
    linkage: Linkage,
    settings: VerifySettings | None = None,
    stack: Stack | None = None,
) -> Verification:
    """Build the model of the printed ``stack`` (None: planned with the default print
    settings), drive it through the motion and back, and judge it.

    A linkage without a depth ordering cannot be printed without parts colliding:
    `VerificationError` naming the conflict."""
    settings = settings or VerifySettings()
    t_start = time.perf_counter()
    servo = get_servo(settings.servo)
    if not 0.0 < settings.speed_rpm <= servo.no_load_rpm:
        raise InputError(
            "--speed-rpm",
            None,
            f"must be in (0, {servo.no_load_rpm:g}] for the {servo.name} "
            f"(its no-load speed), got {settings.speed_rpm:g}",
        )
    check_option("--safety-factor", settings.safety_factor, 1.0, MAX_SAFETY_FACTOR)
    angles = linkage.pose_angles_deg
    if angles.size < 2:
        raise LinkageError(
            "linkage", "pose_angles_deg", "verify needs the crank angles of at least 2 poses"
        )
    if stack is None:
        stack = _plan_reachable(design, linkage)
    plan = compile_plan(linkage)
    profile = _Profile(float(angles[0]), float(angles[-1]), settings.speed_rpm)
    if profile.duration_s > MAX_SIMULATED_S:
        raise InputError(
            "--speed-rpm",
            None,
            f"{settings.speed_rpm:g} rpm over the crank's {abs(angles[-1] - angles[0]):.0f} deg "
            f"is {profile.duration_s:.0f} s of motion to simulate, more than "
            f"{MAX_SIMULATED_S:g} s: raise the speed",
        )
    options = ModelOptions(servo, settings.gravity, dict(settings.payloads_g), stack)
    timing = {"build": 0.0, "simulate": 0.0, "analyse": 0.0}
    steps_s = [sim_model.TIMESTEP_S]
    last_error = math.inf
    while True:
        t_run = time.perf_counter()
        built = build_model(design, linkage, replace(options, timestep_s=steps_s[-1]))
        t_built = time.perf_counter()
        run = _simulate(built, profile)
        t_simulated = time.perf_counter()
        verification = _judge(
            design,
            linkage,
            plan,
            built,
            servo_name=servo.name,
            run=run,
            profile=profile,
            settings=settings,
        )
        t_done = time.perf_counter()
        for key, seconds in zip(
            timing, (t_built - t_run, t_simulated - t_built, t_done - t_simulated), strict=True
        ):
            timing[key] += seconds
        finer = 0.5 * steps_s[-1]
        error = _step_error(verification.record)
        if (
            error <= 1.0
            or len(steps_s) > MAX_STEP_REFINEMENTS
            or profile.duration_s / finer > _MAX_REFINED_STEPS
            # Half the step took off less than a quarter of the excess: not the step's.
            or error > _CONVERGING * last_error
        ):
            break
        last_error = error
        steps_s.append(finer)
    verification.record["model"]["timesteps_tried_s"] = steps_s
    verification.record["timing_s"] = {
        **{key: round(seconds, 4) for key, seconds in timing.items()},
        "total": round(time.perf_counter() - t_start, 4),
    }
    return verification


def _step_error(record: dict[str, Any]) -> float:
    """The worst of the checks that measure the simulation's own error (loop closure, the
    bodies' stray, the torque agreement) in ``record``, as a multiple of its tolerance:
    above 1 one fails, and a finer step may resolve it. With a contact the torques are not
    compared (the rigid chain's inverse dynamics knows no contact force), and no step
    makes them agree."""
    agreement = None if record["contacts"] else record["torque"]["inverse_agreement"]
    measured = (
        (record["loop_closure"]["max_mm"], LOOP_TOL_MM),
        (record["pose_error"]["max_mm"], POSE_TOL_MM),
        (agreement, TORQUE_AGREEMENT_TOL),
    )
    return max((value / tol for value, tol in measured if value is not None), default=0.0)


def verify_folder(
    folder: str | os.PathLike[str], settings: VerifySettings | None = None
) -> Verification:
    """`verify` of a stage folder: its design, its linkage and the stack it prints
    (``stack.json``, or planned with the default print settings when the folder has none
    for this linkage; `synthesis.stack.stack_for`). The record says which stack it was."""
    design, linkage = read_stage(folder)
    try:
        stack, source = stack_for(folder, design, linkage)
    except NoLayeringError as exc:
        raise _unstackable(design, linkage, exc) from None
    except AssemblyError:
        stack, source = _plan_reachable(design, linkage), "planned: up to where it locks"
    result = verify(design, linkage, settings, stack)
    result.record["stack"] = {"file": STACK_FILE, "source": source, "sha256": stack.digest()}
    return result


def _plan_reachable(design: Design, linkage: Linkage) -> Stack:
    """The stack of ``linkage`` with the default print settings, over as much of its motion
    as it can make: a linkage that locks at a dead centre before its last pose is stacked
    up to the lock (the physics then shows it stop there, and the judge says why)."""
    try:
        return plan_stack(design, linkage)
    except NoLayeringError as exc:
        raise _unstackable(design, linkage, exc) from None
    except AssemblyError:
        pass
    angles = linkage.pose_angles_deg
    sweep = np.linspace(float(angles[0]), float(angles[-1]), 2001)
    valid = solve(compile_plan(linkage), linkage.xy, np.radians(sweep), slider_direction(linkage))
    reach = int(np.argmin(valid.valid[0])) - 1
    if reach < 1:
        raise VerificationError("the linkage does not move from its first pose")
    part = replace(linkage, pose_angles_deg=np.array([angles[0], sweep[reach]]))
    try:
        stack = plan_stack(design, part)
    except NoLayeringError as exc:
        raise _unstackable(design, linkage, exc) from None
    return replace(stack, linkage_sha256=linkage_digest(linkage))


def _unstackable(design: Design, linkage: Linkage, exc: NoLayeringError) -> VerificationError:
    """The failure for a linkage with no depth ordering, led by the bodies' own collision
    when they collide (connectors on bodies that overlap leave no ordering: the collision is
    the cause, and no stacking fixes it)."""
    reason = f"the parts cannot be stacked: {exc}"
    hit = _bodies_overlap(design, linkage)
    if hit is not None:
        a, b, angle = hit
        reason = (
            f"{a} and {b} overlap at crank {angle:.1f} deg (the bodies collide, which no depth "
            f"ordering can fix); {reason}"
        )
    return VerificationError(reason)


def _bodies_overlap(design: Design, linkage: Linkage) -> tuple[str, str, float] | None:
    """The first two bodies (moving against fixed, or each other) that overlap along the
    motion, by polygons at 0.25 deg steps, and the crank angle; None when none do."""
    import shapely

    from linkwright.synthesis.motion import simulate_motion

    try:
        motion = simulate_motion(design, linkage, 0.25)
    except (AssemblyError, LinkageError):
        return None
    fixed = [(b.name, shapely.Polygon(b.polygon)) for b in design.fixed_bodies]
    moving = design.moving_bodies
    for i, angle in enumerate(motion.crank_deg):
        placed = [
            (b.name, shapely.Polygon(Pose.from_array(motion.bodies[i, k]).apply(b.polygon)))
            for k, b in enumerate(moving)
        ]
        for k, (name, shape) in enumerate(placed):
            for other, obstacle in fixed + placed[:k]:
                if shape.intersection(obstacle).area > 1e-3:
                    return name, other, float(angle)
    return None


# The planned crank motion ---------------------------------------------------------


class _Profile:
    """Rest, a cycloidal sweep from the first to the last pose angle, rest, back, rest.

    The cycloid theta(s) = a + D (s - sin(2 pi s) / 2 pi) starts and ends at rest with
    zero acceleration, so the servo is never asked for a step in torque; its peak
    speed 2 D / T is the requested speed.
    """

    def __init__(self, first_deg: float, last_deg: float, speed_rpm: float) -> None:
        self.first_deg = first_deg
        self.span_rad = math.radians(last_deg - first_deg)
        peak = speed_rpm * 2.0 * math.pi / 60.0
        self.leg_s = max(2.0 * abs(self.span_rad) / peak, 0.05)
        self.duration_s = 3 * _REST_S + 2 * self.leg_s

    def planned(self, crank_rad: Any) -> Any:
        """Whether a crank angle relative to the first pose [rad] (a float or an array)
        lies in the motion as planned, from the first pose to the last. The printing gap
        and the transmission angle are judged there only: a servo's position loop runs the
        crank a tenth of a degree or two past a pose as it stops, which no linkage is
        designed for, and which any contact there still shows. synth's depth ordering
        sweeps past the end poses, as far as its collision sweep does
        (`synthesis.hold.end_margin_deg`), so that no two plates on one layer meet there."""
        u = (
            np.asarray(crank_rad) / self.span_rad
            if self.span_rad
            else np.full_like(np.asarray(crank_rad, dtype=float), 0.5)
        )
        return (u >= -1e-9) & (u <= 1.0 + 1e-9)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """Crank angle relative to the first pose [rad], its rate [rad/s] and its
        acceleration [rad/s^2] at ``t``."""
        t1 = _REST_S
        t2 = t1 + self.leg_s
        t3 = t2 + _REST_S
        t4 = t3 + self.leg_s
        if t < t1:
            return 0.0, 0.0, 0.0
        if t < t2:
            s, sign, base = (t - t1) / self.leg_s, 1.0, 0.0
        elif t < t3:
            return self.span_rad, 0.0, 0.0
        elif t < t4:
            s, sign, base = (t - t3) / self.leg_s, -1.0, self.span_rad
        else:
            return 0.0, 0.0, 0.0
        x = s - math.sin(2.0 * math.pi * s) / (2.0 * math.pi)
        v = (1.0 - math.cos(2.0 * math.pi * s)) / self.leg_s
        a = 2.0 * math.pi * math.sin(2.0 * math.pi * s) / self.leg_s**2
        d = sign * self.span_rad
        return base + d * x, d * v, d * a


# The forward simulation ----------------------------------------------------------------


@dataclass
class _Run:
    time_s: FloatArray  # (T,)
    qpos: FloatArray  # (T, nq)
    qvel: FloatArray
    qacc: FloatArray
    ref_rad: FloatArray  # (T,)
    torque_nm: FloatArray
    site_xpos: FloatArray  # (T, nsite, 3) [m]
    body_xpos: FloatArray  # (T, nbody, 3) [m]
    body_angle: FloatArray  # (T, nbody) [rad] about z
    clearance_m: FloatArray  # (T,)
    clearance_pair: NDArray[np.int64]  # (T, 2) geom ids, -1 when nothing is near
    contacts: dict[tuple[str, str], list[float]]  # pair -> [first t, crank rad there, max depth m]
    # labelled pair -> [least distance m, t, crank rad, geom 1, geom 2] over the samples
    closest: dict[tuple[str, str], list[float]] = field(default_factory=dict)


def _distance_pairs(built: BuiltModel) -> list[tuple[int, int]]:
    """Geom pairs that may never touch and can meet: different parts that may collide (not
    on one pin, `BuiltModel.excluded`), not both static, overlapping in depth."""
    m = built.model
    geoms = [g for g in range(m.ngeom) if built.geom_labels[g] is not None and m.geom_contype[g]]
    pairs = []
    for i, g1 in enumerate(geoms):
        for g2 in geoms[i + 1 :]:
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            if m.body_weldid[b1] == m.body_weldid[b2]:  # one rigid part (or both static)
                continue
            pair = (_part(built, b1), _part(built, b2))
            if pair in built.excluded or pair in built.unchecked:
                continue
            z1, z2 = built.geom_layers[g1], built.geom_layers[g2]
            if z1[0] < z2[1] and z2[0] < z1[1]:
                pairs.append((g1, g2))
    return pairs


def _part(built: BuiltModel, body: int) -> str:
    return WORLD if body == 0 else str(built.model.body(body).name)


def _simulate(built: BuiltModel, profile: _Profile) -> _Run:
    m = built.model
    d = mujoco.MjData(m)
    dt = m.opt.timestep
    n_steps = math.ceil(profile.duration_s / dt)
    every = max(1, round(_SAMPLE_S / dt))
    n_samples = n_steps // every + 1
    act = m.actuator("servo")
    kp, kv = float(act.gainprm[0]), -float(act.biasprm[2])
    crank = m.joint(built.crank_joint)
    crank_q = int(crank.qposadr[0])
    armature = float(m.dof_armature[crank.dofadr[0]])
    pairs = _distance_pairs(built)
    keys = [_label_pair(built, g1, g2) for g1, g2 in pairs]
    out = _Run(
        time_s=np.zeros(n_samples),
        qpos=np.zeros((n_samples, m.nq)),
        qvel=np.zeros((n_samples, m.nv)),
        qacc=np.zeros((n_samples, m.nv)),
        ref_rad=np.zeros(n_samples),
        torque_nm=np.zeros(n_samples),
        site_xpos=np.zeros((n_samples, m.nsite, 3)),
        body_xpos=np.zeros((n_samples, m.nbody, 3)),
        body_angle=np.zeros((n_samples, m.nbody)),
        clearance_m=np.full(n_samples, np.inf),
        clearance_pair=np.full((n_samples, 2), -1, dtype=np.int64),
        contacts={},
    )
    fromto = np.zeros(6)
    k = 0
    for step in range(n_samples * every):
        t = step * dt
        ref, rate, accel = profile(t)
        # Feed-forward folded into the target, as a Dynamixel's position loop does with
        # its two feed-forward gains: kp (ref - q) + kv (rate - qdot) + J_rotor accel.
        # The servo knows its own rotor, not the linkage: the load still makes it lag.
        d.ctrl[0] = ref + (kv * rate + armature * accel) / kp
        sample = step % every == 0
        crank_rad = float(d.qpos[crank_q])
        if sample:
            out.time_s[k] = t
            out.qpos[k] = d.qpos
            out.qvel[k] = d.qvel
            out.ref_rad[k] = ref
        # mj_step evaluates everything at the current state, then integrates: what is read
        # after it (positions, contacts, forces, qacc) belongs to the state recorded above.
        mujoco.mj_step(m, d)
        if d.ncon:  # (reading d.contact costs more than a step; most steps have none)
            for c in d.contact[: d.ncon]:
                _note_contact(built, out, c.geom1, c.geom2, float(c.dist), t, crank_rad)
        if sample:
            out.qacc[k] = d.qacc
            out.torque_nm[k] = d.actuator_force[0]
            out.site_xpos[k] = d.site_xpos
            out.body_xpos[k] = d.xpos
            out.body_angle[k] = np.arctan2(d.xmat[:, 3], d.xmat[:, 0])
            best = np.inf
            measured = zip(pairs, keys, strict=True) if profile.planned(crank_rad) else ()
            for (g1, g2), key in measured:  # the gap is judged over the planned motion
                dist = mujoco.mj_geomDistance(m, d, g1, g2, _CLEARANCE_MAX_M, fromto)
                if dist < best:
                    best = dist
                    out.clearance_pair[k] = (g1, g2)
                entry = out.closest.get(key)
                if entry is None or dist < entry[0]:
                    out.closest[key] = [dist, t, crank_rad, g1, g2]
            out.clearance_m[k] = best
            k += 1
    return out


def _label_pair(built: BuiltModel, g1: int, g2: int) -> tuple[str, str]:
    a, b = built.geom_labels[g1] or "?", built.geom_labels[g2] or "?"
    return (a, b) if a <= b else (b, a)


def _note_contact(
    built: BuiltModel, out: _Run, g1: int, g2: int, dist_m: float, t: float, crank_rad: float
) -> None:
    depth = -dist_m
    if m_to_mm(depth) <= CONTACT_TOL_MM:
        return
    pair = _label_pair(built, g1, g2)
    entry = out.contacts.get(pair)
    if entry is None:
        out.contacts[pair] = [t, crank_rad, depth]
    else:
        entry[2] = max(entry[2], depth)


# Judging ---------------------------------------------------------------------------------


# What to try when the linkage itself is at fault: synth's next-best answer.
_ANOTHER = "try another linkage: synth (or design) again with another --seed"


def _judge(
    design: Design,
    linkage: Linkage,
    plan: KinematicPlan,
    built: BuiltModel,
    *,
    servo_name: str,
    run: _Run,
    profile: _Profile,
    settings: VerifySettings,
) -> Verification:
    m = built.model
    servo = get_servo(servo_name)
    failures: list[str] = []
    crank = m.joint(built.crank_joint)
    crank_q, crank_v = int(crank.qposadr[0]), int(crank.dofadr[0])
    crank_deg = profile.first_deg + np.degrees(run.qpos[:, crank_q])
    ref_deg = profile.first_deg + np.degrees(run.ref_rad)
    direction = slider_direction(linkage)

    # 1. The plan itself: can the crank reach every angle it is asked for?
    dead = _dead_centre(linkage, plan, profile)
    if dead is not None:
        failures.append(
            f"the crank is driven past a dead centre: the loop at joint {dead['joint']} locks "
            f"at crank {dead['crank_deg']:.1f} deg, but the motion asks for "
            f"{dead['requested_deg']:.1f} deg; {_ANOTHER}"
        )

    # 2. Our kinematics at the simulated crank angles, to compare the bodies with.
    conf = solve(plan, linkage.xy, np.radians(crank_deg), direction)
    valid = conf.valid[0]
    kin_joints = conf.joints[0]  # (T, J, 2) mm
    sim_joints = np.stack(
        [m_to_mm(run.site_xpos[:, m.site(_pin_site(built, j)).id, :2]) for j in plan.joint_names],
        axis=1,
    )
    joint_err = np.hypot(*(sim_joints - kin_joints)[valid].transpose(2, 0, 1))
    joint_err_max = float(joint_err.max()) if joint_err.size else math.nan

    loop_err = np.zeros(len(run.time_s))
    for loop in built.loops:
        s1 = m.site(built.sites[(loop.joint, loop.body1)]).id
        s2 = m.site(built.sites[(loop.joint, loop.body2)]).id
        gap = m_to_mm(np.linalg.norm(run.site_xpos[:, s1] - run.site_xpos[:, s2], axis=-1))
        loop_err = np.maximum(loop_err, gap)
    loop_max = float(loop_err.max())
    if loop_max > LOOP_TOL_MM:
        i = int(np.argmax(loop_err))
        failures.append(
            f"a loop opens by {loop_max:.3f} mm at crank {crank_deg[i]:.1f} deg "
            f"(allowed {LOOP_TOL_MM} mm): the joints give under the load there; try a lower "
            f"--speed-rpm or a lighter --payload, or {_ANOTHER}"
        )

    pose_mm, pose_deg = _pose_errors(design, linkage, plan, built, run, kin_joints, valid)
    if valid.any() and pose_mm > POSE_TOL_MM:
        failures.append(
            f"the bodies stray from the kinematics by {pose_mm:.3f} mm at their pins "
            f"(turned {pose_deg:.3f} deg; allowed {POSE_TOL_MM} mm); {_ANOTHER}"
        )
    if not valid.all():
        i = int(np.flatnonzero(~valid)[0])
        failures.append(
            f"the simulated crank reaches {crank_deg[i]:.1f} deg, where the linkage cannot be "
            f"assembled; try a lower --speed-rpm (less overshoot), or {_ANOTHER}"
        )

    lag = np.abs(crank_deg - ref_deg)
    lag_max = float(lag.max())
    if lag_max > TRACKING_TOL_DEG:
        i = int(np.argmax(lag))
        failures.append(
            f"the servo cannot follow the planned crank motion: it lags {lag_max:.1f} deg behind "
            f"at crank {crank_deg[i]:.1f} deg (planned {ref_deg[i]:.1f} deg); try a lower "
            "--speed-rpm or a stronger --servo"
        )

    # 3. Contacts and clearance.
    contacts = tuple(
        sorted(
            (
                Contact(pair, profile.first_deg + math.degrees(q), t, float(m_to_mm(depth)))
                for pair, (t, q, depth) in run.contacts.items()
            ),
            key=lambda c: c.time_s,
        )
    )
    for c in contacts:
        failures.append(
            f"{c.pair[0]} touches {c.pair[1]} at crank {c.crank_deg:.1f} deg, "
            f"{c.depth_mm:.2f} mm deep; {_ANOTHER}"
        )
    clearance_mm = m_to_mm(run.clearance_m)
    assert built.stack is not None
    gap = built.stack.params.gap_mm
    clearance: dict[str, Any] = {"min_mm": None, "pair": None, "crank_deg": None}
    if np.isfinite(clearance_mm).any():
        i = int(np.nanargmin(clearance_mm))
        g1, g2 = run.clearance_pair[i]
        clearance = {
            "min_mm": round(float(clearance_mm[i]), 4),
            "pair": sorted([built.geom_labels[g1] or "?", built.geom_labels[g2] or "?"]),
            "crank_deg": round(float(crank_deg[i]), 3),
        }
    # Parts that come closer than the printing gap print fused or rub: the stack keeps
    # its plates a gap apart in depth, so nothing may come nearer than that side by side.
    clearance["gap_mm"] = gap
    too_close = []
    touching = {c.pair for c in contacts}
    for pair, (dist_m, t, q, g1, g2) in sorted(run.closest.items(), key=lambda kv: kv[1][0]):
        dist_mm = float(m_to_mm(dist_m))
        if dist_mm >= gap or pair in touching:
            continue
        z = _depth_mm(built, int(g1), int(g2))
        where = _depth_text(built, z)
        angle = profile.first_deg + math.degrees(q)
        too_close.append(
            {
                "pair": list(pair),
                "min_mm": round(dist_mm, 4),
                "crank_deg": round(angle, 3),
                "time_s": round(t, 4),
                "depth_mm": [round(z[0], 3), round(z[1], 3)],
                "where": where,
            }
        )
        failures.append(
            f"{pair[0]} and {pair[1]} come {dist_mm:.2f} mm apart at crank {angle:.1f} deg, "
            f"at depth {z[0]:.1f}-{z[1]:.1f} mm ({where}): less than the printing gap "
            f"({gap:g} mm) that printed parts need between them: they would rub or jam; " + _ANOTHER
        )
    clearance["below_gap"] = too_close

    # 4. Torque: forward simulation against inverse dynamics of the rigid linkage.
    inverse = _inverse_torque(
        linkage, plan, built, crank_deg, run.qvel[:, crank_v], run.qacc[:, crank_v]
    )
    forward = run.torque_nm
    # The torque the mechanism itself asks of the crank: the servo's output less what
    # accelerates its own rotor (the crank joint's armature), the part a bench run at
    # another speed profile can compare with (rig.torque).
    load = forward - float(m.dof_armature[crank_v]) * run.qacc[:, crank_v]
    # From the start of the motion on: in the first rest the servo is still taking up the
    # load (at t = 0 it gives nothing, where the rigid chain needs its static torque).
    ok = np.isfinite(inverse) & (run.time_s >= _REST_S)
    scale = float(np.abs(inverse[ok]).max()) if ok.any() else 0.0
    diff = float(np.abs(forward[ok] - inverse[ok]).max()) if ok.any() else math.nan
    agreement = diff / scale if scale > 0 else math.nan
    peak_i = int(np.argmax(np.abs(forward)))
    peak = float(abs(forward[peak_i]))
    limit = servo.stall_torque_nm / settings.safety_factor
    hold = _hold(linkage, plan, built, servo)
    if peak > limit:
        # Where the servo cannot hold the poses, a stronger one (of the same gain) does
        # not help: its advice would only lead to that failure.
        stronger = "" if hold["failing"] else _stronger(peak, servo, settings)
        failures.append(
            f"the crank needs {peak:.2f} N m at crank {crank_deg[peak_i]:.1f} deg; with safety "
            f"factor {settings.safety_factor:g} the {servo.name} ({servo.stall_torque_nm:g} N m "
            f"stall) allows {limit:.2f} N m; try {stronger}a lower --speed-rpm or a lighter "
            "--payload"
        )
    if not contacts and valid.all() and agreement > TORQUE_AGREEMENT_TOL:
        failures.append(
            f"forward and inverse dynamics disagree on the crank torque by {100 * agreement:.1f}% "
            f"of its peak (allowed {100 * TORQUE_AGREEMENT_TOL:g}%)"
        )

    # 4b. Holding the poses: how far short of each the servo stands at rest.
    if hold["failing"]:
        i = max(hold["failing"], key=lambda k: hold["sag_deg"][k] / hold["turn_deg"][k])
        others = [str(k + 1) for k in hold["failing"] if k != i]
        failures.append(
            f"the servo cannot hold pose {i + 1}"
            + (f" (nor {', '.join(others)})" if others else "")
            + f": the load takes {abs(hold['torque_Nm'][i]):.2f} N m at the crank there, which "
            f"its position loop ({servo.kp_nm_per_rad:g} N m/rad) gives "
            f"{hold['sag_deg'][i]:.2f} deg short of the pose angle, "
            f"{100 * hold['sag_deg'][i] / hold['turn_deg'][i]:.0f}% of the crank's "
            f"{hold['turn_deg'][i]:.2f} deg turn to the nearest pose (at most "
            f"{100 * HOLD_TOL:g}%): the crank turns too little for its load; a lighter "
            f"--payload, or {_ANOTHER}"
        )

    # 5. Transmission angle, measured on the simulated pins.
    mu = _transmission_deg(plan, linkage, sim_joints)
    # Judged over the motion as planned (`_Profile.planned`; the dead centre, which is what
    # matters past a pose, is checked above).
    judged = np.where(profile.planned(run.qpos[:, crank_q]), mu, np.inf)
    mu_i = int(np.argmin(judged)) if mu.size else 0
    mu_min = float(mu[mu_i]) if mu.size and np.isfinite(judged[mu_i]) else 90.0
    if mu_min < design.search.min_transmission_deg:
        failures.append(
            f"the transmission angle falls to {mu_min:.1f} deg at crank {crank_deg[mu_i]:.1f} deg "
            f"(at least {design.search.min_transmission_deg:g} deg required); {_ANOTHER}"
        )

    masses = {
        _part(built, b): round(float(m.body_mass[b]) * 1e3, 3)
        for b in range(1, m.nbody)
        if m.body_weldid[b] != 0
    }
    trajectory = Trajectory(
        time_s=run.time_s,
        crank_deg=crank_deg,
        crank_ref_deg=ref_deg,
        torque_nm=forward,
        inverse_nm=inverse,
        clearance_mm=np.where(np.isfinite(clearance_mm), clearance_mm, np.inf),
        transmission_deg=mu,
        qpos=run.qpos,
    )
    record: dict[str, Any] = {
        "format": VERIFY_FORMAT,
        "design": design.name,
        "passed": not failures,
        "failures": failures,
        "servo": servo.to_json(),
        "speed_rpm": settings.speed_rpm,
        "gravity": settings.gravity,
        "payloads_g": dict(settings.payloads_g),
        "motion": {
            "crank_first_deg": round(profile.first_deg, 6),
            "crank_last_deg": round(profile.first_deg + math.degrees(profile.span_rad), 6),
            "duration_s": round(profile.duration_s, 4),
            "samples": len(run.time_s),
            "max_lag_deg": round(lag_max, 4),
        },
        "model": {
            "file": "model.xml",
            "timestep_s": float(m.opt.timestep),
            "integrator": "implicitfast",
            "bodies": list(built.parts),
            "loops": [{"joint": lp.joint, "bodies": [lp.body1, lp.body2]} for lp in built.loops],
            "masses_g": masses,
            "layers": dict(built.stack.levels),
            "stack_sha256": built.stack.digest(),
        },
        "loop_closure": {"max_mm": _round(loop_max), "tolerance_mm": LOOP_TOL_MM},
        "pose_error": {
            "max_mm": _round(pose_mm),
            "max_deg": _round(pose_deg),
            "joint_max_mm": _round(joint_err_max),
            "tolerance_mm": POSE_TOL_MM,
        },
        "contacts": [c.to_json() for c in contacts],
        "clearance": clearance,
        "torque": {
            "crank_deg": np.round(crank_deg, 4).tolist(),
            "torque_Nm": np.round(forward, 6).tolist(),
            "inverse_Nm": [None if not np.isfinite(v) else round(float(v), 6) for v in inverse],
            "load_Nm": np.round(load, 6).tolist(),
            "rotor_inertia_kgm2": float(m.dof_armature[crank_v]),
            "time_s": np.round(run.time_s, 4).tolist(),
            "peak_Nm": round(peak, 6),
            "peak_crank_deg": round(float(crank_deg[peak_i]), 3),
            "stall_Nm": servo.stall_torque_nm,
            "safety_factor": settings.safety_factor,
            "allowed_Nm": round(limit, 6),
            "inverse_max_diff_Nm": _round(diff),
            "inverse_agreement": _round(agreement),
        },
        "transmission": {
            "min_deg": round(mu_min, 4),
            "crank_deg": round(float(crank_deg[mu_i]), 3),
            "required_deg": design.search.min_transmission_deg,
        },
        "dead_centre": dead,
        "hold": {key: value for key, value in hold.items() if key != "failing"},
    }
    return Verification(not failures, tuple(failures), record, built, trajectory, contacts)


def _hold(
    linkage: Linkage, plan: KinematicPlan, built: BuiltModel, servo: ServoRating
) -> dict[str, Any]:
    """How far short of each key pose the servo holds the crank: the static torque there
    (inverse dynamics at rest: gravity and payloads by virtual work), and that over the
    position gain [deg], against the crank's turn to the nearest other pose. ``failing``
    lists the poses (0-based) held short by more than `HOLD_TOL` of that turn."""
    angles = np.asarray(linkage.pose_angles_deg, dtype=np.float64)
    rest = np.zeros(angles.size)
    torque = _inverse_torque(linkage, plan, built, angles, rest, rest)
    # The rule is the search's (`synthesis.hold`); the torque here is the simulated model's.
    # A pose angle where the linkage cannot be assembled has no torque (NaN, never failing
    # here): the dead centre's failure says why.
    held = held_short(angles, torque, servo.kp_nm_per_rad)
    sag_deg, turn_deg = held.sag_deg[0], held.turn_deg[0]
    failing = [int(i) for i in np.flatnonzero(held.failing[0])]
    return {
        "torque_Nm": [_round(float(v)) for v in torque],
        "sag_deg": [_round(float(v), 4) for v in sag_deg],
        "turn_deg": [round(float(v), 4) for v in turn_deg],
        "tolerance": HOLD_TOL,
        "failing": failing,
    }


def _stronger(peak_nm: float, servo: ServoRating, settings: VerifySettings) -> str:
    """The advice's first choice: the weakest known servo whose stall torque carries
    ``peak_nm`` at the safety factor; else the strongest, if it is stronger than ``servo``.
    (A servo's own rotor changes the torque a little: verify with it says whether it passes.)
    """
    allowed = {s.name: s.stall_torque_nm / settings.safety_factor for s in SERVOS.values()}
    enough = [name for name, limit in allowed.items() if limit >= peak_nm]
    if enough:
        choice = min(enough, key=allowed.__getitem__)
    else:
        choice = max(allowed, key=allowed.__getitem__)
        if allowed[choice] <= servo.stall_torque_nm / settings.safety_factor:
            return ""
    return f"--servo {choice} (allows {allowed[choice]:.2f} N m), "


def _depth_mm(built: BuiltModel, g1: int, g2: int) -> tuple[float, float]:
    """The z range [mm] two geoms share."""
    a, b = built.geom_layers[g1], built.geom_layers[g2]
    return max(a[0], b[0]), min(a[1], b[1])


def _depth_text(built: BuiltModel, z: tuple[float, float]) -> str:
    """Which layer of the stack a z range [mm] is in: the bodies, or levels of plates."""
    assert built.stack is not None
    params, stack = built.stack.params, built.stack
    if z[1] <= params.body_height_mm + 1e-9:
        return "the bodies' layer"
    levels = [
        k
        for k in range(1, stack.n_layers + 1)
        if params.level_bottom_mm(k) < z[1] and z[0] < params.level_top_mm(k) + params.gap_mm
    ]
    if not levels:
        return "between the layers"
    if len(levels) == 1:
        return f"level {levels[0]}"
    return f"levels {levels[0]}-{levels[-1]}"


def _round(value: float, digits: int = 6) -> float | None:
    return None if not math.isfinite(value) else round(value, digits)


def _pin_site(built: BuiltModel, joint: str) -> str:
    """The site that shows a pin where the tree puts it: on the first moving member."""
    part = next(p for p in built.members[joint] if p != WORLD)
    return built.sites[(joint, part)]


def _dead_centre(linkage: Linkage, plan: KinematicPlan, profile: _Profile) -> dict[str, Any] | None:
    """Where the planned sweep leaves the linkage's range, if it does."""
    last = profile.first_deg + math.degrees(profile.span_rad)
    n = max(2, int(abs(last - profile.first_deg) / 0.05) + 1)
    sweep = np.linspace(profile.first_deg, last, n)
    conf = solve(plan, linkage.xy, np.radians(sweep), slider_direction(linkage))
    bad = np.flatnonzero(~conf.valid[0])
    if not bad.size:
        return None
    i = max(int(bad[0]) - 1, 0)
    mu = conf.transmission_rad[0, i]
    loop = int(np.argmin(np.minimum(mu, np.pi - mu)))
    return {
        "joint": plan.loop_names[loop],
        "crank_deg": round(float(sweep[i]), 3),
        "requested_deg": round(float(last), 3),
    }


def _link_angles(
    linkage: Linkage, plan: KinematicPlan, joints: FloatArray
) -> dict[str, FloatArray]:
    """Rotation of each link from its first pose ``(..., )`` [rad], from joints ``(..., J, 2)``."""
    xy0 = linkage.xy
    angles = {}
    for link in linkage.links:
        a, b = plan.joint_names.index(link.joints[0]), plan.joint_names.index(link.joints[1])
        v = joints[..., b, :] - joints[..., a, :]
        v0 = xy0[b] - xy0[a]
        angles[link.name] = np.arctan2(v[..., 1], v[..., 0]) - math.atan2(v0[1], v0[0])
    return angles


def _tree_qpos(
    linkage: Linkage, plan: KinematicPlan, built: BuiltModel, joints: FloatArray
) -> FloatArray:
    """MuJoCo ``qpos`` ``(..., nq)`` of the configurations ``joints`` ``(..., J, 2)`` mm."""
    m = built.model
    phi = _link_angles(linkage, plan, joints)
    phi[WORLD] = np.zeros(joints.shape[:-2])
    phi["slider"] = np.zeros(joints.shape[:-2])
    q = np.zeros((*joints.shape[:-2], m.nq))
    for tj in built.tree:
        adr = int(m.joint(tj.name).qposadr[0])
        if tj.kind == "hinge":
            q[..., adr] = wrap_angle(phi[tj.child] - phi[tj.parent])
        else:
            assert linkage.slider is not None
            j = plan.joint_names.index(tj.pin)
            s_mm = (joints[..., j, :] - linkage.xy[j]) @ linkage.slider.direction
            q[..., adr] = mm_to_m(np.asarray(s_mm, dtype=np.float64))
    return q


def _inverse_torque(
    linkage: Linkage,
    plan: KinematicPlan,
    built: BuiltModel,
    crank_deg: FloatArray,
    omega: FloatArray,
    alpha: FloatArray,
) -> FloatArray:
    """The crank torque ``(T,)`` that the rigid linkage needs to move as the simulation did.

    Inverse dynamics of the closed chain by virtual work: with q(theta) the tree
    coordinates our kinematics gives at crank angle theta, G = dq/dtheta and
    H = d2q/dtheta2, the motion has qvel = G w and qacc = G a + H w^2. `mj_inverse`,
    with the constraints off, gives the generalized forces that produce it; the loop
    forces do no work along G, so the crank torque is G . qfrc_inverse. NaN where the
    linkage cannot be assembled.
    """
    m = built.model
    theta = np.radians(crank_deg)
    direction = slider_direction(linkage)
    confs = [solve(plan, linkage.xy, theta + dh, direction) for dh in (-_FD_RAD, 0.0, _FD_RAD)]
    valid = confs[0].valid[0] & confs[1].valid[0] & confs[2].valid[0]
    q_minus, q0, q_plus = (_tree_qpos(linkage, plan, built, c.joints[0]) for c in confs)
    hinge = np.array([m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE for j in range(m.njnt)])
    dplus, dminus = q_plus - q0, q_minus - q0
    dplus[:, hinge] = wrap_angle(dplus[:, hinge])
    dminus[:, hinge] = wrap_angle(dminus[:, hinge])
    g = (dplus - dminus) / (2 * _FD_RAD)
    h = (dplus + dminus) / _FD_RAD**2
    inverse_model = _copy_without_constraints(m)
    d = mujoco.MjData(inverse_model)
    out = np.full(len(theta), np.nan)
    for i in np.flatnonzero(valid):
        d.qpos[:] = q0[i]
        d.qvel[:] = g[i] * omega[i]
        d.qacc[:] = g[i] * alpha[i] + h[i] * omega[i] ** 2
        mujoco.mj_inverse(inverse_model, d)
        out[i] = float(g[i] @ d.qfrc_inverse)
    return out


def _copy_without_constraints(m: mujoco.MjModel) -> mujoco.MjModel:
    unconstrained = copy.copy(m)
    unconstrained.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return unconstrained


def _pose_errors(
    design: Design,
    linkage: Linkage,
    plan: KinematicPlan,
    built: BuiltModel,
    run: _Run,
    kin_joints: FloatArray,
    valid: NDArray[np.bool_],
) -> tuple[float, float]:
    """How far the moving bodies stray from the kinematics: the largest distance [mm]
    between where MuJoCo's and our kinematics' poses put a body's pins (its carrying link's
    joints), and the largest angle [deg] between the poses.

    The pins are where a body is held, so there its stray is comparable with a printed
    pin's play whatever the body's size or where its frame's origin lies; the angle is that
    distance over the pins' spacing (dump_truck's body1 at seed 2, pins 8.06 mm apart, turned
    0.0107 deg for 1.5 um at a pin)."""
    if not valid.any():
        return math.nan, math.nan
    m = built.model
    names = list(plan.bodies)
    first = np.stack([design.moving_body(n).poses[0].as_array() for n in names])
    kin = body_poses(plan, kin_joints[None], first, linkage.xy)[0]  # (T, B, 3)
    carriers = linkage.body_links()
    worst_mm, worst_deg = 0.0, 0.0
    for b, name in enumerate(names):
        link = carriers[name].name
        body = m.body(link).id
        origin0 = linkage.xy[linkage.joint_index(_tree_pin(built, link))]
        phi = run.body_angle[:, body]  # (T,) MuJoCo's turn of the link from its first pose
        origin = m_to_mm(run.body_xpos[:, body, :2])  # (T, 2) where its tree pin is
        # The pins in the body's own frame (its first pose), placed by either pose.
        c0, s0 = math.cos(first[b, 2]), math.sin(first[b, 2])
        world0 = linkage.xy[[linkage.joint_index(j) for j in carriers[name].joints]]
        d0 = world0 - first[b, :2]
        local = np.stack([c0 * d0[:, 0] + s0 * d0[:, 1], -s0 * d0[:, 0] + c0 * d0[:, 1]], -1)
        sim_pose = np.column_stack(
            [
                origin + _rotate(first[b, :2] - origin0, phi),
                first[b, 2] + phi,
            ]
        )
        err_mm = np.hypot(*(_place(sim_pose, local) - _place(kin[:, b], local)).T)  # (P, T)
        err_deg = np.degrees(np.abs(wrap_angle(sim_pose[:, 2] - kin[:, b, 2])))
        worst_mm = max(worst_mm, float(err_mm[:, valid].max()))
        worst_deg = max(worst_deg, float(err_deg[valid].max()))
    return worst_mm, worst_deg


def _rotate(v: FloatArray, angle: FloatArray) -> FloatArray:
    """``(2,)`` vector ``v`` turned by each of ``(T,)`` angles [rad]: ``(T, 2)``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)


def _place(poses: FloatArray, local: FloatArray) -> FloatArray:
    """``(P, 2)`` body-frame points placed by ``(T, 3)`` poses: ``(T, P, 2)``."""
    c, s = np.cos(poses[:, None, 2]), np.sin(poses[:, None, 2])
    x = poses[:, None, 0] + c * local[:, 0] - s * local[:, 1]
    y = poses[:, None, 1] + s * local[:, 0] + c * local[:, 1]
    return np.stack([x, y], axis=-1)


def _tree_pin(built: BuiltModel, part: str) -> str:
    return next(tj.pin for tj in built.tree if tj.child == part)


def _transmission_deg(plan: KinematicPlan, linkage: Linkage, joints: FloatArray) -> FloatArray:
    """The worst loop's transmission angle ``(T,)`` [deg] (distance from a dead centre),
    measured on positions ``(T, J, 2)``, as `synthesis.kinematics` defines it."""
    worst = np.full(joints.shape[0], 90.0)
    for step in plan.steps:
        j, a = joints[:, step.joint], joints[:, step.a]
        if step.kind == "dyad":
            b = joints[:, step.b]
            u, v = a - j, b - j
            with np.errstate(invalid="ignore", divide="ignore"):
                cos = np.sum(u * v, axis=-1) / (
                    np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1)
                )
        elif step.kind == "slider":
            assert linkage.slider is not None
            ux, uy = linkage.slider.direction
            p = a - linkage.xy[step.joint]
            w = ux * p[:, 1] - uy * p[:, 0]
            with np.errstate(invalid="ignore", divide="ignore"):
                cos = w / np.linalg.norm(a - j, axis=-1)
        else:
            continue
        # A link of zero length (two pins on one spot) leaves the loop undetermined,
        # like a dead centre: its angle is undefined (NaN here) and counts as 0.
        mu = np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)))
        worst = np.minimum(worst, np.minimum(mu, 180.0 - mu))
    return worst
