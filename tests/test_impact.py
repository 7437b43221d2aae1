"""The impulse-momentum impact against the paper's equations and the laws they encode."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pymrecon.core.frames import cross2
from pymrecon.core.impact import ImpactStatus, contact_velocity, kinetic_energy, solve_impact

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def impacts(draw, lam=None, feasible=True):
    """A random two-vehicle impact in the collision frame: A at x < 0, B at x > 0."""
    f = lambda lo, hi: draw(st.floats(lo, hi, **finite))  # noqa: E731
    case = dict(
        mass_a=f(600, 3000),
        inertia_a=f(500, 6000),
        cm_a=np.array([-f(0.2, 3.0), f(-1.5, 1.5)]),
        velocity_a=np.array([f(1, 30), f(-30, 30)]),
        yaw_rate_a=f(-2, 2),
        mass_b=f(600, 3000),
        inertia_b=f(500, 6000),
        cm_b=np.array([f(0.2, 3.0), f(-1.5, 1.5)]),
        velocity_b=np.array([f(-30, 5), f(-30, 30)]),
        yaw_rate_b=f(-2, 2),
        restitution=f(0, 1),
        impulse_ratio=0.0 if lam is None else lam,
    )
    rel = contact_velocity(case["cm_a"], case["velocity_a"], case["yaw_rate_a"]) - contact_velocity(
        case["cm_b"], case["velocity_b"], case["yaw_rate_b"]
    )
    assume(rel[0] > 0.5)  # closing
    if lam is None:
        if feasible:  # anywhere between no friction and the critical ratio
            lam0 = float(solve_impact(**case).critical_ratio)
            fraction = draw(st.floats(0, 1))
            case["impulse_ratio"] = fraction * lam0 if np.isfinite(lam0) else 0.0
        else:
            case["impulse_ratio"] = draw(st.floats(-1, 1))
    return case


def physical(case):
    sol = solve_impact(**case)
    assume(sol.status == ImpactStatus.OK)
    return sol


def paper_equations(c):
    """Solve the six equations of docs/model.md (M2 v2 = M1 v1) as written."""
    ma, mb, ja, jb = c["mass_a"], c["mass_b"], c["inertia_a"], c["inertia_b"]
    (xa, ya), (xb, yb) = c["cm_a"], c["cm_b"]
    e, lam = c["restitution"], c["impulse_ratio"]
    v1 = np.array([*c["velocity_a"], *c["velocity_b"], c["yaw_rate_a"], c["yaw_rate_b"]])
    m1 = np.array(
        [
            [ma, 0, mb, 0, 0, 0],
            [0, ma, 0, mb, 0, 0],
            [ma * (ya - lam * xa), 0, 0, 0, -ja, 0],
            [0, 0, mb * (yb - lam * xb), 0, 0, -jb],
            [e, 0, -e, 0, e * ya, -e * yb],
            [lam, -1, 0, 0, 0, 0],
        ]
    )
    m2 = m1.copy()
    m2[4] = [-1, 0, 1, 0, -ya, yb]
    return np.linalg.solve(m2, m1 @ v1)


@settings(max_examples=300, deadline=None)
@given(impacts())
def test_closed_form_solves_the_papers_six_equations(case):
    sol = physical(case)
    v2 = paper_equations(case)
    ours = np.array([*sol.velocity_a, *sol.velocity_b, sol.yaw_rate_a, sol.yaw_rate_b])
    np.testing.assert_allclose(ours, v2, rtol=1e-9, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(impacts())
def test_linear_momentum_is_conserved(case):
    sol = physical(case)
    before = case["mass_a"] * case["velocity_a"] + case["mass_b"] * case["velocity_b"]
    after = case["mass_a"] * sol.velocity_a + case["mass_b"] * sol.velocity_b
    np.testing.assert_allclose(after, before, rtol=1e-12, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(impacts(), st.floats(-50, 50), st.floats(-50, 50))
def test_angular_momentum_about_any_fixed_point_is_conserved(case, px, py):
    sol = physical(case)
    point = np.array([px, py])

    def angular_momentum(va, wa, vb, wb):
        la = cross2(case["cm_a"] - point, case["mass_a"] * va) + case["inertia_a"] * wa
        lb = cross2(case["cm_b"] - point, case["mass_b"] * vb) + case["inertia_b"] * wb
        return la + lb

    before = angular_momentum(
        case["velocity_a"], case["yaw_rate_a"], case["velocity_b"], case["yaw_rate_b"]
    )
    after = angular_momentum(sol.velocity_a, sol.yaw_rate_a, sol.velocity_b, sol.yaw_rate_b)
    assert abs(after - before) <= 1e-9 * (1 + abs(before))


@settings(max_examples=300, deadline=None)
@given(impacts())
def test_normal_closing_speed_is_reversed_and_scaled_by_e(case):
    sol = physical(case)
    rel = contact_velocity(case["cm_a"], sol.velocity_a, sol.yaw_rate_a) - contact_velocity(
        case["cm_b"], sol.velocity_b, sol.yaw_rate_b
    )
    assert abs(rel[0] + case["restitution"] * sol.closing_speed) <= 1e-9 * (
        1 + abs(sol.closing_speed)
    )


def _energy(case, sol):
    before = kinetic_energy(
        case["mass_a"], case["inertia_a"], case["velocity_a"], case["yaw_rate_a"]
    ) + kinetic_energy(case["mass_b"], case["inertia_b"], case["velocity_b"], case["yaw_rate_b"])
    after = kinetic_energy(
        case["mass_a"], case["inertia_a"], sol.velocity_a, sol.yaw_rate_a
    ) + kinetic_energy(case["mass_b"], case["inertia_b"], sol.velocity_b, sol.yaw_rate_b)
    return before, after


@settings(max_examples=500, deadline=None)
@given(impacts(lam=0.0), st.floats(0, 1))
def test_energy_never_increases_up_to_the_critical_ratio(case, fraction):
    """Where friction opposes the sliding (lambda0 has the sign of the sliding speed), every
    |lambda| up to |lambda0| is physical and loses energy, even for e = 1."""
    lam0 = float(solve_impact(**case).critical_ratio)
    sliding = float(solve_impact(**case).sliding_speed)
    assume(np.isfinite(lam0) and lam0 * sliding > 0)
    case = dict(case, impulse_ratio=fraction * lam0)
    sol = solve_impact(**case)
    assert sol.status == ImpactStatus.OK
    before, after = _energy(case, sol)
    assert after <= before * (1 + 1e-12)
    # and lambda0 is where the contact points leave without relative tangential speed
    if fraction == 1.0:
        rel = contact_velocity(case["cm_a"], sol.velocity_a, sol.yaw_rate_a) - contact_velocity(
            case["cm_b"], sol.velocity_b, sol.yaw_rate_b
        )
        assert abs(rel[1]) <= 1e-8 * (1 + abs(sliding))


@settings(max_examples=300, deadline=None)
@given(impacts(feasible=False))
def test_every_accepted_impact_loses_energy_and_rejected_ones_apply_no_impulse(case):
    sol = solve_impact(**case)
    before, after = _energy(case, sol)
    if sol.status == ImpactStatus.OK:
        assert after <= before * (1 + 1e-9)
        assert sol.normal_impulse > 0
    else:
        np.testing.assert_array_equal(sol.velocity_a, case["velocity_a"])
        assert sol.normal_impulse == 0


def test_beyond_the_critical_ratio_is_reported_not_raised():
    case = dict(
        mass_a=1400,
        inertia_a=2300,
        cm_a=[-2.0, 0.3],
        velocity_a=[15.0, 3.0],
        yaw_rate_a=0.0,
        mass_b=1100,
        inertia_b=1500,
        cm_b=[0.8, -0.5],
        velocity_b=[0.0, -2.0],
        yaw_rate_b=0.0,
        restitution=0.1,
        impulse_ratio=0.0,
    )
    lam0 = float(solve_impact(**case).critical_ratio)
    assert solve_impact(**dict(case, impulse_ratio=lam0 * 0.99)).status == ImpactStatus.OK
    assert (
        solve_impact(**dict(case, impulse_ratio=lam0 * 1.5)).status
        == ImpactStatus.BEYOND_CRITICAL_RATIO
    )
    assert solve_impact(**dict(case, impulse_ratio=-lam0 * 0.5)).status == ImpactStatus.WRONG_SIGN


def test_separating_contact_is_not_closing():
    sol = solve_impact(1000, 1500, [-2, 0], [-5, 0], 0, 1000, 1500, [2, 0], [5, 0], 0, 0.2, 0.1)
    assert sol.status == ImpactStatus.NOT_CLOSING
    assert sol.energy_dissipated == 0


def test_population_is_solved_in_one_call_like_one_by_one():
    rng = np.random.default_rng(3)
    n = 50
    lam = rng.uniform(-0.3, 0.3, n)
    args = dict(
        mass_a=1400,
        inertia_a=2300,
        cm_a=np.stack([-rng.uniform(1, 2.5, n), rng.uniform(-1, 1, n)], -1),
        velocity_a=np.stack([rng.uniform(5, 20, n), rng.uniform(-3, 3, n)], -1),
        yaw_rate_a=0.0,
        mass_b=1100,
        inertia_b=1500,
        cm_b=np.stack([rng.uniform(0.5, 2, n), rng.uniform(-1, 1, n)], -1),
        velocity_b=np.zeros((n, 2)),
        yaw_rate_b=0.0,
        restitution=0.1,
        impulse_ratio=lam,
    )
    together = solve_impact(**args)
    for i in range(n):
        one = solve_impact(
            **{k: (v[i] if isinstance(v, np.ndarray) else v) for k, v in args.items()}
        )
        assert one.status == together.status[i]
        np.testing.assert_allclose(one.velocity_b, together.velocity_b[i], rtol=1e-12)
