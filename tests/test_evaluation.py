"""Metrics, baselines (heuristic, VINN, ACT) and a small closed-loop evaluation run."""
import json

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from sculpt_eval.aggregate import confusion, overshoot, summarise
from sculpt_eval.episodes import settings_mismatch, start_block
from sculpt_eval.evaluate import main as evaluate_main
from sculpt_eval.tables import markdown_tables
from sculpt_eval.scaling import main as scaling_main
from sculpt_core.cell_config import load_cell
from sculpt_core.goals import load_goal
from sculpt_policy.checkpoint import save_checkpoint
from sculpt_policy.checkpoint_predictor import CheckpointPredictor
from sculpt_core.demo_files import write_demo
from sculpt_policy.baselines.heuristic import HeuristicPolicy
from sculpt_core.metrics import chamfer, emd, hausdorff, hausdorff_max
from sculpt_policy.normalizer import MinMaxNormalizer
from sculpt_policy.policies import build_policy, config_from_dict
from sculpt_policy.baselines.vinn import VINNPolicy
from sculpt_sim.simulated_cell import SimulatedCell

from helpers.tiny import TINY, TINY_ACT, toy_demos

NORM = MinMaxNormalizer([0.52, -0.08, 0.117, -1.57, 0.004, -1], [0.68, 0.08, 0.2, 1.57, 0.08, 1])


def brute(a, b):
    d = cdist(a, b)
    r, c = linear_sum_assignment(d)
    return (d.min(1).mean() + d.min(0).mean(), d[r, c].mean(), d.min(1).max() + d.min(0).max(),
            max(d.min(1).max(), d.min(0).max()))


def test_metrics_match_brute_force_and_known_values():
    rng = np.random.default_rng(0)
    a, b = rng.random((200, 3)), rng.random((200, 3))
    cd, e, h, hm = brute(a, b)
    assert chamfer(a, b) == pytest.approx(cd) and emd(a, b) == pytest.approx(e)
    assert hausdorff(a, b) == pytest.approx(h) and hausdorff_max(a, b) == pytest.approx(hm)
    assert chamfer(a, a) == 0 and emd(a, a) == 0 and hausdorff(a, a) == 0
    shift = np.array([0.003, 0.0, 0.004])          # 5 mm
    assert emd(a, a + shift) == pytest.approx(0.005)
    assert hausdorff_max(a, a + shift) <= 0.005 + 1e-12
    assert emd(a, b[:150]) > 0                     # different sizes: resampled, documented


@pytest.fixture
def tiny_setup(tmp_path):
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "tiny", build_policy(config_from_dict(TINY), NORM))
    for d in toy_demos(2):
        write_demo(tmp_path / "data", "X", "Train", int(d.name[-1]), d.states, d.actions)
    np.save(tmp_path / "data" / "X" / "goal.npy", toy_demos(1)[0].goal)
    return tmp_path, ckpt


def valid(grasps):
    return all(0.5 < g[0] < 0.7 and -0.1 < g[1] < 0.1 and -np.pi / 2 <= g[3] < np.pi / 2
               and 0 <= g[4] <= 0.09 for g in grasps)


def test_each_baseline_returns_valid_grasps_for_a_real_state(tiny_setup, tmp_path):
    root, ckpt = tiny_setup
    sim = SimulatedCell(seed=0)
    state, goal = sim.observe(mode="truth"), load_goal("x")
    vinn = VINNPolicy(ckpt, root / "data", k=3)
    assert len(vinn.keys) == 2 * 4 * (360 // 15)
    p = vinn.predict(state, goal)
    assert p.done or (len(p.grasps) == 1 and valid(p.grasps))

    act = build_policy(config_from_dict(TINY_ACT), NORM)
    s, chunk = torch.rand(3, 128, 3) * 0.05 + 0.1, torch.rand(3, 4, 6) * 2 - 1
    loss = act(s, s, torch.zeros(3, 6), chunk)
    loss.backward()
    assert torch.isfinite(loss) and act.head.weight.grad is not None
    save_checkpoint(tmp_path / "act", act.eval())
    pa = CheckpointPredictor(tmp_path / "act").predict(state, goal)
    assert pa.chunk.shape == (4, 6) and valid(pa.grasps)
    assert valid(HeuristicPolicy().predict(state, goal).grasps)


def test_small_evaluation_run_writes_tables_and_figures(tiny_setup, tmp_path):
    root, ckpt = tiny_setup
    out = tmp_path / "eval"
    args = ["--data", str(root / "data"), "--out", str(out), "--shapes", "x", "--runs", "1",
            "--max-grasps", "2", "--observation", "truth", "--tsne", str(ckpt),
            "--policy", f"tiny={ckpt}", "--policy", "heuristic=heuristic:radial",
            "--starts", "varied", "--clay", "voxel"]
    evaluate_main(args)            # the voxel clay: this checks the plumbing, not sculpting
    table = (out / "tables.md").read_text()
    assert "| tiny |" in table and "| heuristic |" in table and "Noise floor" in table
    assert "| demo (expert) |" in table and "of its best |" in table
    results = json.loads((out / "results.json").read_text())
    run = results["x"]["tiny"][0]
    assert len(results["x"]["tiny"]) == 1 and run["n_grasps"] <= 2
    assert len(run["chamfer_per_grasp"]) == run["n_grasps"] and run["start_chamfer"] > 0
    assert run["start"] == start_block(1000, "varied", load_cell())
    assert (out / "final_shapes.png").stat().st_size > 1000
    assert (out / "cd_curves.png").stat().st_size > 1000
    assert (out / "tsne.png").stat().st_size > 1000
    evaluate_main(args)                # resumes: nothing re-run, same results
    assert json.loads((out / "results.json").read_text()) == results
    with pytest.raises(SystemExit):    # other start blocks would mix into these results
        evaluate_main([a for a in args if a not in ("--starts", "varied")])
    assert run["loop"] == {"replan_each_grasp": False, "min_grasps": 0}
    with pytest.raises(SystemExit):    # nor episodes of another loop
        evaluate_main(args + ["--replan-each-grasp"])
    # The data-scaling table reads these outputs (two policies stand in for two dataset sizes).
    summary = json.loads((out / "summary.json").read_text())["summary"]["x"]
    scaling_main(["--point", f"10={out}:tiny", "--point", f"30={out}:heuristic",
                  "--out", str(tmp_path / "scaling.md")])
    rows = (tmp_path / "scaling.md").read_text().splitlines()
    ten, thirty, demo = (next(r for r in rows if r.startswith(f"| {k} |"))
                         for k in ("10", "30", "demonstrations"))
    assert f"| {summary['tiny']['chamfer'][0]:.4f} | {summary['tiny']['emd'][0]:.4f} |" in ten
    assert f"| {summary['heuristic']['chamfer'][0]:.4f} |" in thirty
    assert f"| {summary['demo (expert)']['chamfer'][0]:.4f} |" in demo
    assert (tmp_path / "scaling.png").stat().st_size > 1000
    with pytest.raises(SystemExit):    # a policy the run does not hold: named in the error
        scaling_main(["--point", f"10={out}:nope", "--out", str(tmp_path / "s.md")])


def test_workers_give_the_same_records_and_merge_resumes(tiny_setup, tmp_path):
    """Two Ray workers run the episodes one process runs, record for record; an evaluation
    resumed with another's results merged runs only what neither holds."""
    root, ckpt = tiny_setup
    common = ["--data", str(root / "data"), "--shapes", "x", "--max-grasps", "2",
              "--observation", "truth", "--tsne", str(ckpt), "--clay", "voxel",
              "--policy", f"tiny={ckpt}", "--policy", "heuristic=heuristic:radial",
              "--policy", f"vinn=vinn:{ckpt}:{root / 'data'}"]

    def records(out):
        saved = json.loads((out / "results.json").read_text())["x"]
        return {name: [{k: v for k, v in r.items() if k != "inference_time"} for r in recs]
                for name, recs in saved.items()}

    evaluate_main(common + ["--out", str(tmp_path / "one"), "--runs", "3"])
    evaluate_main(common + ["--out", str(tmp_path / "two"), "--runs", "3", "--workers", "2"])
    one = records(tmp_path / "one")
    assert [r["seed"] for r in one["tiny"]] == [1000, 1001, 1002]
    assert records(tmp_path / "two") == one
    assert len({json.dumps(r["grasps"]) for r in one["tiny"]}) > 1    # seeds matter
    # Another machine ran runs 0-1; this one merges them and runs run 2 only.
    evaluate_main(common + ["--out", str(tmp_path / "part"), "--runs", "2"])
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    (resumed / "results.json").write_text(json.dumps(
        {"x": {n: [r for r in recs if r["seed"] == 1002]
               for n, recs in json.loads((tmp_path / "one" / "results.json").read_text())[
                   "x"].items()}}))
    evaluate_main(common + ["--out", str(resumed), "--runs", "3",
                            "--merge", str(tmp_path / "part")])
    saved = {p: json.loads((p / "results.json").read_text())["x"]
             for p in (resumed, tmp_path / "part", tmp_path / "one")}
    for name in ("tiny", "heuristic", "vinn"):   # the very records (inference times too)
        assert saved[resumed][name] == saved[tmp_path / "part"][name] + \
            saved[tmp_path / "one"][name][2:]


def test_overshoot_confusion_and_varied_starts():
    cell = load_cell()
    record = {"start_chamfer": 0.02, "chamfer_per_grasp": [0.012, 0.009, 0.0101],
              "chamfer": 0.0101, "emd": 0.01, "hausdorff": 0.03, "n_grasps": 3,
              "inference_time": 0.1}
    assert overshoot(record) == pytest.approx(0.0011)
    at_best = dict(record, chamfer_per_grasp=[0.012, 0.009, 0.0092])
    s = summarise([record, at_best])["overshoot"]
    assert s["stops_at_best"] == 0.5 and s["max"] == pytest.approx(0.0011)
    goals = {g: load_goal(g) for g in ("x", "line")}
    results = {"x": {"p": [{"final_state": goals["x"].tolist()},
                           {"final_state": goals["line"].tolist()}]},
               "line": {"p": [{"final_state": (goals["line"] + 0.0005).tolist()}] * 2}}
    matrix = confusion(results, goals, runs=2)
    assert matrix == {"p": {"x": {"x": 1, "line": 1}, "line": {"x": 0, "line": 2}}}
    table = markdown_tables({}, {}, matrix)
    assert "(3/4 on the goal it was given)" in table and "| x | 1 | 1 |" in table
    a, b = start_block(5, "varied", cell), start_block(6, "varied", cell)
    assert a == start_block(5, "varied", cell) and a != b
    assert np.all(np.abs(np.array(a["size"]) - cell.clay.size) <= 0.01)
    assert start_block(5, "default", cell) == {"size": None, "yaw": 0.0}
    saved = {"x": {"p": [{"start": a}]}, "line": {"p": [{}]}}      # {}: an older record
    defaults = {"starts": "default", "loop": {"replan_each_grasp": False, "min_grasps": 0}}
    varied = dict(defaults, starts="varied")
    assert settings_mismatch(saved, defaults) == varied
    assert settings_mismatch({"x": {"p": [{}]}}, varied) == defaults
    assert settings_mismatch({"x": {"p": [{"start": a}]}}, varied) is None
    replanned = {"start": a, "loop": {"replan_each_grasp": True, "min_grasps": 2}}
    assert settings_mismatch({"x": {"p": [replanned]}}, varied)["loop"]["min_grasps"] == 2


@pytest.mark.ros
def test_evaluation_through_the_ros_graph_with_per_shape_specs(tiny_setup, tmp_path,
                                                                ros_domain, monkeypatch):
    _, env = ros_domain
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    root, ckpt = tiny_setup
    (tmp_path / "single_x").symlink_to(ckpt)       # a single-goal policy per shape
    out = tmp_path / "eval_ros"
    evaluate_main(["--data", str(root / "data"), "--out", str(out), "--shapes", "x",
                   "--runs", "1", "--max-grasps", "2", "--tsne", str(ckpt), "--ros",
                   "--clay", "voxel",
                   "--policy", f"tiny (S)={tmp_path / 'single_{shape}'}",
                   "--policy", "heuristic=heuristic:radial"])
    results = json.loads((out / "results.json").read_text())
    for name in ("tiny (S)", "heuristic"):
        [run] = results["x"][name]
        assert run["via"] == "ros" and run["n_grasps"] <= 2 and run["seed"] == 1000
        assert 0 < run["chamfer"] < 0.05 and len(run["final_state"]) == 2048
        assert len(run["grasps"]) == run["n_grasps"] == len(run["chamfer_per_grasp"])
        curve = [run["start_chamfer"], *run["chamfer_per_grasp"]]   # a policy may stop at once
        assert curve[-1] == pytest.approx(run["chamfer"], rel=1e-3)
    assert results["x"]["heuristic"][0]["n_grasps"] == 2      # the heuristic never stops early
    assert results["x"]["heuristic"][0]["inference_time"] > 0
    assert "| tiny (S) |" in (out / "tables.md").read_text()


def test_operator_answers_and_void_episodes_in_the_table():
    """The real-cell protocol's operator words, and a void episode: counted with its reason,
    left out of every figure."""
    from sculpt_eval.aggregate import summarise
    from sculpt_eval.cell_protocol import Answer, OperatorGate, parse_answer
    from sculpt_eval.tables import markdown_tables
    assert parse_answer("") == Answer("ready") and parse_answer(" ready\n") == Answer("ready")
    assert parse_answer("keep") == Answer("keep")
    assert parse_answer("void clay fell off") == Answer("void", "clay fell off")
    assert parse_answer("void") is None and parse_answer("maybe") is None
    asked, said = [], []
    gate = OperatorGate(asked.append, terminal=False, log=said.append)
    for text in ("maybe", "void knocked", "keep"):
        gate.put(text)
    assert gate.ask("keep or void?", ("keep", "void"), 5) == Answer("void", "knocked")
    assert gate.ask("reset the clay", ("ready",), 5) == Answer("ready")   # 'keep' = a button
    assert asked == ["keep or void?", "reset the clay"] and "not understood" in said[0]
    with pytest.raises(TimeoutError, match="no operator answer"):
        gate.ask("reset again", ("ready",), 0.2)
    run = {"chamfer": 0.006, "emd": 0.005, "hausdorff": 0.02, "n_grasps": 8,
           "inference_time": 0.1}
    rows = summarise([{**run, "void": None}, {**run, "chamfer": 0.05, "void": "knocked off"}])
    assert rows["runs"] == 1 and rows["void"] == 1 and rows["chamfer"][0] == 0.006
    table = markdown_tables({"x": {"diffusion (M)": rows}}, {})
    assert "| diffusion (M) | 0.0060 ± 0.0000" in table and "1 (0; 1 void: knocked off)" in table
