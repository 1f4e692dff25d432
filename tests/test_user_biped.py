"""Your own biped walks from its spec (issue #26): the generated simple biped of
robots.simple_biped (no copied model files), its gait derived from the model
(walking.gaits.spec_gait), one-line errors for what walking needs and the spec lacks, and
Bolt's walk. The walks run examples/walk.py as a child process, real engines and QP."""

import pytest
from example_runs import run_example, run_in_process, run_script

from robots import simple_biped
from robots.spec import SpecError
from walking.gaits import gait, spec_gait, walking_config


@pytest.fixture(scope="module")
def biped(tmp_path_factory) -> str:
    return simple_biped.write(str(tmp_path_factory.mktemp("biped")))


def edited(tmp_path, biped: str, old: str, new: str) -> str:
    """A copy of the biped's spec (next to its URDF) with ``old`` replaced by ``new``."""
    text = open(biped).read()
    assert old in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new).replace('urdf = "simple_biped.urdf"', f'urdf = "{biped[:-5]}.urdf"'))
    return str(path)


def test_gait_derived_from_the_model(tmp_path, biped):
    g = spec_gait(biped)
    assert g.z0 == pytest.approx(0.9 * 0.3433, abs=0.001)  # 0.9 of the standing COM height
    # the spec's one [gait] value: the waist held outside the QP (its other way: the torso's task)
    assert g.config["wbc"]["held_joints"] == {"waist_pitch": (20.0, 0.5)} and "torso_frame" not in g.config
    other = spec_gait(edited(tmp_path, biped, 'held_joints = { "waist_pitch" = [20.0, 0.5] }', 'torso_frame = "torso"'))
    assert other.config["torso_frame"] == "torso" and not other.config["wbc"].get("held_joints")
    assert g.t_ssp == pytest.approx(0.20)  # lambda T = 1.14, rounded to 10 ms
    assert g.config["step_width"] == pytest.approx(0.16)  # 0.8 of the feet's 0.2 m
    assert g.config["step_limits"]["lateral_min"] == pytest.approx(0.05)
    assert g.config["zero_stance_ankle_torque"] is False  # point feet: no ankle
    assert g.config["wbc"]["swing_foot"][0] == pytest.approx(1000.0)
    cfg = walking_config(biped, controller="hlip")
    assert cfg.step_limits.sagittal_max == pytest.approx(1.1 * g.z0, abs=1e-3) and cfg.controller == "hlip"
    assert gait(biped) is gait(biped)  # derived once per file version


def test_gait_table_values_are_read(tmp_path, biped):
    path = edited(tmp_path, biped, "[gait]\n", "[gait]\nT = 0.25\nz0 = 0.28\nstep_limits = { lateral_min = 0.07 }\n")
    g = spec_gait(path)
    assert (g.t_ssp, g.z0, g.config["step_limits"]["lateral_min"]) == (0.25, 0.28, 0.07)


@pytest.mark.parametrize("old, new, message", [
    ('name = "right"', 'name = "rear"', "feet: walking needs two feet named 'left' and 'right'"),
    ("[gait]\n", "[gait]\nT = 3\n", "gait.T: must be in [0.1, 1] s"),
    ("[gait]\n", "[gait]\nstride = 0.3\n", "gait.stride: unknown field"),
    ('leg_links = ["*_thigh", "*_shank"]', 'leg_links = ["*_thigh", "*_shank"]\nactuated = ["*_hip_pitch", "*_knee"]',
     "actuated: foot 'left' is placed by 2 actuated joints"),
    ("_hip_pitch = 0.6", "_hip_pitch = 0.45", "stand: the COM stands"),
])
def test_what_walking_needs_is_a_one_line_error(tmp_path, biped, old, new, message):
    path = edited(tmp_path, biped, old, new)
    with pytest.raises(SpecError, match=message.replace("[", r"\[").replace("]", r"\]")):
        spec_gait(path)
    run = run_script if "rear" in new else run_in_process  # (the first case in a child, the others here)
    res = run("walk", "--robot", path, "--out", str(tmp_path / "run"))
    err = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(err) == 1 and message in err[0], res.stderr[-2000:]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_simple_biped_walks_from_its_spec(tmp_path, biped):
    s = run_example("walk", tmp_path / "run", "--robot", biped, "--profile", "0:0:2,0.2:0:4", "--no-plot")
    assert not s["fell"] and s["qp_failures"] == 0 and s["steps"] > 20
    assert max(abs(e) for e in s["plateaus"][-1]["error"]) < 0.1


@pytest.mark.slow
def test_bolt_walks_forward(tmp_path):
    s = run_example("walk", tmp_path / "run", "--robot", "bolt", "--profile", "0:0:2,0.2:0:4", "--seed", "3",
                    "--no-plot")
    assert not s["fell"] and s["qp_failures"] == 0
    assert max(abs(e) for e in s["plateaus"][-1]["error"]) < 0.1
