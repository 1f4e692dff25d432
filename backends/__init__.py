"""Physics backends for stepwise: MuJoCo and PyBullet behind one interface.

>>> import robots, backends
>>> sim = backends.make("mujoco", robots.load("cassie"))      # doctest: +SKIP
>>> sim.reset(); sim.step(np.zeros(sim.nu)); s = sim.state()  # doctest: +SKIP

A user's own plant file of the robot (MuJoCo MJCF) with a map TOML (``docs/user-plant.md``):

>>> sim = backends.make("mujoco", robots.load("cassie"), plant="my_cassie.xml", plant_map="my_cassie.toml")  # doctest: +SKIP
>>> backends.check_plant_files("my_cassie.xml", "my_cassie.toml", "mujoco", robot="cassie")  # cheap, before a run  # doctest: +SKIP

Other engines: :func:`register` a factory, then :func:`make` accepts its name.

Holds: the engines behind :class:`Backend`, their state in Pinocchio conventions, the
disturbances and a plant's imperfections, user plant files and their maps. May import
``robots``; never ``wbc``, ``planners``, ``viz`` or ``harness`` (an engine knows no controller).

Disturbances of the paper: :meth:`Backend.set_external_force` (constant, callable or
:func:`ramp`), ``slope=`` in :func:`make`, :meth:`Backend.set_velocity_bias`, and robot
variants (``robots.load("cassie", payload_mass=10.0)``, ``leg_mass_scale=2.5``).
"""

from __future__ import annotations

import os
from collections.abc import Callable

from .base import Backend, Contact, FloorContact, SimConfig, State
from .disturbances import pulse, ramp
from .plant_files import check_plant_files

__all__ = ["make", "available", "register", "unregister", "Backend", "State", "Contact", "FloorContact", "SimConfig", "ramp",
           "pulse", "check_plant_files"]


def _mujoco():
    from .mujoco_backend import MujocoBackend

    return MujocoBackend


def _pybullet():
    from .pybullet_backend import PybulletBackend

    return PybulletBackend


def _user_plant():
    from .user_plant import UserPlantBackend

    return UserPlantBackend


def _user_plant_pybullet():
    from .user_plant_pybullet import UserPlantPybulletBackend

    return UserPlantPybulletBackend


_BUILTIN = ("mujoco", "pybullet")
_BACKENDS: dict[str, Callable[[], Callable[..., Backend]]] = {"mujoco": _mujoco, "pybullet": _pybullet}


def available() -> list[str]:
    """Names accepted by :func:`make` (built-in and registered)."""
    return sorted(_BACKENDS)


def register(name: str, factory: Callable[..., Backend], *, replace: bool = False) -> None:
    """Make ``factory`` available to :func:`make` under ``name`` (case-insensitive).

    Args:
        name: a new backend name (``"mujoco"`` and ``"pybullet"`` cannot be replaced).
        factory: called as ``factory(robot, config, **engine_options)`` with a validated
            :class:`SimConfig`; returns a :class:`Backend` (a Backend subclass works as is).
        replace: allow replacing a name registered before.

    Raises:
        ValueError: bad name, not callable, or the name exists and ``replace`` is False.
    """
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"backend name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ValueError(f"backend factory for {name!r} must be callable, got {factory!r}")
    key = name.lower()
    if key in _BUILTIN:
        raise ValueError(f"backend {name!r} is built in and cannot be replaced; register another name")
    if key in _BACKENDS and not replace:
        raise ValueError(f"backend {name!r} is already registered; pass replace=True to replace it")
    _BACKENDS[key] = lambda: factory


def unregister(name: str) -> None:
    """Remove a backend added by :func:`register` (built-in ones stay)."""
    key = name.lower() if isinstance(name, str) else name
    if key in _BUILTIN:
        raise ValueError(f"backend {name!r} is built in and cannot be removed")
    if key not in _BACKENDS:
        raise ValueError(f"backend {name!r} is not registered; registered: {', '.join(available())}")
    del _BACKENDS[key]


def make(name: str, robot, *, control_dt: float = 0.001, sim_dt: float = 0.0005, gravity: bool = True,
         slope: float = 0.0, slope_axis: str = "y", friction: float | None = None, fixed_base: bool = False,
         plant: str | os.PathLike | None = None, plant_map=None, **engine_options) -> Backend:
    """Create a backend simulating ``robot`` (a :class:`robots.RobotModel`), reset to ``robot.q_stand``.

    Args:
        name: ``"mujoco"`` or ``"pybullet"`` (see :func:`available`).
        robot: the robot model (variants carry payload and leg mass changes).
        control_dt: period of :meth:`Backend.step`, s; a whole multiple of ``sim_dt``.
        sim_dt: physics time step, s.
        gravity: -9.81 m/s^2 along world z if True, none if False.
        slope: floor inclination, rad, about the world ``slope_axis`` ("x" or "y") through the origin.
        friction: robot-floor sliding friction coefficient (default: the randomized plant's
            floor friction if ``robot.plant`` drew one, else 1).
        fixed_base: weld the pelvis to the world (at the pose given to reset).
        plant: a user's own plant file of the robot (MJCF with ``"mujoco"``, URDF with ``"pybullet"``):
            simulate it instead of stepwise's generated model (:class:`backends.user_plant.UserPlantBackend`,
            :class:`backends.user_plant_pybullet.UserPlantPybulletBackend`); state and torques stay in
            ``robot``'s conventions. Needs ``plant_map``.
        plant_map: path of the map TOML (or a :class:`backends.plant_map.PlantMap`) relating
            ``plant`` to ``robot``; see ``docs/user-plant.md``. The fit is checked on creation.
        **engine_options: engine-specific settings, passed to the backend class: PyBullet takes
            ``solver_iterations`` (default 50, PyBullet's own) and ``armature`` (``"rotors"``, default, or
            ``"none"``); MuJoCo takes none; with ``plant``: ``check`` (default True) and ``tolerance``
            (a :class:`backends.user_plant.FitTolerance`). Registered backends get them all.

    Raises:
        ValueError: unknown name, or a bad setting (the message names it).
    """
    if not isinstance(name, str) or name.lower() not in _BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(available())}")
    for attr in ("mjcf_path", "urdf_path", "model", "q_stand"):
        if not hasattr(robot, attr):
            raise ValueError(f"robot must be a robots.RobotModel (missing {attr!r}), got {type(robot).__name__}")
    factory, engine_options = _resolve_factory(name.lower(), plant, plant_map, engine_options)
    if friction is None:
        plant = getattr(robot, "plant", None)
        friction = plant.floor_friction if plant is not None and plant.floor_friction is not None else 1.0
    config = SimConfig(control_dt=control_dt, sim_dt=sim_dt, gravity=gravity, slope=slope, slope_axis=slope_axis,
                       friction=friction, fixed_base=fixed_base)
    try:
        return factory(robot, config, **engine_options)
    except TypeError as exc:
        if engine_options:
            raise ValueError(f"bad engine option(s) {sorted(engine_options)} for {name!r}: {exc}") from exc
        raise


def _resolve_factory(key: str, plant, plant_map, engine_options: dict) -> tuple[Callable[..., Backend], dict]:
    """The backend factory for ``make`` and its engine options (with the user plant's, if any)."""
    if plant is None:
        if plant_map is not None:
            raise ValueError("plant_map given without plant (the user's plant file)")
        return _BACKENDS[key](), engine_options
    if plant_map is None:
        raise ValueError(f"plant={os.fspath(plant)!r} needs plant_map= (the map TOML, see docs/user-plant.md)")
    factory = {"mujoco": _user_plant, "pybullet": _user_plant_pybullet}.get(key, _BACKENDS[key])()
    return factory, {"plant": plant, "plant_map": plant_map, **engine_options}
