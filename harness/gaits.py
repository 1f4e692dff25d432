"""Each robot's walking gait: step time T, COM height z0, its E1 velocity profile, where its
pelvis has fallen, and the :class:`wbc.walking.WalkingConfig` fields that differ from Cassie's.

:func:`walking_config` builds the controller's configuration of a robot, so a
:class:`wbc.walking.WalkingController` for the G1 needs no example::

    from harness.gaits import walking_config
    walker = WalkingController(robots.load("g1"), walking_config("g1"))

Importing this module imports nothing heavy (the configuration classes load on call).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Gait:
    """A walking gait.

    Attributes:
        t_ssp: single-support (step) time T, s.
        z0: COM height above the stance sole, m.
        profile: the E1 velocity plateaus, ``"vx:vy:seconds,..."``.
        fall_height: the pelvis below this height above the floor has fallen, m.
        config: :class:`wbc.walking.WalkingConfig` fields that differ from their defaults.
        kind: ``"walk"`` (a biped) or ``"trot"`` (four feet in diagonal pairs: the config is a
            :class:`wbc.trotting.TrottingConfig`).
    """

    t_ssp: float
    z0: float
    profile: str
    fall_height: float
    config: dict = field(default_factory=dict)
    kind: str = "walk"


CASSIE_FALL_HEIGHT = 0.55  # m: Cassie's pelvis below this has fallen
#: the two gaits of the paper's E1 (velocity tracking), Cassie's
PRESETS = {
    "sagittal": Gait(t_ssp=0.3, z0=0.75, profile="0:0:10,0.5:0:10,1.0:0:10,0:0.3:10", fall_height=CASSIE_FALL_HEIGHT),
    "lateral": Gait(t_ssp=0.4, z0=0.65, profile="0:0:10,0:0.2:10,0:0.4:10", fall_height=CASSIE_FALL_HEIGHT),
}
#: each robot's own gait (Cassie's are the presets: this entry is its default, the sagittal one)
ROBOT_GAITS = {
    "cassie": PRESETS["sagittal"],
    # G1: COM 0.69 m standing; z0 = 0.66 keeps the knees bent at the longest step. T = 0.4 s:
    # lambda T = sqrt(g / z0) T = 1.54 (Cassie 1.08), the 0.8 m/s plateau then asks 0.32 m steps
    # of a 0.6 m leg. Flat feet: the stance ankle keeps its torque, bounded by the sole's CoP
    # limits (FlatContact), so the S2S origin is the sole centre. Feet 0.24 m apart. The pelvis
    # and swing-foot orientation tasks keep their yaw rows beside the hip-yaw outputs
    # (hip_yaw_owns_yaw=False): with the handover the G1 fell at 3.2 s of --profile
    # 0:0:4,0.4:0:8 (MuJoCo, adaptive-state), without it at 6.2 s; it falls either way (its
    # waist roll and pitch motors, 35 N m, saturate on 20-80 % of the ticks).
    "g1": Gait(t_ssp=0.4, z0=0.66, profile="0:0:10,0.4:0:10,0.8:0:10,0:0.3:10", fall_height=0.45,
               config=dict(zero_stance_ankle_torque=False, step_width=0.24, z_max=0.1, launch_offset=0.04,
                           hip_yaw_owns_yaw=False)),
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


def gait(robot: str, preset: str = "sagittal") -> Gait:
    """The gait of ``robot`` (a name of :data:`ROBOT_GAITS`); Cassie walks ``preset``
    (:data:`PRESETS`), the other robots only their own. ValueError names a bad robot or preset."""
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
    """The :class:`wbc.walking.WalkingConfig` of ``robot`` walking its gait (:func:`gait`):
    its T and z0 (or ``t_ssp``, ``z0``), its own fields, then ``fields`` (any WalkingConfig
    field, e.g. ``controller="hlip"``). ValueError names a bad value."""
    from wbc.trotting import TrottingConfig
    from wbc.walking import WalkingConfig

    g = gait(robot, preset)
    config = {**g.config, **fields}
    if isinstance(config.get("wbc"), dict):  # task gains that differ from walking_wbc_config's
        config["wbc"] = wbc_config(config["wbc"])
    return (TrottingConfig if g.kind == "trot" else WalkingConfig)(t_ssp=g.t_ssp if t_ssp is None else t_ssp, z0=g.z0 if z0 is None else z0,
                         **config)


def wbc_config(gains: dict):
    """:func:`wbc.walking.walking_wbc_config` with the tasks of ``gains`` (task name -> ``(kp,
    kd, weight)``) replaced. ValueError names an unknown task or a bad value."""
    import dataclasses

    from wbc.controller import Gains
    from wbc.walking import walking_wbc_config

    base = walking_wbc_config()
    for name, value in gains.items():
        if not isinstance(getattr(base, name, None), Gains):
            raise ValueError(f"wbc.{name}: no such task gains in WbcConfig")
        if not isinstance(value, (tuple, list)) or len(value) != 3:
            raise ValueError(f"wbc.{name}: expected (kp, kd, weight), got {value!r}")
    return dataclasses.replace(base, **{name: Gains(*value) for name, value in gains.items()})
