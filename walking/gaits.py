"""Each robot's gait numbers: step time T, COM height z0, its E1 velocity profile, where its
pelvis has fallen, the :class:`walking.config.WalkingConfig` fields that differ from Cassie's,
and the COM height it stands at (:data:`STANDING_COM_HEIGHT`).

:func:`walking_config` builds the controller's configuration of a robot, so a
:class:`walking.biped.WalkingController` for the G1 needs no example::

    from walking.gaits import walking_config
    walker = WalkingController(robots.load("g1"), walking_config("g1"))

Importing this module imports nothing heavy (the configuration classes load on call).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Gait:
    """A walking gait.

    Attributes:
        t_ssp: single-support (step) time T, s.
        z0: COM height above the stance sole, m.
        profile: the E1 velocity plateaus, ``"vx:vy:seconds,..."``.
        fall_height: the pelvis below this height above the floor has fallen, m.
        config: :class:`walking.config.WalkingConfig` fields that differ from their defaults.
        kind: ``"walk"`` (a biped) or ``"trot"`` (four feet in diagonal pairs: the config is a
            :class:`walking.config.TrottingConfig`).
    """

    t_ssp: float
    z0: float
    profile: str
    fall_height: float
    config: dict = field(default_factory=dict)
    kind: str = "walk"


#: standing COM height of each robot, m (measured at its ``q_stand``; the examples' ``--z0``
#: must lie within a reach of it, harness.cli.Z0_REACH)
STANDING_COM_HEIGHT = {"cassie": 0.83, "g1": 0.69, "bolt": 0.33, "go2": 0.30}

CASSIE_FALL_HEIGHT = 0.55  # m: Cassie's pelvis below this has fallen
#: the two gaits of the paper's E1 (velocity tracking), Cassie's
PRESETS = {
    "sagittal": Gait(t_ssp=0.3, z0=0.75, profile="0:0:10,0.5:0:10,1.0:0:10,0:0.3:10", fall_height=CASSIE_FALL_HEIGHT),
    "lateral": Gait(t_ssp=0.4, z0=0.65, profile="0:0:10,0:0.2:10,0:0.4:10", fall_height=CASSIE_FALL_HEIGHT),
}
def _g1_gait() -> Gait:
    """The G1's :class:`Gait`: :data:`robots.g1.GAIT` with the fields of its ``ROBOT_GAITS`` comment."""
    from robots import g1

    spec = g1.GAIT
    config, wbc = spec_options(spec)
    wbc.update(posture=(50.0, 10.0, (0.02,) * 12 + (0.1,) * 17), swing_foot_orientation=(200.0, 28.0, (1.0, 1.0, 0.05)))
    return Gait(t_ssp=spec.T, z0=spec.z0, profile=spec.profile, fall_height=spec.fall_height,
                config=dict(zero_stance_ankle_torque=False, step_width=spec.step_width, z_max=spec.swing_height,
                            z_neg=0.0, launch_offset=0.04, hip_yaw_owns_yaw=False, **config, wbc=wbc))


def spec_options(given) -> tuple[dict, dict]:
    """The :class:`walking.config.WalkingConfig` fields and the ``wbc`` entries (see :func:`wbc_config`)
    of a :class:`robots.spec.GaitSpec`'s QP options (torso task, pivot weight, load transfer,
    centre-of-pressure scale, held joints); options left out are left out."""
    config: dict = {}
    wbc: dict = {}
    for name in ("pivot_weight", "transfer_time"):
        if getattr(given, name) is not None:
            config[name] = float(getattr(given, name))
    if given.torso_frame is not None:
        config["torso_frame"] = wbc["torso_frame"] = given.torso_frame
    if given.cop_scale is not None:
        wbc["cop_scale"] = float(given.cop_scale)
    if given.held_joints:
        wbc["held_joints"] = {str(k): (float(v[0]), float(v[1])) for k, v in given.held_joints.items()}
    if given.held_mode is not None:
        wbc["held_mode"] = given.held_mode
    return config, wbc


#: each robot's own gait (Cassie's are the presets: this entry is its default, the sagittal one)
ROBOT_GAITS = {
    "cassie": PRESETS["sagittal"],
    # G1: its gait is robots.g1.GAIT (see there for what was measured), with these fields:
    # flat feet keep their ankle torque (bounded by the sole's CoP limits, FlatContact), so the
    # S2S origin is the sole centre; the pelvis and swing-foot yaw rows stay beside the hip-yaw
    # outputs (hip_yaw_owns_yaw=False: with the handover it fell at 3.2 s of --profile
    # 0:0:4,0.4:0:8 on c2bd496); the posture task holds the waist and arms (actuated joints 12-28)
    # with weight 0.1, the legs 0.02; the swing foot's roll is held like its pitch (weights
    # 1, 1, 0.05; 0.05 on roll let a flat foot land on its edge: stance foot rolled 1-5 deg);
    # the swing foot ends its Bezier at the floor (z_neg 0): a flat foot struck 1 cm into it
    # (-0.01, Cassie's) drifted +0.053 m/s in place, at 0 +0.039 (MuJoCo, seed 1, 6 s; with
    # cop_scale 0.45 as well: +0.017).
    "g1": _g1_gait(),
    # Bolt: COM 0.33 m standing, z0 = 0.30; T = 0.2 s (lambda T = 1.14, near Cassie's). Point
    # feet: no ankle torque to zero (the nearest motor is the knee). Speeds scaled by leg length
    # (0.4 / 0.9 of Cassie's). Two points span no support area, so it cannot stand while
    # settling: settle and launch are short. Measured (MuJoCo, adaptive-state,
    # --profile 0:0:4,0.2:0:8), each change for the failure it removed:
    # * touchdown at 1 N (3 N before; it weighs 12 N): the swing foot rests on the floor with
    #   1-2 N while the QP asks zero force of it, so at 3 N the first touchdown came 0.1 s late
    #   (phase 1.5), the COM ran backwards at 0.5 -> 1.3 m/s and Bolt fell at 1.6 s;
    # * swing foot Kp 1000 / Kd 60 (Cassie's 300 / 35): the 0.2 s step of a 1.3 kg robot; at 300
    #   the foot lagged its reference by 1-2 cm, scuffed (touchdowns detected mid-swing), landed
    #   up to 15 cm from its target, and Bolt fell at 5.8 s (H-LIP at 2.5 s);
    # * swing height 0.08 m (0.05) and swing-foot weight 50 (10): with --seed 2-4 (launch
    #   velocity 0.07-0.08 m/s forward) the COM reaches 0.6-0.7 m/s before the first touchdown
    #   (two points cannot stop it while settling), the first step is 0.25-0.3 m, and the swing
    #   foot, moving forward faster than it lifted, stuck on the floor (2-7 N) while its knee
    #   extended and lifted the body: touchdown detected at phase 0.5, fell at 0.6-0.7 s.
    "bolt": Gait(t_ssp=0.2, z0=0.30, profile="0:0:4,0.2:0:8,0:0.2:8", fall_height=0.2,
                 config=dict(zero_stance_ankle_torque=False, step_width=0.2, z_max=0.08, launch_offset=0.03,
                             touchdown_force=1.0, settle_time=0.02, launch_time=0.25,
                             wbc=dict(swing_foot=(1000.0, 60.0, 50.0)))),
    # Go2: trot (diagonal pairs FL+RR, FR+RL as the two virtual legs of a biped). COM 0.31 m
    # standing, z0 = 0.30; T = 0.2 s (lambda T = 1.14). Point feet: no ankle torque to zero.
    "go2": Gait(t_ssp=0.2, z0=0.30, profile="0:0:4,0.5:0:8,0:0.2:8,0:0:0.5:8", fall_height=0.15, kind="trot",
                config=dict(zero_stance_ankle_torque=False, hip_yaw_owns_yaw=False, z_max=0.08, launch_offset=0.0,
                            touchdown_force=10.0, launch_time=0.5)),
}


#: the derived gaits of spec files, by (path, modification time): deriving loads the model
_SPEC_GAITS: dict[tuple[str, int], Gait] = {}


def gait(robot: str, preset: str = "sagittal") -> Gait:
    """The gait of ``robot`` (a name of :data:`ROBOT_GAITS`, or a robot spec ``*.toml`` file:
    :func:`spec_gait`); Cassie walks ``preset`` (:data:`PRESETS`), the other robots only their
    own. ValueError names a bad robot or preset."""
    if isinstance(robot, str) and robot.lower().endswith(".toml"):
        if preset != "sagittal":
            raise ValueError(f"--preset {preset} is a Cassie gait; a spec file's robot walks its own [gait]")
        key = (os.path.abspath(robot), os.stat(robot).st_mtime_ns) if os.path.isfile(robot) else None
        if key is None or key not in _SPEC_GAITS:
            g = spec_gait(robot)
            if key is None:
                return g
            _SPEC_GAITS[key] = g
        return _SPEC_GAITS[key]
    if robot not in ROBOT_GAITS:
        raise ValueError(f"no gait for robot {robot!r}; gaits: {', '.join(ROBOT_GAITS)}")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(sorted(PRESETS))}")
    if robot == "cassie":
        return PRESETS[preset]
    if preset != "sagittal":
        raise ValueError(f"--preset {preset} is a Cassie gait; --robot {robot} walks its own "
                         "(use --T, --z0, --profile)")
    return ROBOT_GAITS[robot]


def walking_config(robot: str, preset: str = "sagittal", t_ssp: float | None = None, z0: float | None = None,
                   **fields):
    """The :class:`walking.config.WalkingConfig` of ``robot`` walking its gait (:func:`gait`):
    its T and z0 (or ``t_ssp``, ``z0``), its own fields, then ``fields`` (any WalkingConfig
    field, e.g. ``controller="hlip"``). ValueError names a bad value."""
    from .config import TrottingConfig, WalkingConfig

    g = gait(robot, preset)
    config = {**g.config, **fields}
    if isinstance(config.get("wbc"), dict):  # task gains that differ from walking_wbc_config's
        config["wbc"] = wbc_config(config["wbc"])
    if isinstance(config.get("step_limits"), dict):
        import planners

        config["step_limits"] = planners.StepLimits(**config["step_limits"])
    return (TrottingConfig if g.kind == "trot" else WalkingConfig)(t_ssp=g.t_ssp if t_ssp is None else t_ssp, z0=g.z0 if z0 is None else z0,
                         **config)


def wbc_config(gains: dict):
    """:func:`walking.config.walking_wbc_config` with the tasks of ``gains`` (task name -> ``(kp,
    kd, weight)``) replaced. ValueError names an unknown task or a bad value."""
    import dataclasses

    from wbc.controller import Gains

    from .config import walking_wbc_config

    base = walking_wbc_config()
    gains = dict(gains)
    held = gains.pop("held_joints", None)
    if held is not None:  # joints held by a PD outside the QP: glob -> (kp, kd) (wbc.held)
        base = dataclasses.replace(base, held_joints={str(k): tuple(v) for k, v in dict(held).items()})
    for key in ("held_mode", "held_acceleration", "cop_scale"):
        if key in gains:
            base = dataclasses.replace(base, **{key: gains.pop(key)})
    if "torso_frame" in gains:  # the body of the torso orientation task (its gains: "torso_orientation")
        base = dataclasses.replace(base, torso_frame=gains.pop("torso_frame"))
    for name, value in gains.items():
        if not isinstance(getattr(base, name, None), Gains):
            raise ValueError(f"wbc.{name}: no such task gains in WbcConfig")
        if not isinstance(value, (tuple, list)) or len(value) != 3:
            raise ValueError(f"wbc.{name}: expected (kp, kd, weight), got {value!r}")
    return dataclasses.replace(base, **{name: Gains(*value) for name, value in gains.items()})


# ---------------------------------------------------------------------- a user's biped
#: lambda T = sqrt(g / z0) T of a derived gait: Bolt's 1.14 (Cassie's E1: 1.08)
DERIVED_LAMBDA_T = 1.14
#: a point-foot biped's COM may stand this far (m) in front of or behind the line between its
#: feet: Bolt with its COM 2.3 cm behind the line pitched over before its first step
POINT_FEET_COM_TOLERANCE = 0.01


def spec_gait(path: str) -> Gait:
    """The gait of the biped a robot spec file describes: its ``[gait]`` table
    (:class:`robots.spec.GaitSpec`), each missing value derived from the model at its
    standing pose (COM height h, lateral distance between the feet w, base height b, weight m g):

    * ``z0`` 0.9 h; ``T`` from lambda T = 1.14 (Bolt's), rounded to 10 ms, in [0.1, 1] s;
    * ``step_width`` 0.8 w; ``step_limits``: sagittal 1.1 z0, lateral [0.25 w, 2 w];
    * ``swing_height`` 0.27 z0 (Bolt's 0.08 m, Cassie's 0.2 m); ``fall_height`` 0.55 b;
      ``touchdown_force`` 0.08 m g;
    * ``profile``: 4 s in place, 8 s forward and 8 s sideways at v = 0.67 z0 / s (0.2 m/s for Bolt);
    * the QP options of the table (``torso_frame``, ``pivot_weight``, ``transfer_time``,
      ``cop_scale``, ``held_joints``, ``held_mode``) as given, none when left out (:func:`spec_options`);
    * point feet (one contact point each, like Bolt): no ankle torque to zero, a short settle
      (0.02 s) and launch (0.25 s, COM 0.1 z0 inside the stance foot), swing-foot feedback
      Kp 40 / T^2, Kd 1.9 sqrt(Kp), weight 50 (Bolt's 1000 / 60 / 50 at T = 0.2 s); line feet (two points) walk
      Cassie's way, with a passive stance ankle; flat feet keep their ankle torque.

    What walking needs and cannot derive is checked, each with a one-line ValueError
    (:class:`robots.SpecError`) naming the spec field: two feet named ``left`` and ``right``, each
    placed by at least 3 actuated joints, and for point feet the COM above the line between
    them (within 1 cm) at the standing pose.
    """
    import numpy as np

    import robots
    from robots.spec import SpecError, load_gait_spec, load_spec

    spec, _, _ = load_spec(path)
    given = load_gait_spec(path)
    names = sorted(f.name for f in spec.feet)
    if names != ["left", "right"]:
        raise SpecError(f"feet: walking needs two feet named 'left' and 'right', the spec has {names}")
    try:
        robot = robots.load(path)
    except (FileNotFoundError, RuntimeError) as err:
        raise SpecError(f"{os.path.basename(path)}: {str(err).splitlines()[0]}") from None
    from wbc.controller import leg_chain

    actuated = set(robot.actuated_joints)
    for foot in ("left", "right"):
        motors = [robot.model.names[j] for j in reversed(leg_chain(robot, foot)) if robot.model.names[j] in actuated]
        if len(motors) < 3:
            raise SpecError(f"actuated: foot {foot!r} is placed by {len(motors)} actuated joints "
                            f"({', '.join(motors) or 'none'}); walking needs at least 3 per leg")
    q = robot.q_stand
    com = robot.com(q)
    soles = {f: robot.frame_position(q, f"{f}-sole") for f in ("left", "right")}
    ground = min(p[2] for p in soles.values())
    height = float(com[2] - ground)
    width = float(abs(soles["left"][1] - soles["right"][1]))
    if width <= 0.0:
        raise SpecError("stand: the feet stand at the same lateral position; a biped needs them apart")
    points = {len(pts) for pts in robot.feet.values()}
    point_feet = points == {1}
    if point_feet:
        mid = (soles["left"] + soles["right"]) / 2
        line = soles["left"] - soles["right"]
        normal = np.array([-line[1], line[0]]) / np.hypot(line[0], line[1])
        offset = float(normal @ (com[:2] - mid[:2]))
        if abs(offset) > POINT_FEET_COM_TOLERANCE:
            raise SpecError(f"stand: the COM stands {100 * offset:+.1f} cm off the line between the point feet "
                            f"(at most {100 * POINT_FEET_COM_TOLERANCE:g} cm: two points cannot hold it); "
                            "change stand.angles")
    z0 = given.z0 if given.z0 is not None else round(0.9 * height, 3)
    if given.T is not None:
        t_ssp = given.T
    else:
        t_ssp = float(min(max(round(DERIVED_LAMBDA_T * np.sqrt(z0 / 9.81), 2), 0.1), 1.0))
    lim = given.step_limits
    limits = dict(sagittal_max=lim.sagittal_max if lim.sagittal_max is not None else round(1.1 * z0, 3),
                  lateral_min=lim.lateral_min if lim.lateral_min is not None else round(0.25 * width, 3),
                  lateral_max=lim.lateral_max if lim.lateral_max is not None else round(2.0 * width, 3))
    if limits["lateral_min"] > limits["lateral_max"]:
        raise SpecError(f"gait.step_limits: lateral_min {limits['lateral_min']:g} exceeds lateral_max "
                        f"{limits['lateral_max']:g} (one of them derived from the feet {width:.3f} m apart)")
    step_width = given.step_width if given.step_width is not None else round(0.8 * width, 3)
    v = round(0.67 * z0, 2)
    profile = given.profile if given.profile is not None else f"0:0:4,{v:g}:0:8,0:{v:g}:8"
    base_height = float(q[2] - ground)
    config = dict(step_width=step_width, z_max=given.swing_height if given.swing_height is not None else round(0.27 * z0, 3),
                  touchdown_force=(given.touchdown_force if given.touchdown_force is not None
                                   else round(0.08 * robot.total_mass * 9.81, 2)),
                  step_limits=limits, zero_stance_ankle_torque=points == {2})
    if point_feet:
        kp = 40.0 / t_ssp**2
        config.update(settle_time=0.02, launch_time=0.25, launch_offset=round(0.1 * z0, 3),
                      wbc=dict(swing_foot=(float(round(kp)), float(round(1.9 * np.sqrt(kp), 1)), 50.0)))
    options, wbc_options = spec_options(given)  # the QP options the [gait] table gives, if any
    config.update(options)
    if wbc_options:
        config["wbc"] = {**config.get("wbc", {}), **wbc_options}
    return Gait(t_ssp=t_ssp, z0=z0, profile=profile,
                fall_height=given.fall_height if given.fall_height is not None else round(0.55 * base_height, 3),
                config=config)
