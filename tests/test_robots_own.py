"""Bring your own robot: RobotSpec / TOML specs, robots.from_urdf, and G1, Go2 (and Bolt's refusal) standing.

The standing runs go through ``examples/stand.py`` (a child process) with the real engines and the real QP.
"""

import copy

import numpy as np
import pytest
from example_runs import run_example, run_script

import robots
from robots import bolt, g1, go2
from robots.custom import description_from_urdf


def go2_toml(tmp_path, **edits) -> str:
    """A spec TOML of the Go2 (the same content as robots/go2.py), with ``edits`` appended verbatim."""
    lines = ['name = "go2toml"', f'urdf = "{go2.urdf_path()}"', 'base = "base"', 'visuals = "collision"',
             'leg_links = ["*_hip", "*_thigh", "*_calf", "*_foot"]']
    lines += [f"{k} = {v}" for k, v in edits.items()]
    for leg in go2.LEGS:
        lines += ["[[feet]]", f'name = "{leg}"', f'body = "{leg}_foot"', f"points = [[0.0, 0.0, {-go2.FOOT_BOTTOM}]]",
                  f"radius = {go2.FOOT_RADIUS}"]
    lines += ["[stand]", f"height = {go2.STAND_HEIGHT}", "[stand.angles]"]
    lines += [f"{j} = {a}" for j, a in go2.STAND_ANGLES.items()]
    path = tmp_path / "go2.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


# ---------------------------------------------------------------------- the spec
def test_builtin_robots_are_specs_on_the_public_path():
    for module in (g1, bolt, go2):
        spec = module.spec()
        assert isinstance(spec, robots.RobotSpec)
        spec.validate()
    desc = bolt.build_description()
    assert [a.joint for a in desc.actuators] == ["FL_HAA", "FL_HFE", "FL_KFE", "FR_HAA", "FR_HFE", "FR_KFE"]
    assert {c.foot: c.body for c in desc.contacts} == {"left": "FL_LOWER_LEG", "right": "FR_LOWER_LEG"}  # massless foot merged
    np.testing.assert_allclose(desc.contacts[0].point, [0, 0.008, -0.2 - bolt.FOOT_RADIUS])
    desc = go2.build_description()
    assert len(desc.actuators) == 12 and sorted({c.foot for c in desc.contacts}) == ["FL", "FR", "RL", "RR"]
    assert all(g.mesh.endswith(".stl") for b in desc.bodies for g in b.visuals if g.kind == "mesh")  # no COLLADA


def test_toml_spec_equals_the_dataclass(tmp_path):
    spec, path, kind = robots.load_spec(go2_toml(tmp_path))
    assert kind == "urdf" and path == go2.urdf_path()
    a, b = description_from_urdf(path, spec), go2.build_description()
    assert [c.name.split("_")[0] for c in a.contacts] == [c.foot for c in b.contacts]
    np.testing.assert_allclose([c.point for c in a.contacts], [c.point for c in b.contacts])
    assert a.keyframe == b.keyframe and a.total_mass == b.total_mass


@pytest.mark.parametrize("mutate,field", [
    (lambda s: setattr(s.feet[1], "body", "FR_FOT"), "feet[1].body"),
    (lambda s: setattr(s, "base", "pelvis"), "base"),
    (lambda s: setattr(s.stand, "height", -0.3), "stand.height"),
    (lambda s: s.stand.angles.update(FL_ELBOW=0.2), "stand.angles.FL_ELBOW"),
    (lambda s: setattr(s.feet[0], "points", []), "feet[0].points"),
    (lambda s: setattr(s.feet[0], "up", (0.0, 0.0, 2.0)), "feet[0].up"),
    (lambda s: setattr(s, "actuated", ["*_HAA", "*_ANKLE"]), "actuated[1]"),
    (lambda s: setattr(s, "torque_limits", {"*": 0.0}), "torque_limits.*"),
    (lambda s: setattr(s, "visuals", "dae"), "visuals"),
    (lambda s: s.feet.append(copy.deepcopy(s.feet[0])), "feet[2].name"),
    (lambda s: setattr(s, "leg_links", ["*_THIGH"]), "leg_links[0]"),
])
def test_spec_errors_name_the_field(mutate, field):
    spec = bolt.spec()
    mutate(spec)
    with pytest.raises(robots.SpecError) as err:
        description_from_urdf(bolt.urdf_path(), spec)
    assert str(err.value).startswith(field + ":"), str(err.value)


def test_toml_errors_name_the_field(tmp_path):
    with pytest.raises(robots.SpecError, match=r"^stand\.heigth: unknown field"):
        robots.load_spec(_with(tmp_path, "[stand]", "[stand]\nheigth = 1"))
    with pytest.raises(robots.SpecError, match=r"^friction: expected a finite number"):
        robots.load_spec(go2_toml(tmp_path, friction='"high"'))
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\nbase = "b"\n')
    with pytest.raises(robots.SpecError, match=r"^urdf: name the robot file"):
        robots.load_spec(str(path))
    path.write_text("name = \n")
    with pytest.raises(robots.SpecError, match="not valid TOML"):
        robots.load_spec(str(path))


def _with(tmp_path, old: str, new: str) -> str:
    path = go2_toml(tmp_path)
    with open(path) as fh:
        text = fh.read()
    with open(path, "w") as fh:
        fh.write(text.replace(old, new, 1))
    return path


# ---------------------------------------------------------------------- standing
def run_stand(tmp_path, *args):
    return run_example("stand", tmp_path / "run", *args)


def check_quiet(summary, duration):
    assert not summary["fell"] and summary["sim_time_s"] == pytest.approx(duration)
    assert summary["max_height_error_m"] < 0.02 and summary["max_tilt_deg"] < 2.0
    assert summary["qp_solved_fraction"] >= 0.999


def test_spec_file_robot_stands_mujoco(tmp_path):
    check_quiet(run_stand(tmp_path, "--robot", go2_toml(tmp_path), "--duration", "1", "--no-plot"), 1.0)


def test_bolt_stand_refused_with_one_line():
    res = run_script("stand", "--robot", "bolt")
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "no support area" in err[0] and "walk.py --robot bolt" in err[0]


def test_bad_spec_file_refused_with_one_line(tmp_path):
    path = _with(tmp_path, 'body = "FR_foot"', 'body = "FR_fot"')
    res = run_script("stand", "--robot", path)
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "feet[1].body: no link 'FR_fot'" in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("robot,backend,duration", [("g1", "mujoco", "5"), ("g1", "pybullet", "2"),
                                                    ("go2", "mujoco", "5"), ("go2", "pybullet", "5")])
def test_robot_stands(shared_run, robot, backend, duration):
    """(The G1 on MuJoCo is the run tests/test_stand.py checks too: one run, tests/conftest.py.)
    The G1 in PyBullet (0.2x real time here) stands 2 s: on 5-s runs its height error reaches
    its maximum, 0.018 mm, by 0.75 s and stays there, the tilt's (0.0001 deg) at the start."""
    _, summary, _ = shared_run("stand", "--robot", robot, "--backend", backend, "--duration", duration, "--no-plot")
    check_quiet(summary, float(duration))


def test_from_mjcf_reads_back_a_generated_model():
    """robots.from_mjcf on the Go2's generated MJCF gives the same tree, motors, stance and mass matrix."""
    import pinocchio as pin

    ref = robots.load("go2")
    spec = go2.spec()
    spec.name, spec.visuals = "go2-from-mjcf", "none"
    for foot in spec.feet:  # the MJCF holds the contact spheres already: the spec's points replace them
        foot.drop_collision_spheres = True
    model = robots.from_mjcf(ref.mjcf_path, spec)
    assert [b.name for b in model.description.bodies] == [b.name for b in ref.description.bodies]
    assert model.actuated_joints == ref.actuated_joints
    np.testing.assert_allclose(model.torque_limit, ref.torque_limit)
    np.testing.assert_allclose(model.q_stand, ref.q_stand, atol=1e-9)
    q = ref.q_stand
    np.testing.assert_allclose(pin.crba(model.model, model.model.createData(), q),
                               pin.crba(ref.model, ref.model.createData(), q), atol=1e-12)
