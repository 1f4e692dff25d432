"""The fit check of a user plant against the controller model (``docs/user-plant.md``).

:func:`check_fit` resets the plant backend at the standing pose and a few random
loop-closed configurations through the map and compares FK of same-named bodies (minus the
map's ``skip_bodies``), the contact points (distance to the plant's contact geoms), the
COM, the velocity map, joint axes, actuation, the loops (the controller's estimated joints
and the plant's own at reset), masses and the standing load. Thresholds are a
:class:`FitTolerance` (the map's ``[check]`` table sets its fields, :func:`tolerance_of`).

Engine-independent: the backend answers ``probe_*`` methods (see :class:`FitProbe`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

__all__ = ["FitTolerance", "FitReport", "FitProbe", "check_fit", "tolerance_of", "joint_axes"]


@dataclass(frozen=True)
class FitTolerance:
    """Thresholds of :func:`check_fit` (a residual above its threshold refuses the map).

    Attributes:
        position: FK of matched bodies, m.
        contact_position: contact points (distance of the model's point to the plant's contact
            geom surface) and their standing clearance, m; offsets below it are reported as
            measured model differences.
        angle: orientation of matched bodies, rad.
        com: centre of mass, m.
        velocity: velocity mapping vs finite differences, m/s or rad/s (unit-size velocities),
            on the base and the measured joints.
        velocity_estimated: the same on the estimated joints; below it, residuals above
            ``velocity`` are model differences (the estimated joints are least-squares fits of
            the controller's loops where the plant's loop geometry differs).
        axis: 1 - cos of the angle between a mapped joint's axis in the plant and in the model.
        mass_rel: |plant mass - model mass| / model mass.
        actuation: joint torque error per unit of commanded torque.
        loop: controller loop residual of the estimated passive joints, m (residuals above
            10 um and below it are model differences: the plant's loop geometry is not the model's).
        reset_loop: the plant's own loop residual after a reset, m.
        normal_force_rel: |standing sum Fn - m g| / m g after settling.
        contact_load: fraction of the standing load carried by the mapped contact geoms.
    """

    position: float = 2e-3
    contact_position: float = 5e-3
    angle: float = 0.02
    com: float = 2e-3
    velocity: float = 1e-3
    velocity_estimated: float = 0.1
    axis: float = 1e-4
    mass_rel: float = 0.02
    actuation: float = 1e-6
    loop: float = 2e-3
    reset_loop: float = 1e-6
    normal_force_rel: float = 0.05
    contact_load: float = 0.9


def tolerance_of(plant_map, defaults: FitTolerance | None = None) -> FitTolerance:
    """``defaults`` (a :class:`FitTolerance`) with the fields the map's ``[check]`` table sets."""
    return replace(defaults or FitTolerance(), **plant_map.tolerance)


#: contact-point offsets above this are listed as model differences (m)
_REPORTED_OFFSET = 1e-4
#: loop residuals of the estimated joints above this are listed as model differences (m)
_REPORTED_LOOP = 1e-5


@dataclass
class FitReport:
    """What :func:`check_fit` measured (residuals are maxima over the checked configurations).

    Attributes:
        matched_bodies: plant body names equal to controller body names (compared in FK).
        skipped_bodies: the map's ``skip_bodies`` left out of the comparison.
        fk_position: (worst name, m) over matched bodies.
        fk_angle: (worst body, rad).
        contact_surface: (worst contact point, m): distance of the model's contact point to the
            surface of its plant geoms (sphere, capsule, box, cylinder; others not measured).
        contact_by_point: that distance for each contact point, m (nan: not measured).
        stand_clearance: lowest point of the mapped contact geoms at the standing pose, m (0 expected).
        com: COM residual, m.
        velocity: (worst coordinate, residual) of the velocity mapping vs finite differences,
            over the base and the measured joints.
        velocity_estimated: the same over the estimated joints.
        axis: (worst joint, 1 - cos) of the joint-axis agreement at the standing pose.
        actuation: (worst actuated joint, residual per unit torque).
        loop: largest loop residual of the estimated passive joints, m.
        reset_loop: largest residual of the plant's own loops after the checked resets, m.
        mass_plant, mass_model: kg.
        normal_force: mean vertical floor force on the robot over the last 0.2 s of settling,
            corrected by the COM momentum change over that window, N (nan if skipped).
        normal_force_raw: mean sum of floor normal forces over the same window, N.
        weight: plant m g, N.
        contact_load: fraction of it on the mapped contact geoms.
        height_drop: base height lost while settling, m.
        configurations: number of configurations compared (standing + random).
        model_differences: measured differences within tolerance, one line each.
        problems: failed checks, worst first (empty: the map fits).
    """

    matched_bodies: list[str] = field(default_factory=list)
    skipped_bodies: list[str] = field(default_factory=list)
    fk_position: tuple[str, float] = ("", 0.0)
    fk_angle: tuple[str, float] = ("", 0.0)
    contact_surface: tuple[str, float] = ("", 0.0)
    contact_by_point: dict[str, float] = field(default_factory=dict)
    stand_clearance: float = 0.0
    com: float = 0.0
    velocity: tuple[str, float] = ("", 0.0)
    velocity_estimated: tuple[str, float] = ("", 0.0)
    axis: tuple[str, float] = ("", 0.0)
    actuation: tuple[str, float] = ("", 0.0)
    loop: float = 0.0
    reset_loop: float = 0.0
    mass_plant: float = 0.0
    mass_model: float = 0.0
    normal_force: float = float("nan")
    normal_force_raw: float = float("nan")
    weight: float = 0.0
    contact_load: float = float("nan")
    height_drop: float = float("nan")
    configurations: int = 0
    model_differences: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    axis_by_joint: dict[str, float] = field(default_factory=dict)
    fk_by_name: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def format(self) -> str:
        """A few lines for a log or a terminal."""
        skipped = f", skipped {', '.join(self.skipped_bodies)}" if self.skipped_bodies else ""
        lines = [
            f"plant fit over {self.configurations} configurations ({len(self.matched_bodies)} matched bodies{skipped}): "
            f"{'OK' if self.ok else 'DOES NOT FIT'}",
            f"  FK position {self.fk_position[1]:.2e} m ({self.fk_position[0] or '-'}), orientation "
            f"{self.fk_angle[1]:.2e} rad ({self.fk_angle[0] or '-'})",
            f"  contact points: surface {self.contact_surface[1]:.2e} m ({self.contact_surface[0]}), "
            f"standing clearance {self.stand_clearance:+.2e} m",
            f"  COM {self.com:.2e} m; velocity map {self.velocity[1]:.2e} ({self.velocity[0] or '-'}), estimated "
            f"joints {self.velocity_estimated[1]:.2e} ({self.velocity_estimated[0] or '-'}); loops of the estimated "
            f"joints {self.loop:.2e} m; plant loops at reset {self.reset_loop:.2e} m",
            f"  joint axes 1-cos {self.axis[1]:.2e} ({self.axis[0]}); actuation {self.actuation[1]:.2e} per N m "
            f"({self.actuation[0]})",
            f"  mass plant {self.mass_plant:.3f} kg / model {self.mass_model:.3f} kg",
        ]
        if math.isnan(self.normal_force):
            lines.append("  standing load: skipped")
        else:
            lines.append(f"  standing load after settling: floor force {self.normal_force:.2f} N (momentum-balanced; raw "
                         f"sum Fn {self.normal_force_raw:.1f} N) vs m g {self.weight:.2f} N, "
                         f"{100 * self.contact_load:.1f} % on the mapped contact geoms, base height -"
                         f"{self.height_drop * 1e3:.1f} mm")
        lines += [f"  model difference: {d}" for d in self.model_differences]
        lines += [f"  PROBLEM: {p}" for p in self.problems]
        return "\n".join(lines)


class FitProbe(Protocol):
    """What :func:`check_fit` and the calibration ask of a user-plant backend (besides :class:`backends.Backend`).

    Poses and axes are those of the plant's current configuration (after ``reset``).
    """

    plant_map: object
    estimator: object
    reset_loop_residual: float
    _mapped: list[str]

    def probe_bodies(self) -> dict[str, int]: ...
    def probe_body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]: ...
    def probe_contact_offset(self, point: str, p: np.ndarray) -> float | None: ...
    def probe_stand_clearance(self) -> float | None: ...
    def probe_joint_axes(self) -> np.ndarray: ...
    def probe_actuation(self, tau: np.ndarray) -> np.ndarray: ...
    def probe_mass(self) -> float: ...
    def probe_gravity(self) -> float: ...
    def probe_extra_damping(self, damping: float): ...
    def probe_advance(self, h: float) -> np.ndarray: ...
    def probe_com_velocity(self) -> np.ndarray: ...
    def com(self) -> np.ndarray: ...


def joint_axes(robot, data, q: np.ndarray, joints: list[str]) -> np.ndarray:
    """(n, 3) world axes of 1-DOF controller joints at q (nq,)."""
    import pinocchio as pin

    model = robot.model
    pin.computeJointJacobians(model, data, q)
    out = []
    for j in joints:
        jid = model.getJointId(j)
        jac = pin.getJointJacobian(model, data, jid, pin.WORLD)
        col = jac[:, model.joints[jid].idx_v]
        ang = col[3:6]
        out.append(ang / np.linalg.norm(ang) if np.linalg.norm(ang) > 1e-9 else col[:3] / np.linalg.norm(col[:3]))
    return np.array(out)


def _compare_kinematics(robot, backend: FitProbe, q: np.ndarray, data, matched: list[tuple[str, int, int]],
                        rep: FitReport) -> None:
    """FK, contact, COM and loop residuals at controller configuration q (plant set by reset)."""
    import pinocchio as pin

    backend.reset(q)
    rep.reset_loop = max(rep.reset_loop, float(backend.reset_loop_residual))
    qc = backend.state().q
    pin.framesForwardKinematics(robot.model, data, qc)
    pin.centerOfMass(robot.model, data, qc)
    for name, fid, bid in matched:
        of = data.oMf[fid]
        pos, rot = backend.probe_body_pose(bid)
        dp = float(np.linalg.norm(of.translation - pos))
        da = float(np.linalg.norm(pin.log3(of.rotation.T @ rot)))
        rep.fk_by_name[name] = max(rep.fk_by_name.get(name, 0.0), dp)
        if dp > rep.fk_position[1]:
            rep.fk_position = (name, dp)
        if da > rep.fk_angle[1]:
            rep.fk_angle = (name, da)
    for c in robot.contacts:
        p = data.oMf[robot.model.getFrameId(c.name)].translation
        dist = backend.probe_contact_offset(c.name, p)
        if dist is None:
            rep.contact_by_point.setdefault(c.name, float("nan"))
            continue
        rep.contact_by_point[c.name] = max(rep.contact_by_point.get(c.name, 0.0), dist)
        if dist > rep.contact_surface[1]:
            rep.contact_surface = (c.name, dist)
    rep.com = max(rep.com, float(np.linalg.norm(data.com[0] - backend.com())))
    rep.loop = max(rep.loop, backend.estimator.residual(qc))
    rep.configurations += 1


def _velocity_residual(robot, backend: FitProbe, q: np.ndarray,
                       rng: np.random.Generator) -> tuple[tuple[str, float], tuple[str, float]]:
    """Velocity map vs finite differences of the position map at q with a random v: the worst
    (name, residual) over the base and measured joints, and over the estimated joints."""
    import pinocchio as pin

    v = rng.normal(0.0, 1.0, backend.nv)
    est = backend.estimator
    if est.iv.size:  # loop-consistent passive rates
        jac = robot.loop_jacobian(q)
        v[est.iv] = 0.0
        v[est.iv] = -np.linalg.lstsq(jac[:, est.iv], jac @ v, rcond=None)[0]
    backend.reset(q, v)
    s0 = backend.state()
    h = 1e-6
    est.reset(s0.q)
    q1 = backend.probe_advance(h)
    fd = pin.difference(robot.model, s0.q, q1) / h
    err = np.abs(fd - s0.v)
    names = ["base vx", "base vy", "base vz", "base wx", "base wy", "base wz"]
    names += [robot.model.names[jid] for jid in range(2, robot.model.njoints)]
    estimated = np.isin(np.arange(err.size), est.iv)
    out = []
    for sel in (~estimated, estimated):
        idx = np.flatnonzero(sel)
        if not idx.size:
            out.append(("", 0.0))
            continue
        k = int(idx[np.argmax(err[idx])])
        out.append((names[k] if k < len(names) else f"v[{k}]", float(err[k])))
    return out[0], out[1]


def check_fit(robot, backend: FitProbe, tolerance: FitTolerance | None = None, n_random: int = 3,
              seed: int = 0, settle_time: float = 0.5, settle_damping: float = 20.0) -> FitReport:
    """Compare a user plant with the controller model through the backend's map.

    Resets the backend (leaves it reset at ``robot.q_stand``). Measures FK of the bodies whose
    names match (minus the map's ``skip_bodies``) and of the contact points at the standing
    pose and ``n_random`` random loop-closed configurations, the COM, the plant's loop
    residual after each reset, the velocity map (finite differences), joint axes, actuation
    (torque per unit command), plant vs model mass, and the standing load: the robot is held
    by a joint PD on the actuated joints for ``settle_time`` s, with ``settle_damping``
    N m s/rad added to every robot joint meanwhile (the spring mode rings otherwise; restored
    after), and the vertical floor force over the last 0.2 s, balanced by the change of the
    COM momentum, is compared with m g (skipped without gravity or on a slope).

    Returns:
        A :class:`FitReport`; ``report.problems`` lists what exceeds ``tolerance``.
    """
    import pinocchio as pin

    tol = tolerance or FitTolerance()
    rep = FitReport()
    data = robot.model.createData()
    body_frames = {f.name: i for i, f in enumerate(robot.model.frames) if f.type == pin.FrameType.BODY}
    skip = set(backend.plant_map.skip_bodies)
    matched = []
    for name, b in backend.probe_bodies().items():
        if name in body_frames:
            if name in skip:
                rep.skipped_bodies.append(name)
            else:
                matched.append((name, body_frames[name], b))
    rep.matched_bodies = [n for n, _, _ in matched]

    # kinematics at standing and random configurations
    rng = np.random.default_rng(seed)
    configs = [robot.q_stand.copy()] + [robot.random_configuration(rng) for _ in range(n_random)]
    for q in configs:
        _compare_kinematics(robot, backend, q, data, matched, rep)

    # joint axes at standing
    backend.reset()
    axes_c = joint_axes(robot, data, robot.q_stand, backend._mapped)
    for j, ac, ap in zip(backend._mapped, axes_c, backend.probe_joint_axes()):
        rep.axis_by_joint[j] = float(1.0 - ac @ ap)
    rep.axis = max(rep.axis_by_joint.items(), key=lambda kv: kv[1])
    clearance = backend.probe_stand_clearance()
    rep.stand_clearance = 0.0 if clearance is None else clearance

    # velocity map
    for q in configs[:2]:
        measured, estimated = _velocity_residual(robot, backend, q, rng)
        rep.velocity = max(rep.velocity, measured, key=lambda x: x[1])
        rep.velocity_estimated = max(rep.velocity_estimated, estimated, key=lambda x: x[1])

    # actuation: torque on each mapped joint per unit controller torque
    backend.reset()
    worst = (robot.actuated_joints[0], 0.0)
    for k, j in enumerate(robot.actuated_joints):
        tau = np.zeros(backend.nu)
        tau[k] = 1.0
        err = float(np.abs(backend.probe_actuation(tau) - tau).max())
        if err > worst[1]:
            worst = (j, err)
    rep.actuation = worst

    # masses
    rep.mass_plant = backend.probe_mass()
    rep.mass_model = robot.total_mass
    g = backend.probe_gravity()
    rep.weight = rep.mass_plant * g

    # standing load under a joint PD hold (extra joint damping while settling, restored after)
    if g > 0 and backend.config.slope == 0.0 and settle_time > 0:
        _standing_load(robot, backend, rep, settle_time, settle_damping)
    backend.reset()
    backend.estimator.clear_stats()
    _verdict(backend, rep, tol)
    return rep


def _standing_load(robot, backend: FitProbe, rep: FitReport, settle_time: float, settle_damping: float) -> None:
    backend.reset()
    iq = np.array([robot.joint_q_index(j) for j in robot.actuated_joints])
    iv = robot.actuated_v_indices
    q_ref = robot.q_stand[iq]
    kp, kd = 10.0 * backend.torque_limit, 0.1 * backend.torque_limit
    dt = backend.control_dt
    ticks = max(1, int(round(settle_time / dt)))
    tail = max(1, int(round(0.2 / dt)))
    fz, mapped_fn, total_fn, vz = [], [], [], []
    with backend.probe_extra_damping(settle_damping):
        for k in range(ticks):
            s = backend.state()
            backend.step(kp * (q_ref - s.q[iq]) - kd * s.v[iv])
            if k >= ticks - tail - 1:
                vz.append(float(backend.probe_com_velocity()[2]))
                fcs = backend.floor_contacts()
                fz.append(sum(float(fc.force[2]) for fc in fcs))
                total_fn.append(sum(fc.normal_force for fc in fcs))
                mapped_fn.append(sum(fc.normal_force for fc in fcs if fc.point is not None))
    window = len(vz) - 1
    # sum of vertical contact force over the window, balanced by the COM momentum change
    rep.normal_force = float(np.mean(fz[1:]) - rep.mass_plant * (vz[-1] - vz[0]) / (window * dt))
    rep.normal_force_raw = float(np.mean(total_fn[1:]))
    rep.contact_load = float(np.mean(mapped_fn[1:]) / max(np.mean(total_fn[1:]), 1e-12))
    rep.height_drop = float(robot.q_stand[2] - backend.state().q[2])


def _verdict(backend: FitProbe, rep: FitReport, tol: FitTolerance) -> None:
    """Fill ``rep.problems`` (worst first) and ``rep.model_differences``."""
    problems: list[tuple[float, str]] = []

    def fail(ratio: float, msg: str) -> None:
        if ratio > 1.0:
            problems.append((ratio, msg))

    for j, e in sorted(rep.axis_by_joint.items(), key=lambda kv: -kv[1]):
        if e > tol.axis:
            pj = backend.plant_map.joints[j]
            hint = " (the map sign looks flipped)" if e > 1.0 else ""
            fail(1e6 + e / tol.axis, f"joint {j!r} (plant {pj.plant!r}, sign {pj.sign:+.0f}): axis disagrees with "
                                     f"the model, 1 - cos = {e:.3g}{hint}")
    for name, e in sorted(rep.fk_by_name.items(), key=lambda kv: -kv[1])[:5]:
        fail(e / tol.position, f"FK residual of {name!r}: {e:.3g} m (> {tol.position:g}; [check] skip_bodies "
                               f"leaves out a body whose frame differs)")
    for name, e in sorted(rep.contact_by_point.items(), key=lambda kv: -np.nan_to_num(kv[1])):
        if math.isnan(e):
            rep.model_differences.append(f"contact point {name!r}: not measured (its plant geoms are meshes or planes)")
        elif e > tol.contact_position:
            fail(e / tol.contact_position, f"contact point {name!r} is {e:.3g} m off its plant geoms' surface "
                                           f"(> contact_position {tol.contact_position:g})")
        elif e > _REPORTED_OFFSET:
            rep.model_differences.append(f"contact point {name!r} is {1e3 * e:.2f} mm off its plant geoms' surface")
    fail(rep.fk_angle[1] / tol.angle, f"orientation residual of {rep.fk_angle[0]!r}: {rep.fk_angle[1]:.3g} rad")
    fail(rep.com / tol.com, f"COM residual {rep.com:.3g} m")
    fail(rep.velocity[1] / tol.velocity, f"velocity map residual {rep.velocity[1]:.3g} on {rep.velocity[0]}")
    name, e = rep.velocity_estimated
    fail(e / tol.velocity_estimated, f"velocity map residual {e:.3g} on the estimated joint {name!r} (> "
                                     f"velocity_estimated {tol.velocity_estimated:g})")
    if tol.velocity < e <= tol.velocity_estimated:
        rep.model_differences.append(f"velocity of the estimated joint {name!r} differs from its position's rate "
                                     f"by {e:.3g} (the controller's loops do not close exactly on the plant)")
    fail(rep.actuation[1] / tol.actuation, f"actuation of {rep.actuation[0]!r}: {rep.actuation[1]:.3g} N m per N m "
                                           f"commanded (check the actuator gear in the map)")
    fail(rep.loop / tol.loop, f"loop residual of the estimated joints {rep.loop:.3g} m (loop topology differs?)")
    if _REPORTED_LOOP < rep.loop <= tol.loop:
        rep.model_differences.append(f"the controller's loops close to {1e3 * rep.loop:.2f} mm with the plant's "
                                     f"measured joints (its loop geometry differs)")
    fail(rep.reset_loop / tol.reset_loop, f"the plant's own loops stay open by {rep.reset_loop:.3g} m at reset")
    dm = abs(rep.mass_plant - rep.mass_model) / rep.mass_model
    fail(dm / tol.mass_rel, f"plant mass {rep.mass_plant:.3f} kg vs model {rep.mass_model:.3f} kg")
    if dm > 1e-4 and dm <= tol.mass_rel:
        rep.model_differences.append(f"mass {rep.mass_plant:.3f} kg vs model {rep.mass_model:.3f} kg")
    fail(abs(rep.stand_clearance) / tol.contact_position, f"contact geoms at the standing pose are "
                                                          f"{rep.stand_clearance:+.3g} m from the floor")
    if _REPORTED_OFFSET < abs(rep.stand_clearance) <= tol.contact_position:
        rep.model_differences.append(f"contact geoms at the standing pose are {1e3 * rep.stand_clearance:+.2f} mm "
                                     f"from the floor")
    if not math.isnan(rep.normal_force):
        fail(abs(rep.normal_force - rep.weight) / rep.weight / tol.normal_force_rel,
             f"standing floor force {rep.normal_force:.1f} N vs m g {rep.weight:.1f} N (floor geoms or "
             f"contact reporting wrong?)")
        fail(tol.contact_load / max(rep.contact_load, 1e-9), f"only {100 * rep.contact_load:.0f} % of the standing "
                                                             f"load is on the mapped contact geoms")
    rep.problems = [msg for _, msg in sorted(problems, key=lambda p: -p[0])]
