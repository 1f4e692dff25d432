"""The Go2 trots: the diagonal pairs as the two virtual legs of the S2S stepping (walking.trot)."""

import numpy as np
import pytest
from example_runs import run_example

import planners
import robots
from walking import (TrottingConfig, TrottingController, WalkingConfig, WalkingController, diagonal_pairs,
                     make_walking_controller)
from walking.gaits import walking_config


@pytest.fixture(scope="module")
def go2():
    return robots.load("go2")


def test_diagonal_pairs_and_virtual_feet_from_the_model(go2):
    trot = TrottingController(go2, walking_config("go2"))
    assert trot.pairs == {"left": ("FL", "RR"), "right": ("FR", "RL")}
    trot.cache.update(go2.q_stand, np.zeros(go2.model.nv))
    assert diagonal_pairs(go2, trot.cache) == (("FL", "RR"), ("FR", "RL"))
    # both virtual feet lie on the centre line, under the standing COM (within 1 cm)
    for leg in ("left", "right"):
        mid = trot.pivot_position(leg)
        assert abs(mid[1]) < 1e-9 and abs(mid[0] - trot.cache.com[0]) < 0.01, mid
    # each foot's offset from its pair's midpoint: the pair's two offsets are opposite
    assert np.allclose(trot.geometry.offset["FL"], -trot.geometry.offset["RR"]) and trot.geometry.offset["FL"][1] > 0.1
    # both axes are P1 orbits (one lateral model for both virtual legs)
    assert trot.stepping.lateral.config.orbit == "P1" and trot.stepping.sagittal.config.orbit == "P1"


def test_the_config_picks_the_controller(go2):
    cfg = walking_config("go2", controller="hlip")
    assert isinstance(cfg, TrottingConfig) and cfg.t_ssp == 0.2 and cfg.z0 == 0.30 and cfg.controller == "hlip"
    assert isinstance(make_walking_controller(go2, cfg), TrottingController)
    assert type(walking_config("cassie")) is WalkingConfig
    with pytest.raises(ValueError, match="four feet"):
        make_walking_controller(robots.load("cassie"), TrottingConfig())
    assert isinstance(make_walking_controller(robots.load("cassie"), WalkingConfig()), WalkingController)


def test_bad_trotting_options_name_the_value():
    with pytest.raises(ValueError, match="pivot_weight"):
        TrottingConfig(pivot_weight=float("nan"))
    with pytest.raises(ValueError, match="pairs"):
        TrottingConfig(pairs=(("FL", "RR"), ("FL", "RL")))
    with pytest.raises(ValueError, match="lateral_orbit"):
        planners.Stepping3DConfig(lateral_orbit="P3")


@pytest.mark.slow
def test_go2_trots_forward_mujoco(tmp_path):
    """The issue's check, shortened (about 25 s): stand 1 s, then 0.5 m/s for 5 s."""
    summary = run_example("walk", tmp_path / "run", "--robot", "go2", "--controller", "adaptive-state",
                          "--profile", "0:0:1,0.5:0:5", "--no-plot")
    assert not summary["fell"] and summary["qp_failures"] == 0
    pl = summary["plateaus"][-1]
    assert pl["measured"] is not None, summary["plateaus"]
    assert max(abs(e) for e in pl["error"]) < 0.1, pl
    q = summary["quality"]
    assert q["pelvis_roll_max_deg"] < 3.0 and q["pelvis_pitch_max_deg"] < 3.0, q
    assert q["com_height_error_max_m"] < 0.03, q
