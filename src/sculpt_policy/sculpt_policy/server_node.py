"""policy_server: sculpt_msgs/srv/PredictGrasps on /sculpt/predict_grasps.

ROS wiring only, over sculpt_policy.service.PolicyService (validation, the workspace limits of
every answer, the diagnostics counts) and the policies named by ``policies`` (``name=spec``:
a checkpoint directory, with ``?sampler=...&steps=...&consensus=...&pick=...``, or a
baseline; sculpt_policy.registry; a bad one stops the node with the reason). The request's
``policy`` field picks one ("" = ``default_policy``, else the first). The response's
``policy_points`` advertises how many points the policy samples from each cloud. Predictions
run in their own callback group, so the node stays responsive meanwhile. Each answered chunk
is drawn on /sculpt/planned_grasps (visualization_msgs/MarkerArray). /diagnostics:
``policy_server: policies``, ``: latency``, ``: requests``. Parameters:
sculpt_policy.service.ServerParameters.
"""
from __future__ import annotations

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sculpt_msgs.srv import PredictGrasps
from visualization_msgs.msg import MarkerArray

from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.markers import PLANNED, grasp_markers
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.runtime import run_node

from .registry import make_predictor
from .service import PolicyService, ServerParameters
from .synthetic import synthetic_clouds


class PolicyServer(Node):
    def __init__(self):
        super().__init__("policy_server")
        p = declare_parameters(self, ServerParameters)
        cell = load_cell(p.cell_config)
        import torch
        torch.set_num_threads(p.torch_threads)
        predictors = {name: make_predictor(spec, device=p.device, cell=cell)
                      for name, spec in p.entries().items()}
        log = self.get_logger()
        self.service = PolicyService(
            predictors, p, cell.workspace, cell.base_frame,
            lambda m: log.warning(m, throttle_duration_sec=2.0), log.error)
        self.device = p.device
        if p.warmup:
            state, goal = synthetic_clouds(0, cell)
            for name, predictor in predictors.items():
                t = predictor.predict(state, goal, None, seed=1).inference_time
                log.info(f"warmed up {name}: {t * 1000:.0f} ms")
        self.markers = self.create_publisher(MarkerArray, "/sculpt/planned_grasps", 1)
        self.create_service(PredictGrasps, p.service, self.predict,
                            callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, lambda: self.service.statuses(self.get_name(), self.device),
                           p.diagnostics_period)
        log.info(f"{self.service.describe()}; on {p.service}")

    def predict(self, request, response):
        grasps = self.service.answer(request, response)
        if grasps is not None:
            self.markers.publish(grasp_markers(grasps, request.state.header, PLANNED))
        return response


def main(argv=None):
    raise SystemExit(run_node(PolicyServer, argv))


if __name__ == "__main__":
    main()
