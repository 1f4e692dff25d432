"""The README picture: Cassie mid-step in meshcat with every marker, shot by headless Chromium.

    python -m viz.snapshot docs/meshcat-cassie.png [--size 960 640]

The pose is made up (the left leg lifted, loops closed, the right foot on the floor); the
markers show what :meth:`viz.Viewer.update` draws: COM (orange), past footholds (blue),
target foothold (green), swing-foot reference (pink), predicted pre-impact COM state and
velocity (purple), contact forces (cyan) and a push on the pelvis (red).
"""

from __future__ import annotations

import argparse

import numpy as np

import robots
import viz
from viz.browser import Chromium


def stepping_pose(robot: robots.RobotModel) -> np.ndarray:
    """(nq,) Cassie with its left leg in swing and its right foot flat on the floor."""
    q = robot.q_stand.copy()
    q[robot.joint_q_index("left-pitch-op")] += 0.55
    q[robot.joint_q_index("left-knee-op")] -= 0.9
    q[robot.joint_q_index("left-foot-op")] += 0.1
    q, _ = robot.close_loops(q)
    q[2] -= min(robot.frame_position(q, "right-toe")[2], robot.frame_position(q, "right-heel")[2])
    return q


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("png")
    p.add_argument("--size", type=int, nargs=2, default=(960, 640), metavar=("W", "H"))
    args = p.parse_args(argv)
    robot = robots.load("cassie")
    q = stepping_pose(robot)
    com = robot.com(q)
    points = {c.name: robot.frame_position(q, c.name) for c in robot.contacts}
    stance = (points["right-toe"] + points["right-heel"]) / 2 * [1.0, 1.0, 0.0]
    swing = (points["left-toe"] + points["left-heel"]) / 2
    footholds = [np.array([x, y, 0.0]) for x, y in [(-0.6, 0.135), (-0.3, -0.135), (-0.02, 0.135)]] + [stance]
    viewer = viz.open_viewer(robot)
    if viewer is None:
        return 1
    try:
        viewer.update(0.0, q, com=com, footholds=footholds, target_foothold=[com[0] + 0.25, stance[1] + 0.27, 0.0],
                      swing_ref=swing + [0.02, 0.0, 0.01], predicted_state=np.r_[com + [0.12, 0.0, 0.0], 0.45, -0.12, 0.0],
                      contact_forces={n: (p, np.array([6.0, -8.0, 160.0])) for n, p in points.items() if n.startswith("right")},
                      external_force=(q[:3] + [0.0, 0.1, 0.0], np.array([0.0, 150.0, 0.0])), force=True)
        viewer.set_camera(offset=(1.15, 1.0, 0.2))
        viewer.sync()
        with Chromium(size=tuple(args.size)) as browser:
            browser.open(viewer.web_url)
            browser.wait_for_scene()
            browser.screenshot(args.png)
    finally:
        viewer.close()
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
