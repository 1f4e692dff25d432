"""Quality of a walking run: how well the whole-body layer realises the gait that the S2S
planner asks for.

The adaptive S2S laws correct what the layer under them lets through; velocity errors and
falls alone do not show that layer. :func:`walking_quality` measures it from a run's time
series, over ``t >= t_from`` (3 s by default: settling and the launch are left out), from the
plant's own state where the figure is about the plant (the engine's COM, the true pelvis
attitude), and from the controller's references where it is about tracking them:

======================================  ==============================================================
key                                     meaning
======================================  ==============================================================
``com_height_mean_m``                   mean COM height above the stance sole, m
``com_height_std_m``                    its standard deviation, m
``com_height_p2p_m``                    its peak to peak, m
``com_height_error_rms_m``              RMS of (COM height above the stance sole - z0), m (the
                                        paper's constant-height output)
``com_height_error_max_m``              its largest magnitude, m
``pelvis_roll_max_deg``                 largest |roll| of the pelvis (heading frame), deg
``pelvis_roll_rms_deg``                 its RMS, deg
``pelvis_pitch_max_deg``                largest |pitch|, deg
``pelvis_pitch_rms_deg``                its RMS, deg
``swing_tracking_rms_m``                RMS distance of the swing sole from its Bezier reference, m
``landing_error_median_m``              median horizontal distance of a touchdown from the foothold
                                        planned at the tick before it, m
``landing_error_p95_m``                 its 95th percentile, m
``touchdown_ratio_median``              median step duration (touchdown to touchdown) / T
``touchdown_ratio_iqr``                 its interquartile range
``torque_saturation_share``             share of ticks with any motor within 0.1 % of its limit
``torque_saturation_max_joint_share``   the largest share of ticks one motor spends there
``torque_saturation_by_joint``          motor (joint name) -> its share of ticks there (a table)
``torso_roll_max_deg``                  largest |roll| of the torso frame (heading frame), deg: the
                                        gait's ``torso_frame`` (the base's when it names none)
``torso_pitch_max_deg``                 largest |pitch| of the torso frame, deg
``torso_pitch_rms_deg``                 its RMS, deg
``stance_slip_p95_m``                   95th percentile over stance phases of the largest horizontal
                                        displacement of the stance sole from where it landed, m
``qp_failures``                         QP solves that failed (whole run)
``qp_failures_per_1000_ticks``          the same per 1000 control ticks
======================================  ==============================================================

A figure with nothing to measure (no tick or no step in the window) is None.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from robots.spatial import base_roll_pitch, rotations_roll_pitch

#: the keys of :func:`walking_quality`'s result, in order
QUALITY_KEYS = (
    "com_height_mean_m", "com_height_std_m", "com_height_p2p_m", "com_height_error_rms_m", "com_height_error_max_m",
    "pelvis_roll_max_deg", "pelvis_roll_rms_deg", "pelvis_pitch_max_deg", "pelvis_pitch_rms_deg",
    "swing_tracking_rms_m", "landing_error_median_m", "landing_error_p95_m",
    "touchdown_ratio_median", "touchdown_ratio_iqr", "torque_saturation_share", "stance_slip_p95_m",
    "qp_failures", "qp_failures_per_1000_ticks",
    "torque_saturation_max_joint_share", "torso_roll_max_deg", "torso_pitch_max_deg", "torso_pitch_rms_deg",
    "torque_saturation_by_joint",
)
#: the key whose value is a table (motor -> share), not a number
BY_JOINT_KEY = "torque_saturation_by_joint"
#: time (s) from which a walking run's quality is measured
T_FROM = 3.0
#: a motor within this fraction of its limit counts as saturated
SATURATION_TOLERANCE = 1e-3


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else None


def _max_abs(x: np.ndarray) -> float | None:
    return float(np.max(np.abs(x))) if x.size else None


def _percentile(x: np.ndarray, p: float) -> float | None:
    return float(np.percentile(x, p)) if x.size else None


def stance_slips(stance: np.ndarray, sole: np.ndarray) -> np.ndarray:
    """(k,) per stance phase, the largest horizontal distance (m) of the stance sole from its
    position at the phase's first tick.

    ``stance (n,)``: the stance foot of each tick (any labels; a change starts a new phase);
    ``sole (n, 3)``: the stance sole's world position at each tick.
    """
    if len(stance) == 0:
        return np.zeros(0)
    starts = np.flatnonzero(np.r_[True, stance[1:] != stance[:-1]])
    ends = np.r_[starts[1:], len(stance)]
    return np.array([float(np.max(np.linalg.norm(sole[a:b, :2] - sole[a, :2], axis=1))) for a, b in zip(starts, ends)])


def landing_errors(t: np.ndarray, target: np.ndarray, step_t: np.ndarray, foothold: np.ndarray) -> np.ndarray:
    """(k,) horizontal distance (m) of each touchdown's foothold from the foothold planned at
    the last tick before it (the touchdown tick already plans the next step).

    ``t (n,)`` tick times, ``target (n, 3)`` planned foothold at each tick, ``step_t (k,)``
    touchdown times, ``foothold (k, 3)`` where each touchdown landed.
    """
    idx = np.searchsorted(t, step_t, side="left") - 1
    ok = idx >= 0
    return np.linalg.norm(foothold[ok, :2] - target[idx[ok], :2], axis=1)


def walking_quality(*, t: np.ndarray, com: np.ndarray, q: np.ndarray, stance: np.ndarray, stance_sole: np.ndarray,
                    swing_foot: np.ndarray, swing_ref: np.ndarray, target_foothold: np.ndarray,
                    step_t: np.ndarray, step_foothold: np.ndarray, tau: np.ndarray | None,
                    torque_limit: np.ndarray | None, z0: float, t_ssp: float, qp_failures: int,
                    t_from: float = T_FROM, joint_names: list[str] | None = None,
                    torso_rotation: np.ndarray | None = None) -> dict[str, float | int | None]:
    """The quality figures of a walking run (see the module docstring for each key).

    Args:
        t: (n,) tick times, s.
        com: (n, 3) the plant's COM (the engine's, not the controller model's), m.
        q: (n, nq) the plant's configuration (Pinocchio order: the base quaternion at 3:7).
        stance: (n,) stance foot of each tick (labels; a change is a touchdown).
        stance_sole: (n, 3) world position of the stance sole (the COM height's origin), m.
        swing_foot, swing_ref: (n, 3) swing sole position and its reference, m.
        target_foothold: (n, 3) the planned foothold of the current step at each tick, m.
        step_t: (k,) touchdown times; step_foothold: (k, 3) where they landed.
        tau: (n, nu) commanded motor torques (joint side) or None; torque_limit: (nu,) or None.
        z0: commanded COM height above the stance sole, m; t_ssp: step duration T, s.
        qp_failures: failed QP solves over the run.
        t_from: start of the measured window, s.
        joint_names: (nu,) the motors' joint names (the keys of ``torque_saturation_by_joint``;
            default ``motor_0``, ``motor_1``...).
        torso_rotation: (n, 3, 3) world rotation of the torso frame at each tick (None: the
            torso figures are the base's).
    """
    t = np.asarray(t, float)
    win = t >= t_from
    n_ticks = int(len(t))
    out: dict[str, float | int | None] = dict.fromkeys(QUALITY_KEYS)
    out["qp_failures"] = int(qp_failures)
    out["qp_failures_per_1000_ticks"] = 1000.0 * qp_failures / n_ticks if n_ticks else None
    if not np.any(win):
        return out
    height = np.asarray(com, float)[win, 2] - np.asarray(stance_sole, float)[win, 2]
    out["com_height_mean_m"] = float(np.mean(height))
    out["com_height_std_m"] = float(np.std(height))
    out["com_height_p2p_m"] = float(np.ptp(height))
    out["com_height_error_rms_m"] = _rms(height - z0)
    out["com_height_error_max_m"] = _max_abs(height - z0)
    roll, pitch = base_roll_pitch(np.asarray(q, float)[win])
    roll, pitch = np.degrees(roll), np.degrees(pitch)
    out["pelvis_roll_max_deg"], out["pelvis_roll_rms_deg"] = _max_abs(roll), _rms(roll)
    out["pelvis_pitch_max_deg"], out["pelvis_pitch_rms_deg"] = _max_abs(pitch), _rms(pitch)
    if torso_rotation is not None:
        roll, pitch = rotations_roll_pitch(np.asarray(torso_rotation, float)[win])
        roll, pitch = np.degrees(roll), np.degrees(pitch)
    out["torso_roll_max_deg"] = _max_abs(roll)
    out["torso_pitch_max_deg"], out["torso_pitch_rms_deg"] = _max_abs(pitch), _rms(pitch)
    out["swing_tracking_rms_m"] = _rms(np.linalg.norm(np.asarray(swing_foot)[win] - np.asarray(swing_ref)[win], axis=1))
    step_t = np.asarray(step_t, float).reshape(-1)
    steps = step_t >= t_from
    if np.any(steps):
        err = landing_errors(t, np.asarray(target_foothold, float), step_t[steps],
                             np.asarray(step_foothold, float).reshape(-1, 3)[steps])
        out["landing_error_median_m"], out["landing_error_p95_m"] = _percentile(err, 50), _percentile(err, 95)
    durations = np.diff(step_t[step_t >= t_from]) / t_ssp if len(step_t) else np.zeros(0)
    if durations.size:
        q25, q50, q75 = np.percentile(durations, [25, 50, 75])
        out["touchdown_ratio_median"], out["touchdown_ratio_iqr"] = float(q50), float(q75 - q25)
    if tau is not None and torque_limit is not None and len(tau):
        limit = np.asarray(torque_limit, float) * (1.0 - SATURATION_TOLERANCE)
        saturated = np.abs(np.asarray(tau)[win]) >= limit
        out["torque_saturation_share"] = float(np.mean(np.any(saturated, axis=1)))
        shares = np.mean(saturated, axis=0)
        names = list(joint_names) if joint_names is not None else [f"motor_{k}" for k in range(len(shares))]
        if len(names) != len(shares):
            raise ValueError(f"joint_names: {len(names)} names for {len(shares)} motors")
        out["torque_saturation_max_joint_share"] = float(np.max(shares)) if shares.size else None
        out[BY_JOINT_KEY] = {n: float(x) for n, x in zip(names, shares)}
    slips = stance_slips(np.asarray(stance)[win], np.asarray(stance_sole, float)[win])
    # the first phase of the window started before it: its slip is measured from the window's start
    out["stance_slip_p95_m"] = _percentile(slips, 95)
    return out


def quality_from_series(series: Mapping[str, np.ndarray], *, z0: float, t_ssp: float, qp_failures: int,
                        torque_limit: np.ndarray | None = None, t_from: float = T_FROM,
                        joint_names: list[str] | None = None, torso_rotation: np.ndarray | None = None) -> dict:
    """:func:`walking_quality` of a walking run's recorded columns.

    Columns read: ``t``, ``plant_com`` (the engine's COM; ``com``, the controller's estimate,
    when a run has no plant column), ``q``, ``stance``, ``stance_sole``, ``swing_foot``,
    ``swing_ref``, ``target_foothold``, ``step_t``, ``step_foothold`` and ``tau`` (optional).
    A run stopped before its first tick gives every figure None.
    """
    if "t" not in series or len(series["t"]) == 0 or "stance" not in series:
        return walking_quality(t=np.zeros(0), com=np.zeros((0, 3)), q=np.zeros((0, 7)), stance=np.zeros(0),
                               stance_sole=np.zeros((0, 3)), swing_foot=np.zeros((0, 3)), swing_ref=np.zeros((0, 3)),
                               target_foothold=np.zeros((0, 3)), step_t=np.zeros(0), step_foothold=np.zeros((0, 3)),
                               tau=None, torque_limit=None, z0=z0, t_ssp=t_ssp, qp_failures=qp_failures, t_from=t_from)
    return walking_quality(
        t=series["t"], com=series["plant_com"] if "plant_com" in series else series["com"], q=series["q"],
        stance=series["stance"], stance_sole=series["stance_sole"], swing_foot=series["swing_foot"],
        swing_ref=series["swing_ref"], target_foothold=series["target_foothold"],
        step_t=series.get("step_t", np.zeros(0)), step_foothold=series.get("step_foothold", np.zeros((0, 3))),
        tau=series.get("tau"), torque_limit=torque_limit, z0=z0, t_ssp=t_ssp, qp_failures=qp_failures, t_from=t_from,
        joint_names=joint_names, torso_rotation=torso_rotation)


def frame_rotations(robot, q: np.ndarray, frame: str) -> np.ndarray:
    """(n, 3, 3) world rotation of ``frame`` of ``robot`` (a :class:`robots.RobotModel`) at each
    configuration of ``q (n, nq)`` (a walk's recorded ``q``: the torso figures of the quality)."""
    import pinocchio as pin

    model = robot.model
    if not model.existFrame(frame):
        raise ValueError(f"torso frame: no frame {frame!r} in the {robot.name} model")
    fid = model.getFrameId(frame)
    data = model.createData()
    q = np.asarray(q, float).reshape(-1, model.nq)
    out = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, fid).rotation
    return out


def quality_median(qualities: list[Mapping | None]) -> dict[str, float | None]:
    """Per key, the median over runs of their quality figures (runs without the key, or with
    None there, left out; None where no run has it): a batch group's ``quality_median``."""
    out: dict[str, float | None] = {}
    for key in QUALITY_KEYS:
        if key == BY_JOINT_KEY:  # per motor, the median over the runs that report it
            tables = [q[key] for q in qualities if q and isinstance(q.get(key), Mapping)]
            names = list(dict.fromkeys(n for tab in tables for n in tab))
            out[key] = {n: float(np.median([tab[n] for tab in tables if n in tab])) for n in names} if tables else None
            continue
        values = [float(q[key]) for q in qualities if q and q.get(key) is not None]
        out[key] = float(np.median(values)) if values else None
    return out


def qp_report(qp_diagnostics: dict, solves_before: int, control_dt: float) -> tuple[dict, dict]:
    """A run's QP diagnostics (:meth:`wbc.WholeBodyController.qp_diagnostics`) for its folder.

    Each event gains ``t_s``, the time of its tick (the episode's first tick is solve
    ``solves_before + 1``, at t = 0). Returns ``(summary fields, the whole record)``: the
    summary holds the counts, the first and last event time and the rows named most often;
    the record (DIR/qp_diagnostics.json) every kept event.
    """
    def t_of(solve):
        return None if solve is None else round((solve - solves_before - 1) * control_dt, 6)

    for e in qp_diagnostics.get("events", []):
        e["t_s"] = t_of(e["solve"])
    brief = dict(qp_diagnostics.get("summary", {}))
    brief["first_t_s"] = t_of(brief.pop("first_solve", None))
    brief["last_t_s"] = t_of(brief.pop("last_solve", None))
    brief["rows"] = dict(list(brief.get("rows", {}).items())[:10])
    return brief, qp_diagnostics
