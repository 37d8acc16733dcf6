"""One closed-loop episode in the simulated cell, as the evaluation runs it through the loop
library (sculpt_core.loop, the one the sculpt_loop node runs), and what an episode record says
about the settings it ran with (a results.json of other settings is not resumed into)."""
from __future__ import annotations

import numpy as np

from sculpt_core import loop
from sculpt_core.cell_config import GraspRejected
from sculpt_core.episode import prediction_seed
from sculpt_core.metrics import chamfer


def start_block(seed: int, starts: str, cell) -> dict:
    """The start block of an episode: ``default`` the cell's, ``varied`` each side +-1 cm and
    turned about z (drawn from the seed, so a rerun gets the same block)."""
    if starts == "default":
        return {"size": None, "yaw": 0.0}
    if starts != "varied":
        raise ValueError(f"starts must be 'default' or 'varied', got {starts!r}")
    rng = np.random.default_rng([seed, 7])
    size = np.asarray(cell.clay.size) + rng.uniform(-0.01, 0.01, 3)
    return {"size": np.round(size, 5).tolist(), "yaw": float(rng.uniform(-np.pi / 2, np.pi / 2))}


def run_episode(sim, predictor, goal, seed, max_grasps, observation, starts="default",
                replan_each_grasp=False, min_grasps=0):
    """One closed-loop episode in the simulated cell; returns a JSON-able record.
    ``replan_each_grasp`` / ``min_grasps``: the loop's settings (sculpt_core.loop)."""
    block = start_block(seed, starts, sim.cell)
    sim.reset(seed, size=block["size"], yaw=block["yaw"])
    clock = {"t": 0}
    workspace = sim.cell.workspace

    def capture(_not_before):
        return sim.observe(mode=observation)

    def execute(grasp):
        try:                        # what the driver would refuse, refused here too
            workspace.check_grasp(grasp)
        except GraspRejected as exc:
            raise loop.LoopAborted(f"grasp failed: rejected: {exc}") from None
        sim.grasp(grasp)
        clock["t"] += 1
        return clock["t"]

    times = []

    def predict(state, goal_, previous):
        p = predictor.predict(state.xyz, goal_.xyz, previous, seed=prediction_seed(seed, len(times) + 1))
        times.append(p.inference_time)
        return p

    try:
        out = loop.sculpt(goal, capture, predict, execute,
                          loop.LoopSettings(max_grasps=max_grasps, min_grasps=min_grasps,
                                            replan_each_grasp=replan_each_grasp))
        failed = False
    except loop.LoopAborted as exc:          # scored where it stopped, and counted as failed
        out, failed = exc.partial, True
        out.stop_reason = f"aborted: {exc}"
    goal_xyz = goal.xyz if isinstance(goal, loop.Observation) else np.asarray(goal)
    start_cd = None if out.initial_state is None else chamfer(out.initial_state, goal_xyz)
    return {"seed": seed, "start": block, "loop": loop_record(replan_each_grasp, min_grasps),
            "grasps": [r.grasp.tolist() for r in out.grasps],
            "start_chamfer": start_cd,
            "chamfer_per_grasp": [float(r.chamfer) for r in out.grasps],
            "n_grasps": len(out.grasps), "stop_reason": out.stop_reason, "failed": failed,
            "inference_time": float(np.mean(times)) if times else 0.0,
            "final_state": np.round(out.final_state, 5).tolist(), **out.metrics}


def loop_record(replan_each_grasp: bool, min_grasps: int) -> dict:
    return {"replan_each_grasp": bool(replan_each_grasp), "min_grasps": int(min_grasps)}


def episode_settings(record: dict) -> dict:
    """What an episode was run with, beyond its policy and seed: the start blocks ('default' or
    'varied') and the loop settings (records without them ran the defaults)."""
    varied = (record.get("start") or {}).get("size") is not None
    starts = "cell" if record.get("via") == "cell" else "varied" if varied else "default"
    return {"starts": starts,
            "loop": record.get("loop") or loop_record(False, 0)}


def settings_mismatch(results: dict, wanted: dict) -> dict | None:
    """The settings (episode_settings) of the first saved episode that differ from ``wanted``,
    else None: resuming with other settings would mix two experiments in one table."""
    for policies in results.values():
        for records in policies.values():
            for r in records:
                saved = episode_settings(r)
                if saved != wanted:
                    return saved
    return None
