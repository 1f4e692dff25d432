"""Every task and constraint Jacobian and drift term against finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from wbc import ComTask, FrameOrientationTask, FramePositionTask, JointLock, JointTask, KinematicsCache, LoopClosure
from wbc.contacts import LineContact, PointContact

EPS = 1e-6


@pytest.fixture(scope="module")
def state(cassie):
    rng = np.random.default_rng(3)
    q = cassie.random_configuration(rng)
    jl = cassie.loop_jacobian(q)
    null = np.linalg.svd(jl)[2][np.linalg.matrix_rank(jl, 1e-6):].T  # loop-consistent velocities
    v = null @ rng.normal(size=null.shape[1])
    return q, v


def output_and_terms(model, q, v, fn):
    """(y(q), J v, drift) with y, J, drift given by fn(cache) -> (y, J, drift)."""
    cache = KinematicsCache(model)
    cache.update(q, v)
    y, jac, drift = fn(cache)
    return np.array(y, copy=True), jac @ v, np.array(drift, copy=True), jac.copy()


def check(model, q, v, fn, rot=False, tol=1e-4):
    y0, jv, drift, jac = output_and_terms(model, q, v, fn)
    q1 = pin.integrate(model, q, EPS * v)
    y1, _, _, jac1 = output_and_terms(model, q1, v, fn)
    if rot:  # y is a rotation: finite-difference the world angular velocity
        fd_vel = pin.log3(y1 @ y0.T) / EPS
    else:
        fd_vel = (y1 - y0) / EPS
    fd_drift = (jac1 @ v - jac @ v) / EPS
    scale = 1.0 + np.abs(jv).max()
    assert np.abs(fd_vel - jv).max() <= tol * scale, (fd_vel, jv)
    assert np.abs(fd_drift - drift).max() <= tol * (1.0 + np.abs(drift).max()), (fd_drift, drift)


def test_com_task(cassie, state):
    t = ComTask(1.0, 1.0)
    check(cassie.model, *state, lambda c: (c.com, t.compute_jacobian(c), t.compute_drift(c)))


def test_frame_position_task(cassie, state):
    t = FramePositionTask("left-sole", 1.0, 1.0)
    check(cassie.model, *state, lambda c: (c.placement(t.fid(c)).translation, t.compute_jacobian(c),
                                           t.compute_drift(c)))


def test_frame_orientation_task(cassie, state):
    t = FrameOrientationTask("pelvis", 1.0, 1.0)
    check(cassie.model, *state, lambda c: (c.placement(t.fid(c)).rotation, t.compute_jacobian(c),
                                           t.compute_drift(c)), rot=True)


def test_orientation_error_is_rotation_vector(cassie):
    cache = KinematicsCache(cassie.model)
    cache.update(cassie.q_stand, np.zeros(cassie.model.nv))
    t = FrameOrientationTask("pelvis", 1.0, 1.0)
    rot = cache.placement(t.fid(cache)).rotation
    delta = np.array([0.01, -0.02, 0.03])
    t.set_reference(pin.exp3(-delta) @ rot)
    np.testing.assert_allclose(t.compute_error(cache), delta, atol=1e-12)


def test_joint_task(cassie, state):
    t = JointTask(cassie.model, cassie.actuated_joints, 1.0, 1.0)
    check(cassie.model, *state, lambda c: (c.q[t.iq], t.compute_jacobian(c), t.compute_drift(c)))


def test_loop_closures(cassie, state):
    for lc in cassie.loops:
        cache = KinematicsCache(cassie.model)
        cache.update(*state)
        c = LoopClosure(lc.name, f"{lc.name}-a", f"{lc.name}-b").with_basis_from(cache)
        assert c.dim == (2 if "plantar" in lc.name else 3)
        # at a closed loop the error's rate is J v and its second derivative Jdot v + J vdot
        fn = lambda cache, c=c: (c.compute_error(cache), c.compute_jacobian(cache), c.compute_drift(cache))  # noqa: E731
        check(cassie.model, *state, fn)


def test_joint_lock(cassie, state):
    c = JointLock(cassie.model, cassie.spring_joints)
    idx = [cassie.joint_q_index(j) for j in cassie.spring_joints]
    check(cassie.model, *state, lambda cache: (cache.q[idx], c.compute_jacobian(cache), c.compute_drift(cache)))


def test_contacts(cassie, state):
    """J_c = D J_point and drift = D Jdot_point v, with the force directions D held at q."""
    q, v = state
    q1 = pin.integrate(cassie.model, q, EPS * v)
    for contact, points in ((PointContact("left-toe"), ["left-toe"]),
                            (LineContact("right-toe", "right-heel"), ["right-toe", "right-heel"])):
        c0, c1 = KinematicsCache(cassie.model), KinematicsCache(cassie.model)
        c0.update(q, v)
        c1.update(q1, v)
        contact.update(c0)
        dirs = contact.directions()
        fd_vel, fd_drift = [], []
        for D, p in zip(dirs, points):
            f0, f1 = c0.frame_id(p), c1.frame_id(p)
            fd_vel.append(D @ (c1.placement(f1).translation - c0.placement(f0).translation) / EPS)
            fd_drift.append(D @ (c1.jacobian(f1)[:3] @ v - c0.jacobian(f0)[:3] @ v) / EPS)
        np.testing.assert_allclose(np.concatenate(fd_vel), contact.J @ v, atol=1e-4 * (1 + np.abs(v).max()))
        np.testing.assert_allclose(np.concatenate(fd_drift), contact.drift, atol=1e-3 * (1 + np.abs(contact.drift).max()))
        assert contact.J.shape == (contact.dim, cassie.model.nv)


def test_bad_inputs(cassie):
    with pytest.raises(KeyError, match="nope"):
        JointTask(cassie.model, ["nope"], 1.0, 1.0)
    with pytest.raises(ValueError, match="friction"):
        PointContact("left-toe", mu=0.0)
    t = FrameOrientationTask("pelvis", 1.0, 1.0)
    with pytest.raises(ValueError, match="rotation"):
        t.set_reference(np.zeros(3))


@pytest.mark.parametrize("n_frames", [3, 12])
def test_frame_set_matches_per_frame_pinocchio(cassie, state, n_frames):
    """FrameSet (stacked products on data.J / data.dJ for many frames, per-frame calls for
    few) gives Pinocchio's LWA Jacobians, classical drifts, positions and rotations."""
    from wbc.kinematics import LWA, PER_FRAME_MAX, FrameSet

    q, v = state
    cache = KinematicsCache(cassie.model)
    cache.update(q, v)
    m, d = cache.model, cache.data
    ids = list(range(1, m.nframes, max(1, m.nframes // n_frames)))[:n_frames]
    fs = FrameSet(cache, ids, ids[:2], com=True)
    assert fs._per_frame == (n_frames <= PER_FRAME_MAX)
    assert cache.frame_table is not None  # the pip wheel's layout: no per-frame placement reads
    fs.compute(cache)
    for k, i in enumerate(ids):
        np.testing.assert_allclose(fs.J[k], pin.getFrameJacobian(m, d, i, LWA), atol=1e-12)
        np.testing.assert_allclose(fs.drift[k], pin.getFrameClassicalAcceleration(m, d, i, LWA).vector, atol=1e-10)
        np.testing.assert_allclose(fs.pos[k], d.oMf[i].translation, atol=1e-14)
    for k, i in enumerate(ids[:2]):
        np.testing.assert_allclose(fs.rot[k], d.oMf[i].rotation, atol=1e-15)
    np.testing.assert_allclose(fs.JA_flat[fs.com_row:, :m.nv], d.Jcom)


def test_cache_translation_and_rotation_are_the_placements_own(cassie, state):
    """KinematicsCache.translation / rotation (views of the frame table) are each frame's
    placement, bit for bit, laid out as Pinocchio's (so products with them are the same), and
    follow the next update."""
    q, v = state
    cache = KinematicsCache(cassie.model)
    x = np.array([0.3, -1.7, 2.1])
    for qq in (cassie.q_stand, q):
        cache.update(qq, v)
        for fid in range(cassie.model.nframes):
            oMf = cache.placement(fid)
            rot = cache.rotation(fid)
            assert np.array_equal(cache.translation(fid), oMf.translation) and np.array_equal(rot, oMf.rotation)
            assert rot.flags.f_contiguous == oMf.rotation.flags.f_contiguous
            assert np.array_equal(rot @ x, oMf.rotation @ x)
