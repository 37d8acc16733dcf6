"""sculpt-teach-operator: a scripted operator that teaches the simulated cell through the teach
node, as a person would on the real cell, so CI records real demonstrations.

The expert (sculpt_sim.expert) decides each demonstration's grasps; the operator moves the
simulated arm and squeezes through the hardware interface gripper_driver uses (fake_hardware's
HardwareCommand service, with the driver's own plan executor), so the teach node sees only what
it would see on a Franka: the hand pose and the finger width. Per demonstration: /sim/reset (a
fresh block), /sculpt/teach/start, each grasp (waiting for /sculpt/teach/grasp, the node's
"recorded" cue, before the next, as an operator waits for it), /sculpt/teach/end.

    sculpt-teach-operator --shape x --demos 2 --grasps 3 --out out/teach/operator.json

``--out``: what was executed and recorded per demonstration (JSON), with the per-grasp latency
from the end of the release to the node's cue.
"""
from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np

from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.runtime import BackgroundNode, wait_future, wait_until_ready

from .expert import SHAPES, demonstration


class TeachOperator:
    def __init__(self, client: BackgroundNode, cell, hardware_service: str = "/sim/hardware",
                 timeout: float = 60.0, log=print):
        from rclpy.callback_groups import ReentrantCallbackGroup
        from sculpt_msgs.msg import Grasp
        from std_srvs.srv import Trigger
        from sculpt_robot.backends import RosHardwareArm
        from sculpt_core.executor import PlanExecutor
        node = client.node
        self.cell, self.timeout, self.log, self.trigger = cell, timeout, log, Trigger
        self.squeezes: list[np.ndarray] = []      # measured by the arm after each squeeze
        self.executor = PlanExecutor(
            RosHardwareArm(node, hardware_service, ReentrantCallbackGroup()), cell, log=log,
            on_squeeze=lambda pose, width: self.squeezes.append(
                np.array([*pose.as_tuple(), width])))
        self.services = {name: node.create_client(Trigger, name) for name in
                         ("/sim/reset", "/sculpt/teach/start", "/sculpt/teach/end")}
        self.recorded: list[tuple[int, np.ndarray]] = []     # (arrival ns, grasp) of each cue
        self.cue = threading.Condition()
        node.create_subscription(Grasp, "/sculpt/teach/grasp", self._on_cue, 10)

    def _on_cue(self, msg) -> None:
        with self.cue:
            self.recorded.append((time.time_ns(), grasp_to_vector(msg)))
            self.cue.notify_all()

    def call(self, name: str) -> str:
        client = self.services[name]
        if not wait_until_ready(client, self.timeout):
            raise RuntimeError(f"service {name} is not available")
        resp = wait_future(client.call_async(self.trigger.Request()), self.timeout, name)
        if not resp.success:
            raise RuntimeError(f"{name} failed: {resp.message}")
        return resp.message

    def teach(self, grasps: np.ndarray) -> dict:
        """One demonstration of these grasps; what was executed, recorded and how fast."""
        self.call("/sim/reset")
        self.log(self.call("/sculpt/teach/start"))
        executed, recorded, latencies = [], [], []
        for grasp in grasps:
            released = []           # when the release ended: the first retreat step starts

            def feedback(phase, _progress):
                if phase == "retreat" and not released:
                    released.append(time.time_ns())
            n_cues = len(self.recorded)
            outcome = self.executor.execute_grasp(grasp, feedback=feedback)
            if not outcome.success:
                raise RuntimeError(f"grasp {grasp.tolist()} failed: {outcome.message}")
            executed.append(self.squeezes[-1].tolist())
            with self.cue:
                if not self.cue.wait_for(lambda: len(self.recorded) > n_cues, self.timeout):
                    raise RuntimeError(f"the teach node recorded no grasp within {self.timeout} s")
                arrival, got = self.recorded[n_cues]
            recorded.append(got.tolist())
            latencies.append((arrival - released[0]) / 1e9)
        message = self.call("/sculpt/teach/end")
        self.log(message)
        return {"planned": grasps.tolist(), "executed": executed, "recorded": recorded,
                "latency_s": latencies, "end": message}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shape", default="x", choices=SHAPES)
    ap.add_argument("--demos", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=0, help="first N grasps of each (0 = all)")
    ap.add_argument("--seed", type=int, default=0, help="the expert's variation")
    ap.add_argument("--cell-config", default="cell.yaml")
    ap.add_argument("--hardware-service", default="/sim/hardware")
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--out", type=Path, help="JSON of what was executed and recorded")
    args = ap.parse_args(argv)
    cell = load_cell(args.cell_config)
    rng = np.random.default_rng(args.seed)
    client = BackgroundNode("teach_operator")
    try:
        operator = TeachOperator(client, cell, args.hardware_service, args.timeout)
        demos = []
        for k in range(args.demos):
            grasps = demonstration(args.shape, cell.stage.centre, cell.stage.top_z, rng)
            if args.grasps > 0:
                grasps = grasps[:args.grasps]
            demos.append(operator.teach(grasps))
            lat = demos[-1]["latency_s"]
            print(f"demonstration {k + 1}/{args.demos}: {len(grasps)} grasps; release -> "
                  f"recorded cue {1000 * np.mean(lat):.0f} ms mean, {1000 * max(lat):.0f} max")
    finally:
        client.close()
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"shape": args.shape, "demos": demos}, indent=1))


if __name__ == "__main__":
    main()
