"""The configurations of the walking gaits: :class:`WalkingConfig` (a biped's step cycle and
options), :class:`TrottingConfig` (a four-footed robot's trot: its diagonal pairs as two virtual
legs), and the QP gains each gait starts from (:func:`walking_wbc_config`,
:func:`trotting_wbc_config`). Numbers only: nothing here needs a robot model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import planners
from robots.validation import is_number
from wbc.controller import Gains, WbcConfig

from .terrain import GroundSlopeConfig


def walking_wbc_config() -> WbcConfig:
    """QP gains for walking (COM height only: the horizontal COM is left to foot placement).

    Measured on Cassie, MuJoCo, E1 adaptive-state (quality over t >= 3 s, see harness.quality;
    the hip-yaw outputs on, the base and swing-foot yaw rows off as :class:`WalkingController`
    sets them):

    * COM weight 30 (10 before): the COM height is the output the S2S model assumes constant;
      at 10 the QP let it sit 0.7-1.2 cm above z0 (error RMS 1.2 cm); at 30, 0.5 cm; at 100,
      0.24 cm, but the pelvis pitched more (2.4 deg against 1.6).
    * Base orientation Kp 300 / Kd 35 (100 / 15 before): the pelvis roll and pitch the QP
      achieves in acceleration are lost to the leg springs the controller's model holds rigid;
      stiffer feedback halves them (roll max 4.2 -> 2.3 deg, pitch max 3.6 -> 1.6 deg). Raising
      the weight instead (5 -> 20) changed nothing measurable: the task was met in the QP.
    * Model damping x 0.5 (the low end of a randomized plant's joint damping, issue #31): a
      QP that counts on the model's damping when the plant's joints have less fell at the start
      of fresh randomized plants (H-LIP, start of E1, 5 s: 7 of 24 with x 1, 0 of 24 with x 0.5,
      x 0.75 left 4 of 13 fallers falling). Its cost on the nominal plant (E1, adaptive-state):
      COM height error RMS 0.47 -> 0.78 cm, max 1.26 -> 2.23 cm, stance slip p95 0.14 -> 0.66 cm.
    """
    return WbcConfig(com=Gains(60.0, 12.0, 30.0), base_orientation=Gains(300.0, 35.0, 5.0), contact_kd=100.0,
                     swing_foot=Gains(300.0, 35.0, 10.0), swing_foot_orientation=Gains(50.0, 10.0, (0.05, 1.0, 0.05)),
                     posture=Gains(50.0, 10.0, 0.02), leg_yaw=Gains(200.0, 25.0, 0.2),  # weights: see WalkingConfig
                     model_damping_scale=0.5)


@dataclass
class WalkingConfig:
    """Gait parameters (paper defaults: T = 0.3 s, z0 = 0.75 m) and controller options."""

    controller: str = "adaptive-state"
    z0: float = 0.75
    t_ssp: float = 0.3
    step_width: float = 0.3
    step_limits: planners.StepLimits = field(default_factory=planners.StepLimits)
    # Stepping feedback: LQR (Q = I, R = 10) or "deadbeat"; both walk E1 (README).
    gain: str = "lqr"
    z_max: float = 0.2
    z_neg: float = -0.01
    gamma: float = 0.2
    # Optional dead zone on the S2S prediction error of state tracking (p in m, v in m/s).
    # Zero by default, as in the paper: with the impact time measured, the estimate stays put
    # without one; a dead zone leaves a velocity bias of about its size (0.05 m/s -> -0.08 m/s
    # at 1 m/s in MuJoCo). Output tracking never uses one.
    dead_zone: tuple[float, float] = (0.0, 0.0)
    estimator: planners.EstimatorConfig | None = None  # overrides gamma and dead_zone (e.g. RLS)
    # Horizon of the pre-impact prediction: "nominal" (T, as in the paper) or "measured"
    # (the average single-support duration of the last steps; see ImpactTimeEstimator).
    impact_time: str = "measured"
    # Adaptive controllers: predict the pre-impact state about the pivot the learned S2S offset
    # stands for (planners.SteppingController.pivot_shift: a steady force or a misplaced COM
    # is a pivot shift), not about the stance pivot as H-LIP does. False: the paper's H-LIP
    # prediction for every controller.
    predict_with_offset: bool = True
    # Bias (heading frame, m/s) added to the COM velocity of the S2S state: the paper's
    # "biased estimation" experiment (E4) adds +0.4 m/s forward to what the stepping sees.
    s2s_velocity_bias: tuple[float, float] = (0.0, 0.0)
    touchdown_force: float = 20.0
    min_impact_phase: float = 0.5
    # A step ends at the swing foot's touchdown, early or late (the swing foot keeps going down
    # past T); without one it ends at this phase (1: the stance switches at T whatever the foot
    # does, and a late foot is dropped on).
    max_step_phase: float = 1.5
    # Origin of the S2S position: "pivot", the point of the stance sole under the zero-torque
    # ankle (where the ground force acts when the ankle is passive), or "sole", the sole centre.
    s2s_origin: str = "pivot"
    learn_on_predicted_state: bool = True
    # Past this phase the planned step is held: a target still moving at touchdown is chased
    # with a lag, and the foot lands wider than planned (1: re-plan until touchdown).
    step_freeze_phase: float = 0.6
    # Swing foot orientation: "level" (heading only) or "stance" (parallel to the stance foot,
    # the paper's choice on slopes).
    swing_orientation: str = "level"
    # Hip-yaw outputs (the paper's stance and swing hip yaw): the stance leg's turns the base to
    # the heading, the swing leg's turns the swing foot to it; references stay this far (rad)
    # inside the joint range, so a yaw error never pins a hip at its limit.
    yaw_limit_margin: float = 0.05
    # their weights in the QP (the task's gains come from wbc.leg_yaw)
    stance_yaw_weight: float = 0.2
    swing_yaw_weight: float = 0.5
    # The hip-yaw outputs replace the yaw rows of the base and swing-foot orientation tasks
    # (see walking.biped.BipedGeometry.orientation_weights); False keeps both on each yaw.
    hip_yaw_owns_yaw: bool = True
    zero_stance_ankle_torque: bool = True
    first_stance: str = "left"
    settle_time: float = 0.5
    launch_time: float = 1.0
    launch_offset: float = 0.06  # m: COM outside the stance sole at lift-off (half the orbit's 0.15)
    # The ground's slope estimated from the footholds (walking.terrain.GroundSlope): the swing
    # foot's height is taken above the sloped ground under it, so that it ends at the ground
    # where it lands (None: level ground assumed; on level footholds the estimate is 0 and the
    # walk is unchanged).
    ground_slope: GroundSlopeConfig | None = field(default_factory=GroundSlopeConfig)
    # The COM height held z0 above the estimated sloped ground under the COM (not above the
    # stance sole): False, the default (see the commit measuring it).
    com_height_over_slope: bool = False
    # Safeguards of the adaptive laws (planners.Safeguards; Safeguards.off(): the paper's laws).
    safeguards: planners.Safeguards = field(default_factory=planners.Safeguards)
    wbc: WbcConfig = field(default_factory=walking_wbc_config)
    # Weight of the horizontal COM rows while stepping, whose reference is the LIP acceleration
    # about the stance pivot, g / z0 (c - p), without feedback: it asks the QP to keep the centre
    # of pressure of a flat stance foot at the pivot the S2S state is measured from (the H-LIP's
    # point foot). 0: the rows off, the horizontal COM left to foot placement (a line or point
    # foot has no centre of pressure to place). A trot's default is its own (TrottingConfig).
    pivot_weight: float = 0.0
    # Load transfer at a touchdown, s: for this long after it, the leg that stood the last step
    # stays a contact of the QP with its normal force bounded by (1 - t / transfer_time) m g
    # (lower bound 0) and its swing tasks off, so that the QP does not ask the new stance foot at
    # once for ankle torques sized for the whole weight it does not carry yet. Inside the step's
    # time (the clock and T are unchanged). 0: the stance switches at the touchdown (the paper).
    transfer_time: float = 0.0
    # The body the walking quality reports as the torso (harness.quality: torso roll and pitch);
    # None: the base. Not a task: the QP's torso task, if any, is wbc.torso_frame.
    torso_frame: str | None = None

    def __post_init__(self) -> None:
        for name in ("z0", "t_ssp"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("launch_time", "settle_time"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.swing_orientation not in ("level", "stance"):
            raise ValueError(f"swing_orientation must be 'level' or 'stance', got {self.swing_orientation!r}")
        if self.s2s_origin not in ("pivot", "sole"):
            raise ValueError(f"s2s_origin must be 'pivot' or 'sole', got {self.s2s_origin!r}")
        if not self.max_step_phase >= 1.0:
            raise ValueError(f"max_step_phase must be >= 1, got {self.max_step_phase!r}")
        if self.impact_time not in ("nominal", "measured"):
            raise ValueError(f"impact_time must be 'nominal' or 'measured', got {self.impact_time!r}")
        if self.controller not in planners.CONTROLLER_NAMES:
            raise ValueError(f"unknown stepping controller {self.controller!r}; "
                             f"choose one of {list(planners.CONTROLLER_NAMES)}")
        self._check_numbers()

    def _check_numbers(self) -> None:
        """Every number finite and in its range (a NaN would otherwise surface minutes into a run)."""
        ranges = {  # name: (lower bound, lower bound included)
            "z0": (0.0, False), "t_ssp": (0.0, False), "gamma": (0.0, False), "z_max": (0.0, False),
            "step_width": (0.0, True), "touchdown_force": (0.0, True), "min_impact_phase": (0.0, False),
            "max_step_phase": (1.0, True), "step_freeze_phase": (0.0, True), "yaw_limit_margin": (0.0, True),
            "stance_yaw_weight": (0.0, True), "swing_yaw_weight": (0.0, True),
            "settle_time": (0.0, True), "launch_time": (0.0, True), "z_neg": (None, True), "launch_offset": (None, True),
            "pivot_weight": (0.0, True), "transfer_time": (0.0, True),
        }
        for name, (low, closed) in ranges.items():
            value = getattr(self, name)
            if not is_number(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            if low is not None and (value < low or (value == low and not closed)):
                raise ValueError(f"{name} must be {'>=' if closed else '>'} {low:g}, got {value!r}")
        if self.min_impact_phase > 1.0:
            raise ValueError(f"min_impact_phase must be <= 1, got {self.min_impact_phase!r}")
        for name, nonneg in (("dead_zone", True), ("s2s_velocity_bias", False)):
            value = getattr(self, name)
            if len(value) != 2 or not all(is_number(x) and (x >= 0 or not nonneg) for x in value):
                raise ValueError(f"{name} must be 2 finite numbers{' >= 0' if nonneg else ''}, got {value!r}")
        if self.gain not in ("lqr", "deadbeat"):
            raise ValueError(f"gain must be 'lqr' or 'deadbeat', got {self.gain!r}")
        if self.first_stance not in ("left", "right"):
            raise ValueError(f"first_stance must be 'left' or 'right', got {self.first_stance!r}")


def trotting_wbc_config() -> WbcConfig:
    """QP gains for trotting: :func:`walking_wbc_config` with stiffer swing-foot
    and COM feedback.

    Measured on the Go2, MuJoCo, adaptive-state, ``--profile 0:0:4,0.5:0:8``:

    * swing foot Kp 1000 / Kd 63 (300 / 35 before): the 0.2 s swing of a light leg lagged, the
      feet landed 2 cm short of the target and the 0.5 m/s plateau was -0.100 m/s off (with
      1000 / 63: landing error 0.7 cm, -0.029 m/s);
    * COM Kp 600 / Kd 49 (60 / 12 before): the COM sat 1.0 cm above z0 (the QP's own model
      too; standing, 6 mm above its reference), at 240 / 31 0.43 cm, at 600 / 49 0.15 cm RMS
      (max 0.83 cm; PyBullet 0.12 / 0.20 cm); the velocities moved by less than 0.003 m/s.
    """
    cfg = walking_wbc_config()
    cfg.swing_foot = Gains(SWING_KP, SWING_KD, 10.0)
    cfg.com = Gains(COM_KP, COM_KD, cfg.com.weight)
    return cfg


SWING_KP, SWING_KD = 1000.0, 63.0
COM_KP, COM_KD = 600.0, 49.0


@dataclass
class TrottingConfig(WalkingConfig):
    """A trot's gait and options: every :class:`WalkingConfig` field (``step_width`` and the
    hip-yaw and ankle options have no effect), and:

    Attributes:
        pairs: the feet of the virtual legs ``((a, b), (c, d))``: the first is the stance
            ``"left"`` (the pair with the front-left foot when derived), None: the diagonals
            derived from the standing pose.
    """

    pairs: tuple[tuple[str, str], tuple[str, str]] | None = None
    # Weight of the horizontal COM rows, whose reference is the LIP acceleration about the virtual
    # stance foot, g / z0 (c - p), without feedback: two point feet on a diagonal let the QP put
    # the centre of pressure anywhere between them, and this puts it at their midpoint, the
    # pivot the S2S state is measured from (0: the rows off, as for a biped).
    pivot_weight: float = 10.0
    wbc: WbcConfig = field(default_factory=trotting_wbc_config)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.pivot_weight) and self.pivot_weight >= 0):
            raise ValueError(f"pivot_weight must be a finite number >= 0, got {self.pivot_weight!r}")
        if self.pairs is not None:
            if len(self.pairs) != 2 or any(len(p) != 2 for p in self.pairs) \
                    or len({f for p in self.pairs for f in p}) != 4:
                raise ValueError(f"pairs must be two pairs of four distinct feet, got {self.pairs!r}")
