"""The lab's data loop end to end (issue 14, item 5), through the real executables:
- demonstrations taught on the simulated cell through the teach node -> `sculpt-dataset
  from-bags` -> `sculpt-train` (a few steps) -> policy_server serves it -> one Sculpt episode;
- a tiny dataset written file by file in the authors' layout -> `sculpt-dataset from-official`
  -> `sculpt-train` -> policy_server serves it."""
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from sculpt_msgs.srv import PredictGrasps

from cell_graph import CONFIG, launch_node, sculpt
from ros_harness import VENV_BIN, node_command
from sculpt_msgs_py.cell_config import load_cell
from sculpt_msgs_py.goals import load_goal
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
from sculpt_policy.demo_files import read_demos
from test_policy import TINY

pytestmark = pytest.mark.ros

# A policy small enough to train in seconds on the CPU (test_policy's tiny architecture).
TINY_TRAINING = {
    "policy": TINY,
    # 400 steps, seconds here: the tiny model squeezes within the data's ranges, or says done
    "train": {"batch_size": 4, "lr": 1e-3, "weight_decay": 0.0, "steps": 400, "val_every": 100,
              "save_every": 1000, "seed": 0, "shapes": ["x"]}}


def run(argv, env, timeout=300):
    out = subprocess.run([str(a) for a in argv], env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, f"{argv[0]}: {out.stdout[-3000:]}{out.stderr[-3000:]}"
    return out.stdout


def train_tiny(data: Path, out: Path, env, tmp_path) -> Path:
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps(TINY_TRAINING))
    run([VENV_BIN / "sculpt-train", "--config", config, "--data", data, "--out", out,
         "--device", "cpu"], env)
    assert (out / "model.safetensors").is_file() and (out / "config.json").is_file()
    return out


def test_taught_demonstrations_train_a_policy_that_sculpts(launch, ros_domain, ros_client,
                                                          tmp_path):
    _, env = ros_domain
    record_dir = tmp_path / "bags"
    for name in ("fake_hardware", "cloud_fusion"):
        launch_node(launch, name)
    launch(node_command("teach", params=CONFIG / "teach.yaml",
                        ros_args=["-p", f"record_dir:={record_dir}", "-p", "shape:=x",
                                  "-p", "goal:=x"]))   # the goal the episode below is given
    run([VENV_BIN / "sculpt-teach-operator", "--shape", "x", "--demos", "2", "--grasps", "2",
         "--seed", "5", "--timeout", "120", "--out", tmp_path / "operator.json"], env, 400)
    episodes = sorted(p for p in record_dir.iterdir() if p.is_dir())
    assert len(episodes) == 2
    dataset = tmp_path / "dataset"
    run([VENV_BIN / "sculpt-dataset", "from-bags", *episodes, "--out", dataset, "--shape", "x"],
        env)
    run([VENV_BIN / "sculpt-dataset", "split", dataset, "--test-fraction", "0.5", "--seed", "0"],
        env)
    demos = read_demos(dataset)
    assert sorted(d.split for d in demos) == ["Test", "Train"]
    model = train_tiny(dataset, tmp_path / "taught", env, tmp_path)
    server = launch_node(launch, "policy_server", ["-p", f"policies:=['taught={model}']",
                                                   "-p", "default_policy:=taught"])
    launch_node(launch, "gripper_driver")
    launch_node(launch, "sculpt_loop")
    result, feedback = sculpt(ros_client, "x", 1)
    assert "serving ['taught']" in server.output()
    # A policy trained for seconds on two demonstrations either squeezes once or already judges
    # the clay done (its stop flag; the fused clouds, and so the tiny model, vary run to run):
    # both are an episode that captured, asked the taught policy and ended as it said.
    assert result.success, result.message
    assert result.message in ("max_grasps (1)", "policy done"), result
    assert result.grasps_executed == len(feedback) <= 1, result
    for fb in feedback:                   # what was squeezed is a grasp inside the workspace
        load_cell().workspace.check_grasp(grasp_to_vector(fb.grasp))
    assert math.isfinite(result.chamfer) and result.chamfer > 0


def write_authors_trajectory(directory: Path, states, actions_rz_deg, goal) -> None:
    """One trajectory exactly as the authors' dataset.py reads it, written here file by file
    (not with our writer): state<j>, pcl_center<j>, action<j> (x, y, z, rz deg, width) and
    new_goal_unnormalized."""
    directory.mkdir(parents=True)
    for j, state in enumerate(states):
        np.save(directory / f"state{j}.npy", state.astype(np.float64))
        np.save(directory / f"pcl_center{j}.npy", state.mean(axis=0))
    for j, action in enumerate(actions_rz_deg):
        np.save(directory / f"action{j}.npy", np.asarray(action, np.float64))
    np.save(directory / "new_goal_unnormalized.npy", goal.astype(np.float64))


def test_a_dataset_in_the_authors_layout_trains_a_policy_that_is_served(launch, ros_domain,
                                                                        ros_client, tmp_path):
    _, env = ros_domain
    rng = np.random.default_rng(0)
    cell = load_cell()
    goal = load_goal("x")
    release = tmp_path / "release"
    known = {}                        # trajectory -> the actions written, rz in degrees
    for k in range(5):
        states = [goal + rng.normal(0, 0.002, goal.shape) for _ in range(3)]
        actions = [[rng.uniform(0.58, 0.62), rng.uniform(-0.02, 0.02), rng.uniform(0.13, 0.15),
                    rz, rng.uniform(0.01, 0.04)] for rz in (0.0, 80.0)]
        known[f"Trajectory{k}"] = actions
        write_authors_trajectory(release / f"Trajectory{k}", states, actions, goal)
    dataset = tmp_path / "official"
    run([VENV_BIN / "sculpt-dataset", "from-official", release, "--out", dataset, "--shape",
         "x"], env)
    demos = read_demos(dataset)
    assert len(demos) == 5 and {d.split for d in demos} == {"Train", "Test"}
    for demo in demos:            # their rz 0 deg (fingers along base y) is our yaw +-90 deg
        yaws = demo.actions[:, 3]
        assert abs(math.remainder(yaws[0] - math.pi / 2, math.pi)) < 1e-6
        assert abs(math.remainder(yaws[1] - math.radians(170.0), math.pi)) < 1e-6
        # from-official renumbers the trajectories into its splits: find the one written
        written = min(known.values(), key=lambda a: abs(a[0][0] - demo.actions[0, 0]))
        np.testing.assert_allclose(demo.actions[:, [0, 1, 2, 4]],
                                   np.array(written)[:, [0, 1, 2, 4]], atol=1e-9)
    model = train_tiny(dataset, tmp_path / "official_model", env, tmp_path)
    launch(node_command("policy_server", params=CONFIG / "policy_server.yaml",
                        ros_args=["-p", f"policies:=['official={model}']",
                                  "-p", "default_policy:=official"]))
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    req = PredictGrasps.Request(policy="official", seed=1)
    req.state = arrays_to_cloud(demos[0].states[0], cell.base_frame, 1)
    req.goal = arrays_to_cloud(goal, cell.base_frame, 1)
    resp = ros_client.call(client, req, timeout=60)
    assert resp.success, resp.message
    grasps = [grasp_to_vector(g) for g in resp.grasps]
    assert grasps
    for grasp in grasps:
        cell.workspace.check_grasp(grasp)         # raises GraspRejected naming a broken limit
