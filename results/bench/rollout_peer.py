"""MuJoCo 4.1's Python `rollout` module on pgcem's raw benchmark: the same model, state and controls.

Reads DIR/model.mjb and DIR/state.json written by `pgcem bench-rollout --export DIR` (a MuJoCo 4
build of pgcem: the MJB format is MuJoCo-version specific), and runs N rollouts of STEPS physics
steps from that state with `mujoco.rollout.rollout`, its controls the state's `ctrl` and
`qfrc_applied` held constant (what pgcem's raw benchmark does). Prints one JSON object:
steps/s and ms per batch for each thread count, median of REPEATS, after one warm-up.

With --replay it runs instead the physics steps of pgcem's plan step (DIR/replay.json, written by
the same --export): the torques pgcem applied at every physics step of one with-prior batch, so
both run the same trajectories, and it checks that it ends in pgcem's final states bit for bit
("same_final_states"). Only for scenes without the environment's qfrc_bias compensation
(implicitfast-gravcomp): that compensation is not a control the rollout module can replay.

  .venv-mujoco4/bin/python results/bench/rollout_peer.py DIR --n 96 --steps 100 --threads 1,2 --repeats 7
  .venv-mujoco4/bin/python results/bench/rollout_peer.py DIR --replay --threads 1,2 --repeats 7
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout


def start_state(m: mujoco.MjModel, peer: dict) -> np.ndarray:
    """The rollout's initial state (mjSTATE_FULLPHYSICS: time, qpos, qvel, act, ...)."""
    d = mujoco.MjData(m)
    d.time = peer["time"]
    for field in ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "mocap_pos", "mocap_quat", "qfrc_applied"):
        target = getattr(d, field)
        target[...] = np.asarray(peer[field], dtype=np.float64).reshape(target.shape)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    return state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--n", type=int, default=96)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--replay", action="store_true",
                    help="run pgcem's recorded plan-step physics (DIR/replay.json); --n/--steps come from it")
    a = ap.parse_args()

    m = mujoco.MjModel.from_binary_path(str(a.dir / "model.mjb"))
    peer = json.loads((a.dir / "state.json").read_text())
    x0 = start_state(m, peer)
    if a.replay:
        replay = json.loads((a.dir / "replay.json").read_text())
        if replay["manual_compensation"]:
            raise SystemExit(f"--replay: {replay['engine']} compensates gravity by hand every step; "
                             "the rollout module cannot replay that (use implicitfast-gravcomp)")
        a.n, a.steps = replay["n"], replay["steps"]
        spec = mujoco.mjtState.mjSTATE_CTRL
        control = np.fromfile(a.dir / replay["ctrl_file"], dtype="<f8").reshape(a.n, a.steps, replay["nu"])
        finals = np.fromfile(a.dir / replay["final_file"], dtype="<f8").reshape(a.n, replay["nq"] + replay["nv"])
    else:
        # The controls of every step: ctrl and qfrc_applied of the start state, held constant.
        spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
        u = np.concatenate([peer["ctrl"], peer["qfrc_applied"]])
        control = np.tile(u, (a.n, a.steps, 1))
    initial = np.tile(x0, (a.n, 1))
    warmstart = np.tile(np.asarray(peer["qacc_warmstart"], dtype=np.float64), (a.n, 1))
    out = np.empty((a.n, a.steps, x0.size))
    result = {"engine": f"MuJoCo {mujoco.mj_versionString()} Python rollout", "source": peer["engine"],
              "n": a.n, "steps": a.steps, "repeats": a.repeats, "replay": a.replay, "threads": {}}
    models = [m] * a.n  # skip_checks wants one model per rollout
    for threads in [int(t) for t in a.threads.split(",")]:
        datas = [mujoco.MjData(m) for _ in range(threads)]
        run = lambda: rollout.rollout(models, datas, initial, control, control_spec=spec, state=out,
                                      nstep=a.steps, initial_warmstart=warmstart, skip_checks=True, persistent_pool=threads > 1)
        run()  # warm-up (and the persistent pool's start)
        times = []
        for _ in range(max(1, a.repeats)):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        result["threads"][str(threads)] = {"steps_per_s": a.n * a.steps / med, "batch_ms": med * 1e3}
        if threads > 1:
            rollout.shutdown_persistent_pool()
        if a.replay:
            # mjSTATE_FULLPHYSICS starts time, qpos, qvel: each rollout's last state against pgcem's.
            got = out[:, -1, 1:1 + m.nq + m.nv]
            same = bool(np.array_equal(got, finals))
            result["same_final_states"] = result.get("same_final_states", True) and same
            result["max_abs_diff"] = max(result.get("max_abs_diff", 0.0), float(np.max(np.abs(got - finals))))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
