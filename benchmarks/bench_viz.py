"""What live meshcat visualisation costs a 1 kHz control loop.

The loop, per 1 ms tick: MuJoCo steps (the MJCF's own time step, reset to keyframe 0, a
joint PD on the motors holding the standing pose plus a 1 Hz, 0.05 rad sway so that every body
moves, and a spring-damper harness on the pelvis so that it stays up), the MuJoCo state converted to Pinocchio's
``q``, Pinocchio forward kinematics and centre of mass, and the viewer's inputs (COM, the
contact points with a force each, footholds, swing reference, predicted state, a push),
computed in both kinds of run.
With ``--viz`` runs, :meth:`viz.Viewer.update` is called on every tick with all of them
(it draws at most ``--rate`` frames per wall-clock second and returns at once otherwise).

Runs with and without the viewer alternate (``--repeats`` of each). The machine is shared
(other processes make single runs vary by +-30 %), so the figure of merit compares the best
run of each kind (the least disturbed): cost = ``1 - rtf_viz / rtf_plain`` with real-time
factors = simulated s / wall s; the target is below 10 %. Also printed: medians, the same
ratio by this thread's CPU time, and the measured share of wall time spent inside
``Viewer.update`` (a direct measure of the cost, not a difference of two noisy numbers). ``--browser`` also keeps a headless Chromium showing the scene during the viz
runs: that measures the whole machine (the browser renders WebGL in software on this
machine's 2 cores), not only what the viewer costs the loop.

    python benchmarks/bench_viz.py [--seconds 5] [--repeats 5] [--rate 30] [--browser]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import mujoco
import numpy as np
import pinocchio as pin

import robots
import viz

CONTROL_DT = 0.001


class Loop:
    """The benchmarked control loop on one robot (MuJoCo physics, Pinocchio kinematics)."""

    def __init__(self, robot: robots.RobotModel) -> None:
        self.robot = robot
        self.mj_model = mujoco.MjModel.from_xml_path(robot.mjcf_path)
        self.mj_data = mujoco.MjData(self.mj_model)
        self.substeps = max(1, round(CONTROL_DT / self.mj_model.opt.timestep))
        self.pin_data = robot.model.createData()
        m = self.mj_model
        joints = m.actuator_trnid[:, 0]
        self.act_q = m.jnt_qposadr[joints]
        self.act_v = m.jnt_dofadr[joints]
        self.gear = m.actuator_gear[:, 0]
        self.pelvis = m.jnt_bodyid[0]  # the free joint's body
        self.contact_frames = [(c.name, robot.model.getFrameId(c.name)) for c in robot.contacts]

    def reset(self) -> None:
        mujoco.mj_resetDataKeyframe(self.mj_model, self.mj_data, 0)
        mujoco.mj_forward(self.mj_model, self.mj_data)
        self.q_ref = self.mj_data.qpos[self.act_q].copy()
        self._pos0 = self.mj_data.qpos[:3].copy()
        self._quat0 = self.mj_data.qpos[3:7].copy()
        self._rot_err = np.zeros(3)
        self.sway = np.full_like(self.q_ref, 0.05)  # rad, a 1 Hz sway of every motor

    def harness(self) -> None:
        """A stiff spring-damper holding the pelvis at its start pose (the joint PD alone cannot keep Cassie up)."""
        d = self.mj_data
        mujoco.mju_subQuat(self._rot_err, self._quat0, d.qpos[3:7])
        d.xfrc_applied[self.pelvis, :3] = 5000.0 * (self._pos0 - d.qpos[:3]) - 300.0 * d.qvel[:3]
        d.xfrc_applied[self.pelvis, 3:] = 500.0 * self._rot_err - 30.0 * d.qvel[3:6]

    def q(self) -> np.ndarray:
        """(nq,) Pinocchio configuration of the MuJoCo state (quaternion wxyz -> xyzw)."""
        qpos = self.mj_data.qpos
        q = qpos.copy()
        q[3:6], q[6] = qpos[4:7], qpos[3]
        return q

    def run(self, seconds: float, viewer=None) -> dict:
        """Run ``seconds`` of simulated time; return wall time, real-time factor and frames drawn."""
        self.reset()
        m, d, pm, pd = self.mj_model, self.mj_data, self.robot.model, self.pin_data
        ticks = int(round(seconds / CONTROL_DT))
        push = np.array([0.0, 40.0, 0.0])
        up = np.array([0.0, 0.0, 80.0])
        footholds = [np.array([0.3 * k, 0.135 * (-1) ** k, 0.0]) for k in range(8)]
        predicted = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
        frames0 = viewer.frames if viewer is not None else 0
        in_update = 0.0
        clock = time.perf_counter
        cpu0 = time.thread_time()
        start = clock()
        for k in range(ticks):
            ref = self.q_ref + self.sway * np.sin(2.0 * np.pi * k * CONTROL_DT)  # keeps every body moving
            tau = 300.0 * (ref - d.qpos[self.act_q]) - 10.0 * d.qvel[self.act_v]
            d.ctrl[:] = tau / self.gear
            self.harness()
            for _ in range(self.substeps):
                mujoco.mj_step(m, d)
            q = self.q()
            pin.framesForwardKinematics(pm, pd, q)
            com = pin.centerOfMass(pm, pd, q, False)
            forces = {name: (pd.oMf[fid].translation, up) for name, fid in self.contact_frames}
            predicted[:3] = com
            swing_ref = pd.oMf[self.contact_frames[0][1]].translation
            if viewer is not None:
                t0 = clock()
                viewer.update(k * CONTROL_DT, q, com=com, footholds=footholds, target_foothold=footholds[-1],
                              swing_ref=swing_ref, predicted_state=predicted, contact_forces=forces,
                              external_force=(q[:3], push))
                in_update += clock() - t0
        wall = clock() - start
        cpu = time.thread_time() - cpu0
        return {"wall_s": wall, "rtf": seconds / wall, "cpu_rtf": seconds / cpu, "in_update_s": in_update,
                "frames": (viewer.frames - frames0) if viewer else 0, "base_z_end": float(d.qpos[2])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="cassie", choices=robots.known_robots())
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run (default 5)")
    p.add_argument("--repeats", type=int, default=5, help="runs of each kind (default 5)")
    p.add_argument("--rate", type=float, default=30.0, help="viewer frames per wall-clock second (default 30)")
    p.add_argument("--browser", action="store_true", help="keep a headless Chromium on the scene during viz runs")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    args = p.parse_args(argv)

    robot = robots.load(args.robot)
    loop = Loop(robot)
    viewer = viz.open_viewer(robot, "new", rate_hz=args.rate)
    if viewer is None:
        return 1
    browser = None
    if args.browser:
        from viz.browser import Chromium

        browser = Chromium()
        browser.open(viewer.web_url)
        browser.wait_for_scene()
    loop.run(0.5)  # warm-up
    plain, shown = [], []
    try:
        for _ in range(args.repeats):
            plain.append(loop.run(args.seconds))
            shown.append(loop.run(args.seconds, viewer))
    finally:
        if browser is not None:
            browser.close()
        viewer.close()
    def figures(runs: list[dict], key: str) -> tuple[float, float]:
        values = [r[key] for r in runs]
        return max(values), statistics.median(values)

    best_plain, med_plain = figures(plain, "rtf")
    best_viz, med_viz = figures(shown, "rtf")
    cpu_plain, _ = figures(plain, "cpu_rtf")
    cpu_viz, _ = figures(shown, "cpu_rtf")
    in_update = min(r["in_update_s"] / r["wall_s"] for r in shown)
    frames = sum(r["frames"] for r in shown) / sum(r["wall_s"] for r in shown)
    per_frame = min(r["in_update_s"] / max(r["frames"], 1) for r in shown)
    result = {
        "robot": robot.name, "sim_seconds": args.seconds, "repeats": args.repeats, "rate_hz": args.rate,
        "browser": bool(args.browser), "substeps": loop.substeps,
        "rtf_plain_best": best_plain, "rtf_viz_best": best_viz, "ratio_best": best_viz / best_plain,
        "rtf_plain_median": med_plain, "rtf_viz_median": med_viz, "ratio_median": med_viz / med_plain,
        "cpu_rtf_plain_best": cpu_plain, "cpu_rtf_viz_best": cpu_viz, "cpu_ratio_best": cpu_viz / cpu_plain,
        "share_of_wall_in_update": in_update, "ms_in_update_per_frame": 1e3 * per_frame,
        "frames_per_wall_s": frames, "dropped_frames": viewer.skipped,
        "rtf_plain_runs": [r["rtf"] for r in plain], "rtf_viz_runs": [r["rtf"] for r in shown],
        "base_z_end": plain[-1]["base_z_end"],
    }
    cost = 1.0 - result["ratio_best"]
    print(f"robot {robot.name}: {args.seconds:g} s simulated at 1 kHz ({loop.substeps} MuJoCo steps per tick), "
          f"{args.repeats} alternating runs of each{', browser connected' if args.browser else ''}")
    print(f"  real-time factor, best (median)   without viewer {best_plain:6.2f} ({med_plain:.2f})   "
          f"with viewer {best_viz:6.2f} ({med_viz:.2f})")
    print(f"  ratio with/without: best {result['ratio_best']:.3f}, median {result['ratio_median']:.3f}, "
          f"by thread CPU time {result['cpu_ratio_best']:.3f}")
    print(f"  time inside Viewer.update: {100 * in_update:.1f} % of the wall time, "
          f"{result['ms_in_update_per_frame']:.2f} ms per frame drawn; {frames:.1f} frames per wall s, "
          f"{viewer.skipped} dropped")
    print(f"  the viewer costs the loop {100 * cost:.1f} % of its real-time factor (best runs; target < 10 %)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0 if cost < 0.10 else 2


if __name__ == "__main__":
    sys.exit(main())
