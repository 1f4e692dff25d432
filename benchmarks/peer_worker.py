"""Worker of ``bench_peers.py``: one C++ peer (TSID or PlaCo) on the G1 standing task.

Runs inside the peer's own virtual environment (its own ``pin``), so it imports nothing of
stepwise: numpy, pinocchio and the peer only. Protocol on stdin/stdout: length-prefixed
pickles (protocol 4) of plain Python objects, arrays as ``(bytes, shape)``.

* ``{"op": "init", ...}`` (the task: URDF, joint names, armature, gains, references, feet)
  -> ``{"ok": True, "version": ..., "qp": (n, n_eq, n_in)}`` or ``{"ok": False, "error": ...}``
* ``{"op": "run", "q": ..., "v": ...}`` (a chunk of states, stepwise's joint order) ->
  ``{"tau": ..., "cpu": ..., "failures": k}``: torques in stepwise's actuator order and the
  thread CPU time (s) of each tick (Pinocchio pass, problem assembly and solve)
* ``{"op": "quit"}``
"""

from __future__ import annotations

import pickle
import struct
import sys
import time
import traceback

import numpy as np


def _version(dist: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "?"


def _arr(x) -> np.ndarray:
    data, shape = x
    return np.frombuffer(data, dtype=float).reshape(shape).copy()


def _pack(a: np.ndarray):
    a = np.ascontiguousarray(a, dtype=float)
    return a.tobytes(), a.shape


def read(stream):
    head = stream.read(8)
    if len(head) < 8:
        return None
    (n,) = struct.unpack("<Q", head)
    return pickle.loads(stream.read(n))


def write(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=4)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


class _Peer:
    """Maps stepwise's (q, v) to the peer model's by joint name, the torques back."""

    def _maps(self, model, task) -> None:
        import pinocchio as pin

        names = task["joint_names"]          # stepwise's 1-DOF joints in its q order (after the base)
        act = task["actuated_joints"]        # stepwise's actuator order
        self.q_idx = np.array([model.joints[model.getJointId(n)].idx_q for n in names])
        self.v_idx = np.array([model.joints[model.getJointId(n)].idx_v for n in names])
        self.nq, self.nv = model.nq, model.nv
        self.act_v = np.array([model.joints[model.getJointId(n)].idx_v for n in act])
        arm = np.zeros(model.nv)
        for n, a in task["armature"].items():
            arm[model.joints[model.getJointId(n)].idx_v] = a
        self.armature = arm
        self.pin = pin

    def state(self, q_sw: np.ndarray, v_sw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.zeros(self.nq)
        v = np.zeros(self.nv)
        q[:7] = q_sw[:7]
        v[:6] = v_sw[:6]
        q[self.q_idx] = q_sw[7:]
        v[self.v_idx] = v_sw[6:]
        return q, v


class TSIDPeer(_Peer):
    """TSID's InverseDynamicsFormulationAccForce with eiquadprog (SolverHQuadProgFast)."""

    def __init__(self, task: dict) -> None:
        import pinocchio as pin
        import tsid

        self.tsid = tsid
        self.version = f"tsid {_version('tsid')} (eiquadprog {_version('eiquadprog')}), pin {pin.__version__}"
        robot = tsid.RobotWrapper(task["urdf"], [task["package_dir"]], pin.JointModelFreeFlyer(), False)
        model = robot.model()
        self._maps(model, task)
        na = model.nv - 6
        # armature: TSID adds rotor inertia * gear ratio^2 to M's diagonal
        robot.set_rotor_inertias(self.armature[6:])
        robot.set_gear_ratios(np.ones(na))
        self.robot = robot
        form = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
        q0, v0 = self.state(_arr(task["q0"]), np.zeros(len(task["joint_names"]) + 6))
        form.computeProblemData(0.0, q0, v0)
        data = form.data()
        g = task["gains"]
        self.contacts = []
        for foot in task["feet"]:
            pts = _arr(foot["points"]).T  # (3, 4) in the body frame
            c = tsid.Contact6d(foot["name"], robot, foot["body"], pts, np.array([0.0, 0.0, 1.0]), task["mu"],
                                 task["f_min"] / pts.shape[1], task["f_max"])
            c.setKp(np.zeros(6))
            c.setKd(np.zeros(6))
            c.setReference(robot.framePosition(data, model.getFrameId(foot["body"])))
            form.addRigidContact(c, task["weights"]["force"], 1.0, False)  # priority 0: contact motion is a constraint
            self.contacts.append(c)
        com = tsid.TaskComEquality("com", robot)
        com.setKp(g["com"][0] * np.ones(3))
        com.setKd(g["com"][1] * np.ones(3))
        s_com = tsid.TrajectorySample(3)
        s_com.value(_arr(task["com_ref"]))
        com.setReference(s_com)
        form.addMotionTask(com, g["com"][2], 1, 0.0)
        base = tsid.TaskSE3Equality("base", robot, task["base_frame"])
        base.setKp(g["base"][0] * np.ones(6))
        base.setKd(g["base"][1] * np.ones(6))
        base.setMask(np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0]))
        ref = pin.SE3(_arr(task["base_rot"]), np.zeros(3))
        self._base_ref = tsid.TrajectorySE3Constant("base_ref", ref).computeNext()
        base.setReference(self._base_ref)
        form.addMotionTask(base, g["base"][2], 1, 0.0)
        post = tsid.TaskJointPosture("posture", robot)
        post.setKp(g["posture"][0] * np.ones(na))
        post.setKd(g["posture"][1] * np.ones(na))
        s = tsid.TrajectorySample(na)
        s.value(q0[7:])
        post.setReference(s)
        form.addMotionTask(post, g["posture"][2], 1, 0.0)
        lim = np.zeros(na)
        lim[self.act_v - 6] = _arr(task["torque_limit"])
        bounds = tsid.TaskActuationBounds("torque-bounds", robot)
        bounds.setBounds(-lim, lim)
        form.addActuationTask(bounds, 1.0, 0, 0.0)
        # TSID's bindings do not keep tasks, trajectories or samples alive: this object does
        self._keep = [com, base, post, bounds, s, s_com, ref]
        self.form = form
        self.solver = tsid.SolverHQuadProgFast("qp")
        self.solver.resize(form.nVar, form.nEq, form.nIn)
        self.qp = (form.nVar, form.nEq, form.nIn)

    def tick(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, bool]:
        hqp = self.form.computeProblemData(0.0, q, v)
        sol = self.solver.solve(hqp)
        tau = self.form.getActuatorForces(sol)
        return tau[self.act_v - 6], sol.status == 0


class PlacoPeer(_Peer):
    """PlaCo's DynamicsSolver (its own QP solver), planar contacts on the ankle links."""

    def __init__(self, task: dict) -> None:
        import pinocchio as pin
        import placo

        self.version = f"placo {_version('placo')}, pin {pin.__version__}"
        robot = placo.RobotWrapper(task["urdf"], 0)
        model = robot.model
        self._maps(model, task)
        for n, a in task["armature"].items():
            robot.set_rotor_inertia(n, a)
        self.robot = robot
        q0, _ = self.state(_arr(task["q0"]), np.zeros(len(task["joint_names"]) + 6))
        robot.state.q = q0
        robot.state.qd = np.zeros(model.nv)
        robot.update_kinematics()
        solver = placo.DynamicsSolver(robot)
        solver.mask_fbase(False)
        solver.enable_torque_limits(True)
        for i, n in enumerate(task["actuated_joints"]):
            robot.set_torque_limit(n, float(_arr(task["torque_limit"])[i]))
        g = task["gains"]
        self.contacts = []
        for foot in task["feet"]:
            pts = _arr(foot["points"])
            ft = solver.add_frame_task(foot["body"], robot.get_T_world_frame(foot["body"]))
            ft.configure(foot["name"], "hard", 1.0, 1.0)
            c = solver.add_planar_contact(ft)
            c.length = float(pts[:, 0].max() - pts[:, 0].min())
            c.width = float(pts[:, 1].max() - pts[:, 1].min())
            c.mu = task["mu"]
            c.weight_forces = task["weights"]["force"]
            self.contacts.append(c)
        com = solver.add_com_task(_arr(task["com_ref"]))
        com.configure("com", "soft", g["com"][2])
        com.kp, com.kd = g["com"][0], g["com"][1]
        base = solver.add_orientation_task(task["base_frame"], _arr(task["base_rot"]))
        base.configure("base", "soft", g["base"][2])
        base.kp, base.kd = g["base"][0], g["base"][1]
        post = solver.add_joints_task()
        post.set_joints({n: float(q0[model.joints[model.getJointId(n)].idx_q]) for n in task["actuated_joints"]})
        post.configure("posture", "soft", g["posture"][2])
        post.kp, post.kd = g["posture"][0], g["posture"][1]
        self.solver = solver
        self.qp = None

    def tick(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, bool]:
        r = self.robot
        r.state.q = q
        r.state.qd = v
        r.update_kinematics()
        res = self.solver.solve(False)  # no integration: torques for the given state
        return res.tau[self.act_v], bool(res.success)


PEERS = {"tsid": TSIDPeer, "placo": PlacoPeer}


def main() -> None:
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # the peers' own prints must not reach the pipe
    peer = None
    while True:
        msg = read(inp)
        if msg is None or msg["op"] == "quit":
            return
        try:
            if msg["op"] == "init":
                peer = PEERS[msg["peer"]](msg["task"])
                write(out, {"ok": True, "version": peer.version, "qp": peer.qp})
            elif msg["op"] == "run":
                qs, vs = _arr(msg["q"]), _arr(msg["v"])
                taus, cpu, fails = [], np.empty(len(qs)), 0
                for k in range(len(qs)):
                    q, v = peer.state(qs[k], vs[k])
                    t0 = time.thread_time()
                    tau, ok = peer.tick(q, v)
                    cpu[k] = time.thread_time() - t0
                    taus.append(np.array(tau, dtype=float))
                    fails += not ok
                write(out, {"tau": _pack(np.array(taus)), "cpu": _pack(cpu), "failures": fails})
        except Exception as exc:  # report, do not die: the main process prints it
            write(out, {"ok": False, "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()})


if __name__ == "__main__":
    main()
