"""Physics backends for stepwise: MuJoCo and PyBullet behind one interface.

>>> import robots, backends
>>> sim = backends.make("mujoco", robots.load("cassie"))      # doctest: +SKIP
>>> sim.reset(); sim.step(np.zeros(sim.nu)); s = sim.state()  # doctest: +SKIP

Disturbances of the paper: :meth:`Backend.set_external_force` (constant, callable or
:func:`ramp`), ``slope=`` in :func:`make`, :meth:`Backend.set_velocity_bias`, and robot
variants (``robots.load("cassie", payload_mass=10.0)``, ``leg_mass_scale=2.5``).
"""

from __future__ import annotations

from .base import Backend, Contact, FloorContact, SimConfig, State
from .disturbances import pulse, ramp

__all__ = ["make", "available", "Backend", "State", "Contact", "FloorContact", "SimConfig", "ramp", "pulse"]


def _mujoco():
    from .mujoco_backend import MujocoBackend

    return MujocoBackend


def _pybullet():
    from .pybullet_backend import PybulletBackend

    return PybulletBackend


_BACKENDS = {"mujoco": _mujoco, "pybullet": _pybullet}


def available() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_BACKENDS)


def make(name: str, robot, *, control_dt: float = 0.001, sim_dt: float = 0.0005, gravity: bool = True,
         slope: float = 0.0, slope_axis: str = "y", friction: float = 1.0, fixed_base: bool = False, **engine_options) -> Backend:
    """Create a backend simulating ``robot`` (a :class:`robots.RobotModel`), reset to ``robot.q_stand``.

    Args:
        name: ``"mujoco"`` or ``"pybullet"`` (see :func:`available`).
        robot: the robot model (variants carry payload and leg mass changes).
        control_dt: period of :meth:`Backend.step`, s; a whole multiple of ``sim_dt``.
        sim_dt: physics time step, s.
        gravity: -9.81 m/s^2 along world z if True, none if False.
        slope: floor inclination, rad, about the world ``slope_axis`` ("x" or "y") through the origin.
        friction: robot-floor sliding friction coefficient.
        fixed_base: weld the pelvis to the world (at the pose given to reset).
        **engine_options: engine-specific settings, passed to the backend class: PyBullet takes
            ``solver_iterations`` (default 50, PyBullet's own) and ``armature`` (``"rotors"``, default, or
            ``"none"``); MuJoCo takes none.

    Raises:
        ValueError: unknown name, or a bad setting (the message names it).
    """
    if not isinstance(name, str) or name.lower() not in _BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(available())}")
    for attr in ("mjcf_path", "urdf_path", "model", "q_stand"):
        if not hasattr(robot, attr):
            raise ValueError(f"robot must be a robots.RobotModel (missing {attr!r}), got {type(robot).__name__}")
    config = SimConfig(control_dt=control_dt, sim_dt=sim_dt, gravity=gravity, slope=slope, slope_axis=slope_axis,
                       friction=friction, fixed_base=fixed_base)
    cls = _BACKENDS[name.lower()]()
    try:
        return cls(robot, config, **engine_options)
    except TypeError as exc:
        if engine_options:
            raise ValueError(f"bad engine option(s) {sorted(engine_options)} for {name!r}: {exc}") from exc
        raise
