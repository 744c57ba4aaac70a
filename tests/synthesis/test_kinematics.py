"""Batched kinematics against closed forms (Freudenstein, the slider-crank) and an
independent Newton-continuation solver; invariants (rigid links, body poses, the
validity mask, transmission angles, batching, branches) and the plan compiler."""

from __future__ import annotations

import numpy as np
import pytest
from newton import (
    NewtonSolver,
    continuation,
    fourbar,
    fourbar_from_lengths,
    fourbar_lengths,
    is_grashof,
    link_pairs,
    random_chain,
    slider_crank,
)

import linkwright.synthesis.kinematics as kinematics
from linkwright.synthesis.errors import LinkageError
from linkwright.synthesis.geometry import transform_points, wrap_angle
from linkwright.synthesis.kinematics import (
    body_poses,
    compile_plan,
    map_chunks,
    slider_direction,
    solve,
)
from linkwright.synthesis.linkage import Crank, Joint, Link, Linkage

# Position agreement with closed forms and with the rigid-link invariant, mm
# (joints are within ~150 mm of the origin, so this is ~1e4 ulp).
POS_TOL_MM = 1e-9
# Agreement with Newton continuation, whose errors compound over K loops.
NEWTON_TOL_MM = 1e-7
DEG = np.pi / 180.0


def sweep(linkage: Linkage, n: int = 360, full_turn: bool = True) -> np.ndarray:
    """``(n,)`` crank angles (rad) starting at the first pose, one full turn (endpoint excluded)."""
    t0 = np.radians(linkage.first_crank_angle_deg)
    return t0 + np.linspace(0.0, 2.0 * np.pi, n, endpoint=not full_turn)


def random_fourbars(seed: int, count: int, grashof: bool) -> list[Linkage]:
    """Four-bars from uniform random joints, keeping those of one Grashof class."""
    rng = np.random.default_rng(seed)
    found = []
    while len(found) < count:
        lk = fourbar(*rng.uniform(0.0, 100.0, (4, 2)))
        if is_grashof(lk) == grashof:
            found.append(lk)
    return found


def joint(lk: Linkage, conf: kinematics.Configuration, name: str) -> np.ndarray:
    """``(A, 2)`` positions of one joint of candidate 0."""
    return conf.joints[0, :, lk.joint_index(name)]


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


# 1. Freudenstein ----------------------------------------------------------------


@pytest.mark.parametrize("grashof", [True, False])
def test_fourbar_satisfies_freudenstein(grashof: bool) -> None:
    # Lengths: ground d = |r0 - q0|, crank a = |p1 - q0|, coupler b = |q1 - p1|,
    # rocker c = |q1 - r0|. With phi (crank) and psi (rocker) measured ccw from the
    # direction of r0 - q0, p1 = a(cos phi, sin phi) and q1 = (d + c cos psi, c sin psi)
    # in the ground frame; expanding |q1 - p1|^2 = b^2 and dividing by 2ac gives
    #   K1 cos psi - K2 cos phi + K3 = cos(phi - psi),
    #   K1 = d/a, K2 = d/c, K3 = (a^2 - b^2 + c^2 + d^2) / (2ac)
    # (Norton's form). Freudenstein's K1' cos phi' - K2' cos psi' + K3 = cos(phi' - psi'),
    # K1' = d/c, K2' = d/a, is the same identity with both angles measured from
    # q0 - r0 instead (phi' = phi + pi, psi' = psi + pi).
    checked = 0
    for lk in random_fourbars(seed=11 if grashof else 12, count=4, grashof=grashof):
        d, a, b, c = fourbar_lengths(lk)
        k1, k2, k3 = d / a, d / c, (a * a - b * b + c * c + d * d) / (2.0 * a * c)
        q0, r0, p1_0, q1_0 = (lk.xy[lk.joint_index(n)] for n in ("q0", "r0", "p1", "q1"))
        ground = np.arctan2(*(r0 - q0)[::-1])
        crank = sweep(lk, 720)
        conf = solve(compile_plan(lk), lk.xy, crank)
        valid = conf.valid[0]
        p1, q1 = joint(lk, conf, "p1"), joint(lk, conf, "q1")
        phi = np.arctan2(*(p1 - q0).T[::-1]) - ground
        psi = np.arctan2(*(q1 - r0).T[::-1]) - ground
        residual = k1 * np.cos(psi) - k2 * np.cos(phi) + k3 - np.cos(phi - psi)
        np.testing.assert_allclose(residual[valid], 0.0, atol=1e-9)
        # Freudenstein's own angle convention, the brief's form of the equation.
        phi_f, psi_f = phi + np.pi, psi + np.pi
        residual_f = d / c * np.cos(phi_f) - d / a * np.cos(psi_f) + k3 - np.cos(phi_f - psi_f)
        np.testing.assert_allclose(residual_f[valid], 0.0, atol=1e-9)

        # Closed form: with T = tan(psi/2), A T^2 + B T + C = 0 for
        # A = cos phi - K1 - K2 cos phi + K3, B = -2 sin phi, C = K1 - (K2 + 1) cos phi + K3.
        # Of the two roots, the solver must follow the one on the first pose's side of
        # the line p1 -> r0 (the sign of cross(r0 - p1, q1 - p1)).
        phi_c = crank - ground  # from the input, not from the solved positions
        A = np.cos(phi_c) - k1 - k2 * np.cos(phi_c) + k3
        B = -2.0 * np.sin(phi_c)
        C = k1 - (k2 + 1.0) * np.cos(phi_c) + k3
        disc = B * B - 4.0 * A * C
        closes = disc > 1e-6
        sq = np.sqrt(np.where(closes, disc, 0.0))
        qq = -0.5 * (B + np.copysign(sq, B))  # the cancellation-free pair of roots
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.stack([2.0 * np.arctan(qq / A), 2.0 * np.arctan(C / qq)])
        p1_c = q0 + a * np.stack([np.cos(crank), np.sin(crank)], axis=-1)
        q1_roots = r0 + c * np.stack([np.cos(ground + roots), np.sin(ground + roots)], axis=-1)
        branch = np.sign(cross(r0 - p1_0, q1_0 - p1_0))
        side = np.sign(cross(r0 - p1_c, q1_roots - p1_c))  # (2, A)
        pick = np.where(side[0] == branch, 0, 1)
        psi_closed = roots[pick, np.arange(crank.size)]
        # Away from the dead centres (disc -> 0) the roots are well conditioned.
        use = closes & valid & (side[0] != side[1])
        np.testing.assert_allclose(wrap_angle(psi[use] - psi_closed[use]), 0.0, atol=1e-9)
        np.testing.assert_array_equal(closes & ~valid, False)
        checked += int(use.sum())
    assert checked > 1000  # the comparison covered most of the sweeps


# 2. Slider-crank closed form ----------------------------------------------------


@pytest.mark.parametrize("ahead", [True, False])
def test_slider_crank_matches_closed_form(ahead: bool) -> None:
    rng = np.random.default_rng(21 if ahead else 22)
    guides = [0.0, *rng.uniform(-np.pi, np.pi, 3)]  # along x first, then rotated
    for guide in guides:
        r = rng.uniform(10.0, 30.0)
        e = rng.uniform(-20.0, 20.0)
        cl = rng.uniform(r + abs(e) + 5.0, 90.0)  # the coupler length
        lk, prm = slider_crank(rng, r, cl, e, guide, ahead)
        if guide == 0.0:
            assert np.allclose(prm["u"], [1.0, 0.0])
        crank = sweep(lk, 360)
        conf = solve(compile_plan(lk), lk.xy, crank, slider_direction(lk))
        assert conf.valid.all()  # cl > r + |e|: the crank turns fully
        # s = r cos t + sigma sqrt(cl^2 - (r sin t - e)^2), t the crank angle from the guide.
        t = crank - guide
        s = r * np.cos(t) + prm["sigma"] * np.sqrt(cl * cl - (r * np.sin(t) - e) ** 2)
        q1 = prm["q0"] + s[:, None] * prm["u"] + e * prm["n"]
        np.testing.assert_allclose(joint(lk, conf, "q1"), q1, rtol=0, atol=POS_TOL_MM)
        p1 = prm["q0"] + r * np.stack([np.cos(crank), np.sin(crank)], axis=-1)
        np.testing.assert_allclose(joint(lk, conf, "p1"), p1, rtol=0, atol=POS_TOL_MM)
        # The guide's sense is not part of the geometry: -u gives the same motion.
        flipped = solve(compile_plan(lk), lk.xy, crank, -np.asarray(prm["u"]))
        np.testing.assert_allclose(flipped.joints, conf.joints, rtol=0, atol=POS_TOL_MM)


# 3. Rigid links -------------------------------------------------------------------


def sample_linkages() -> list[tuple[str, Linkage]]:
    rng = np.random.default_rng(31)
    out = [("fourbar", fb) for fb in random_fourbars(32, 3, True) + random_fourbars(33, 3, False)]
    for i in range(3):
        r = rng.uniform(10.0, 40.0)
        e = rng.uniform(-30.0, 30.0)
        cl = rng.uniform(20.0, 80.0)  # the coupler length
        if cl > abs(e) - r + 2.0:  # the guide must be reachable somewhere
            out.append(("slider", slider_crank(rng, r, cl, e, rng.uniform(-3, 3), i % 2 == 0)[0]))
    out += [("chain2", random_chain(rng, 2)) for _ in range(4)]
    out += [("chain3", random_chain(rng, 3)) for _ in range(4)]
    return out


def test_links_stay_rigid_over_a_full_turn() -> None:
    valid_samples = {}
    for kind, lk in sample_linkages():
        crank = sweep(lk, 360)
        conf = solve(compile_plan(lk), lk.xy, crank, slider_direction(lk))
        valid = conf.valid[0]
        assert valid[0], f"{kind}: the first pose must assemble"
        xy = conf.joints[0][valid]  # (A', J, 2)
        for i, j, length in link_pairs(lk):
            dist = np.hypot(*(xy[:, i] - xy[:, j]).T)
            np.testing.assert_allclose(dist, length, rtol=0, atol=POS_TOL_MM, err_msg=kind)
        if lk.slider is not None:
            s = xy[:, lk.joint_index(lk.slider.joint)]
            off = cross(np.asarray(lk.slider.direction), s - lk.slider.origin)
            np.testing.assert_allclose(off, 0.0, atol=POS_TOL_MM, err_msg=kind)
        valid_samples[kind] = valid_samples.get(kind, 0) + int(valid[1:].sum())
    # Every kind moved: the invariant was checked away from the first pose.
    assert set(valid_samples) == {"fourbar", "slider", "chain2", "chain3"}
    assert min(valid_samples.values()) > 100, valid_samples


# 4. Against Newton continuation -------------------------------------------------


def moving_chains(seed: int, k_bodies: int, count: int) -> list[Linkage]:
    """Random chains whose loops stay closed and away from dead centres for 30 deg."""
    rng = np.random.default_rng(seed)
    found = []
    for _ in range(200):
        lk = random_chain(rng, k_bodies)
        crank = np.radians(lk.first_crank_angle_deg) + DEG * np.arange(31.0)
        conf = solve(compile_plan(lk), lk.xy, crank)
        if np.all(conf.valid[0] & (conf.worst_transmission_rad()[0] > 5.0 * DEG)):
            found.append(lk)
            if len(found) == count:
                return found
    raise AssertionError(f"only {len(found)} of 200 random {k_bodies}-body chains move 30 deg")


@pytest.mark.parametrize("k_bodies", [2, 3])
def test_chains_match_newton_continuation(k_bodies: int) -> None:
    compared = 0
    for lk in moving_chains(40 + k_bodies, k_bodies, count=4):
        plan = compile_plan(lk)
        newton = NewtonSolver(lk)
        # The square system: 3K - 1 moving joints, 6K - 3 pair lengths plus the crank.
        assert len(link_pairs(lk)) + 1 == 2 * (3 * k_bodies - 1)
        for sense in (1.0, -1.0):
            crank = np.radians(lk.first_crank_angle_deg) + sense * DEG * np.arange(361.0)
            conf = solve(plan, lk.xy, crank)
            ok = conf.valid[0] & (conf.worst_transmission_rad()[0] > 5.0 * DEG)
            # Stop at the first step that is invalid or near a dead centre.
            n_steps = crank.size if ok.all() else int(np.argmin(ok))
            path, residual = continuation(newton, crank[:n_steps])
            if sense > 0:
                assert n_steps >= 31
            # Newton reached every step the solver calls good, and solved it.
            assert path.shape[0] == n_steps, (path.shape[0], n_steps)
            assert np.all(residual < 1e-10)
            np.testing.assert_allclose(conf.joints[0, :n_steps], path, rtol=0, atol=NEWTON_TOL_MM)
            compared += n_steps
    assert compared >= 8 * 31


def test_newton_reference_can_tell_branches_apart() -> None:
    # The reference itself must be sensitive: the mirrored assembly of the last
    # dyad satisfies the same lengths but is a different configuration.
    lk = moving_chains(45, 2, count=1)[0]
    xy = lk.xy.copy()
    p2, r1, q2 = (lk.joint_index(n) for n in ("p2", "r1", "q2"))
    e = (xy[r1] - xy[p2]) / np.hypot(*(xy[r1] - xy[p2]))
    v = xy[q2] - xy[p2]
    xy[q2] = xy[p2] + 2.0 * (v @ e) * e - v  # reflect q2 across the line p2-r1
    crank = np.radians(lk.first_crank_angle_deg) + DEG * np.arange(20.0)
    path, _ = continuation(NewtonSolver(lk.with_xy(xy)), crank)
    conf = solve(compile_plan(lk), lk.xy, crank)
    n = path.shape[0]
    assert n > 1
    assert np.max(np.abs(conf.joints[0, :n] - path)) > 1.0


# 5. Body poses ----------------------------------------------------------------------


def test_body_poses_carry_their_joints() -> None:
    rng = np.random.default_rng(51)
    cases = [random_chain(rng, 3) for _ in range(3)]
    cases.append(slider_crank(rng, 20.0, 60.0, 5.0, 0.7, True)[0])
    for lk in cases:
        plan = compile_plan(lk)
        first = np.column_stack(
            [rng.uniform(-100, 100, (len(plan.bodies), 2)), rng.uniform(-4, 4, len(plan.bodies))]
        )
        crank = sweep(lk, 180)
        conf = solve(plan, lk.xy, crank, slider_direction(lk))
        poses = body_poses(plan, conf.joints, first, lk.xy)  # (1, A, B, 3)
        assert poses.shape == (1, crank.size, len(plan.bodies), 3)
        valid = conf.valid[0]
        carriers = lk.body_links()
        for b, name in enumerate(plan.bodies):
            idx = [lk.joint_index(n) for n in carriers[name].joints]
            # The joints in the body frame at the first pose...
            c, s = np.cos(first[b, 2]), np.sin(first[b, 2])
            local = (lk.xy[idx] - first[b, :2]) @ np.array([[c, -s], [s, c]])
            # ...carried by the solved pose land on the solved joints.
            carried = transform_points(poses[0, valid, b], local)
            np.testing.assert_allclose(
                carried, conf.joints[0][valid][:, idx], rtol=0, atol=POS_TOL_MM
            )
            # At the first crank angle the body is exactly at its first pose.
            np.testing.assert_allclose(poses[0, 0, b, :2], first[b, :2], rtol=0, atol=POS_TOL_MM)
            assert abs(wrap_angle(poses[0, 0, b, 2] - first[b, 2])) < 1e-12
        assert valid[1:].any()


# 6. The validity mask ---------------------------------------------------------------

# Offsets (rad) of the probes put on either side of each closing/opening crank angle.
PROBE_RAD = np.array([1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3])


def probes(boundaries: list[float]) -> np.ndarray:
    """Crank angles just before and after each boundary angle."""
    b = np.asarray(boundaries)[:, None]
    return np.concatenate([(b - PROBE_RAD).ravel(), (b + PROBE_RAD).ravel()])


def test_fourbar_valid_exactly_where_the_loop_closes() -> None:
    counts = np.zeros(3, dtype=int)
    rng = np.random.default_rng(63)
    for lk in random_fourbars(61, 6, False) + random_fourbars(62, 4, True):
        g, a, cl, c = fourbar_lengths(lk)
        q0, r0 = lk.xy[lk.joint_index("q0")], lk.xy[lk.joint_index("r0")]
        ground = np.arctan2(*(r0 - q0)[::-1])
        # The crank angles where |p1 - r0| reaches cl + c or |cl - c|, from
        # |p1 - r0|^2 = a^2 + g^2 - 2 a g cos(t - ground).
        boundaries = []
        for reach in (cl + c, abs(cl - c)):
            cos_t = (a * a + g * g - reach * reach) / (2.0 * a * g)
            if abs(cos_t) <= 1.0:
                boundaries += [ground + np.arccos(cos_t), ground - np.arccos(cos_t)]
        near = probes(boundaries) if boundaries else np.zeros(0)
        crank = np.concatenate([sweep(lk, 3600), rng.uniform(-np.pi, np.pi, 400), near])
        conf = solve(compile_plan(lk), lk.xy, crank)
        p1 = q0 + a * np.stack([np.cos(crank), np.sin(crank)], axis=-1)
        dist = np.hypot(*(p1 - r0).T)  # |p1 - r0|, from the input angle alone
        closes = (abs(cl - c) <= dist) & (dist <= cl + c)
        margin = 1e-9 * (cl + c)
        clear = (np.abs(dist - abs(cl - c)) > margin) & (np.abs(dist - (cl + c)) > margin)
        np.testing.assert_array_equal(conf.valid[0][clear], closes[clear])
        counts += [
            int((closes & clear).sum()),
            int((~closes & clear).sum()),
            int(clear[crank.size - near.size :].sum()),
        ]
    assert counts.min() > 100, counts  # both outcomes, and the probes, were exercised


def test_slider_crank_valid_exactly_where_the_loop_closes() -> None:
    rng = np.random.default_rng(64)
    counts = np.zeros(3, dtype=int)
    for i in range(6):
        r = rng.uniform(20.0, 40.0)
        cl = rng.uniform(10.0, r)  # short coupler: the crank cannot turn fully
        e = rng.uniform(-0.5, 0.5) * r
        guide = rng.uniform(-np.pi, np.pi)
        lk, _ = slider_crank(rng, r, cl, e, guide, i % 2 == 0)
        # Where the crank tip's distance r sin(t - guide) - e from the guide is +-cl.
        boundaries = []
        for reach in (e + cl, e - cl):
            if abs(reach) <= r:
                v = np.arcsin(reach / r)
                boundaries += [guide + v, guide + np.pi - v]
        near = probes(boundaries)
        crank = np.concatenate([sweep(lk, 3600), near])
        conf = solve(compile_plan(lk), lk.xy, crank, slider_direction(lk))
        height = np.abs(r * np.sin(crank - guide) - e)  # distance of p1 from the guide
        closes = height <= cl
        clear = np.abs(height - cl) > 1e-9 * cl
        np.testing.assert_array_equal(conf.valid[0][clear], closes[clear])
        counts += [
            int((closes & clear).sum()),
            int((~closes & clear).sum()),
            int(clear[crank.size - near.size :].sum()),
        ]
    assert counts.min() > 100, counts


# 7. Transmission angle ----------------------------------------------------------------


def test_fourbar_transmission_angle() -> None:
    for lk in random_fourbars(71, 3, True) + random_fourbars(72, 3, False):
        _, a, b, c = fourbar_lengths(lk)
        q0, r0 = lk.xy[lk.joint_index("q0")], lk.xy[lk.joint_index("r0")]
        crank = sweep(lk, 720)
        conf = solve(compile_plan(lk), lk.xy, crank)
        valid = conf.valid[0]
        assert conf.transmission_rad.shape == (1, crank.size, 1)
        mu = conf.transmission_rad[0, :, 0]
        # From the solved positions: the angle at q1 between q1->p1 and q1->r0.
        u = joint(lk, conf, "p1") - joint(lk, conf, "q1")
        v = r0 - joint(lk, conf, "q1")
        mu_pos = np.abs(np.arctan2(cross(u, v), np.sum(u * v, axis=-1)))
        # Law of cosines on the triangle p1 q1 r0, p1 from the input angle.
        p1 = q0 + a * np.stack([np.cos(crank), np.sin(crank)], axis=-1)
        diag2 = np.sum((p1 - r0) ** 2, axis=-1)
        mu_cos = np.arccos(np.clip((b * b + c * c - diag2) / (2.0 * b * c), -1.0, 1.0))
        # arccos loses digits near 0 and pi (d arccos / dx = -1/sin mu).
        use = valid & (np.sin(mu_cos) > 1e-3)
        assert use.sum() > 100
        np.testing.assert_allclose(mu[use], mu_pos[use], rtol=0, atol=1e-9)
        np.testing.assert_allclose(mu[use], mu_cos[use], rtol=0, atol=1e-9)
        worst = conf.worst_transmission_rad()
        assert worst.shape == (1, crank.size)
        assert np.all((worst >= 0.0) & (worst <= np.pi / 2))
        np.testing.assert_allclose(worst[0], np.minimum(mu, np.pi - mu), rtol=0, atol=0)


def test_slider_transmission_angle() -> None:
    rng = np.random.default_rng(73)
    lk, prm = slider_crank(rng, 25.0, 40.0, 20.0, 1.1, True)  # reaches its lock-up
    crank = sweep(lk, 720)
    conf = solve(compile_plan(lk), lk.xy, crank, slider_direction(lk))
    valid = conf.valid[0]
    coupler = joint(lk, conf, "p1") - joint(lk, conf, "q1")
    # The coupler's angle from the guide's normal, folded to [0, pi/2]: pi/2 when it
    # pushes along the guide, 0 at the lock-up where the crank circle touches the line.
    along_normal = np.abs(coupler @ prm["n"]) / prm["l"]
    expected = np.arccos(np.clip(along_normal, 0.0, 1.0))
    worst = conf.worst_transmission_rad()[0]
    use = valid & (expected > 1e-3)
    assert use.sum() > 100 and (~valid).sum() > 100
    np.testing.assert_allclose(worst[use], expected[use], rtol=0, atol=1e-9)
    assert np.all((worst >= 0.0) & (worst <= np.pi / 2))


# 8. Batching ---------------------------------------------------------------------------


def batch(seed: int, kind: str) -> tuple[kinematics.KinematicPlan, np.ndarray, np.ndarray | None]:
    """S = 7 candidates of one topology, ``(7, J, 2)``, and their slider directions."""
    rng = np.random.default_rng(seed)
    if kind == "chain":
        links = [random_chain(rng, 2) for _ in range(7)]
        return compile_plan(links[0]), np.stack([lk.xy for lk in links]), None
    links = [
        slider_crank(rng, 20.0, rng.uniform(15, 60), rng.uniform(-10, 10), g, g > 0)[0]
        for g in rng.uniform(-3, 3, 7)
    ]
    directions = np.stack([slider_direction(lk) for lk in links])
    return compile_plan(links[0]), np.stack([lk.xy for lk in links]), directions


def assert_same(a: kinematics.Configuration, b: kinematics.Configuration) -> None:
    # Not bitwise: numpy's SIMD cos/sin may round differently by array length.
    np.testing.assert_allclose(a.joints, b.joints, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_allclose(a.transmission_rad, b.transmission_rad, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", ["chain", "slider"])
def test_batch_equals_one_by_one(kind: str) -> None:
    plan, xy0, directions = batch(81, kind)
    crank = np.linspace(-np.pi, np.pi, 90)
    together = solve(plan, xy0, crank, directions)
    assert together.joints.shape == (7, 90, plan.n_joints, 2)
    assert together.valid.any() and not together.valid.all()
    for i in range(7):
        alone = solve(plan, xy0[i], crank, None if directions is None else directions[i])
        assert_same(
            kinematics.Configuration(
                together.joints[i : i + 1],
                together.valid[i : i + 1],
                together.transmission_rad[i : i + 1],
            ),
            alone,
        )
    # (A,) angles shared by all equal the same angles given per candidate.
    per_candidate = np.tile(crank, (7, 1))
    assert_same(solve(plan, xy0, per_candidate, directions), together)
    # And per-candidate angles really are per candidate.
    shifted = per_candidate + np.arange(7)[:, None] * 0.1
    moved = solve(plan, xy0, shifted, directions)
    for i in (0, 6):
        alone = solve(plan, xy0[i], shifted[i], None if directions is None else directions[i])
        np.testing.assert_allclose(moved.joints[i], alone.joints[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", ["chain", "slider"])
def test_map_chunks_and_small_chunks(kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    plan, xy0, directions = batch(82, kind)
    crank = np.linspace(-np.pi, np.pi, 60)
    reference = solve(plan, xy0, crank, directions)  # default chunks: one for 7 x 60
    monkeypatch.setattr(kinematics, "_CHUNK_ELEMENTS", 100)  # 1 candidate per chunk
    assert_same(solve(plan, xy0, crank, directions), reference)

    def keep(s: slice, conf: kinematics.Configuration) -> tuple[slice, kinematics.Configuration]:
        return s, conf

    for jobs in (1, 2):
        parts = map_chunks(keep, plan, xy0, crank, directions, jobs=jobs)
        slices = [s for s, _ in parts]
        assert len(slices) == 7
        assert [(s.start, s.stop) for s in slices] == [(i, i + 1) for i in range(7)]
        joined = kinematics.Configuration(
            np.concatenate([c.joints for _, c in parts]),
            np.concatenate([c.valid for _, c in parts]),
            np.concatenate([c.transmission_rad for _, c in parts]),
        )
        assert_same(joined, reference)
    monkeypatch.setattr(kinematics, "_CHUNK_ELEMENTS", 150)  # 2 per chunk, a short last one
    parts = map_chunks(keep, plan, xy0, crank, directions, jobs=2)
    assert [(s.start, s.stop) for s, _ in parts] == [(0, 2), (2, 4), (4, 6), (6, 7)]
    assert_same(kinematics.Configuration(
        np.concatenate([c.joints for _, c in parts]),
        np.concatenate([c.valid for _, c in parts]),
        np.concatenate([c.transmission_rad for _, c in parts]),
    ), reference)  # fmt: skip


# 9. Branches ------------------------------------------------------------------------------


def reflect(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``point`` reflected across the line through a and b (works on (..., 2))."""
    e = (b - a) / np.hypot(*(b - a).T)[..., None]
    v = point - a
    return a + 2.0 * np.sum(v * e, axis=-1, keepdims=True) * e - v


def test_mirrored_fourbar_keeps_its_assembly_mode() -> None:
    rng = np.random.default_rng(91)
    for _ in range(4):
        # A crank-rocker (crank shortest, Grashof): it turns fully in both modes.
        a = rng.uniform(10.0, 20.0)
        d, b, c = rng.uniform(40.0, 60.0, 3)
        lk = fourbar_from_lengths(rng, d, a, b, c)
        assert is_grashof(lk)
        r0, p1, q1 = (lk.joint_index(n) for n in ("r0", "p1", "q1"))
        xy = lk.xy.copy()
        xy[q1] = reflect(xy[q1], xy[p1], xy[r0])
        mirrored = lk.with_xy(xy)
        crank = sweep(lk, 360)
        solved = []
        for linkage in (lk, mirrored):
            conf = solve(compile_plan(linkage), linkage.xy, crank)
            assert conf.valid.all()
            solved.append(conf.joints[0])
        signs = []
        for jp in solved:
            side = cross(jp[:, r0] - jp[:, p1], jp[:, q1] - jp[:, p1])
            assert np.all(np.abs(side) > 1e-6)
            assert np.all(np.sign(side) == np.sign(side[0]))
            signs.append(np.sign(side[0]))
        assert signs[0] == -signs[1]
        # The other mode is the reflection of the first across p1-r0 at every angle.
        one, other = solved
        np.testing.assert_allclose(
            other[:, q1], reflect(one[:, q1], one[:, p1], one[:, r0]), rtol=0, atol=POS_TOL_MM
        )
        np.testing.assert_allclose(other[:, p1], one[:, p1], rtol=0, atol=0)


def test_mirrored_second_loop_flips_only_that_dyad() -> None:
    lk = moving_chains(92, 2, count=1)[0]
    names = ("p2", "r1", "q2")
    p2, r1, q2 = (lk.joint_index(n) for n in names)
    xy = lk.xy.copy()
    xy[q2] = reflect(xy[q2], xy[p2], xy[r1])
    crank = np.radians(lk.first_crank_angle_deg) + DEG * np.arange(31.0)
    base = solve(compile_plan(lk), lk.xy, crank)
    flip = solve(compile_plan(lk), xy, crank)
    assert flip.valid.all()
    others = [i for i in range(len(lk.joints)) if i != q2]
    np.testing.assert_allclose(flip.joints[0][:, others], base.joints[0][:, others], atol=1e-12)
    expected = reflect(base.joints[0][:, q2], base.joints[0][:, p2], base.joints[0][:, r1])
    np.testing.assert_allclose(flip.joints[0][:, q2], expected, rtol=0, atol=POS_TOL_MM)


# 10. The plan -------------------------------------------------------------------------------


def test_fourbar_plan_is_crank_then_dyad() -> None:
    lk = fourbar((0, 0), (40, 0), (10, 10), (35, 30))
    plan = compile_plan(lk)
    ix = lk.joint_index
    assert [s.kind for s in plan.steps] == ["crank", "dyad"]
    crank, dyad = plan.steps
    assert (crank.joint, crank.a) == (ix("p1"), ix("q0"))
    assert dyad.joint == ix("q1") and {dyad.a, dyad.b} == {ix("p1"), ix("r0")}
    assert plan.loop_names == ("q1",)
    assert plan.bodies == {"coupler": (ix("p1"), ix("q1"))}
    assert plan.slider_joint == -1


def test_slider_crank_plan_is_crank_then_slider() -> None:
    lk = slider_crank(np.random.default_rng(101), 20.0, 50.0, 5.0, 0.3, True)[0]
    plan = compile_plan(lk)
    assert [s.kind for s in plan.steps] == ["crank", "slider"]
    assert plan.slider_joint == lk.joint_index("q1") == plan.steps[1].joint
    assert plan.steps[1].a == lk.joint_index("p1")


def test_chain_plan_solves_every_joint_from_known_ones() -> None:
    lk = random_chain(np.random.default_rng(102), 3)
    plan = compile_plan(lk)
    known = {lk.joint_index(n) for n in lk.ground_joints}
    for step in plan.steps:
        assert step.joint not in known
        needs = {step.a} | ({step.b} if step.kind in ("dyad", "rigid") else set())
        assert needs <= known, step
        known.add(step.joint)
    assert known == set(range(len(lk.joints)))
    # One loop per body: q1, q2, q3 close by dyads; r_k and p_{k+1} are rigid placements.
    assert sorted(plan.loop_names) == ["q1", "q2", "q3"]
    assert sum(s.kind == "rigid" for s in plan.steps) == 4


def test_triad_cannot_be_solved_dyad_by_dyad() -> None:
    # A Stephenson six-bar driven so that its last loop is a triad (an Assur group of
    # class III): ternary T = {t1, t2, t3} hangs from the crank tip by p1-t1 and from
    # the ground by g2-t2 and g3-t3. 6 links, 7 pairs: 1 DOF, but after the crank no
    # joint is known from two sides.
    joints = (
        Joint("q0", (0.0, 0.0), True),
        Joint("g2", (60.0, 0.0), True),
        Joint("g3", (30.0, 60.0), True),
        Joint("p1", (10.0, 5.0)),
        Joint("t1", (25.0, 15.0)),
        Joint("t2", (40.0, 10.0)),
        Joint("t3", (32.0, 30.0)),
    )
    links = (
        Link("crank", ("q0", "p1")),
        Link("a", ("p1", "t1")),
        Link("b", ("g2", "t2")),
        Link("c", ("g3", "t3")),
        Link("triad", ("t1", "t2", "t3")),
    )
    lk = Linkage("multibar", joints, links, Crank("q0", "p1"))
    lk.validate()  # a well-formed one-DOF linkage...
    with pytest.raises(LinkageError, match="dyad by dyad") as err:
        compile_plan(lk)  # ...that the dyad compiler cannot order
    assert err.value.field == "links"
    for name in ("t1", "t2", "t3"):
        assert name in str(err.value)
