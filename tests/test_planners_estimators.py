"""Parameter estimators for z = Theta^T phi: convergence, safeguards, counters."""

import numpy as np
import pytest

from planners import EstimatorConfig, HLIPModel, ProjectionEstimator, RLSEstimator, S2SModel, make_estimator

THETA_TRUE = np.array([[1.2, 0.5], [0.3, 1.4], [-1.3, -3.8], [0.02, 0.1]])  # (4, 2)


def samples(n, rng, noise=0.0):
    for _ in range(n):
        phi = np.concatenate([rng.normal(size=3), [1.0]])
        yield phi, THETA_TRUE.T @ phi + noise * rng.normal(size=2)


@pytest.mark.parametrize("method", ["projection", "rls"])
def test_converges_on_exciting_data(method):
    rng = np.random.default_rng(0)
    est = make_estimator(np.zeros((4, 2)), EstimatorConfig(method=method, gamma=0.5))
    for phi, z in samples(400, rng):
        est.update(phi, z)
    # RLS keeps a trace of its prior (weight 0.99^400 / p0)
    np.testing.assert_allclose(est.theta, THETA_TRUE, atol=1e-6 if method == "projection" else 1e-4)
    assert est.n_samples == est.n_updates == 400 and est.n_refused == 0


def test_projection_step_formula():
    gamma = np.diag([0.1, 0.2, 0.3, 0.4])
    est = ProjectionEstimator(np.zeros((4, 2)), EstimatorConfig(gamma=gamma))
    phi, z = np.array([0.1, 0.5, 0.2, 1.0]), np.array([0.3, -0.2])
    est.update(phi, z)
    np.testing.assert_allclose(est.theta, gamma @ np.outer(phi, z) / (phi @ phi))
    np.testing.assert_allclose(est.last_error, z)
    # Gamma = I solves min ||Theta - Theta_prev|| s.t. z = Theta^T phi: exact after one step
    exact = ProjectionEstimator(np.zeros((4, 2)), EstimatorConfig(gamma=1.0))
    exact.update(phi, z)
    np.testing.assert_allclose(exact.predict(phi), z)


def test_rls_forgetting_tracks_a_change():
    rng = np.random.default_rng(1)
    est = RLSEstimator(np.zeros((4, 2)), EstimatorConfig(method="rls", forgetting=0.9))
    for phi, z in samples(200, rng):
        est.update(phi, z)
    shifted = THETA_TRUE + 0.3
    for _ in range(200):
        phi = np.concatenate([rng.normal(size=3), [1.0]])
        est.update(phi, shifted.T @ phi)
    np.testing.assert_allclose(est.theta, shifted, atol=1e-6)
    assert np.trace(est.covariance) <= est.config.p_max + 1e-9


def test_rls_covariance_bounded_without_excitation():
    est = RLSEstimator(np.zeros((4, 2)), EstimatorConfig(method="rls", forgetting=0.9, p_max=50.0))
    phi = np.array([0.1, 0.5, 0.15, 1.0])
    for _ in range(500):
        est.update(phi, THETA_TRUE.T @ phi + 1e-3)
    assert np.trace(est.covariance) <= 50.0 + 1e-9


def test_dead_zone_skips_small_errors():
    est = ProjectionEstimator(np.zeros((4, 2)), EstimatorConfig(dead_zone=[0.01, 0.05]))
    phi = np.array([0.0, 0.0, 0.0, 1.0])
    assert not est.update(phi, [0.005, -0.04])
    assert est.n_dead_zone == 1 and est.n_updates == 0
    np.testing.assert_array_equal(est.theta, 0.0)
    assert est.update(phi, [0.005, 0.06])  # one component outside: update
    assert est.n_updates == 1


def test_error_clipping_bounds_an_outlier():
    est = ProjectionEstimator(np.zeros((4, 2)), EstimatorConfig(gamma=1.0, error_clip=0.1))
    phi = np.array([0.0, 0.0, 0.0, 1.0])
    est.update(phi, [5.0, -0.05])
    np.testing.assert_allclose(est.theta[3], [0.1, -0.05])
    np.testing.assert_allclose(est.last_error, [5.0, -0.05])  # reported unclipped
    assert est.n_clipped == 1


def test_refused_update_keeps_estimate_and_counts():
    hlip = HLIPModel(0.75, 0.3)
    theta0 = hlip.model.theta()

    def controllable(theta):
        m = S2SModel.from_theta(theta)
        return abs(np.linalg.det(np.column_stack([m.B, m.A @ m.B]))) > 1e-3

    est = ProjectionEstimator(theta0, EstimatorConfig(gamma=1.0), validator=controllable)
    # a sample that drives the learned B to zero: with Gamma = I the update would fit it exactly
    phi = np.array([0.0, 0.0, 1.0, 0.0])
    assert not est.update(phi, [0.0, 0.0])
    np.testing.assert_array_equal(est.theta, theta0)
    assert est.n_refused == 1 and est.n_updates == 0
    # non-finite candidates are refused too
    assert not est.update(np.array([1e200, 1e200, 1e200, 1.0]), [1e300, 1e300])
    assert est.n_refused == 2
    est.reset()
    assert est.n_refused == est.n_samples == 0 and est.last_error is None


def test_controllers_refuse_singular_models():
    """The stepping controller's validity check refuses models with (I - A) singular."""
    from planners import SteppingConfig, make_stepping_controller

    hlip = HLIPModel(0.75, 0.3)
    ctrl = make_stepping_controller("adaptive-state", SteppingConfig(hlip, estimator=EstimatorConfig(gamma=1.0)))
    validator = ctrl.estimators[0].validator
    good = hlip.model.theta()
    assert validator(good)
    singular = S2SModel(np.array([[1.0, 0.3], [0.0, 0.5]]), hlip.B).theta()  # eigenvalue 1
    assert not validator(singular)
    uncontrollable = S2SModel(hlip.A, np.zeros(2)).theta()
    assert not validator(uncontrollable)


def test_reset_to_new_initial_estimate():
    est = ProjectionEstimator(np.zeros((4, 2)))
    est.reset(np.ones((4, 2)))
    np.testing.assert_array_equal(est.theta, 1.0)
    with pytest.raises(ValueError, match="theta0"):
        est.reset(np.ones((3, 2)))
