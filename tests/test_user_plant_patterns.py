"""Plant files as people have them (issue #23): the patterns of published models load through --plant.

Each plant is stepwise's own generated MJCF transformed in the test (tests/plant_patterns.py):
the base on three slides + a ball or three slides + three hinges, one unnamed capsule sole
per foot 2 cm shorter than the toe-heel span, the achilles-rod bodies re-hung from the hip
end of the rod, the rods 1 mm longer. Maps are the identity (stepwise's names), contacts by
body, a ``[check]`` table. Real MuJoCo, no mocks.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import backends
from plant_patterns import RODS, Pattern, identity_map, write_pattern_plant

ROOT = Path(__file__).resolve().parents[1]
BASES = ("slides+ball", "slides+hinges")
#: the four patterns of the issue together, and a rod model difference
INDEPENDENT = Pattern(base="slides+ball", sole=True, sole_shorter=0.02, rehang_rods=True, rod_longer=0.001)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("patterns")


def plant_files(robot, folder, pattern: Pattern, tag: str, **map_options) -> tuple[str, str]:
    xml = write_pattern_plant(robot, folder, pattern, tag)
    toml = folder / f"{tag}.toml"
    toml.write_text(identity_map(robot, pattern, **map_options))
    return xml, str(toml)


@pytest.fixture(scope="module")
def independent(cassie, folder):
    """The plant with all four patterns (and 1 mm longer rods), its map and the backend."""
    xml, toml = plant_files(cassie, folder, INDEPENDENT, "independent", check={"position": 0.003})
    with backends.make("mujoco", cassie, plant=xml, plant_map=toml) as sim:
        yield xml, toml, sim


# ---------------------------------------------------------------- 1. the base
@pytest.mark.parametrize("base", BASES)
def test_base_joint_forms_fit_and_reset_exactly(cassie, folder, base):
    xml, toml = plant_files(cassie, folder, Pattern(base=base), base.replace("+", "-"))
    with backends.make("mujoco", cassie, plant=xml, plant_map=toml) as sim:
        rep = sim.fit_report
        print(f"\n{base}:\n" + rep.format())
        assert sim.base.kind == base
        assert rep.ok, rep.problems
        assert rep.fk_position[1] < 1e-9 and rep.fk_angle[1] < 1e-9 and rep.velocity[1] < 1e-4
        rng = np.random.default_rng(5)
        q = cassie.random_configuration(rng)
        q[:3] += [0.4, -0.3, 0.2]
        v = np.zeros(cassie.model.nv)
        v[:6] = rng.normal(0.0, 0.5, 6)           # base velocity only: the joints' rates stay loop-consistent
        sim.reset(q, v)
        s = sim.state()
        assert np.abs(pin.difference(cassie.model, q, s.q)[:6]).max() < 1e-9
        assert np.abs(s.v[:6] - v[:6]).max() < 1e-9
        for _ in range(20):                       # and it simulates: falling freely, the base velocity changes
            sim.step(np.zeros(cassie.nu))
        s1 = sim.state()
        r0, r1 = pin.XYZQUATToSE3(s.q[:7]).rotation, pin.XYZQUATToSE3(s1.q[:7]).rotation
        assert (r1 @ s1.v[:3] - r0 @ s.v[:3])[2] == pytest.approx(-9.81 * 0.02, rel=0.1)


def test_a_base_of_another_form_is_refused_naming_its_joints(cassie, folder):
    xml, toml = plant_files(cassie, folder, Pattern(base="slides+ball"), "bad-base")
    text = Path(xml).read_text().replace('name="base-ball" type="ball"', 'name="base-ball" type="hinge" axis="0 0 1"')
    Path(xml).write_text(text)
    with pytest.raises(ValueError, match=r"three slides \+ a ball.*base-ball \(hinge\)"):
        backends.check_plant_files(xml, toml, "mujoco")


# ---------------------------------------------------------------- 2 and 4. one unnamed sole, 2 cm shorter
def test_one_capsule_sole_serves_toe_and_heel(cassie, independent):
    _, _, sim = independent
    rep = sim.fit_report
    assert rep.ok, rep.problems
    for c in cassie.contacts:                     # the sole's ends are 1 cm short of the model's points
        assert rep.contact_by_point[c.name] == pytest.approx(2.75e-3, abs=0.1e-3)
    assert sum("mm off its plant geoms' surface" in d for d in rep.model_differences) == 4
    assert rep.contact_load > 0.999
    # standing: floor contacts of each capsule go to both of its foot's points
    sim.reset()
    for _ in range(20):
        sim.step(np.zeros(cassie.nu))
    contacts = sim.contacts()
    assert all(contacts[c.name].active for c in cassie.contacts), {n: c.normal_force for n, c in contacts.items()}
    for fc in sim.floor_contacts():
        pts = [c for c in cassie.contacts if c.body == fc.body]
        assert fc.point in [c.name for c in pts]
    sim.reset()


def test_the_contact_tolerance_is_the_maps(cassie, folder):
    pattern = Pattern(sole=True, sole_shorter=0.02)
    xml, toml = plant_files(cassie, folder, pattern, "strict-sole", check={"contact_position": 0.002})
    with pytest.raises(ValueError, match=r"contact point '.*' is 0.0027\d* m off .*contact_position 0.002"):
        backends.make("mujoco", cassie, plant=xml, plant_map=toml)


def test_named_geoms_may_share_a_sole_within_one_foot(cassie, folder):
    pattern = Pattern(sole=True)
    xml, _ = plant_files(cassie, folder, pattern, "named-sole")
    text = Path(xml).read_text()
    for side in ("left", "right"):                # name the capsules, then list each for toe and heel
        text = text.replace('<geom type="capsule"', f'<geom name="{side}-sole" type="capsule"', 1)
    Path(xml).write_text(text)
    toml = Path(folder) / "named-sole.toml"
    lines = [ln for ln in identity_map(cassie, pattern).splitlines() if "{ body" not in ln]
    lines += [f'"{c.name}" = ["{c.foot}-sole"]' for c in cassie.contacts]
    toml.write_text("\n".join(lines) + "\n")
    with backends.make("mujoco", cassie, plant=xml, plant_map=str(toml)) as sim:
        assert sim.fit_report.ok and sim.fit_report.contact_surface[1] < 1e-6


# ---------------------------------------------------------------- 3. same-named bodies with other frames
def test_rehung_rods_are_refused_unless_skipped(cassie, folder):
    pattern = Pattern(rehang_rods=True)
    xml, toml = plant_files(cassie, folder, pattern, "rods-kept", skip_rods=False)
    with pytest.raises(ValueError) as err:
        backends.make("mujoco", cassie, plant=xml, plant_map=toml)
    first = str(err.value).split("\n")[1]
    assert "achilles-rod" in first and "skip_bodies" in first
    residual = float(first.split(":")[1].split()[0])
    assert 0.4 < residual < 0.6
    xml, toml = plant_files(cassie, folder, pattern, "rods-skipped")
    with backends.make("mujoco", cassie, plant=xml, plant_map=toml) as sim:
        rep = sim.fit_report
        assert rep.ok and sorted(rep.skipped_bodies) == sorted(RODS)
        assert not set(RODS) & set(rep.matched_bodies)
        assert "skipped left-achilles-rod" in rep.format() or "skipped right-achilles-rod" in rep.format()


# ---------------------------------------------------------------- the plant's own loops at reset
def test_reset_closes_the_plants_own_loops(cassie, independent, caplog):
    xml, toml, sim = independent
    assert sim.fit_report.reset_loop <= 1e-6
    rng = np.random.default_rng(11)
    for q in (cassie.q_stand, cassie.random_configuration(rng)):
        with caplog.at_level(logging.WARNING, logger="backends.user_plant"):
            sim.reset(q)
        assert sim.reset_loop_residual <= 1e-6
        # the 1 mm longer rods: the passive joints moved from the controller's values to close them
        s = sim.state()
        passive = [cassie.joint_q_index(j) for j in cassie.passive_joints]
        moved = np.abs(s.q[passive] - q[passive]).max()
        assert 1e-4 < moved < 0.05
        # with the passive joints at the controller's values, the plant's loops are open by ~mm
        d = sim.data
        saved = d.qpos.copy()
        d.qpos[sim._soft_q] = sim._sign[sim._soft] * (q[sim._c_q[sim._soft]] - sim._offset[sim._soft])
        assert sim._closer.residual() > 3e-4
        d.qpos[:] = saved
    assert "left open" not in caplog.text
    sim.reset()


def test_a_loop_geometry_difference_is_reported_not_refused(cassie, folder):
    """Achilles joints estimated, the rest measured, the plant's rods 1 mm longer: the controller's
    loops cannot close exactly on the plant's measured joints (a model difference below `loop`)."""
    achilles = tuple(j for j in cassie.passive_joints if "achilles" in j)
    pattern = Pattern(rod_longer=0.001)
    xml, toml = plant_files(cassie, folder, pattern, "rods-longer", unmapped=achilles)
    with backends.make("mujoco", cassie, plant=xml, plant_map=toml) as sim:
        rep = sim.fit_report
        assert rep.ok, rep.problems
        assert 2e-4 < rep.loop < 2e-3 and rep.reset_loop <= 1e-6
        assert any("controller's loops close to" in d for d in rep.model_differences), rep.model_differences
    xml, toml = plant_files(cassie, folder, pattern, "rods-longer-strict", unmapped=achilles, check={"loop": 1e-4})
    with pytest.raises(ValueError, match=r"loop residual of the estimated joints"):
        backends.make("mujoco", cassie, plant=xml, plant_map=toml)


# ---------------------------------------------------------------- the command line
def run_example(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_plant_example_checks_and_calibrates(cassie, independent, tmp_path):
    xml, toml, _ = independent
    res = run_example("examples/plant.py", "check", xml, toml)
    assert res.returncode == 0, res.stderr
    assert "OK" in res.stdout and "skipped" in res.stdout and "model difference" in res.stdout
    # calibrate a map with wrong signs and offsets back to the plant's
    bad = Path(toml).read_text().replace('"left-knee-op" = "left-knee-op"',
                                         '"left-knee-op" = { plant = "left-knee-op", sign = -1, offset = 0.3 }')
    bad_path = tmp_path / "bad.toml"
    bad_path.write_text(bad)
    out = tmp_path / "calibrated.toml"
    res = run_example("examples/plant.py", "calibrate", xml, str(bad_path), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "left-knee-op" in res.stdout
    fixed = backends.plant_map.load_plant_map(out)
    assert fixed.joints["left-knee-op"].sign == 1.0 and abs(fixed.joints["left-knee-op"].offset) < 1e-6
    assert fixed.contact_bodies and fixed.skip_bodies == tuple(RODS)       # the rest of the map is kept
    # a bad map: exit 2, one line naming the file, the entry and the value
    broken = tmp_path / "broken.toml"
    broken.write_text(bad.replace('{ body = "left-foot" }', '{ body = "left-fot" }', 1))
    res = run_example("examples/plant.py", "check", xml, str(broken))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "broken.toml" in res.stderr and "contacts.left-toe.body" in res.stderr and "'left-fot'" in res.stderr


def test_walk_refuses_a_bad_map_before_the_run_folder(independent, tmp_path):
    xml, toml, _ = independent
    broken = tmp_path / "broken.toml"
    broken.write_text(Path(toml).read_text().replace('position = 0.003', 'position = -1'))
    out = tmp_path / "run"
    res = run_example("examples/walk.py", "--plant", xml, "--plant-map", str(broken), "--out", str(out))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "check.position" in res.stderr and "-1" in res.stderr
    assert not out.exists()


@pytest.mark.slow
def test_walk_on_the_independent_plant(independent, tmp_path):
    """`examples/walk.py --plant FILE --plant-map MAP`: the controller walks the patterned plant."""
    xml, toml, _ = independent
    out = tmp_path / "walk"
    res = run_example("examples/walk.py", "--plant", xml, "--plant-map", toml, "--controller", "adaptive-state",
                      "--duration", "4", "--no-plot", "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    assert "left open" not in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    print(f"\nwalk on the independent plant: status {summary['status']}, fell {summary['fell']}, "
          f"steps {summary['steps']}, reset loop residual {summary['plant_reset_loop_residual_m']:.2e} m")
    assert summary["status"] == "completed" and not summary["fell"] and summary["steps"] >= 6
    assert summary["plant_reset_loop_residual_m"] <= 1e-6


# ---------------------------------------------------------------- PyBullet: a URDF plant with [loops]
URDF_FLIPPED = ("left-knee-op", "right-tarsus-spring-joint")


@pytest.fixture(scope="module")
def urdf_plant(cassie, folder):
    from plant_patterns import write_urdf_plant

    return write_urdf_plant(cassie, folder, "urdf-plant", flipped=URDF_FLIPPED)


def test_pybullet_urdf_plant_with_loops_fits_and_stands(cassie, urdf_plant):
    wbc = pytest.importorskip("wbc")
    urdf, toml = urdf_plant
    backends.check_plant_files(urdf, toml, "pybullet", robot="cassie")
    with backends.make("pybullet", cassie, plant=urdf, plant_map=toml) as sim:
        rep = sim.fit_report
        print("\npybullet URDF plant:\n" + rep.format())
        assert rep.ok, rep.problems
        assert len(rep.matched_bodies) == 4 and rep.fk_position[1] < 1e-6 and rep.fk_angle[1] < 1e-6
        assert rep.contact_surface[1] < 1e-6 and rep.com < 1e-6 and rep.reset_loop <= 1e-6 and rep.loop < 1e-5
        assert rep.axis_by_joint["left-knee-op"] < 1e-9       # the flipped axis, undone by the map's sign
        assert len(sim.loop_constraints) == len(cassie.loops)
        rng = np.random.default_rng(2)
        q = cassie.random_configuration(rng)
        sim.reset(q)
        assert sim.reset_loop_residual <= 1e-6
        assert np.abs(pin.difference(cassie.model, q, sim.state().q)).max() < 1e-6
        ctrl = wbc.WholeBodyController(cassie)
        q0 = ctrl.equilibrium_configuration(cassie.q_stand)
        sim.reset(q0)
        ctrl.reset_references(q0)
        worst = 0.0
        for _ in range(500):
            s = sim.measured_state()
            sim.step(ctrl.compute(s.q, s.v).tau)
            worst = max(worst, abs(s.q[2] - q0[2]))
        assert worst < 0.03
        assert {fc.point for fc in sim.floor_contacts()} <= {c.name for c in cassie.contacts} | {None}


def test_pybullet_urdf_plant_needs_its_loops(cassie, urdf_plant, tmp_path):
    urdf, toml = urdf_plant
    text = Path(toml).read_text()
    no_loops = tmp_path / "no-loops.toml"
    no_loops.write_text(text[:text.index("[loops]")])
    with pytest.raises(ValueError, match=r"no-loops.toml: \[loops\]: missing"):
        backends.check_plant_files(urdf, str(no_loops), "pybullet", robot="cassie")
    bad_link = tmp_path / "bad-link.toml"
    bad_link.write_text(text.replace('body2 = "P_left-hip-pitch"', 'body2 = "P_left-hip-pich"'))
    with pytest.raises(ValueError, match=r"loops\.left-pitch-rod-joint\.body2: plant link 'P_left-hip-pich'"):
        backends.make("pybullet", cassie, plant=urdf, plant_map=str(bad_link))
