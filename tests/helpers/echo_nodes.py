"""A second process for the foundation tests: a PredictGrasps server and an ExecuteGrasp action
server that answer from their inputs, so the test can check every field crossed DDS intact."""
import time

from rclpy.action import ActionServer
from rclpy.node import Node
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.srv import PredictGrasps

from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_msgs_py.runtime import run_node

PHASES = ("approach", "descend", "squeeze", "hold", "release", "retreat")


class EchoNode(Node):
    def __init__(self):
        super().__init__("echo_nodes")
        self.create_service(PredictGrasps, "/test/predict_grasps", self.predict)
        self.server = ActionServer(self, ExecuteGrasp, "/test/execute_grasp", self.execute)

    def predict(self, request, response):
        try:
            state = cloud_to_arrays(request.state)
            goal = cloud_to_arrays(request.goal)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        # Grasp k: the state's centroid, yaw from the previous grasp, width = k mm.
        centre = state.xyz.mean(axis=0)
        prev = grasp_to_vector(request.previous) if request.has_previous else [0] * 5
        response.grasps = [vector_to_grasp([*centre, prev[3], 0.001 * k]) for k in (1, 2, 3)]
        response.success = True
        response.message = f"{len(state.xyz)} {len(goal.xyz)} {request.policy} {request.seed}"
        response.done = request.seed == 7
        response.inference_time = 0.5
        return response

    def execute(self, goal_handle):
        for i, phase in enumerate(PHASES):
            goal_handle.publish_feedback(
                ExecuteGrasp.Feedback(phase=phase, progress=(i + 1) / len(PHASES)))
            time.sleep(0.02)
        goal_handle.succeed()
        g = goal_handle.request.grasp
        return ExecuteGrasp.Result(success=True, message=f"width {g.width:.3f}",
                                   duration=goal_handle.request.speed_scale)


def main():
    raise SystemExit(run_node(EchoNode))


if __name__ == "__main__":
    main()
