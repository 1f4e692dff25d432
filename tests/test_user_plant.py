"""A user-supplied plant file of Cassie driven through a plant map (backends/user_plant.py).

The "user" plant is stepwise's own generated MJCF rewritten (:func:`robots.user_plant.write_user_plant`:
every joint, actuator, contact geom and most bodies renamed, the floating base moved to a new
body with the pelvis welded at an offset, some joint axes negated, a joint reference angle
added, gears changed, the floor renamed, another time step). The map TOML says how it
corresponds. Real MuJoCo, no mocks.
"""

from __future__ import annotations

import logging
import math
import re
import time

import numpy as np
import pinocchio as pin
import pytest

import backends
from backends import plant_calibration
from backends.plant_map import load_plant_map
from robots.user_plant import FLIPPED, KEEP_BODIES, plant_joint, write_user_plant


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def files(cassie, tmp_path_factory):
    return write_user_plant(cassie, tmp_path_factory.mktemp("user_plant"))


@pytest.fixture(scope="module")
def sim(cassie, files):
    plant, plant_map = files
    with backends.make("mujoco", cassie, plant=plant, plant_map=plant_map) as s:
        yield s


@pytest.fixture(scope="module")
def nominal(cassie):
    with backends.make("mujoco", cassie) as s:
        yield s


def write_map(files, tmp_path, edit) -> str:
    """A copy of the test map with ``edit(text) -> text`` applied."""
    with open(files[1]) as fh:
        text = fh.read()
    path = tmp_path / "edited.toml"
    path.write_text(edit(text))
    return str(path)


# ---------------------------------------------------------------- state and fit
def test_fit_report_of_the_user_plant(sim):
    rep = sim.fit_report
    print("\n" + rep.format())
    assert rep.ok, rep.problems
    assert rep.fk_position[1] < 1e-8 and rep.fk_angle[1] < 1e-8 and rep.contact_surface[1] < 1e-8
    assert rep.com < 1e-5            # the 0.1 g base_link only
    assert rep.velocity[1] < 1e-4 and rep.actuation[1] < 1e-12 and rep.loop < 1e-6
    assert rep.normal_force == pytest.approx(rep.weight, rel=0.01) and rep.contact_load > 0.999
    assert len(rep.matched_bodies) == len(KEEP_BODIES)


def test_reset_state_is_the_controller_state(cassie, sim):
    sim.reset()
    s = sim.state()
    assert np.abs(s.q - cassie.q_stand).max() < 1e-6
    assert np.abs(s.v).max() < 1e-9
    rng = np.random.default_rng(3)
    q = cassie.random_configuration(rng)
    v = rng.normal(0.0, 0.5, cassie.model.nv)
    jac = cassie.loop_jacobian(q)
    est = sim.estimator.iv
    v[est] = 0.0
    v[est] = -np.linalg.lstsq(jac[:, est], jac @ v, rcond=None)[0]   # loop-consistent passive rates
    sim.reset(q, v)
    s = sim.state()
    assert np.abs(s.q[:3] - q[:3]).max() < 1e-9
    assert np.abs(pin.difference(cassie.model, q, s.q)).max() < 1e-6
    assert np.abs(s.v - v).max() < 1e-6
    sim.reset()


def test_contacts_map_to_the_controller_points(cassie, sim, nominal):
    for s in (sim, nominal):
        s.reset()
        for _ in range(20):
            s.step(np.zeros(cassie.nu))
    ours, ref = sim.contacts(), nominal.contacts()
    assert list(ours) == [c.name for c in cassie.contacts]
    for name in ours:
        assert ours[name].active and ref[name].active
        assert ours[name].normal_force == pytest.approx(ref[name].normal_force, rel=0.02, abs=1.0)
    assert sim.total_normal_force() == pytest.approx(nominal.total_normal_force(), rel=0.01)
    bodies = {fc.body for fc in sim.floor_contacts() if fc.point}
    assert bodies <= {c.body for c in cassie.contacts}
    est = sim.estimator.iq          # estimated from rigid loops; the nominal plant reports its soft ones
    diff = np.abs(pin.difference(cassie.model, nominal.state().q, sim.state().q))
    measured = np.setdiff1d(np.arange(cassie.model.nv), sim.estimator.iv)
    assert diff[measured].max() < 1e-5
    assert diff[sim.estimator.iv].max() < 1e-3


@pytest.mark.parametrize("joint", ["left-knee-op", "right-knee-op", "left-roll-op", "right-foot-op"])
def test_torque_moves_a_joint_as_in_the_nominal_plant(cassie, files, joint):
    plant, plant_map = files
    k = cassie.actuated_joints.index(joint)
    iq = cassie.joint_q_index(joint)
    tau = np.zeros(cassie.nu)
    tau[k] = 0.2 * cassie.torque_limit[k]
    runs, est = [], None
    for kw in ({}, {"plant": plant, "plant_map": plant_map, "check": False}):
        with backends.make("mujoco", cassie, gravity=False, **kw) as s:
            q0 = cassie.q_stand.copy()
            q0[2] += 0.3
            s.reset(q0)
            for _ in range(5):
                s.step(tau)
            runs.append(s.state())
            est = getattr(s, "estimator", est)
    moved = runs[0].q[iq] - cassie.q_stand[iq]
    assert moved > 1e-4                                    # the torque really moves it, positively
    assert runs[1].q[iq] - cassie.q_stand[iq] == pytest.approx(moved, rel=1e-3)
    diff = np.abs(pin.difference(cassie.model, runs[0].q, runs[1].q))
    measured = np.setdiff1d(np.arange(cassie.model.nv), est.iv)
    assert diff[measured].max() < 1e-3 * abs(moved)
    print(f"\n{joint}: moved {moved:.4f} rad, estimated joints vs nominal plant {diff[est.iv].max():.2e} rad")
    assert diff[est.iv].max() < 0.3 * abs(moved)   # rigid loops vs the nominal plant's soft ones


def test_estimated_loop_joints_close_while_the_plant_moves(cassie, sim):
    sim.reset()
    sim.estimator.clear_stats()
    rng = np.random.default_rng(0)
    amp = 0.3 * cassie.torque_limit * rng.uniform(-1, 1, cassie.nu)
    worst = 0.0
    t0 = time.perf_counter()
    for k in range(300):
        s = sim.state()
        worst = max(worst, sim.estimator.residual(s.q))
        sim.step(amp * math.sin(2 * math.pi * 3.0 * k * sim.control_dt))
    wall = time.perf_counter() - t0
    stats = sim.estimator.stats()
    moved = np.abs(sim.state().q[7:] - cassie.q_stand[7:]).max()
    print(f"\npassive-joint estimate: {stats['median_us']:.0f} us median, {stats['p99_us']:.0f} us p99 per tick "
          f"({stats['calls']} ticks), loop residual max {worst:.2e} m (pre-step {stats['max_residual_m']:.2e} m), "
          f"joints moved up to {moved:.3f} rad, {wall / 300 * 1e6:.0f} us per tick in all")
    assert moved > 0.05
    assert worst < 1e-5
    sim.reset()


# ---------------------------------------------------------------- refusals
def test_a_wrong_sign_is_refused_naming_the_joint(cassie, files, tmp_path):
    plant, _ = files
    path = write_map(files, tmp_path, lambda t: t.replace(
        f'plant = "{plant_joint("left-knee-op")}", sign = 1', f'plant = "{plant_joint("left-knee-op")}", sign = -1'))
    with pytest.raises(ValueError, match="does not fit") as err:
        backends.make("mujoco", cassie, plant=plant, plant_map=path)
    assert "'left-knee-op'" in str(err.value).split("\n")[1]   # the first problem names it
    assert "FK residual" in str(err.value)


@pytest.mark.parametrize("edit, words", [
    (lambda t: t + "\n[joints.oops\n", ["edited.toml", "not valid TOML"]),
    (lambda t: t.replace('"left-knee-op" =', '"left-kneee-op" ='), ["left-kneee-op", "not joints of"]),
    (lambda t: t.replace(f'"{plant_joint("left-knee-op")}"', '"NO_SUCH_JOINT"', 1), ["NO_SUCH_JOINT", "left-knee-op"]),
    (lambda t: t.replace("sign = -1", "sign = 2", 1), ["sign", "+1 or -1", "got 2"]),
    (lambda t: t.replace("offset = 0.0", "offset = nan", 1), ["offset", "finite"]),
    (lambda t: t.replace('floor = ["ground"]', 'floor = ["ground"]\ncolour = "red"'), ["unknown key", "colour"]),
    (lambda t: t.replace(f'"{plant_joint("left-yaw-op")}"', f'"{plant_joint("left-roll-op")}"', 1),
     ["used for both", plant_joint("left-roll-op")]),
    (lambda t: t.replace('"right-heel" = [', '"right-heel" = ["G_LEFT_TOE", '), ["G_LEFT_TOE", "different controller bodies"]),
    (lambda t: re.sub(r'(?m)^"left-roll-op" = \{.*\n', "", t, count=1), ["must be mapped", "left-roll-op"]),
])
def test_bad_maps_are_refused_with_clear_errors(cassie, files, tmp_path, edit, words):
    path = write_map(files, tmp_path, edit)
    with pytest.raises(ValueError) as err:
        backends.make("mujoco", cassie, plant=files[0], plant_map=path, check=False)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_missing_files_and_unsupported_requests(cassie, files, tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_plant_map(tmp_path / "none.toml")
    with pytest.raises(ValueError, match="no such file"):
        backends.make("mujoco", cassie, plant=str(tmp_path / "none.xml"), plant_map=files[1])
    with pytest.raises(ValueError, match="needs plant_map"):
        backends.make("mujoco", cassie, plant=files[0])
    with pytest.raises(ValueError, match="not a URDF"):         # pybullet takes URDF plants
        backends.make("pybullet", cassie, plant=files[0], plant_map=files[1])
    with pytest.raises(ValueError, match="fixed_base"):
        backends.make("mujoco", cassie, plant=files[0], plant_map=files[1], fixed_base=True)


# ---------------------------------------------------------------- calibration
def test_calibration_recovers_signs_and_offsets(cassie, files, caplog):
    plant, plant_map = files
    true = load_plant_map(plant_map)
    naive = true
    for j in true.joints:
        naive = naive.with_joint(j, sign=1.0, offset=0.0)
    with caplog.at_level(logging.WARNING, logger="backends.user_plant"):
        report = plant_calibration.calibrate_report(cassie, plant, naive)
    print("\n" + report.format())
    found = report.plant_map
    for j, jm in true.joints.items():
        assert found.joints[j].sign == jm.sign, j
    for j in ("left-pitch-op", "right-foot-op"):          # their child bodies keep their names
        assert found.joints[j].offset == pytest.approx(true.joints[j].offset, abs=1e-6), j
    flagged = {(j, what) for j, what, _, _ in report.disagreements}
    assert {(j, "sign") for j in FLIPPED} <= flagged
    assert all(j in caplog.text for j in FLIPPED)
    # and the calibrated map fits
    with backends.make("mujoco", cassie, plant=plant, plant_map=found) as s:
        assert s.fit_report.ok
    assert load_plant_map_roundtrip(found, plant) == found.joints


def load_plant_map_roundtrip(pm, plant):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = f"{d}/m.toml"
        with open(path, "w") as fh:
            fh.write(pm.to_toml())
        return load_plant_map(path).joints


# ---------------------------------------------------------------- registration
def test_register_a_backend(cassie):
    from backends.mujoco_backend import MujocoBackend

    calls = []

    def factory(robot, config, **options):
        calls.append(options)
        return MujocoBackend(robot, config)

    backends.register("toy-engine", factory)
    try:
        assert "toy-engine" in backends.available()
        with backends.make("Toy-Engine", cassie, control_dt=0.002) as s:
            assert s.control_dt == 0.002 and calls == [{}]
        with pytest.raises(ValueError, match="already registered"):
            backends.register("toy-engine", factory)
        backends.register("toy-engine", factory, replace=True)
        with pytest.raises(ValueError, match="built in"):
            backends.register("mujoco", factory, replace=True)
        with pytest.raises(ValueError, match="callable"):
            backends.register("other", 42)
    finally:
        backends.unregister("toy-engine")
    assert backends.available() == ["mujoco", "pybullet"]
    with pytest.raises(ValueError, match="unknown backend 'toy-engine'"):
        backends.make("toy-engine", cassie)


# ---------------------------------------------------------------- the controller on the user plant
def test_wbc_stands_on_the_user_plant(cassie, sim):
    wbc = pytest.importorskip("wbc")
    ctrl = wbc.WholeBodyController(cassie)
    q0 = ctrl.equilibrium_configuration(cassie.q_stand)
    sim.reset(q0)
    ctrl.reset_references(q0)
    z0 = q0[2]
    worst_dz = 0.0
    for _ in range(2000):
        s = sim.measured_state()
        res = ctrl.compute(s.q, s.v)
        sim.step(res.tau)
        worst_dz = max(worst_dz, abs(s.q[2] - z0))
    assert worst_dz < 0.02
    sim.reset()


@pytest.mark.slow
def test_walk_example_runs_on_the_user_plant(files, tmp_path):
    """`examples/walk.py --plant FILE --plant-map MAP`: the controller walks the user's plant."""
    import json

    from example_runs import run_example  # (examples/walk.py as a child process)

    xml, toml = files
    out = tmp_path / "walk"
    summary = run_example("walk", out, "--plant", xml, "--plant-map", toml, "--profile", "0.3:0:3", "--duration", "3.5",
                          "--no-plot")
    assert summary["plant_file"] == xml and summary["status"] in ("completed", "fell")
    assert not summary["fell"] and summary["steps"] >= 5
    with open(out / "summary.json") as fh:
        assert json.load(fh)["plant_map"] == toml
