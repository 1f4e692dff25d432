"""Bad input raises ValueError naming the bad value; the package imports nothing of ours."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planners import (
    CONTROLLER_NAMES,
    Bezier,
    EstimatorConfig,
    GaitTiming,
    HLIPModel,
    ProjectionEstimator,
    S2SModel,
    Stance,
    StepLimits,
    Stepping3D,
    SteppingConfig,
    StepTrajectories,
    make_stepping_controller,
)


@pytest.mark.parametrize("kwargs, match", [
    (dict(z0=0.0, t_ssp=0.3), "z0"),
    (dict(z0=-0.75, t_ssp=0.3), "z0"),
    (dict(z0=0.75, t_ssp=0.0), "t_ssp"),
    (dict(z0=0.75, t_ssp=-0.3), "t_ssp"),
    (dict(z0=0.75, t_ssp=0.3, t_dsp=-0.1), "t_dsp"),
    (dict(z0=float("nan"), t_ssp=0.3), "z0"),
    (dict(z0="tall", t_ssp=0.3), "z0"),
    (dict(z0=0.75, t_ssp=0.3, g=0.0), "g"),
])
def test_hlip_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HLIPModel(**kwargs)


def test_unknown_controller_lists_valid_names():
    config = SteppingConfig(HLIPModel(0.75, 0.3))
    with pytest.raises(ValueError) as info:
        make_stepping_controller("mpc", config)
    message = str(info.value)
    assert "'mpc'" in message and all(name in message for name in CONTROLLER_NAMES)
    with pytest.raises(ValueError, match="valid names"):
        Stepping3D(("hlip", "adaptive"))
    assert CONTROLLER_NAMES == ("hlip", "adaptive-state", "adaptive-output")


def test_wrong_array_shapes():
    hlip = HLIPModel(0.75, 0.3)
    ctrl = make_stepping_controller("adaptive-state", SteppingConfig(hlip))
    with pytest.raises(ValueError, match=r"x must have shape \(2,\), got shape \(3,\)"):
        ctrl.step_size(np.zeros(3), "left", 0.5)
    with pytest.raises(ValueError, match="x_pre"):
        ctrl.on_impact(np.zeros((2, 1)), 0.1)
    with pytest.raises(ValueError, match="x must be finite"):
        ctrl.step_size([np.nan, 0.0], "left", 0.5)
    with pytest.raises(ValueError, match="v_des"):
        ctrl.step_size(np.zeros(2), "left", float("inf"))
    with pytest.raises(ValueError, match="u_cmd"):
        ctrl.on_impact(np.zeros(2), None)
    with pytest.raises(ValueError, match="A must have shape"):
        S2SModel(np.eye(3), np.zeros(2))
    with pytest.raises(ValueError, match="theta must have shape"):
        S2SModel.from_theta(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="phi"):
        ProjectionEstimator(np.zeros((4, 2))).update(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="z must have shape"):
        ProjectionEstimator(np.zeros((4, 2))).update(np.ones(4), np.zeros(3))
    with pytest.raises(ValueError, match="gamma"):
        ProjectionEstimator(np.zeros((4, 2)), EstimatorConfig(gamma=np.eye(3)))
    with pytest.raises(ValueError, match="x must have shape"):
        hlip.predict_pre_impact(np.zeros(4), 0.1)
    with pytest.raises(ValueError, match="v_des"):
        Stepping3D().step_size(np.zeros(2), np.zeros(2), "left", (0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="start and target"):
        StepTrajectories().swing_horizontal(0.5, np.zeros(2), np.zeros(3), 0.3)


def test_bad_configuration_values():
    hlip = HLIPModel(0.75, 0.3)
    with pytest.raises(ValueError, match="orbit"):
        SteppingConfig(hlip, orbit="P3")
    with pytest.raises(ValueError, match="gain"):
        SteppingConfig(hlip, gain="pole-placement")
    with pytest.raises(ValueError, match="hlip"):
        SteppingConfig(hlip=(0.75, 0.3))
    with pytest.raises(ValueError, match="step_width"):
        SteppingConfig(hlip, step_width=-0.1)
    with pytest.raises(ValueError, match="method"):
        EstimatorConfig(method="kalman")
    with pytest.raises(ValueError, match="forgetting"):
        EstimatorConfig(method="rls", forgetting=1.5)
    with pytest.raises(ValueError, match="gamma"):
        EstimatorConfig(gamma=-0.2)
    with pytest.raises(ValueError, match="dead_zone"):
        EstimatorConfig(dead_zone=-0.01)
    with pytest.raises(ValueError, match="error_clip"):
        EstimatorConfig(error_clip=0.0)
    with pytest.raises(ValueError, match="lateral_min"):
        StepLimits(lateral_min=0.7, lateral_max=0.6)
    with pytest.raises(ValueError, match="t_ssp"):
        GaitTiming(t_ssp=0.0)
    with pytest.raises(ValueError, match="t_dsp"):
        GaitTiming(t_ssp=0.3, t_dsp=-0.05)
    with pytest.raises(ValueError, match="duration"):
        Bezier([0.0, 1.0]).evaluate(0.5, duration=0.0)
    with pytest.raises(ValueError, match="coeffs"):
        Bezier([1.0])
    with pytest.raises(ValueError, match="z0"):
        StepTrajectories().com_height(0.5, 0.7, -0.75, 0.3)
    with pytest.raises(ValueError, match="stance"):
        Stance.parse("middle")
    with pytest.raises(ValueError, match="stance"):
        make_stepping_controller("hlip", SteppingConfig(hlip)).step_size(np.zeros(2), "middle", 0.0)


def test_package_imports_nothing_of_ours():
    code = ("import sys, planners; "
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('robots', 'wbc', 'backends', 'examples', 'pinocchio', 'mujoco', 'pybullet', 'proxsuite')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parents[1])
    assert result.returncode == 0, result.stdout + result.stderr
