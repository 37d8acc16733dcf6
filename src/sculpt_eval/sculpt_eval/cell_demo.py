"""sculpt-demo: bring up the simulated cell, sculpt goals with the compact policy, report.

    sculpt-demo [--goals x [line cone]] [--max-grasps 10] [--policy compact] [--out out/demo]

The clay is the faithful MPM clay (the sim_cell launch file, config/fake_hardware.yaml).

Prints a line per grasp (grasp, CD to the goal, time), writes <out>/<goal>_strip.png (start,
each grasp, goal) and <out>/results.json, shuts the cell down, exits 0 when every goal ran.
Node logs go to <out>/cell.log.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


from sculpt_core.cell_config import load_cell
from sculpt_core.conventions import format_grasp
from sculpt_core.goals import load_goal
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.runtime import wait_future, wait_until_ready
from sculpt_sim.render import render_strip

from .sim_graph import SimGraph


def run_cell_demo(goals, max_grasps: int, policy: str, out: Path, timeout: float = 900.0,
                  overrides: dict | None = None, echo_logs: bool = False,
                  bringup: str = "sim_cell") -> dict:
    from std_srvs.srv import Trigger

    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    log = open(out / "cell.log", "w")
    cell = SimGraph("sculpt_demo", overrides, log, echo=echo_logs, launch=bringup)
    results = {"goals": {}, "policy": policy}
    try:
        print("[demo] starting the simulated cell (fake_hardware, cloud_fusion, "
              "policy_server, gripper_driver, sculpt_loop) ...", flush=True)
        cell.start(180, out / "cell.log")
        reset = cell.node.create_client(Trigger, "/sim/reset")
        for i, name in enumerate(goals):
            if i > 0:
                wait_until_ready(reset, 30)
                wait_future(reset.call_async(Trigger.Request()), 60, "/sim/reset")
                time.sleep(1.0)
            cell.states.clear()
            print(f"[demo] sculpting '{name}' with policy '{policy}' "
                  f"(max {max_grasps} grasps)", flush=True)
            t_goal = time.monotonic()
            per_grasp = []
            last = [time.monotonic()]

            def on_feedback(msg, per_grasp=per_grasp, last=last):
                fb = msg.feedback
                now = time.monotonic()
                g = grasp_to_vector(fb.grasp)
                per_grasp.append({"index": int(fb.grasp_index), "grasp": g.tolist(),
                                  "chamfer": float(fb.chamfer), "seconds": now - last[0]})
                print(f"[demo] {name} grasp {fb.grasp_index:2d}: {format_grasp(g)}  "
                      f"CD {fb.chamfer:.4f} m  {now - last[0]:5.1f} s", flush=True)
                last[0] = now

            res = cell.sculpt(name, max_grasps, policy, on_feedback, timeout)
            seconds = time.monotonic() - t_goal
            goal_cloud = load_goal(name)
            strip = out / f"{name}_strip.png"
            time.sleep(0.5)
            frames = list(cell.states)
            if frames:
                render_strip(frames + [goal_cloud], strip,
                             ["start"] + [f"grasp {k}" for k in range(1, len(frames))]
                             + ["goal"], base_z=load_cell().stage.top_z)
            results["goals"][name] = {
                "success": bool(res.success), "message": res.message,
                "grasps_executed": int(res.grasps_executed), "chamfer": res.chamfer,
                "emd": res.emd, "hausdorff": res.hausdorff, "seconds": seconds,
                "per_grasp": per_grasp, "strip": str(strip) if frames else None}
            print(f"[demo] '{name}': {res.grasps_executed} grasps, CD {res.chamfer:.4f}, "
                  f"EMD {res.emd:.4f}, Hausdorff {res.hausdorff:.4f} m in {seconds:.0f} s "
                  f"({res.message}); strip: {strip}", flush=True)
            if not res.success:
                break
    finally:
        codes = cell.close()
        log.close()
    results["total_seconds"] = time.monotonic() - t_start
    results["node_exit_codes"] = codes
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(f"[demo] results: {out / 'results.json'}; cell stopped ({codes})", flush=True)
    return results


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Sculpt on the simulated cell.")
    parser.add_argument("--goals", nargs="+", default=["x"], choices=["x", "line", "cone"])
    parser.add_argument("--max-grasps", type=int, default=10)
    parser.add_argument("--policy", default="compact")
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--logs", action="store_true", help="echo node logs to the console")
    parser.add_argument("--bringup", default="sim_cell", metavar="LAUNCH",
                        help="the launch file of the cell to bring up: sim_cell, or "
                             "franky_sim_cell (the real driver against a simulated Franka)")
    args = parser.parse_args(argv)
    results = run_cell_demo(args.goals, args.max_grasps, args.policy, args.out,
                            echo_logs=args.logs, bringup=args.bringup)
    ok = len(results["goals"]) == len(args.goals) and all(
        g["success"] for g in results["goals"].values())
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
