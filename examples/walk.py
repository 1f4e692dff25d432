"""Walk at a commanded velocity with S2S foot placement (H-LIP or adaptive) on the TSC-QP.

    python examples/walk.py                                   # E1: 0 -> 0.5 -> 1.0 m/s forward, 0.3 m/s sideways
    python examples/walk.py --controller hlip --backend pybullet
    python examples/walk.py --preset lateral                  # T = 0.4 s, z0 = 0.65 m, lateral plateaus
    python examples/walk.py --payload 10 --profile 0:0:10,1.0:0:20    # E2: unknown 10 kg box
    python examples/walk.py --robot g1                        # the G1's own gait (ROBOT_GAITS)

Per 1 ms control tick: observe (measured state, foot contacts) -> plan (gait clock, S2S
step from the stepping controller, output references) -> QP (torques) -> step the simulator.
The controller always uses the nominal robot model: payloads, heavy legs, pushes, slopes
and velocity bias are unknown to it.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import TYPE_CHECKING

import numpy as np

from harness.cli import CONTROLLERS, add_plant_arguments, finite_float, nonnegative_float, parser, plant_draw, plant_options, positive_float
from harness.recorder import TimeSeries
from harness.results import RunGuard, WallClock, exit_status, finish, finish_early, release_folder, run_dir
from harness.episode import contact_arrows

if TYPE_CHECKING:  # the heavy modules are imported after the command line is checked (--help is fast)
    import planners
    from wbc.walking import WalkingController

FALL_HEIGHT = 0.55  # m: pelvis below this has fallen
FALL_TILT_DEG = 45.0
MAX_FORCE = 5000.0  # N: the largest push or drag accepted (Cassie weighs 330 N)
WINDOW = 3.0  # s: velocities are measured over the last 3 s of each plateau
MAX_YAW_RATE = 2.0  # rad/s: the largest yaw-rate command accepted
YAW_ACCEL = 1.0  # rad/s^2: rate limit of the yaw-rate command
PRESETS = {  # the two gaits of the paper's E1 (velocity tracking)
    "sagittal": dict(t_ssp=0.3, z0=0.75, profile="0:0:10,0.5:0:10,1.0:0:10,0:0.3:10"),
    "lateral": dict(t_ssp=0.4, z0=0.65, profile="0:0:10,0:0.2:10,0:0.4:10"),
}
#: each robot's own gait: T, z0 and the E1 profile scaled to it, where the pelvis has fallen, and
#: the WalkingConfig fields that differ from Cassie's (the presets above are Cassie's)
ROBOT_GAITS = {
    "cassie": dict(fall_height=FALL_HEIGHT, config={}),
    # G1: COM 0.69 m standing; z0 = 0.66 keeps the knees bent at the longest step. T = 0.4 s:
    # lambda T = sqrt(g / z0) T = 1.54 (Cassie 1.08), the 0.8 m/s plateau then asks 0.32 m steps
    # of a 0.6 m leg. Flat feet: the stance ankle keeps its torque, bounded by the sole's CoP
    # limits (FlatContact), so the S2S origin is the sole centre. Feet 0.24 m apart.
    "g1": dict(t_ssp=0.4, z0=0.66, profile="0:0:10,0.4:0:10,0.8:0:10,0:0.3:10", fall_height=0.45,
               config=dict(zero_stance_ankle_torque=False, step_width=0.24, z_max=0.1, launch_offset=0.04)),
    # Bolt: COM 0.33 m standing, z0 = 0.30; T = 0.2 s (lambda T = 1.14, near Cassie's). Point
    # feet: no ankle torque to zero (the nearest motor is the knee). It weighs 12 N: touchdown
    # at 3 N. Speeds scaled by leg length (0.4 / 0.9 of Cassie's). Two points span no support
    # area, so it cannot stand while settling: settle and launch are short.
    "bolt": dict(t_ssp=0.2, z0=0.30, profile="0:0:10,0.2:0:10,0.4:0:10,0:0.15:10", fall_height=0.2,
                 config=dict(zero_stance_ankle_torque=False, step_width=0.2, z_max=0.05, launch_offset=0.03,
                             touchdown_force=3.0, settle_time=0.02, launch_time=0.25)),
}


def parse_profile(text: str) -> list[tuple[float, float, float, float]]:
    """``"vx:vy:seconds,..."`` or ``"vx:vy:wz:seconds,..."`` (m/s, m/s, rad/s, s; the two forms
    may be mixed, wz = 0 in the first) -> [(vx, vy, wz, duration)]; ValueError names a bad entry."""
    if not text.strip():
        raise ValueError("--profile is empty: expected vx:vy:seconds or vx:vy:wz:seconds entries")
    out = []
    for item in text.split(","):
        parts = item.split(":")
        try:
            if len(parts) not in (3, 4):
                raise ValueError
            values = [float(x) for x in parts]
        except ValueError:
            raise ValueError(f"bad profile entry {item!r} (--profile): expected vx:vy:seconds or vx:vy:wz:seconds") \
                from None
        vx, vy, wz, dur = values if len(values) == 4 else (values[0], values[1], 0.0, values[2])
        if not all(np.isfinite([vx, vy, wz, dur])):
            raise ValueError(f"bad profile entry {item!r} (--profile): values must be finite")
        if dur <= 0:
            raise ValueError(f"bad profile entry {item!r} (--profile): duration must be > 0")
        if max(abs(vx), abs(vy)) > 5.0:
            raise ValueError(f"bad profile entry {item!r} (--profile): |velocity| must be <= 5 m/s")
        if abs(wz) > MAX_YAW_RATE:
            raise ValueError(f"bad profile entry {item!r} (--profile): |wz| must be <= {MAX_YAW_RATE:g} rad/s")
        out.append((vx, vy, wz, dur))
    return out


def parse_pushes(text: str) -> list[tuple[float, float, float, float]]:
    """``"Fx:Fy:start:seconds,..."`` -> [(Fx, Fy, start, duration)] (N, s); ValueError names a bad entry."""
    if not text.strip():
        raise ValueError("--push is empty: expected Fx:Fy:start:seconds,...")
    out = []
    for item in text.split(","):
        try:
            fx, fy, t0, dur = (float(x) for x in item.split(":"))
        except ValueError:
            raise ValueError(f"bad --push {item!r}: expected Fx:Fy:start:seconds") from None
        if not all(np.isfinite([fx, fy, t0, dur])) or t0 < 0 or dur <= 0 or max(abs(fx), abs(fy)) > MAX_FORCE:
            raise ValueError(f"bad --push {item!r}: forces finite and within +-{MAX_FORCE:g} N, start >= 0 s, "
                             "duration > 0 s")
        out.append((fx, fy, t0, dur))
    return out


def parse_drag(text: str) -> tuple[float, float]:
    """``"Fx:Fy"`` -> (Fx, Fy) N; ValueError names a bad value."""
    try:
        fx, fy = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"bad --drag {text!r}: expected Fx:Fy (N)") from None
    if not np.isfinite([fx, fy]).all() or max(abs(fx), abs(fy)) > MAX_FORCE:
        raise ValueError(f"bad --drag {text!r}: forces must be finite and within +-{MAX_FORCE:g} N")
    return fx, fy


def pelvis_force(drag: tuple[float, float] | None, pushes: list, ramp_start: float):
    """The pelvis force profile ``t -> (3,)``: a drag ramped in over 5 s plus push pulses (None: none)."""
    import backends

    parts = []
    if drag is not None and any(drag):
        parts.append(backends.ramp([drag[0], drag[1], 0.0], 5.0, start=ramp_start))
    parts += [backends.pulse([fx, fy, 0.0], t0, dur) for fx, fy, t0, dur in pushes]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return lambda t: sum(f(t) for f in parts)


class VelocityProfile:
    """Plateaus of commanded ``(vx, vy, wz)`` after ``t0``, changed at a limited rate (``rate``
    m/s^2 for the velocities, ``yaw_rate`` rad/s^2 for wz).

    ``plateaus``: ``(vx, vy, wz, seconds)`` entries (``(vx, vy, seconds)`` ones mean wz = 0).
    """

    def __init__(self, plateaus: list[tuple], t0: float, rate: float, yaw_rate: float = YAW_ACCEL) -> None:
        self.plateaus = [tuple(p) if len(p) == 4 else (p[0], p[1], 0.0, p[2]) for p in plateaus]
        self.t0, self.rate, self.yaw_rate = t0, rate, yaw_rate
        self.ends = t0 + np.cumsum([p[3] for p in self.plateaus])
        self.cmd = np.zeros(3)

    def target(self, t: float) -> np.ndarray:
        if t < self.t0:
            return np.zeros(3)
        k = min(int(np.searchsorted(self.ends, t, side="right")), len(self.plateaus) - 1)
        return np.array(self.plateaus[k][:3])

    def __call__(self, t: float, dt: float, state=None) -> np.ndarray:
        """The command (3,) at ``t``, ``dt`` after the last call (``state``: unused here; a path
        follower reads the robot's pose from it)."""
        limit = np.array([self.rate, self.rate, self.yaw_rate]) * dt
        self.cmd += np.clip(self.target(t) - self.cmd, -limit, limit)
        return self.cmd.copy()


def heading_frame_velocity(steps) -> np.ndarray | None:
    """(2,) mean velocity from foot placement over ``steps`` (touchdowns in order), in the heading
    frame: each same-foot period ``i -> i + 2`` (a whole P2 period) rotated into the mean heading
    of its two steps; the sum of the displacements over the sum of the periods (None: < 3 steps)."""
    if len(steps) < 3:
        return None
    dist, time = np.zeros(2), 0.0
    for a, m, b in zip(steps[:-2], steps[1:-1], steps[2:]):
        yaw = m.heading + 0.5 * float(np.angle(np.exp(1j * (b.heading - m.heading))))
        c, s = np.cos(yaw), np.sin(yaw)
        d = b.foothold[:2] - a.foothold[:2]
        dist += (c * d[0] + s * d[1], -s * d[0] + c * d[1])
        time += b.t - a.t
    return dist / time if time > 0 else None


def plateau_velocities(steps, profile: VelocityProfile) -> list[dict]:
    """Mean velocity from foot placement over the last WINDOW s of each completed plateau, in
    the heading frame, and the yaw rate of the base over the same window.

    Velocity: :func:`heading_frame_velocity` of the touchdowns in the window; yaw rate: the
    base yaw at the touchdowns, unwrapped, first to last, over the time.
    """
    out = []
    start = profile.t0
    for (vx, vy, wz, _), end in zip(profile.plateaus, profile.ends):
        entry = {"commanded": [vx, vy], "measured": None, "error": None, "window_s": [end - WINDOW, end],
                 "commanded_yaw_rate": wz, "yaw_rate": None, "yaw_rate_error": None}
        sel = [s for s in steps if end - WINDOW <= s.t <= end]
        if len(sel) >= 3 and end - WINDOW >= start:
            span = sel[-1].t - sel[0].t
            v = heading_frame_velocity(sel)
            if v is not None and span > 0:
                entry["measured"] = v.tolist()
                entry["error"] = (v - [vx, vy]).tolist()
                yaw = np.unwrap([s.base_yaw for s in sel])
                entry["yaw_rate"] = float((yaw[-1] - yaw[0]) / span)
                entry["yaw_rate_error"] = entry["yaw_rate"] - wz
        out.append(entry)
        start = end
    return out


def foot_placement_velocity(step_t: np.ndarray, footholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times (n-2,), velocity (n-2, 2)) from the same-foot displacement between touchdowns.

    ``step_t (n,)``: touchdown times; ``footholds (n, >=2)``: where each touchdown landed.
    """
    if len(step_t) < 3:
        return np.zeros(0), np.zeros((0, 2))
    fh = footholds[:, :2]
    return step_t[2:], (fh[2:] - fh[:-2]) / (step_t[2:] - step_t[:-2])[:, None]


def plot(series: dict[str, np.ndarray], path: str, meta: dict | None = None) -> None:
    """The run's figure. ``meta`` (optional): ``title``, ``plateaus`` (summary entries: their
    measurement windows are shaded with the error written on them) and ``fell_at`` (s)."""
    import matplotlib.pyplot as plt

    meta = meta or {}
    fig, ax = plt.subplots(6, 1, figsize=(10, 16), sharex=True)
    t = series.get("t", np.zeros(0))
    if len(t):
        ax[0].plot(t, series["v_cmd"][:, 0], "k--", label="commanded vx")
        ax[0].plot(t, series["v_cmd"][:, 1], "k:", label="commanded vy")
    if "step_t" in series and len(series["step_t"]) > 2:
        st = series["step_t"]
        tv, v = foot_placement_velocity(st, series["step_foothold"])
        ax[0].plot(tv, v[:, 0], ".-", ms=3, label="actual vx (foot placement)")
        ax[0].plot(tv, v[:, 1], ".-", ms=3, label="actual vy (foot placement)")
        ax[1].plot(st, series["step_u_cmd"][:, 0], ".", ms=3, label="commanded step x")
        ax[1].plot(st, series["step_u_actual"][:, 0], "x", ms=3, label="actual step x")
        ax[1].plot(st, series["step_u_cmd"][:, 1], ".", ms=3, label="commanded step y")
        ax[1].plot(st, series["step_u_actual"][:, 1], "x", ms=3, label="actual step y")
        # the learned S2S models relative to where they started: A and B entries in % of their
        # initial value, the offsets C in their own units (m, m/s)
        names = ["A11", "A12", "A21", "A22", "B1", "B2"]
        for row, key, axis in ((2, "step_theta_sagittal", "sagittal"), (3, "step_theta_lateral", "lateral")):
            theta = series[key]
            base = theta[0]
            for k, name in enumerate(names):
                ref = base[k] if abs(base[k]) > 1e-6 else 1.0
                ax[row].plot(st, 100.0 * (theta[:, k] - base[k]) / abs(ref), label=name)
            ax[4].plot(st, theta[:, 6] - base[6], label=f"C1 {axis} (m)")
            ax[4].plot(st, theta[:, 7] - base[7], label=f"C2 {axis} (m/s)")
    if "v_cmd" in series and series["v_cmd"].shape[1] > 2 and np.any(series["v_cmd"][:, 2] != 0):  # turning
        q = series["q"]
        from robots.spatial import base_yaw

        yaw = np.unwrap(base_yaw(q))
        rate = np.gradient(yaw, t) if len(t) > 1 else np.zeros_like(t)
        k = max(len(t) // 2000, 1)
        ax[0].plot(t, series["v_cmd"][:, 2], "k-.", label="commanded wz (rad/s)")
        ax[0].plot(t[::k], np.convolve(rate, np.ones(300) / 300, "same")[::k], label="actual wz (rad/s, 0.3 s mean)")
    for pl in meta.get("plateaus", []):  # the measurement windows and their errors
        lo, hi = pl["window_s"]
        ax[0].axvspan(lo, hi, color="tab:green", alpha=0.12)
        if pl.get("error") is not None:
            ax[0].text((lo + hi) / 2, 0.97, f"err {pl['error'][0]:+.3f}\n{pl['error'][1]:+.3f}", ha="center",
                       va="top", fontsize=7, transform=ax[0].get_xaxis_transform())
    if meta.get("fell_at") is not None:
        for a in ax:
            a.axvline(meta["fell_at"], color="r", lw=1.5)
        ax[0].text(meta["fell_at"], 0.5, " fell", color="r", transform=ax[0].get_xaxis_transform())
    ax[0].set_ylabel("velocity (m/s),\nyaw rate (rad/s)")
    ax[1].set_ylabel("step size (m)")
    ax[2].set_ylabel("sagittal S2S A, B\n(% of initial)")
    ax[3].set_ylabel("lateral S2S A, B\n(% of initial)")
    ax[4].set_ylabel("S2S offsets C\n(change: m, m/s)")
    if len(t):
        ax[5].plot(t, series["com"][:, 2], label="COM height")
    ax[5].set_ylabel("COM height (m)")
    ax[5].set_xlabel("time (s)")
    if meta.get("title"):
        ax[0].set_title(meta["title"], fontsize=10)
    for a in ax:
        if a.get_legend_handles_labels()[0]:  # no steps yet: nothing to label
            a.legend(fontsize=7, ncol=4)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run_title(args, draw) -> str:
    """robot, controller, engine and the disturbances of a run, for its plot."""
    parts = [f"{args.robot} / {getattr(args, 'controller', '')} / {args.backend}"]
    for name, unit in (("payload", "kg payload"), ("drag", "N drag"), ("push", "push"), ("slope", "rad slope"),
                       ("velocity_bias", "m/s velocity bias")):
        value = getattr(args, name, None)
        if value:
            parts.append(f"{value} {unit}")
    if getattr(args, "leg_scale", 1.0) != 1.0:
        parts.append(f"legs x{args.leg_scale:g}")
    if draw is not None:
        parts.append(f"plant {draw.label}")
    if getattr(args, "plant", None):
        parts.append(f"plant file {os.path.basename(args.plant)}")
    return ", ".join(parts)


def predicted_world_state(walker: "WalkingController") -> np.ndarray:
    """(6,) S2S predicted pre-impact COM state in the world: [position, velocity]."""
    sole = walker.pivot_position(walker.clock.stance.value)  # the origin of the S2S state
    c, s = np.cos(walker.heading), np.sin(walker.heading)
    rot = np.array([[c, -s], [s, c]])
    p = rot @ walker.x_pre[:, 0]
    v = rot @ walker.x_pre[:, 1]
    return np.array([sole[0] + p[0], sole[1] + p[1], sole[2] + walker.config.z0, v[0], v[1], 0.0])


def model_vector(model: "planners.S2SModel") -> np.ndarray:
    return np.concatenate([model.A.ravel(), model.B, model.C])


def main(argv: list[str] | None = None) -> dict:
    p = parser("walk", __doc__.splitlines()[0], robots=tuple(ROBOT_GAITS), default_duration=0.0)
    p.add_argument("--controller", default="adaptive-state", choices=CONTROLLERS,
                   help="stepping controller (default %(default)s)")
    p.add_argument("--preset", default="sagittal", choices=sorted(PRESETS), help="gait and profile of E1")
    p.add_argument("--profile", default=None, help="velocity plateaus vx:vy:seconds or vx:vy:wz:seconds (m/s, rad/s, s), "
                   "comma-separated (default: the preset's)")
    p.add_argument("--T", dest="t_ssp", type=positive_float, default=None, help="step (single support) time, s")
    p.add_argument("--z0", type=positive_float, default=None, help="COM height, m")
    p.add_argument("--gamma", type=positive_float, default=0.2, help="adaptation gain (Gamma = gamma I)")
    p.add_argument("--dead-zone", type=nonnegative_float, nargs=2, default=(0.0, 0.0), metavar=("P", "V"),
                   help="state-tracking dead zone on the prediction error (m, m/s)")
    p.add_argument("--z-neg", type=finite_float, default=-0.01, help="end height of the swing foot Bezier, m (< 0: strike)")
    p.add_argument("--gain", default="lqr", choices=("lqr", "deadbeat"), help="stepping feedback gain (default %(default)s)")
    p.add_argument("--impact-time", default="measured", choices=("measured", "nominal"),
                   help="horizon of the pre-impact prediction: measured step durations or T (default %(default)s)")
    p.add_argument("--safeguards", default="on", choices=("on", "off"),
                   help="learning safeguards of the adaptive controllers (README, 'Robustness'; default %(default)s)")
    p.add_argument("--accel", type=positive_float, default=0.5, help="rate limit of the velocity command, m/s^2")
    p.add_argument("--payload", type=nonnegative_float, default=0.0, help="unknown box on the pelvis, kg")
    p.add_argument("--leg-scale", type=positive_float, default=1.0, help="unknown leg mass/inertia factor")
    p.add_argument("--drag", default=None, help="horizontal drag on the pelvis 'Fx:Fy', ramped in over 5 s")
    p.add_argument("--push", default=None, help="pelvis pushes 'Fx:Fy:start:seconds,...' (N, s since the start)")
    p.add_argument("--slope", type=finite_float, default=0.0, help="floor slope about y, rad (> 0: the floor descends along +x, downhill walking forward)")
    p.add_argument("--velocity-bias", type=finite_float, default=0.0, help="bias on the forward COM velocity the stepping controller sees, m/s, ramped in over 5 s (E4)")
    add_plant_arguments(p)
    args = p.parse_args(argv)
    preset = PRESETS[args.preset]
    gait = ROBOT_GAITS[args.robot]
    if args.robot != "cassie":
        if args.preset != "sagittal":
            p.error(f"--preset {args.preset} is a Cassie gait; --robot {args.robot} walks its own (use --T, --z0, --profile)")
        preset = gait
    t_ssp = preset["t_ssp"] if args.t_ssp is None else args.t_ssp
    z0 = preset["z0"] if args.z0 is None else args.z0
    try:
        plateaus = parse_profile(preset["profile"] if args.profile is None else args.profile)
        drag = parse_drag(args.drag) if args.drag is not None else None
        pushes = parse_pushes(args.push) if args.push is not None else []
        if t_ssp > 2.0 or z0 > 2.0:
            raise ValueError(f"--T and --z0 must be at most 2 (s, m), got {t_ssp:g} and {z0:g}")
        if abs(args.slope) >= 0.5:
            raise ValueError(f"--slope must be within (-0.5, 0.5) rad, got {args.slope}")
        if abs(args.velocity_bias) > 5.0:
            raise ValueError(f"--velocity-bias must be within [-5, 5] m/s, got {args.velocity_bias}")
        if args.payload > 1000.0:
            raise ValueError(f"--payload must be <= 1000 kg, got {args.payload}")
        if args.leg_scale > 100.0:
            raise ValueError(f"--leg-scale must be <= 100, got {args.leg_scale}")
        import planners
        from wbc.walking import WalkingConfig

        cfg = WalkingConfig(controller=args.controller, t_ssp=t_ssp, z0=z0, gamma=args.gamma,
                            dead_zone=tuple(args.dead_zone), z_neg=args.z_neg,
                            impact_time=args.impact_time, gain=args.gain,
                            safeguards=planners.Safeguards() if args.safeguards == "on" else planners.Safeguards.off(),
                            # on a slope the swing foot lands parallel to the stance foot (as in the paper)
                            swing_orientation="stance" if args.slope else "level", **gait["config"])
    except ValueError as err:
        p.error(str(err))
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    if user_plant and (args.payload or args.leg_scale != 1.0):
        p.error("--payload and --leg-scale change stepwise's generated plant; with --plant edit your file instead")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = run_dir(args)
    head = {"robot": args.robot, "backend": args.backend, "controller": args.controller, "argv": argv or sys.argv[1:]}
    profile = VelocityProfile(plateaus, cfg.settle_time + cfg.launch_time, args.accel)
    try:
        return run(args, out, head, cfg, profile, drag, pushes, draw, user_plant)
    finally:
        release_folder(out)  # (done by finish; again here in case a bug escaped before it)


def plateau_summary(walker: "WalkingController", profile: VelocityProfile, series: dict | None = None) -> dict:
    """What walk.py measures: the velocity (and yaw rate) of each plateau, and the heading."""
    return {"plateaus": plateau_velocities(walker.steps, profile), **heading_summary(walker)}


def heading_summary(walker: "WalkingController") -> dict:
    """The commanded and measured final base heading (rad) and their difference."""
    yaw = float(np.unwrap([s.base_yaw for s in walker.steps])[-1]) if walker.steps else walker.base_heading
    return {"final_heading_cmd_rad": float(walker.base_heading), "final_heading_rad": yaw,
            "final_heading_error_rad": yaw - float(walker.base_heading)}


def run(args, out: str, head: dict, cfg, command, drag, pushes, draw, user_plant, plot_fn=None,
        measure=plateau_summary, on_viewer=None) -> dict:
    """Load the models, walk, write the results (whatever stops the walk).

    ``command(t, dt, state) -> (v_x, v_y, omega_z)`` is the velocity command source (a
    :class:`VelocityProfile` or a path follower; ``command.ends[-1]``: the default end time);
    ``measure(walker, command, series) -> dict``: what the example reports (``series``: the time
    series so far, name -> array); ``command.done`` True ends the run; ``on_viewer(viewer)``:
    extra drawing once the viewer is open (examples/path.py draws its path); ``plot_fn(series,
    path)``: the figure (default: :func:`plot` with the run's title, windows and fall).
    """
    from tqdm import tqdm

    import backends
    import robots
    from wbc.walking import WalkingController

    sim = viewer = None
    plant_reset_residual = None  # a user plant's own loop residual after the reset, m
    series = TimeSeries()
    fell, n_recorded = False, 0
    clock = WallClock()
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        plant = robots.load(args.robot, payload_mass=args.payload, leg_mass_scale=args.leg_scale, plant=draw)
        nominal = robots.load(args.robot)  # the controller's model: disturbances are unknown to it
        sim = backends.make(args.backend, plant, slope=args.slope, **user_plant)
        walker = WalkingController(nominal, cfg)
        sim.reset(walker.wbc.equilibrium_configuration(plant.q_stand))  # springs loaded as at rest
        plant_reset_residual = getattr(sim, "reset_loop_residual", None)
        sim.set_external_force(pelvis_force(drag, pushes, cfg.settle_time + cfg.launch_time))
        duration = args.duration or float(command.ends[-1])
        if args.viz:
            import viz

            viewer = viz.open_viewer(nominal, args.viz)
            if viewer is not None:
                viewer.set_floor(args.slope)
                if on_viewer is not None:
                    on_viewer(viewer)
        feet = nominal.feet
        clock = WallClock()
        ticks = int(round(duration / sim.control_dt))
        guard.running(f"running {args.controller} on {args.robot}/{args.backend}: {ticks} ticks ({duration:g} s) -> {out}")
        for _ in tqdm(range(ticks), desc=f"walk {args.controller}/{args.backend}",
                      leave=False, mininterval=2.0, disable=None):
            guard.check()  # SIGINT/SIGTERM: stop here, between whole ticks
            state = sim.measured_state()                                            # observe
            contacts = sim.contacts()
            foot_force = {f: sum(contacts[c].normal_force for c in names) for f, names in feet.items()}
            v_cmd = command(state.t, sim.control_dt, state)
            # E4: the bias on the stepping controller's velocity estimate comes in over 5 s of walking
            walker.velocity_bias[0] = args.velocity_bias * min(max((state.t - command.t0) / 5.0, 0.0), 1.0)
            res = walker.update(state.t, state.q, state.v, foot_force, tuple(v_cmd))  # plan + QP
            sim.step(res.tau)                                                       # simulate
            true = sim.state()
            predicted = predicted_world_state(walker)
            series.add(t=state.t, q=true.q, com=walker.cache.com, v_cmd=v_cmd, base_heading_cmd=walker.base_heading,
                       u_cmd=walker.u_cmd, solved=res.solved,
                       x_sagittal=walker.x_now[0], x_lateral=walker.x_now[1], swing_ref=walker.swing_ref,
                       target_foothold=walker.swing_target, predicted_state=predicted)
            for s in walker.steps[n_recorded:]:
                series.add(step_t=s.t, step_u_cmd=s.u_cmd, step_u_actual=s.u_actual, step_foothold=s.foothold,
                           step_x_sagittal=s.x_sagittal, step_x_lateral=s.x_lateral,
                           step_theta_sagittal=model_vector(walker.stepping.sagittal.model(s.stance)),
                           step_theta_lateral=model_vector(walker.stepping.lateral.model(s.stance)))
            n_recorded = len(walker.steps)
            if viewer is not None:
                viewer.update(state.t, true.q, com=walker.cache.com, footholds=[s.foothold for s in walker.steps[-8:]],
                              target_foothold=walker.swing_target, swing_ref=walker.swing_ref,
                              predicted_state=predicted, contact_forces=contact_arrows(walker.cache, contacts),
                              external_force=(true.q[:3], sim.applied_external_force))
            if getattr(command, "done", False):  # e.g. the end of a path
                break
            tilt = np.degrees(np.arccos(np.clip(1 - 2 * (true.q[3] ** 2 + true.q[4] ** 2), -1, 1)))
            height = true.q[2] - sim.config.floor_height(true.q[0], true.q[1])  # above the floor under it
            if height < ROBOT_GAITS[args.robot]["fall_height"] or tilt > FALL_TILT_DEG:
                fell = guard.fell = True
                logging.warning("robot fell at t = %.2f s (pelvis %.2f m above the floor, tilt %.0f deg)",
                                true.t, height, tilt)
                break
    wall = clock.elapsed()
    for closable in (sim, viewer):
        if closable is not None:
            closable.close()
    if not guard.started:
        return finish_early(out, head, guard, wall)
    sim_time = float(sim.time)
    measured = measure(walker, command, series.arrays())
    summary = {
        **head, "fell": fell, **guard.fields(),
        "sim_time_s": sim_time, "wall_time_s": wall, "realtime_factor": sim_time / wall if wall > 0 else 0.0,
        "ticks": series.rows("t"), "qp_failures": int(walker.wbc.qp.failures),
        "t_ssp": cfg.t_ssp, "z0": cfg.z0, "impact_time": args.impact_time, "gain": args.gain,
        "mean_step_duration_s": float(np.mean(np.diff([s.t for s in walker.steps]))) if len(walker.steps) > 1 else None, "gamma": args.gamma, "payload_kg": args.payload, "leg_scale": args.leg_scale,
        "slope_rad": args.slope, "drag": args.drag, "push": args.push, "velocity_bias": args.velocity_bias,
        "plant": None if draw is None else draw.to_dict(), "plant_file": args.plant, "plant_map": args.plant_map,
        "plant_mass_kg": plant.total_mass if not user_plant else None,
        "plant_reset_loop_residual_m": plant_reset_residual,
        "safeguards": args.safeguards, "learning": {**walker.stepping.diagnostics(), "frozen_steps_by_reason": dict(walker.frozen_steps)},
        "steps": len(walker.steps), "estimator_updates": walker.stepping.sagittal.n_updates,
        "estimator_refusals": walker.stepping.sagittal.n_refused + walker.stepping.lateral.n_refused,
        **measured,
    }
    if plot_fn is None:
        meta = {"title": run_title(args, draw), "plateaus": measured.get("plateaus", []),
                "fell_at": sim_time if fell else None}
        plot_fn = lambda s, p: plot(s, p, meta)  # noqa: E731
    summary = finish(out, summary, series, plot_fn)
    for pl in measured.get("plateaus", []):
        yaw = f" yaw rate {pl['yaw_rate']:.3f} rad/s" if pl.get("yaw_rate") is not None and pl["commanded_yaw_rate"] else ""
        fmt = (lambda xs: "--" if xs is None else "[" + ", ".join(f"{x:+.3f}" for x in xs) + "]")
        print(f"  plateau {pl['commanded']}: measured {fmt(pl['measured'])} error {fmt(pl['error'])}{yaw}")
    return summary


if __name__ == "__main__":
    sys.exit(exit_status(main()))
