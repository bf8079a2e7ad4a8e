"""The dynamics the plan neglects (assumption A.2, Sec. 5.2): relative orbital motion and drag in the verification.

References: the exact two-body gravity difference (the field is its linearisation), the paper's own numbers for the
disturbance budget (Sec. 5.2), the CoM law ``m_c r_c'' = f0 + m_c g`` and the rigid-translation property of a
uniform field checked on simulated states, and the field-free simulation as the limit of a far orbit.
"""

from __future__ import annotations

import numpy as np
import pytest

from capdet_mc.campaign.rows import summary_to_row
from capdet_mc.config import ConfigError, DragConfig, OrbitConfig, load_scenario, with_overrides
from capdet_mc.maneuver.solve import solve_maneuver
from capdet_mc.model.dynamics import chaser_state
from capdet_mc.verification.orbit import (
    GEO_ALTITUDE_KM,
    MU_EARTH,
    R_EARTH,
    OrbitField,
    disturbance_budget,
    drag_acceleration,
    mean_motion,
)
from capdet_mc.verification.simulate import Controls, Reference, simulate, simulate_tracking


def test_field_is_the_linearised_two_body_gravity_difference():
    """g_CW(t, r) against -mu (R + r) / |R + r|^3 + mu R / |R|^3 with R = a o(t): equal to O(|r| / a) (1e-6 here);
    the zenith o(t) is a unit vector in the orbit plane turning at n (one orbit brings it back)."""
    cfg = OrbitConfig(altitude_km=500.0, normal=(1.0, 1.0, 0.0), radial=(0.0, 0.3, 1.0))
    orb = OrbitField.from_config(cfg, 130.0)
    a = R_EARTH + 500e3
    assert orb.n == pytest.approx(np.sqrt(MU_EARTH / a**3), rel=1e-12)
    assert 2 * np.pi / orb.n / 60 == pytest.approx(94.6, abs=0.1)  # a 500 km orbit's period, min
    rng = np.random.default_rng(7)
    for t in rng.uniform(0, 6000, 5):
        o = orb.radial(t)
        assert np.linalg.norm(o) == pytest.approx(1.0, abs=1e-12) and abs(o @ orb.normal) < 1e-12
        R = a * o
        for r in rng.uniform(-10, 10, (4, 3)):
            exact = -MU_EARTH * (R + r) / np.linalg.norm(R + r) ** 3 + MU_EARTH * R / np.linalg.norm(R) ** 3
            lin = orb.acceleration(t, r)
            assert np.linalg.norm(lin - exact) <= 1e-5 * np.linalg.norm(exact)
    np.testing.assert_allclose(orb.radial(2 * np.pi / orb.n), orb.radial(0.0), atol=1e-9)
    assert orb.radial(0.0) @ np.array([0.0, 0.3, 1.0]) > 0


def test_budget_and_drag_reproduce_the_papers_numbers():
    """Sec. 5.2: with r <= 10 m and r_dot <= 0.39 m/s (10 deg/s), 3 n^2 r + 2 n r_dot is 1.9 % of F_max / m_c at
    500 km and 0.12 % at GEO; 1e-11 kg/m^3, C_d 2.2 and 12 m^2 give the target 0.008 N of drag, 0.12 % of F_max.
    Paper chaser: F_max 6.25 N, m_c 130 kg; target 130 kg."""
    r = np.array([[10.0, 0.0, 0.0]])
    v = np.array([[0.0, 0.39, 0.0]])
    b = disturbance_budget(r, v, 6.25, 130.0, 130.0)
    assert b.cw_500km == pytest.approx(0.019, abs=0.0005)
    assert b.cw_geo == pytest.approx(0.0012, abs=0.00005)
    assert drag_acceleration(500.0, DragConfig(), 130.0) * 130.0 == pytest.approx(0.008, abs=0.0005)  # N
    assert b.drag == pytest.approx(0.0012, abs=0.00005)
    assert b.tidal_500km == pytest.approx(2 * mean_motion(500.0) ** 2 * 10.0 / (6.25 / 130.0), rel=1e-12)
    assert b.cw_orbit is None and b.drag_orbit is None
    geo = disturbance_budget(r, v, 6.25, 130.0, 130.0, OrbitConfig(altitude_km=GEO_ALTITUDE_KM))
    assert geo.cw_orbit == pytest.approx(b.cw_geo, rel=1e-12) and geo.drag_orbit is None
    assert 2 * np.pi / mean_motion(GEO_ALTITUDE_KM) / 3600 == pytest.approx(23.93, abs=0.01)  # a sidereal day, h


def _com_history(chaser, xs):
    data = chaser.new_data()
    cm = [chaser.com_motion(data, chaser_state(x, chaser.n)) for x in xs]
    return np.array([c[0] for c in cm]), np.array([c[1] for c in cm])


def test_com_obeys_the_field_and_a_uniform_field_only_translates(chaser, random_state):
    """Simulated states under a strong test field (n = 0.05 rad/s, 0.01 m/s^2 of 'drag') and constant controls:
    m_c (v_c(t) - v_c(0)) = f0 t + m_c int g(t, r_c(t)) dt (Simpson on the simulated CoM) to 1e-8 N s; under a
    uniform field alone (no tidal term) attitude, joints and their rates are those of the field-free run and the
    CoM is displaced by b t^2 / 2."""
    s0 = random_state(speed=0.2)
    f0, n0, tm = np.array([1.0, -2.0, 0.5]), np.array([0.05, 0.0, -0.1]), np.array([0.2, -0.1, 0.05])
    T = 4.0
    ctrl = Controls(np.array([0.0, T]), f0[None, :], np.array([0.0, T]), np.tile(n0, (2, 1)), np.tile(tm, (2, 1)))
    t_eval = np.linspace(0.0, T, 401)
    m = chaser.mass
    orb = OrbitField(0.05, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 0.01)
    ts, xs = simulate(chaser, s0, ctrl, T, rtol=1e-11, t_eval=t_eval, orbit=orb)
    np.testing.assert_allclose(ts, t_eval, atol=1e-12)
    rc, vc = _com_history(chaser, xs)
    g = np.array([orb.acceleration(t, r) for t, r in zip(ts, rc, strict=True)])
    assert np.max(np.linalg.norm(g, axis=1)) > 0.01  # the field matters: ~f0 / m_c
    h = ts[1] - ts[0]
    for k in (100, 250, 400):  # Simpson over [0, t_k] (even number of steps)
        w = np.ones(k + 1)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        impulse = f0 * ts[k] + m * h / 3.0 * (w[:, None] * g[: k + 1]).sum(axis=0)
        np.testing.assert_allclose(m * (vc[k] - vc[0]), impulse, atol=1e-8)
    uniform = OrbitField(0.0, orb.normal, orb.radial0, 0.01)  # n = 0: b = 0.01 m/s^2 along +y, constant
    _, xu = simulate(chaser, s0, ctrl, T, rtol=1e-11, t_eval=t_eval, orbit=uniform)
    _, x0 = simulate(chaser, s0, ctrl, T, rtol=1e-11, t_eval=t_eval)
    n = chaser.n
    np.testing.assert_allclose(xu[:, 3 : 7 + n], x0[:, 3 : 7 + n], atol=1e-9)  # attitude and joints
    su = [chaser_state(x, n) for x in xu]
    sf = [chaser_state(x, n) for x in x0]
    np.testing.assert_allclose([s.u[3:] for s in su], [s.u[3:] for s in sf], atol=1e-9)  # type: ignore[index]
    shift = _com_history(chaser, xu)[0] - _com_history(chaser, x0)[0]
    np.testing.assert_allclose(shift, 0.5 * 0.01 * ts[:, None] ** 2 * np.array([0.0, 1.0, 0.0]), atol=1e-9)


def test_far_orbit_is_the_field_free_simulation(chaser, random_state):
    """altitude -> infinity (1e12 km: n = 6e-16 rad/s, no drag): both simulations equal the field-free ones."""
    s0 = random_state(speed=0.1)
    T = 3.0
    f0 = np.array([0.5, 0.2, -0.4])
    ctrl = Controls(np.array([0.0, T]), f0[None, :], np.array([0.0, T]), np.zeros((2, 3)), np.zeros((2, chaser.n)))
    far = OrbitField.from_config(OrbitConfig(altitude_km=1e12, drag=None), 130.0)
    assert far.n < 1e-15
    _, xa = simulate(chaser, s0, ctrl, T, rtol=1e-10, orbit=far)
    _, xb = simulate(chaser, s0, ctrl, T, rtol=1e-10)
    np.testing.assert_allclose(xa[-1], xb[-1], atol=1e-12)
    assert s0.u is not None
    k = 4
    ref = Reference(np.linspace(0, T, k), np.tile(s0.q0, (k, 1)), np.zeros((k, 3)), np.tile(s0.theta, (k, 1)), np.zeros((k, chaser.n)))
    out_a = simulate_tracking(chaser, s0, ctrl, ref, T, 1.0, chaser.joint_torque_max, orbit=far)
    out_b = simulate_tracking(chaser, s0, ctrl, ref, T, 1.0, chaser.joint_torque_max)
    np.testing.assert_allclose(out_a[1][-1], out_b[1][-1], atol=1e-12)
    assert out_a[2:] == out_b[2:]


@pytest.fixture(scope="module")
def solved():
    """One small paper maneuver (3 deg/s, 41 nodes), tracking check only, without and with a 500 km orbit + drag."""
    base = {"target.rate_deg_s": 3.0, "guidance.step1.nodes": 41, "guidance.step2.nodes": 41, "verify.open_loop": False}
    sc = with_overrides(load_scenario(), base)
    sc_orbit = with_overrides(sc, {"verify.orbit": {"altitude_km": 500.0, "drag": {}}})
    sc_far = with_overrides(sc, {"verify.orbit": {"altitude_km": 1e12}})
    return {k: solve_maneuver(s) for k, s in (("free", sc), ("orbit", sc_orbit), ("far", sc_far))}


def test_budget_of_a_solved_plan_from_its_trajectory(solved):
    """The summary's budget is recomputed from the trajectory's rc_*, vc_* columns; the campaign row carries it; a
    500 km orbit with drag makes the open-loop CoM miss the fixture by centimetres, a far one changes nothing."""
    res = solved["orbit"]
    s = res.summary
    assert s.status == "feasible"
    r = res.trajectory[["rc_x", "rc_y", "rc_z"]].to_numpy()
    v = res.trajectory[["vc_x", "vc_y", "vc_z"]].to_numpy()
    n = np.sqrt(MU_EARTH / (R_EARTH + 500e3) ** 3)
    a_max = s.limits.force_max / s.chaser_mass
    est = np.max(3 * n**2 * np.linalg.norm(r, axis=1) + 2 * n * np.linalg.norm(v, axis=1)) / a_max
    b = s.disturbance_budget
    assert b is not None
    assert b.cw_500km == pytest.approx(est, rel=1e-12) and b.cw_orbit == pytest.approx(est, rel=1e-12)
    assert b.drag_orbit == pytest.approx(b.drag, rel=1e-12)
    assert b.r_max == pytest.approx(10.0, abs=1e-6)  # the start, at rest 10 m away
    row = summary_to_row({}, s)
    assert row["budget_cw_500km"] == b.cw_500km and row["budget_drag"] == b.drag and row["budget_cw_geo"] == b.cw_geo
    free, far = solved["free"].summary, solved["far"].summary
    assert free.disturbance_budget is not None and free.disturbance_budget.cw_orbit is None
    cl_free, cl_far, cl_orbit = (x.verification.closed_loop for x in (free, far, s))  # type: ignore[union-attr]
    assert cl_far.ee_position_error == pytest.approx(cl_free.ee_position_error, abs=1e-9)
    assert cl_orbit.com_position_error > 0.05  # drag alone: 5.9e-5 m/s^2 over 90 s, ~0.2 m open loop


@pytest.mark.parametrize(
    "orbit,field",
    [
        ({}, "verify.orbit.altitude_km"),
        ({"altitude_km": 0}, "verify.orbit.altitude_km"),
        ({"altitude_km": 500, "radial": [0, 0, 3]}, "verify.orbit.radial"),
        ({"altitude_km": 500, "normal": [0, 0, 0]}, "verify.orbit.normal"),
        ({"altitude_km": 500, "drag": {"area": -1}}, "verify.orbit.drag.area"),
    ],
)
def test_bad_orbit_config_is_one_line(orbit, field):
    with pytest.raises(ConfigError) as e:
        with_overrides(load_scenario(), {"verify.orbit": orbit})
    assert f"'{field}'" in str(e.value) and "\n" not in str(e.value)
