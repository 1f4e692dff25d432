"""The figure of a walking run (matplotlib, imported on call).

:func:`walk_plot` draws a walk's recorded columns (``t``, ``v_cmd``, ``q``, ``com`` per tick;
``step_t``, ``step_foothold``, ``step_u_cmd``, ``step_u_actual``, ``step_theta_*`` per step):
commanded and actual velocity (and yaw rate when turning), commanded and actual steps, the
learned S2S models relative to where they started, the COM height (the controller's estimate,
and the plant's above the stance sole against z0) and the pelvis roll and pitch, with the run's
quality figures (``meta["quality"]``) written on the last two panels.
"""

from __future__ import annotations

import os

import numpy as np

from .metrics import foot_placement_velocity


class NoPlot(RuntimeError):
    """Raised by a plot function that has nothing to draw: plot.png is the placeholder saying
    why (``summary["plot_error"]``, :func:`harness.results.finish`), and no error is logged."""


def walk_title(robot: str, controller: str, backend: str, *, payload: float = 0.0, drag: str | None = None,
               push: str | None = None, slope: float = 0.0, velocity_bias: float = 0.0, leg_scale: float = 1.0,
               plant_label: str | None = None, plant_file: str | None = None) -> str:
    """robot, controller, engine and the disturbances of a run, for its plot."""
    parts = [f"{robot} / {controller} / {backend}"]
    for value, unit in ((payload, "kg payload"), (drag, "N drag"), (push, "push"), (slope, "rad slope"),
                        (velocity_bias, "m/s velocity bias")):
        if value:
            parts.append(f"{value} {unit}")
    if leg_scale != 1.0:
        parts.append(f"legs x{leg_scale:g}")
    if plant_label is not None:
        parts.append(f"plant {plant_label}")
    if plant_file:
        parts.append(f"plant file {os.path.basename(plant_file)}")
    return ", ".join(parts)


def walk_plot(series: dict[str, np.ndarray], path: str, meta: dict | None = None) -> None:
    """The run's figure, written to ``path``. ``meta`` (optional): ``title``, ``plateaus``
    (summary entries: their measurement windows are shaded with the error written on them) and
    ``fell_at`` (s), ``z0`` (m) and ``quality`` (:func:`harness.quality.walking_quality`)."""
    import matplotlib.pyplot as plt

    meta = meta or {}
    fig, ax = plt.subplots(7, 1, figsize=(10, 18), sharex=True)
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
        ax[5].plot(t, series["com"][:, 2], lw=0.8, label="COM height (controller's model)")
        if "plant_com" in series and "stance_sole" in series:
            ax[5].plot(t, series["plant_com"][:, 2] - series["stance_sole"][:, 2], lw=0.8,
                       label="plant COM above the stance sole")
        if meta.get("z0") is not None:
            ax[5].axhline(meta["z0"], color="k", ls="--", lw=0.8, label="z0")
        from robots.spatial import base_roll_pitch

        roll, pitch = base_roll_pitch(series["q"])
        ax[6].plot(t, np.degrees(roll), lw=0.8, label="pelvis roll")
        ax[6].plot(t, np.degrees(pitch), lw=0.8, label="pelvis pitch")
    quality = meta.get("quality") or {}
    if quality.get("com_height_error_rms_m") is not None:  # the run's quality figures, written on the panels
        ax[5].text(0.01, 0.03, "t >= 3 s: height error RMS {:.1f} cm, max {:.1f} cm; std {:.1f} cm".format(
            100 * quality["com_height_error_rms_m"], 100 * quality["com_height_error_max_m"],
            100 * quality["com_height_std_m"]), transform=ax[5].transAxes, fontsize=8)
        ax[6].text(0.01, 0.03, "t >= 3 s: roll max {:.1f} deg, pitch max {:.1f} deg; landing error median {:.1f} cm, "
                   "touchdown at {:.2f} T".format(quality["pelvis_roll_max_deg"], quality["pelvis_pitch_max_deg"],
                                                  100 * (quality["landing_error_median_m"] or 0.0),
                                                  quality["touchdown_ratio_median"] or 0.0),
                   transform=ax[6].transAxes, fontsize=8)
    ax[5].set_ylabel("COM height (m)")
    ax[6].set_ylabel("pelvis attitude (deg)")
    ax[6].set_xlabel("time (s)")
    if meta.get("title"):
        ax[0].set_title(meta["title"], fontsize=10)
    for a in ax:
        if a.get_legend_handles_labels()[0]:  # no steps yet: nothing to label
            a.legend(fontsize=7, ncol=4)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
