"""Trotting: a four-footed robot walked as a biped on two virtual legs (the diagonal pairs).

A trot alternates the stance between the two diagonal pairs of feet (front-left with
rear-right, front-right with rear-left). Each pair is one virtual leg whose virtual foot is
the midpoint of its two feet; the step cycle of :mod:`walking.cycle` then applies unchanged.
What differs from a biped (:class:`TrotGeometry`):

* S2S state of each horizontal axis: the COM relative to the stance pair's virtual foot, in
  the heading frame; the step ``u`` is the new virtual stance foot less the old one;
* both horizontal axes are P1 orbits (:attr:`planners.Stepping3DConfig.lateral_orbit`): the
  two virtual feet lie on the centre line, so there is no lateral step width to alternate;
* each swing foot follows the step's horizontal Bezier from its lift-off position to the
  virtual target plus its own offset from its pair's midpoint (the standing pose's, turned
  to the landing heading), and the vertical Bezier;
* the QP distributes the forces over the stance pair (point contacts) with the centre of
  pressure at their midpoint (the horizontal COM rows ask the LIP acceleration about it),
  holds the COM height at z0 above the virtual stance foot and the trunk level with the commanded heading (roll,
  pitch and yaw: without hip-yaw joints the trunk's yaw is an orientation output);
* point feet: no ankle torque to zero, no swing-foot orientation task.

Which feet pair up comes from the model (the standing foot positions in the base frame), so
nothing here names a robot.
"""

from __future__ import annotations

import numpy as np

import planners
from planners import Stance
from robots import RobotModel
from robots.spatial import rot_z, wrap_angle
from wbc.controller import WholeBodyController

from .config import TrottingConfig
from .cycle import GaitGeometry, StepCycle


def diagonal_pairs(robot: RobotModel, cache) -> tuple[tuple[str, str], tuple[str, str]]:
    """The two diagonal pairs of a four-footed robot, from the feet's positions in the base
    frame at the pose of ``cache``: ``((front-left, rear-right), (front-right, rear-left))``.
    ValueError when the model has not four feet, one in each quadrant."""
    if len(robot.feet) != 4:
        raise ValueError(f"a trot needs four feet, the model has {sorted(robot.feet)}")
    base = cache.placement(cache.frame_id(robot.base_frame))
    where = {}
    for foot in robot.feet:
        p = base.rotation.T @ (cache.placement(cache.frame_id(f"{foot}-sole")).translation - base.translation)
        where[(p[0] > 0, p[1] > 0)] = foot
    if len(where) != 4:
        raise ValueError(f"a trot needs one foot in each quadrant of the base frame, got {sorted(robot.feet)}")
    return (where[(True, True)], where[(False, False)]), (where[(True, False)], where[(False, True)])


class TrotGeometry(GaitGeometry):
    """A trot's virtual legs: a diagonal pair each, its virtual foot the pair's midpoint."""

    orients_swing_feet = False

    def __init__(self, robot: RobotModel, config: TrottingConfig, wbc: WholeBodyController,
                 trajectories: planners.StepTrajectories) -> None:
        super().__init__(robot, config, wbc, trajectories)
        cache = self.cache
        pairs = config.pairs if config.pairs is not None else diagonal_pairs(robot, cache)
        unknown = {f for p in pairs for f in p} - set(robot.feet)
        if unknown:
            raise ValueError(f"pairs name feet {sorted(unknown)} the model does not have ({sorted(robot.feet)})")
        #: virtual leg -> its two feet
        self.pairs: dict[str, tuple[str, str]] = {"left": tuple(pairs[0]), "right": tuple(pairs[1])}
        self.sole = {f: cache.frame_id(f"{f}-sole") for f in robot.feet}
        # each foot's horizontal offset from its pair's midpoint, base frame, standing pose (m, (2,))
        base = cache.placement(cache.frame_id(robot.base_frame))
        self.offset: dict[str, np.ndarray] = {}
        for pair in self.pairs.values():
            mid = self.virtual_foot(pair)
            for f in pair:
                self.offset[f] = (base.rotation.T @ (cache.placement(self.sole[f]).translation - mid))[:2]
        self.swing_start: dict[str, np.ndarray] = {}

    @staticmethod
    def stepping_options(config: TrottingConfig) -> dict:
        """No lateral step width; a P1 orbit on both axes."""
        return {"step_width": 0.0, "lateral_orbit": "P1"}

    def virtual_foot(self, feet: tuple[str, str]) -> np.ndarray:
        """(3,) world position of the midpoint of ``feet``' soles."""
        return 0.5 * (self.cache.placement(self.sole[feet[0]]).translation
                      + self.cache.placement(self.sole[feet[1]]).translation)

    def feet(self, leg: str) -> tuple[str, ...]:
        return self.pairs[leg]

    def pivot_position(self, leg: str) -> np.ndarray:
        """(3,) world position of the virtual foot of virtual leg ``leg`` (``left``/``right``)."""
        return self.virtual_foot(self.pairs[leg])

    def ground_point(self, leg: str) -> np.ndarray:
        """The virtual foot."""
        return self.pivot_position(leg)

    def start_step(self, stance: Stance, pivot: np.ndarray, rz: np.ndarray) -> None:
        """Each swing foot relative to the virtual stance foot (step frame)."""
        self.swing_start = {f: (rz.T @ (self.cache.placement(self.sole[f]).translation - pivot))[:2]
                            for f in self.pairs[stance.other.value]}

    def set_swing_references(self, stance: Stance, pivot: np.ndarray, ground: np.ndarray, rz: np.ndarray,
                             u_cmd: np.ndarray, s_hor: float, vertical: planners.TrajectoryPoint, t_impact: float,
                             heading: float, next_heading: float, base_heading: float) -> np.ndarray:
        """Each swing foot to the virtual target plus its own offset; returns their midpoint's reference (3,)."""
        # the landing heading relative to the step frame turns the feet's offsets
        turn = rot_z(wrap_angle(next_heading - heading))[:2, :2]
        refs = []
        for f in self.pairs[stance.other.value]:
            target = u_cmd + turn @ self.offset[f]
            refs.append(self.steer_swing_foot(f, self.swing_start[f], target, s_hor, pivot, ground, rz, vertical,
                                              t_impact))
        return 0.5 * (refs[0] + refs[1])


class TrottingController(StepCycle):
    """Trotting controller of a four-footed robot (see the module docstring).

    The step cycle's interface: :meth:`update` returns a :class:`~walking.telemetry.WalkingResult`
    with a :class:`~walking.telemetry.WalkingTelemetry` whose ``stance`` is the virtual leg
    (``left``: the first pair), ``stance_sole``, ``swing_foot``, ``swing_ref`` and
    ``swing_target`` are virtual feet (pair midpoints), and whose
    :class:`~walking.telemetry.StepRecord` footholds are the virtual stance feet.

    Args:
        robot: the robot model (controller side), four feet.
        config: gait and controller options.
    """

    def __init__(self, robot: RobotModel, config: TrottingConfig | None = None) -> None:
        super().__init__(robot, config or TrottingConfig(), TrotGeometry)

    @property
    def pairs(self) -> dict[str, tuple[str, str]]:
        """Virtual leg -> its two feet."""
        return self.geometry.pairs
