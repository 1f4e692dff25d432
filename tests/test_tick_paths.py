"""The per-tick fast paths of issue 24 against the formulas they replace.

Backends read the engine once per physics step, check torques cheaply, and gather MuJoCo's
floor contacts in one pass; the safeguards' gain check uses a closed-form 2x2 spectral
radius; the solver restarts ProxQP's proximal parameters on warm starts.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import backends
import robots
from backends.base import FloorContact
from planners.safeguards import Safeguards, spectral_radius_2x2
from wbc.solvers import ProxQPSolver, SolverSettings


@pytest.fixture(scope="module")
def cassie():
    return robots.load("cassie")


@pytest.fixture(scope="module")
def walked(cassie):
    """A MuJoCo backend after 0.3 s of zero torques (feet on the floor)."""
    sim = backends.make("mujoco", cassie)
    sim.reset()
    for _ in range(300):
        sim.step(np.zeros(cassie.nu))
    yield sim
    sim.close()


def test_spectral_radius_2x2_matches_eigvals():
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 30.0):
        for _ in range(2000):
            M = scale * rng.normal(size=(2, 2))
            expected = np.max(np.abs(np.linalg.eigvals(M)))
            assert spectral_radius_2x2(M) == pytest.approx(expected, rel=1e-12, abs=1e-300)
    assert spectral_radius_2x2(np.array([[0.0, 1.0], [-1.0, 0.0]])) == pytest.approx(1.0)  # complex pair
    assert spectral_radius_2x2(np.array([[2.0, 0.0], [0.0, -3.0]])) == 3.0
    assert np.isnan(spectral_radius_2x2(np.array([[np.nan, 0.0], [0.0, 1.0]])))


def test_gain_is_robust_unchanged_on_random_loops():
    guard = Safeguards()
    rng = np.random.default_rng(1)
    for _ in range(2000):
        A, B, K = rng.normal(size=(2, 2)), rng.normal(size=2), rng.normal(size=2)
        closed = A + np.outer(B, K)
        rho = np.max(np.abs(np.linalg.eigvals(closed)))
        if abs(rho - guard.rho_max) > 1e-9:
            assert guard.gain_is_robust(A, B, K) == (rho <= guard.rho_max)


def _floor_contacts_reference(sim) -> list[tuple]:
    """MuJoCo's floor contacts, contact by contact (the formula the backend used before)."""
    m, d = sim.model, sim.data
    out, f6 = [], np.zeros(6)
    for i in range(d.ncon):
        g1, g2 = d.contact.geom1[i], d.contact.geom2[i]
        if g1 == sim._floor_id:
            geom, sign = int(g2), 1.0
        elif g2 == sim._floor_id:
            geom, sign = int(g1), -1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        frame = d.contact.frame[i].reshape(3, 3)
        out.append((sim._geom_body[geom], sim._contact_geom.get(geom), d.contact.pos[i].copy(), sign * frame[0],
                    float(f6[0]), sign * (frame.T @ f6[:3])))
    return out


def test_mujoco_floor_contacts_match_the_per_contact_formula(walked):
    reference = _floor_contacts_reference(walked)
    got = walked.floor_contacts()
    assert len(got) == len(reference) > 0
    for fc, (body, point, pos, normal, fn, force) in zip(got, reference):
        assert isinstance(fc, FloorContact)
        assert (fc.body, fc.point) == (body, point)
        np.testing.assert_array_equal(fc.position, pos)
        np.testing.assert_array_equal(fc.normal, normal)
        assert fc.normal_force == fn
        np.testing.assert_allclose(fc.force, force, rtol=1e-14, atol=1e-12)
    got[0].position[:] = 1e3  # the results are the caller's: the next read is unaffected
    assert walked.floor_contacts()[0].position[0] != 1e3


def test_state_is_read_once_per_step_and_fresh_each_call(walked, cassie):
    calls = []
    engine_state = walked._engine_state

    def counted():
        calls.append(1)
        return engine_state()

    walked._engine_state = counted
    try:
        a, b = walked.state(), walked.measured_state()
        n0 = len(calls)
        assert n0 <= 1  # both from one engine read (none if the state was read since the last step)
        np.testing.assert_array_equal(a.q, b.q)
        a.q[:] = 0.0
        b.v[:] = 0.0  # mutating a returned state never reaches the cache
        c = walked.state()
        assert np.all(c.q[3:7] != 0.0) and np.any(c.v != 0.0)
        walked.step(np.zeros(cassie.nu))
        q_after = walked.state().q
        walked.measured_state()
        assert len(calls) == n0 + 1  # one read after the step, shared
        assert not np.array_equal(q_after, c.q)
        walked.reset()
        np.testing.assert_array_equal(walked.state().q, cassie.q_stand)
        assert len(calls) == n0 + 2
    finally:
        del walked._engine_state


@pytest.mark.parametrize("bad", [np.array([np.nan] + [0.0] * 9), [0.0] * 9, np.full(10, np.inf)])
def test_step_still_refuses_bad_torques(walked, bad):
    with pytest.raises(ValueError, match="tau"):
        walked.step(bad)


def test_step_accepts_lists_and_copies_torques(walked, cassie):
    tau = np.full(cassie.nu, 1e6)
    walked.step(tau)
    np.testing.assert_array_equal(tau, 1e6)  # clipped on a copy
    assert walked.saturated.all()
    walked.step([0.0] * cassie.nu)
    np.testing.assert_array_equal(walked.applied_torque, 0.0)


def test_warm_mu_setting_is_checked():
    assert SolverSettings().warm_mu == (1e-3, 1e-1)
    SolverSettings(warm_mu=None)
    for bad in ((0.0, 1.0), (1.0,), (np.nan, 1.0), "x"):
        with pytest.raises(ValueError, match="warm_mu"):
            SolverSettings(warm_mu=bad)


def test_warm_solves_restart_from_warm_mu():
    """A warm-started solve is handed ``warm_mu`` (and gives the cold solution back)."""
    rng = np.random.default_rng(2)
    n, n_eq, n_in = 8, 3, 4
    M = rng.normal(size=(n, n))
    H, g = M @ M.T + 1e-6 * np.eye(n), rng.normal(size=n)
    A, b = rng.normal(size=(n_eq, n)), rng.normal(size=n_eq)
    C, l, u = rng.normal(size=(n_in, n)), -np.ones(n_in), np.ones(n_in)
    for warm_mu in ((1e-3, 1e-1), (1e-5, 1e-3), None):
        solver = ProxQPSolver(SolverSettings(warm_mu=warm_mu))
        handed = []
        x0, ok = solver.solve(H, g, A, b, C, l, u)
        x0 = x0.copy()
        update = solver._qp.update

        class Spy:  # records the proximal parameters the update is given
            def __getattr__(self, name):
                return getattr(solver._qp_real, name)

            def update(self, *args, **kwargs):
                handed.append((kwargs.get("mu_eq"), kwargs.get("mu_in")))
                return update(*args, **kwargs)

        solver._qp_real, solver._qp = solver._qp, Spy()
        x1, ok1 = solver.solve(H, g, A, b, C, l, u)
        assert ok and ok1
        np.testing.assert_allclose(x1, x0, atol=1e-5)
        assert handed == [(None, None) if warm_mu is None else warm_mu]
