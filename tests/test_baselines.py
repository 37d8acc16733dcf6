"""The paper's baselines as it describes them: the heuristic's modes and segments, ACT's
style latent and temporal ensembling, the scripted expert as a scored policy on goals no
demonstration shows, and the heuristic's tuning on the training goals."""
import json
import math

import numpy as np
import pytest

from sculpt_core.cell_config import load_cell
from sculpt_core.goals import goal_names, load_goal
from sculpt_core.metrics import chamfer
from sculpt_eval.tune_heuristic import TUNING_SEED, main as tune_main
from sculpt_policy.baselines.heuristic import (HeuristicConstants, HeuristicPolicy, goal_mode,
                                               sector_excess)
from sculpt_policy.checkpoint_predictor import CheckpointPredictor
from sculpt_policy.policies.configuration import PolicyConfigError
from sculpt_policy.registry import make_predictor
from sculpt_policy.temporal_ensemble import TemporalEnsemble
from sculpt_sim.demo_generator import main as gen_demos_main
from sculpt_sim.expert import SHAPES, UNSEEN_SHAPES, ScriptedExpert, demonstration

from helpers.tiny import TINY_ACT, tiny_checkpoint

CELL = load_cell()
TOP = CELL.stage.top_z


def block(half=(0.04, 0.04), height=0.05, n=6000, seed=0, top_half=None):
    """Points filling a box on the stage (a narrower upper half with ``top_half``)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform([-1, -1, 0], [1, 1, 1], (n, 3)) * [*half, height]
    if top_half is not None:
        upper = p[:, 2] > height / 2
        p[upper, :2] *= np.asarray(top_half) / np.asarray(half)
    return p + [*CELL.stage.centre, TOP]


def test_radial_mode_squeezes_the_pair_that_differs_most_at_its_height():
    goal = block()
    state = goal.copy()
    # Stretch the clay along 135 deg (the bisector of sector pair 3 of 8): too far there.
    c = np.array(CELL.stage.centre)
    d = state[:, :2] - c
    ang = np.arctan2(d[:, 1], d[:, 0])
    pair3 = np.abs(((ang - 3 * np.pi / 4 + np.pi / 8) % np.pi)) < np.pi / 4
    state[pair3, :2] = c + d[pair3] * 1.4
    scores = sector_excess(state, goal, state[:, :2].mean(0), 8)
    assert int(np.argmax([s.excess for s in scores])) == 3 and scores[3].excess > 0.005
    policy = HeuristicPolicy("radial", CELL, HeuristicConstants(layers=1))   # one band
    p = policy.predict(state, goal)
    assert not p.done and len(p.grasps) == 1
    x, y, z, yaw, width = p.grasps[0]
    assert abs(math.sin(yaw - 3 * np.pi / 4)) < 1e-9          # closes along that direction
    assert np.hypot(x - state[:, 0].mean(), y - state[:, 1].mean()) < 1e-9   # centred
    assert z == pytest.approx(TOP + CELL.gripper.pad_height / 2 + 0.002)     # its bottom
    along = np.abs((state[:, :2] - [x, y]) @ [math.cos(yaw), math.sin(yaw)])
    assert width < 2 * along.max()                          # it squeezes: narrower than the clay
    assert policy.predict(goal, goal).done and len(policy.predict(goal, goal).grasps) == 0
    # A goal narrower only in its upper half: with height bands the squeeze goes up there.
    cone_like = block(top_half=(0.025, 0.025))
    q = HeuristicPolicy("radial", CELL, HeuristicConstants(layers=3)).predict(block(), cone_like)
    assert q.grasps[0][2] > TOP + 0.03
    assert policy.predict(block(), cone_like).grasps[0][2] == pytest.approx(0.117)


def test_linear_mode_and_the_mode_picked_by_the_goal():
    line = block(half=(0.07, 0.012))
    state = block()
    assert goal_mode(line, 1.6) == "linear" and goal_mode(block(), 1.6) == "radial"
    for mode in ("linear", "auto"):
        p = HeuristicPolicy(mode, CELL).predict(state, line)
        x, y, z, yaw, width = p.grasps[0]
        assert yaw == pytest.approx(-math.pi / 2) and z == pytest.approx(CELL.workspace.z[0])
        assert width < 0.08 and abs(y - state[:, 1].mean()) < 1e-9
    assert HeuristicPolicy("linear", CELL).predict(line, line).done
    with pytest.raises(ValueError, match="heuristic mode"):
        HeuristicPolicy("spiral", CELL)
    assert make_predictor("heuristic").mode == "auto"


def test_act_latent_from_the_prior_with_consensus_and_temporal_ensembling(tmp_path):
    ckpt = tiny_checkpoint(tmp_path / "act", config=TINY_ACT)
    state, goal = load_goal("cone"), load_goal("x")
    zero = CheckpointPredictor(ckpt)
    a, b = zero.predict(state, goal, seed=1), zero.predict(state, goal, seed=2)
    prior = CheckpointPredictor(ckpt, latent="prior")
    c, d = prior.predict(state, goal, seed=1), prior.predict(state, goal, seed=2)
    # z = 0 decodes one chunk (the seeds only resample the clouds); z ~ prior decodes others
    assert np.abs(a.chunk - b.chunk).max() < np.abs(c.chunk - d.chunk).max()
    np.testing.assert_array_equal(c.chunk, prior.predict(state, goal, seed=1).chunk)
    assert prior.sampler_name == "act prior latent" and zero.sampler_name == "act"
    assert CheckpointPredictor(ckpt, latent="prior", consensus=4).consensus == 4
    for bad, why in ((dict(consensus=4), "needs latent=prior"), (dict(latent="mean"),
                                                                 "latent must be one of")):
        with pytest.raises(PolicyConfigError, match=why):
            CheckpointPredictor(ckpt, **bad)
    with pytest.raises(PolicyConfigError, match="latent applies to ACT"):
        make_predictor(f"{tiny_checkpoint(tmp_path / 'dp')}?latent=prior")
    with pytest.raises(ValueError, match="ensemble must be a decay"):
        make_predictor(f"{ckpt}?ensemble=x")

    # Temporal ensembling: one grasp a call, the weighted mean of every chunk's prediction for
    # the step (oldest first, weights exp(-m i)); a call without the last answer restarts.
    m = 0.5
    ensemble = make_predictor(f"{ckpt}?ensemble={m}")
    assert isinstance(ensemble, TemporalEnsemble) and ensemble.consensus == 1
    chunks, previous = [], None
    for step in range(5):
        chunks.append(zero.predict(state, goal, previous, seed=10 + step).chunk)
        p = ensemble.predict(state, goal, previous, seed=10 + step)
        rows = [chunks[t][step - t] for t in range(len(chunks)) if step - t < 4]
        w = np.exp(-m * np.arange(len(rows)))
        expected = (w[:, None] * np.array(rows)).sum(0) / w.sum()
        np.testing.assert_allclose(p.chunk[0, [0, 1, 2, 4, 5]], expected[[0, 1, 2, 4, 5]],
                                   atol=1e-9)
        yaws = np.array(rows)[:, 3]
        doubled = np.angle((w * np.exp(2j * yaws)).sum()) / 2
        assert abs(np.sin(p.chunk[0, 3] - doubled)) < 1e-9
        if p.done:
            break
        assert len(p.grasps) == 1
        previous = p.grasps[0]
    # Yaws either side of the half-turn wrap (+89, -89 deg) average to 90 deg, not to 0.
    from sculpt_core.conventions import mean_grasp
    rows = np.zeros((2, 6))
    rows[:, 3] = np.radians([89.0, -89.0])
    assert abs(abs(mean_grasp(rows, np.ones(2))[3]) - np.pi / 2) < 1e-9
    restarted = ensemble.predict(state, goal, None, seed=10)
    np.testing.assert_allclose(restarted.chunk[0], chunks[0][0], atol=1e-9)
    other = ensemble.predict(state, goal, previous + 0.01, seed=11)       # not its last answer
    np.testing.assert_allclose(other.chunk[0],
                               zero.predict(state, goal, previous + 0.01, seed=11).chunk[0],
                               atol=1e-9)


def test_goals_no_demonstration_shows_and_the_expert_scored_on_them(tmp_path):
    assert set(UNSEEN_SHAPES) <= set(goal_names()) and not set(UNSEEN_SHAPES) & set(SHAPES)
    for unseen in UNSEEN_SHAPES:        # shapes of their own: far from every training goal
        goal = load_goal(unseen)
        assert min(chamfer(goal, load_goal(s)) for s in SHAPES) > 0.015
    with pytest.raises(SystemExit):     # never written as demonstrations
        gen_demos_main([str(tmp_path / "d"), "--shapes", "t"])
    expert = ScriptedExpert("t", CELL.stage.centre, TOP)
    plan = expert.predict(load_goal("x"), load_goal("t"), None, seed=3)
    np.testing.assert_array_equal(plan.grasps, demonstration(
        "t", CELL.stage.centre, TOP, np.random.default_rng(3)))
    assert not plan.done and len(plan.grasps) >= 4
    assert all(CELL.workspace.check_grasp(g) is not None for g in plan.grasps)
    after = expert.predict(load_goal("x"), load_goal("t"), plan.grasps[-1], seed=4)
    assert after.done and len(after.grasps) == 0
    with pytest.raises(ValueError, match="unknown shape"):
        ScriptedExpert("pyramid", CELL.stage.centre, TOP)

    # Evaluated as the policies are, and compared with the training goals too.
    from sculpt_eval.evaluate import main as evaluate_main
    from sculpt_core.demo_files import write_demo
    from helpers.tiny import toy_demos
    for d in toy_demos(1):
        write_demo(tmp_path / "data", "X", "Train", 0, d.states, d.actions)
        np.save(tmp_path / "data" / "X" / "goal.npy", d.goal)
    out = tmp_path / "eval"
    evaluate_main(["--data", str(tmp_path / "data"), "--out", str(out), "--shapes", "t",
                   "--runs", "1", "--clay", "voxel", "--observation", "truth", "--tsne", "none",
                   "--policy", "expert (scripted)=expert:{shape}", "--policy", "heuristic=heuristic",
                   "--confusion-goals", "x", "line"])
    results = json.loads((out / "results.json").read_text())
    run = results["t"]["expert (scripted)"][0]
    assert run["n_grasps"] == len(plan.grasps) and run["stop_reason"] == "policy done"
    assert len(results["t"]["heuristic"]) == 1
    table = (out / "tables.md").read_text()
    assert "| given \\ closest | t | x | line |" in table and "### T" in table


def test_our_rows_beside_the_papers_with_their_ratios():
    from sculpt_eval.paper import PAPER_CD, comparison_markdown, paper_key
    assert [paper_key(n) for n in ("diffusion (S)", "diffusion (M)", "ACT (M), prior latent x8",
                                   "VINN (image)", "diffusion (M, image)", "heuristic",
                                   "demo (expert)", "tiny")] == [
        "diffusion (S)", "diffusion (M)", "ACT", "VINN (image)", "diffusion (image)",
        "heuristic", "demo", None]
    row = {"chamfer": (0.01, 0.001)}
    summary = {"x": {"diffusion (S)": {"chamfer": (0.005, 0.0)}, "diffusion (M)": row,
                     "heuristic": {"chamfer": (0.015, 0.0)}, "tiny": row}}
    md = comparison_markdown(summary)
    ratio = PAPER_CD["x"]["heuristic"] / PAPER_CD["x"]["diffusion (S)"]
    assert f"| heuristic | 0.0150 | 3.00 | 1.50 | 0.0087 | {ratio:.2f} |" in md
    assert "| tiny | 0.0100 | 2.00 | 1.00 | - | - |" in md


def test_the_heuristic_tuning_ranks_its_grid_on_the_training_goals(tmp_path, capsys):
    out = tmp_path / "tune"
    args = ["--shapes", "x", "--grid", "width_gain=2,20", "layers=1", "done_excess=0.001",
            "--max-grasps", "1", "--clay", "voxel", "--out", str(out)]
    tune_main(args)                     # the voxel clay: the plumbing, not the figures
    results = json.loads((out / "results.json").read_text())
    names = sorted(results["x"])
    assert names == ["done_excess=0.001 layers=1 width_gain=2.0",
                     "done_excess=0.001 layers=1 width_gain=20.0"]
    assert all(r[0]["seed"] == TUNING_SEED and r[0]["n_grasps"] == 1
               for r in results["x"].values())
    widths = [results["x"][n][0]["grasps"][0][4] for n in names]
    assert widths[1] < widths[0]        # the larger gain squeezes deeper
    table = (out / "ranking.md").read_text()
    assert all(f"| {n} |" in table for n in names)
    tune_main(args)                     # resumes: nothing re-run
    assert json.loads((out / "results.json").read_text()) == results
    with pytest.raises(SystemExit, match="not FIELD"):
        tune_main(["--grid", "gain=2", "--out", str(out)])


def test_image_observation_renders_from_a_fixed_camera_and_trains_and_serves(tmp_path):
    import torch
    from sculpt_policy.image_encoder import ImageEncoderConfig, render_clouds
    from sculpt_policy.baselines.vinn import VINNPolicy
    from sculpt_policy.policies import build_policy, config_from_dict
    from sculpt_core.demo_files import write_demo
    from helpers.tiny import TINY, NORM, toy_demos
    cfg = ImageEncoderConfig(size=32, elevation_deg=90.0, azimuth_deg=90.0)   # from above
    blob = torch.zeros(1, 50, 3)
    left, right = render_clouds(blob - torch.tensor([0.5, 0, 0]), cfg), render_clouds(
        blob + torch.tensor([0.5, 0, 0]), cfg)
    assert left.shape == (1, 3, 32, 32) and left.min() == 0
    cols = [float(img[0, 1].sum(0).argmax()) for img in (left, right)]
    assert cols[0] < 16 < cols[1]                    # +x is to the image's right, seen from above
    # The z-buffer: the nearer (higher, seen from above) of two points on one pixel is drawn.
    low, high = torch.tensor([[[0.0, 0.0, -0.5]]]), torch.tensor([[[0.0, 0.0, 0.5]]])
    both = render_clouds(torch.cat([low, high], 1), cfg)
    assert torch.equal(both, render_clouds(high, cfg))
    assert both.max() > render_clouds(low, cfg).max()

    with pytest.raises(PolicyConfigError, match="observation"):
        config_from_dict({**TINY, "observation": "depth"})
    image = {**TINY, "name": "tiny_image", "observation": "image",
             "image": {"size": 16, "width": 4, "latent_dim": 16}}
    policy = build_policy(config_from_dict(image), NORM)
    s = torch.rand(3, 128, 3) * 0.05 + torch.tensor([0.6, 0.0, 0.12])
    loss = policy(s, s, torch.zeros(3, 6), torch.rand(3, 4, 6) * 2 - 1)
    loss.backward()
    assert torch.isfinite(loss) and policy.encoder.net.stem[0].weight.grad.abs().sum() > 0
    act = build_policy(config_from_dict({**TINY_ACT, "observation": "image",
                                         "image": image["image"]}), NORM)
    assert torch.isfinite(act(s, s, torch.zeros(3, 6), torch.rand(3, 4, 6) * 2 - 1))
    from sculpt_policy.checkpoint import save_checkpoint
    ckpt = save_checkpoint(tmp_path / "image", policy.eval())
    state, goal = load_goal("x"), load_goal("cone")
    p = CheckpointPredictor(ckpt).predict(state, goal, seed=1)
    assert p.chunk.shape == (4, 6) and np.isfinite(p.chunk).all()
    for d in toy_demos(2):
        write_demo(tmp_path / "data", "X", "Train", int(d.name[-1]), d.states, d.actions)
    np.save(tmp_path / "data" / "X" / "goal.npy", toy_demos(1)[0].goal)
    vinn = VINNPolicy(ckpt, tmp_path / "data", k=3)       # VINN in the image latent space
    assert vinn.keys.shape[1] == 2 * 16
    assert np.isfinite(vinn.predict(state, goal).chunk).all()
