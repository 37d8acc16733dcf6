"""The lab's data loop end to end, through the real executables:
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

from helpers.cell_graph import CONFIG, launch_node, sculpt
from helpers.ros_harness import VENV_BIN, node_command
from sculpt_core.cell_config import load_cell
from sculpt_core.goals import load_goal
from sculpt_core.conventions import yaw_difference
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_core.demo_files import read_demos
from sculpt_robot.bag import episode_states, is_finished
from helpers.tiny import TINY

pytestmark = pytest.mark.ros

# A policy small enough to train in seconds on the CPU (test_policy's tiny architecture).
TINY_TRAINING = {
    "policy": TINY,
    # 100 steps, seconds here: the tiny model squeezes within the data's ranges, or says done
    "train": {"batch_size": 4, "lr": 1e-3, "weight_decay": 0.0, "steps": 100, "val_every": 100,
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


def check_taught_episodes(demos, episodes, teach_log):
    """Each episode holds what the operator did: a state before and after each grasp with all
    four cameras, the measured grasps (what the expert planned), its final state as the goal;
    the node logged each recording's latency."""
    cameras = [f"/cam{i}/cam{i}/depth/color/points" for i in range(1, 5)]
    latencies = []
    for demo, path in zip(demos, episodes):
        assert is_finished(path) and path.name.startswith("x_")
        states, goal = episode_states(path, cameras)
        assert len(states) == 3                          # before, after each of 2 grasps
        assert all(s["fused"] is not None and set(s["cameras"]) == set(cameras)
                   for s in states)
        grasps = [grasp_to_vector(s["grasp_after"]) for s in states[:-1]]
        assert states[-1]["grasp_after"] is None
        for got, executed, planned in zip(grasps, demo["executed"], demo["planned"]):
            # The bag holds what the arm did (measured), which is what the expert planned.
            np.testing.assert_allclose(got[:3], executed[:3], atol=1e-4)
            assert yaw_difference(got[3], executed[3]) < 1e-3
            assert got[4] == pytest.approx(executed[4], abs=1e-4)
            np.testing.assert_allclose(got[[0, 1, 2, 4]], np.array(planned)[[0, 1, 2, 4]],
                                       atol=1e-3)
            assert yaw_difference(got[3], planned[3]) < math.radians(0.5)
        np.testing.assert_allclose(grasps, demo["recorded"], atol=1e-9)
        # Each squeeze changed the clay, and the goal is the final state.
        xyz = [cloud_to_arrays(s["fused"], False).xyz for s in states]
        for before, after in zip(xyz, xyz[1:]):
            assert before.shape != after.shape or not np.allclose(before, after)
        np.testing.assert_array_equal(cloud_to_arrays(goal, False).xyz, xyz[-1])
        latencies += demo["latency_s"]
    # Demonstration 2 starts from a fresh block, not from where demonstration 1 ended.
    first_end = cloud_to_arrays(episode_states(episodes[0], [])[0][-1]["fused"], False).xyz
    second_start = cloud_to_arrays(episode_states(episodes[1], [])[0][0]["fused"], False).xyz
    assert first_end.shape != second_start.shape or not np.allclose(first_end, second_start)
    print(f"\nper-grasp latency, release -> grasp and cloud after recorded (operator's cue): "
          f"mean {1000 * np.mean(latencies):.0f} ms, max {1000 * max(latencies):.0f} ms "
          f"over {len(latencies)} grasps")
    node_log = [line for line in teach_log.splitlines() if "after the release" in line]
    assert len(node_log) == 4, teach_log[-3000:]
    print("teach node:", *(line.split("]: ")[-1] for line in node_log), sep="\n  ")


def test_taught_demonstrations_train_a_policy_that_sculpts(launch, ros_domain, ros_client,
                                                          tmp_path):
    """Two demonstrations taught through the teach node (the scripted operator moves the
    simulated arm) -> sculpt-dataset from-bags -> split -> sculpt-train -> policy_server serves
    the result -> one Sculpt episode with it."""
    _, env = ros_domain
    record_dir = tmp_path / "bags"
    for name in ("fake_hardware", "cloud_fusion"):
        launch_node(launch, name)
    teach = launch(node_command("teach", params=CONFIG / "teach.yaml",
                                ros_args=["-p", f"record_dir:={record_dir}", "-p", "shape:=x"]))
    report = tmp_path / "operator.json"
    run([VENV_BIN / "sculpt-teach-operator", "--shape", "x", "--demos", "2", "--grasps", "2",
         "--seed", "3", "--timeout", "120", "--out", report], env, 400)
    demos = json.loads(report.read_text())["demos"]
    episodes = sorted(p for p in record_dir.iterdir() if p.is_dir())
    assert len(demos) == 2 and len(episodes) == 2
    check_taught_episodes(demos, episodes, teach.output())
    dataset = tmp_path / "dataset"
    run([VENV_BIN / "sculpt-dataset", "from-bags", *episodes, "--out", dataset, "--shape", "x"],
        env)
    read = sorted(read_demos(dataset, test_fraction=0.5), key=lambda d: d.name)
    assert len(read) == 2
    for got, demo in zip(read, demos):            # the recorded grasps, as training data
        assert got.states.shape[0] == 3
        np.testing.assert_allclose(got.actions[:, [0, 1, 2, 4]],
                                   np.array(demo["recorded"])[:, [0, 1, 2, 4]], atol=1e-6)
        assert max(yaw_difference(a, b) for a, b in
                   zip(got.actions[:, 3], np.array(demo["recorded"])[:, 3])) < 1e-5
    run([VENV_BIN / "sculpt-dataset", "split", dataset, "--test-fraction", "0.5", "--seed", "0"],
        env)
    assert sorted(d.split for d in read_demos(dataset)) == ["Test", "Train"]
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
