#!/usr/bin/env python3
"""The reference plant: the push scene on the wall clock, written against PyPI's
`mujoco` and `eclipse-zenoh` only (none of pgcem's code, bindings or engine), so that
it checks the plant interface from the outside (docs/realtime.md).

    python3 deploy/plant.py --connect tcp/127.0.0.1:7448 --run-id RUN --out DIR

It waits for the planner's setup message (the initial state and the target), then
steps MuJoCo at the control period on its own clock (absolute deadlines), publishes
its measured state before each step, and applies the newest plan's action for the
step (zero, the rest command, where no plan covers it). It scores the episode with
its own code and writes DIR/plant_summary.json. If the planner goes (its liveliness
token, or no plan for --planner-timeout s), the plant holds: it stops the arm with a
joint-space damping controller on top of gravity compensation (zero residual), holds
the pose for --stop-s s, says so in one line and exits with status 3.

Messages (little-endian, header "PGPL" | version u16 = 1 | kind u8 | 0):
  1 setup  planner -> plant: task (u16 n + bytes), steps u64, period f64, nq u32, nv u32,
           qpos, qvel, target pos[3], target quat[4]
  2 state  plant -> planner: step u64, time f64, nq u32, nv u32, qpos, qvel,
           applied plan i64 (-1: hold), row u32
  3 plan   planner -> plant: id u64, first step u64, first time f64, action length u32,
           rows u32, actions (rows x action length)
"""

import argparse
import importlib.metadata
import json
import math
import os
import struct
import sys
import threading
import time

import numpy as np

MAGIC = b"PGPL"
VERSION = 1
KIND_SETUP, KIND_STATE, KIND_PLAN = 1, 2, 3

# The push task's torque control (franka-push-facts: MuJoCo Playground's Panda push):
# torque = clip(0.1 * a * gear, -8, 8) N m, a clipped to [-1, 1].
GEAR = np.array([150.0, 150.0, 150.0, 150.0, 20.0, 20.0, 20.0])
ACTION_SCALE, TORQUE_LIMIT = 0.1, 8.0
# Success (paper, Section IV-B): planar position error < 5 cm and orientation error < 15 deg.
SUCCESS_POS_M, SUCCESS_ORI_DEG = 0.05, 15.0
# The safe stop: joint damping (N m s / rad) towards zero velocity, applied at every physics
# step within the torque limit (a 0.5 rad/s arm comes to below 0.02 rad/s in 0.5 s).
STOP_DAMPING = np.array([20.0, 20.0, 20.0, 20.0, 2.0, 2.0, 2.0])


def fail(msg, code=2):
    print(f"plant: {msg}", file=sys.stderr, flush=True)
    sys.exit(code)


class Reader:
    def __init__(self, b, kind, what):
        if len(b) < 8 or b[:4] != MAGIC:
            raise ValueError(f"{what}: not a plant message")
        version, k = struct.unpack_from("<HB", b, 4)
        if version != VERSION:
            raise ValueError(f"{what}: version {version}, this plant speaks {VERSION}")
        if k != kind:
            raise ValueError(f"{what}: kind {k}, expected {kind}")
        self.b, self.at, self.what = b, 8, what

    def take(self, fmt):
        vals = struct.unpack_from("<" + fmt, self.b, self.at)
        self.at += struct.calcsize("<" + fmt)
        return vals

    def f64s(self, n):
        a = np.frombuffer(self.b, dtype="<f8", count=n, offset=self.at)
        self.at += 8 * n
        return a.copy()

    def end(self):
        if self.at != len(self.b):
            raise ValueError(f"{self.what}: {len(self.b) - self.at} bytes after its end")


def decode_setup(b):
    r = Reader(b, KIND_SETUP, "setup")
    (n,) = r.take("H")
    task = bytes(r.b[r.at:r.at + n]).decode()
    r.at += n
    steps, dt, nq, nv = r.take("QdII")
    qpos, qvel = r.f64s(nq), r.f64s(nv)
    target_pos, target_quat = r.f64s(3), r.f64s(4)
    r.end()
    return dict(task=task, steps=steps, dt=dt, qpos=qpos, qvel=qvel, target_pos=target_pos, target_quat=target_quat)


def decode_plan(b):
    r = Reader(b, KIND_PLAN, "plan")
    pid, first, first_t, adim, rows = r.take("QQdII")
    actions = r.f64s(rows * adim).reshape(rows, adim)
    r.end()
    return dict(id=pid, first=first, first_t=first_t, actions=actions)


def encode_state(step, t, qpos, qvel, applied):
    plan, row = applied if applied is not None else (-1, 0)
    head = MAGIC + struct.pack("<HBBQdII", VERSION, KIND_STATE, 0, step, t, len(qpos), len(qvel))
    return head + np.asarray(qpos, "<f8").tobytes() + np.asarray(qvel, "<f8").tobytes() + struct.pack("<qI", plan, row)


class Plans:
    """The plans received, newest last. The plan in force at step k is the newest one
    that starts at or before k; past its last row, or with none, the plant holds."""

    def __init__(self):
        self.lock = threading.Lock()
        self.plans = []
        self.received = 0
        self.last_arrival = None

    def receive(self, plan):
        with self.lock:
            self.plans.append(plan)
            self.received += 1
            self.plans = self.plans[-16:]
            self.last_arrival = time.monotonic()

    def action(self, k, adim):
        with self.lock:
            for p in reversed(self.plans):
                if p["first"] <= k:
                    row = k - p["first"]
                    if row < len(p["actions"]):
                        return p["actions"][row], (p["id"], row)
                    break
        return np.zeros(adim), None


def orientation_error(qa, qb):
    """2 asin(|vec(qa * conj(qb))|): the rotation angle between two unit quaternions."""
    aw, ax, ay, az = qa
    bw, bx, by, bz = qb[0], -qb[1], -qb[2], -qb[3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    return 2.0 * math.asin(min(math.sqrt(x * x + y * y + z * z), 1.0))


class PushPlant:
    def __init__(self, mujoco, scene, setup):
        self.mj = mujoco
        self.m = mujoco.MjModel.from_xml_path(scene)
        self.d = mujoco.MjData(self.m)
        if len(setup["qpos"]) != self.m.nq or len(setup["qvel"]) != self.m.nv:
            fail(f"the planner's state has nq {len(setup['qpos'])}, nv {len(setup['qvel'])}; "
                 f"{scene} has nq {self.m.nq}, nv {self.m.nv}: another scene")
        self.d.qpos[:] = setup["qpos"]
        self.d.qvel[:] = setup["qvel"]
        self.d.mocap_pos[0] = setup["target_pos"]
        self.d.mocap_quat[0] = setup["target_quat"]
        mujoco.mj_forward(self.m, self.d)
        self.substeps = max(1, round(setup["dt"] / self.m.opt.timestep))
        joints = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}") for i in range(1, 8)]
        if min(joints) < 0:
            fail(f"{scene} has no Panda joints joint1..joint7: not the push scene")
        self.arm_dof = [self.m.jnt_dofadr[j] for j in joints]
        self.object = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self.target_pos, self.target_quat = setup["target_pos"], setup["target_quat"]

    def errors(self):
        p, q = self.d.xpos[self.object], self.d.xquat[self.object]
        pos = math.hypot(p[0] - self.target_pos[0], p[1] - self.target_pos[1])
        return pos, math.degrees(orientation_error(q, self.target_quat))

    def step(self, torque=None):
        """One control step: the torques (None: the safe stop's damping, recomputed at
        every physics step) plus the arm's gravity and bias compensation
        (qfrc_applied = qfrc_bias on the arm dofs, between mj_step1 and mj_step2)."""
        for _ in range(self.substeps):
            self.mj.mj_step1(self.m, self.d)
            tau = torque if torque is not None else -STOP_DAMPING * self.d.qvel[self.arm_dof]
            self.d.ctrl[:7] = np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT)
            self.d.qfrc_applied[self.arm_dof] = self.d.qfrc_bias[self.arm_dof]
            self.mj.mj_step2(self.m, self.d)
        self.mj.mj_forward(self.m, self.d)
        return bool(np.all(np.isfinite(self.d.qvel)))

    def arm_speed(self):
        return float(np.abs(self.d.qvel[self.arm_dof]).max())

    def torque(self, action):
        return ACTION_SCALE * np.clip(np.nan_to_num(action), -1.0, 1.0) * GEAR


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint of the planner (repeatable)")
    ap.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on (repeatable)")
    ap.add_argument("--run-id", required=True, help="the planner's run id (keys pgcem/<run>/plant/*)")
    ap.add_argument("--scene", default=os.path.join(os.path.dirname(__file__), "..", "assets", "push_prism.xml"),
                    help="MJCF of the push scene (default: assets/push_prism.xml)")
    ap.add_argument("--out", required=True, help="folder for plant_summary.json")
    ap.add_argument("--setup-timeout", type=float, default=30.0, help="s to wait for the planner's setup")
    ap.add_argument("--planner-timeout", type=float, default=1.0, help="s without a plan before the plant holds")
    ap.add_argument("--stop-s", type=float, default=0.5, help="s the plant holds the stopped arm before it exits")
    args = ap.parse_args()
    if not args.connect and not args.listen:
        fail("give --connect or --listen")
    try:
        import mujoco
        import zenoh
    except ImportError as e:
        fail(f"{e}: pip install mujoco eclipse-zenoh (PyPI)")

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    base = f"pgcem/{args.run_id}/plant"
    setup_box, plans = {}, Plans()
    got_setup = threading.Event()
    planner_gone = threading.Event()
    errors = []

    def on_setup(sample):
        if got_setup.is_set():
            return
        try:
            setup_box.update(decode_setup(sample.payload.to_bytes()))
            got_setup.set()
        except ValueError as e:
            errors.append(str(e))

    def on_plan(sample):
        try:
            plans.receive(decode_plan(sample.payload.to_bytes()))
        except ValueError as e:
            errors.append(str(e))

    def on_planner(sample):
        if sample.kind == zenoh.SampleKind.DELETE:
            planner_gone.set()

    os.makedirs(args.out, exist_ok=True)
    with zenoh.open(conf) as session:
        _token = session.liveliness().declare_token(f"{base}/alive/{os.getpid()}")
        _s1 = session.declare_subscriber(f"{base}/setup", on_setup)
        _s2 = session.declare_subscriber(f"{base}/plan", on_plan)
        _s3 = session.liveliness().declare_subscriber(f"pgcem/{args.run_id}/alive/planner/**", on_planner)
        pub = session.declare_publisher(f"{base}/state")
        if not got_setup.wait(args.setup_timeout):
            fail(f"no setup from a planner on run {args.run_id} in {args.setup_timeout:.0f} s")
        setup = setup_box
        if setup["task"] != "push":
            fail(f"the planner runs task {setup['task']!r}; this plant runs the push task only")
        plant = PushPlant(mujoco, args.scene, setup)
        steps, dt = setup["steps"], setup["dt"]
        pos0, ori0 = plant.errors()
        counts = {"fresh": 0, "older": 0, "hold": 0}
        late_ms, first_success, lost_at, end = [], None, None, "completed"
        start = time.monotonic()
        for k in range(steps + 1):
            deadline = start + k * dt
            now = time.monotonic()
            if deadline > now:
                time.sleep(deadline - now)
            late_ms.append(1e3 * max(0.0, time.monotonic() - deadline))
            pos, ori = plant.errors()
            if first_success is None and pos < SUCCESS_POS_M and ori < SUCCESS_ORI_DEG:
                first_success = k * dt
            if k == steps:
                pub.put(encode_state(k, k * dt, plant.d.qpos, plant.d.qvel, None))
                break
            silent = plans.last_arrival is not None and time.monotonic() - plans.last_arrival > args.planner_timeout
            if planner_gone.is_set() or silent:
                lost_at = k * dt
                break
            action, applied = plans.action(k, len(GEAR))
            pub.put(encode_state(k, k * dt, plant.d.qpos, plant.d.qvel, applied))
            counts["hold" if applied is None else "fresh" if applied[1] == 0 else "older"] += 1
            if not plant.step(plant.torque(action)):
                end = "diverged"
                break
        if lost_at is not None:
            # The planner is gone: zero residual, damp the arm to rest, hold the pose.
            why = "its liveliness token went" if planner_gone.is_set() else f"no plan for {args.planner_timeout} s"
            t0 = time.monotonic()
            for j in range(max(1, round(args.stop_s / dt))):
                plant.step(None)
                time.sleep(max(0.0, t0 + (j + 1) * dt - time.monotonic()))
            speed = plant.arm_speed()
            print(f"plant: the planner is gone at t = {lost_at:.2f} s ({why}); the arm stopped "
                  f"(max joint speed {speed:.3f} rad/s) and held its pose", file=sys.stderr, flush=True)
            end = "planner-lost"
        pos, ori = plant.errors()
        late = sorted(late_ms)
        summary = {
            "end": end,
            "steps": steps,
            "control_dt": dt,
            "initial_pos_err_m": pos0,
            "initial_ori_err_deg": ori0,
            "final_pos_err_m": pos,
            "final_ori_err_deg": ori,
            "success": pos < SUCCESS_POS_M and ori < SUCCESS_ORI_DEG,
            "first_success_s": first_success,
            "applied": counts,
            "plans_received": plans.received,
            "late_ms_p99": late[min(len(late) - 1, int(0.99 * len(late)))] if late else 0.0,
            "late_ms_max": late[-1] if late else 0.0,
            "planner_lost_at_s": lost_at,
            "final_arm_speed": plant.arm_speed(),
            "message_errors": errors[:5],
            "mujoco": mujoco.__version__,
            "eclipse_zenoh": importlib.metadata.version("eclipse-zenoh"),
        }
        with open(os.path.join(args.out, "plant_summary.json"), "w") as f:
            json.dump(summary, f, indent=2)
        print(f"plant: {end}: object {pos0 * 100:.1f} cm / {ori0:.1f} deg -> {pos * 100:.1f} cm / {ori:.1f} deg "
              f"({args.out}/plant_summary.json)", file=sys.stderr, flush=True)
    sys.exit(3 if end == "planner-lost" else 0 if end == "completed" else 1)


if __name__ == "__main__":
    main()
