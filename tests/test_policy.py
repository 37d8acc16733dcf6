"""SculptDiff policy: modules, normaliser, augmentation, checkpoints, and a tiny model that
overfits a few demonstrations."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from sculpt_core.conventions import hand_rotation
from sculpt_policy.checkpoint import load_checkpoint, save_checkpoint
from sculpt_policy.checkpoint_predictor import CheckpointPredictor
from sculpt_core.demo_files import read_demos, write_demo
from sculpt_policy.normalizer import MinMaxNormalizer
from sculpt_policy.pointbert import (EncoderConfig, PointBERT, farthest_point_sample,
                                     load_pointbert_checkpoint)
from sculpt_policy.policies import (CHECKPOINT_DEFAULTS, DiffusionConfig, PolicyConfigError,
                                    build_policy, config_from_dict)
from sculpt_policy.policies.diffusion.schedule import NoiseSchedule, squared_cosine_betas
from sculpt_core.prediction import split_chunk
from sculpt_policy.probe import GraspClassifier, next_grasp_error, yaw_off_deg
from sculpt_policy.probe import main as probe_main
from sculpt_policy.train import train
from sculpt_policy.training_samples import (DemoDataset, chunk_with_stop, rotate_about,
                                            rotate_actions)
from sculpt_policy.policies.diffusion.unet import ConditionalUnet1D

from helpers.tiny import CENTRE, NORM, TINY, TINY_ACT, tiny_policy, toy_demos


def test_fps_spreads_points_and_runs_batched():
    pts = torch.rand(3, 500, 3)
    idx = farthest_point_sample(pts, 16)
    assert idx.shape == (3, 16) and all(len(set(r.tolist())) == 16 for r in idx)
    chosen = pts[0, idx[0]]
    random = pts[0, torch.randperm(500)[:16]]
    assert torch.pdist(chosen).min() > torch.pdist(random).min()


def test_encoder_and_unet_shapes_and_gradients():
    enc = PointBERT(config_from_dict(TINY).encoder)
    x = torch.rand(2, 128, 3, requires_grad=True)
    z = enc(x)
    assert z.shape == (2, 32)
    z.sum().backward()
    assert x.grad is not None and all(p.grad is not None for p in enc.parameters()
                                      if p.requires_grad)
    net = ConditionalUnet1D(6, 10, [32, 64], 3, 4, 16)
    out = net(torch.rand(5, 4, 6), torch.randint(0, 100, (5,)), torch.rand(5, 10))
    assert out.shape == (5, 4, 6)
    # The paper preset builds, with the paper's sizes.
    paper = PointBERT(EncoderConfig())
    assert paper.head[0].in_features == 768 and paper.head[-1].out_features == 512


def test_schedule_is_squared_cosine_and_noise_is_consistent():
    betas = squared_cosine_betas(100)
    assert betas.shape == (100,) and (betas > 0).all() and betas.max() <= 0.999
    s = NoiseSchedule(100)
    x0, eps = torch.ones(2, 4, 6), torch.zeros(2, 4, 6)
    t = torch.tensor([0, 99])
    noisy = s.add_noise(x0, eps, t)
    np.testing.assert_allclose(noisy[:, 0, 0], s.alpha_bar[t].sqrt().float(), rtol=1e-5)


def test_consistency_net_output_is_read_as_velocity():
    """A consistency net that returns the true velocity v = sqrt(ab) eps - sqrt(1 - ab) x0 of
    x = sqrt(ab) x0 + sqrt(1 - ab) eps gives x0 back at every step, the noisiest included;
    at t = 0 any bounded output moves x by under 3 %."""
    s = NoiseSchedule(100)
    gen = torch.Generator().manual_seed(0)
    x0, eps = torch.rand(5, 4, 6, generator=gen) * 2 - 1, torch.randn(5, 4, 6, generator=gen)
    t = torch.tensor([0, 10, 50, 95, 99])
    ab = s.alpha_bar[t].float().view(-1, 1, 1)
    x = s.add_noise(x0, eps, t)
    velocity = ab.sqrt() * eps - (1 - ab).sqrt() * x0
    np.testing.assert_allclose(s.consistency_x0(lambda *_: velocity, x, t, None), x0,
                               atol=1e-5)
    at_zero = s.consistency_x0(lambda *_: torch.ones(1, 4, 6), x0[:1], t[:1], None)
    assert float((at_zero - x0[:1]).abs().max()) < 0.03


def test_refine_renoises_the_chunk_and_denoises_it_with_ddim_passes():
    """refine(x0, t, steps): x0 noised to step t with the generator's draw, then ``steps``
    DDIM passes (t, then evenly down) into the clipped x0 estimate. A net that returns the
    true noise of its input gives x0 back (clipped to +-1) whatever t and steps; its first
    input is sqrt(ab) x0 + sqrt(1 - ab) z at step t."""
    s = NoiseSchedule(100)
    ab_all = s.alpha_bar.float()
    x0 = torch.rand(3, 4, 6, generator=torch.Generator().manual_seed(0)) * 2.4 - 1.2
    target = x0.clamp(-1, 1)
    for t, steps, visited in ((1, 1, [1]), (5, 1, [5]), (40, 4, [40, 30, 20, 10])):
        z = torch.randn(x0.shape, generator=torch.Generator().manual_seed(7))
        seen = []

        def oracle(x, tt, cond):
            seen.append((x.clone(), int(tt[0]), cond))
            ab = ab_all[tt].view(-1, 1, 1)
            return (x - ab.sqrt() * target) / (1 - ab).sqrt()
        out = s.refine(oracle, x0, t, "obs", torch.Generator().manual_seed(7), steps)
        np.testing.assert_allclose(out, target, atol=1e-5)
        assert [step for _, step, _ in seen] == visited and {c for *_, c in seen} == {"obs"}
        first = ab_all[t].sqrt() * x0 + (1 - ab_all[t]).sqrt() * z
        np.testing.assert_allclose(seen[0][0], first, atol=1e-6)


def test_normalizer_round_trip_and_constant_dims():
    data = np.array([[0.5, 1.0, 3.0], [0.7, 1.0, 5.0]])
    n = MinMaxNormalizer.fit(data)
    y = n.normalize(data)
    np.testing.assert_allclose(y[:, 0], [-1, 1]) and np.testing.assert_allclose(y[:, 1], [0, 0])
    np.testing.assert_allclose(n.denormalize(y), data)
    n2 = MinMaxNormalizer.from_dict(n.to_dict())
    np.testing.assert_allclose(n2.denormalize(torch.tensor(y)).numpy(), data)
    # Sampling error in a constant dimension does not move the output off the constant.
    off = y + np.array([0.0, 0.3, 0.0])
    np.testing.assert_allclose(n.denormalize(off)[:, 1], [1.0, 1.0])
    np.testing.assert_allclose(n2.denormalize(torch.tensor(off)).numpy()[:, 1], [1.0, 1.0])


def test_min_position_span_widens_narrow_positions_only():
    # Cone-like rows: x and y jitter by 1 mm about the stage axis, z varies by 2.5 cm, width by
    # 3 cm; a constant position (z of an X data set) stays constant.
    rows = np.array([[0.6000, 0.0000, 0.117, 0.1, 0.03, -1.0],
                     [0.6010, 0.0010, 0.142, 1.5, 0.06, 1.0]])
    plain = MinMaxNormalizer.fit(rows)
    wide = MinMaxNormalizer.fit(rows, min_position_span=0.005)
    np.testing.assert_allclose(wide.high - wide.low, [0.005, 0.005, 0.025, 1.4, 0.03, 2.0])
    np.testing.assert_allclose(wide.mid[:2], plain.mid[:2])            # about the same middle
    # The jitter now spans a fifth of [-1, 1], and the data still round-trips.
    np.testing.assert_allclose(np.ptp(wide.normalize(rows)[:, :2], axis=0), [0.4, 0.4])
    np.testing.assert_allclose(wide.denormalize(wide.normalize(rows)), rows, atol=1e-12)
    flat = rows.copy()
    flat[:, 2] = 0.117
    n = MinMaxNormalizer.fit(flat, min_position_span=0.005)
    assert n.out_scale[2] == 0.0 and n.denormalize(np.full((1, 6), 0.7))[0, 2] == 0.117
    # Saved and loaded with its widened ranges: a checkpoint needs nothing new.
    np.testing.assert_allclose(MinMaxNormalizer.from_dict(wide.to_dict()).span, wide.span)


def test_yaw_cut_keeps_a_mode_at_the_wrap_in_one_piece():
    # Line's demonstrated yaws: +89.6 and -89.7 deg are one grasp (the gripper's half turn).
    line, x = np.radians([89.6, -89.7, 90.0, -89.0]), np.radians([45.0, -44.0, 46.0, -45.0])
    rows = np.array([[0.6, 0.0, 0.13, y, 0.03, -1.0] for y in np.concatenate([line, x])])
    fitted, convention = MinMaxNormalizer.fit(rows, cut_yaw=True), MinMaxNormalizer.fit(rows)
    assert convention.yaw_cut == -math.pi / 2
    # The cut lies in an empty arc, >= 22 deg from every demonstrated yaw (mod 180).
    gap = np.abs(np.remainder(np.degrees(rows[:, 3] - fitted.yaw_cut) + 90, 180) - 90)
    assert gap.min() > 22, np.degrees(fitted.yaw_cut)
    yaws = fitted.normalize(rows)[:4, 3]
    assert np.ptp(yaws) < 0.05, yaws                    # one cluster for the model
    assert np.ptp(convention.normalize(rows)[:4, 3]) > 1.9   # opposite ends of [-1, 1]
    # Back out in the grasp convention, [-pi/2, pi/2), numpy and torch alike; saved and loaded.
    for n in (fitted, MinMaxNormalizer.from_dict(fitted.to_dict())):
        back = n.denormalize(n.normalize(rows))
        assert np.all((back[:, 3] >= -math.pi / 2) & (back[:, 3] < math.pi / 2))
        np.testing.assert_allclose(np.sin(2 * (back[:, 3] - rows[:, 3])), 0, atol=1e-9)
        np.testing.assert_allclose(back[:, [0, 1, 2, 4, 5]], rows[:, [0, 1, 2, 4, 5]])
        t = n.denormalize(torch.tensor(n.normalize(rows))).numpy()
        np.testing.assert_allclose(t, back, atol=1e-9)
    # A checkpoint saved before the cut existed keeps the convention's wrap.
    old = MinMaxNormalizer.from_dict({"low": list(fitted.low), "high": list(fitted.high)})
    assert old.yaw_cut == -math.pi / 2


def test_training_chunks_see_the_yaw_in_the_fitted_cut():
    demos = toy_demos(n_demos=2, steps=3)
    for d, sign in zip(demos, (1, -1)):
        d.actions[:, 3] = sign * math.radians(89.5)     # one line, named from both ends
    from sculpt_policy.train import make_normalizer
    norm = make_normalizer("fitted", demos, CENTRE, log=None, rotation_deg=0)
    assert abs(math.degrees(norm.yaw_cut)) < 45          # the wrap moved away from +-90
    convention = make_normalizer("fitted", demos, CENTRE, log=None, rotation_deg=0,
                                 yaw_cut="convention")
    assert convention.yaw_cut == -math.pi / 2

    def model_yaw_spread_deg(n):
        """How far apart (deg) the model's yaw targets and previous yaws of the one line lie."""
        ds = DemoDataset(demos, n, 4, 64, CENTRE, augment=False)
        yaws = np.concatenate([ds[i][3].numpy()[:, 3] for i in range(len(ds))])
        prevs = np.array([ds[i][2].numpy()[3] for i in range(len(ds)) if ds.index[i][1] > 0])
        return [math.degrees(np.ptp(v) * n.span[3] / 2) for v in (yaws, prevs)]
    assert max(model_yaw_spread_deg(norm)) < 1.5
    assert min(model_yaw_spread_deg(convention)) > 178
    # With no rotation the ranges are the demonstrations' own (2 % margin), not a turned stage.
    np.testing.assert_allclose([norm.low[1], norm.high[1]], [-0.0004, 0.0204], atol=1e-4)
    with pytest.raises(ValueError, match="yaw_cut must be one of"):
        make_normalizer("fitted", demos, CENTRE, log=None, yaw_cut="middle")


def test_rotation_keeps_the_grasp_on_the_same_clay_point():
    rng = np.random.default_rng(0)
    state = (rng.normal(0, 0.02, (300, 3)) + [0.6, 0.0, 0.12]).astype(np.float32)
    k = 17
    action = np.array([[*state[k, :2], 0.12, 0.3, 0.02]])
    for deg in (1, 90, 181, 359):
        a = math.radians(deg)
        rs, ra = rotate_about(state, CENTRE, a), rotate_actions(action, CENTRE, a)
        np.testing.assert_allclose(ra[0, :2], rs[k, :2], atol=1e-6)
        assert -math.pi / 2 <= ra[0, 3] < math.pi / 2
        # yaw turned by the same angle, modulo the gripper's half turn
        assert abs(math.sin(ra[0, 3] - 0.3 - a)) < 1e-6
        np.testing.assert_allclose(rs[:, 2], state[:, 2])


def test_chunks_pad_with_last_action_and_stop_flag():
    acts = np.arange(15, dtype=float).reshape(3, 5)
    c = chunk_with_stop(acts, 1, 4)
    np.testing.assert_array_equal(c[:, 5], [-1, -1, 1, 1])
    np.testing.assert_array_equal(c[2:, :5], [acts[2], acts[2]])
    grasps, done = split_chunk(c)
    assert len(grasps) == 2 and done


def test_final_state_samples_teach_stopping_at_the_finished_shape():
    norm = MinMaxNormalizer([0.55, -0.05, 0.11, -1.6, 0.0, -1], [0.65, 0.05, 0.15, 1.6, 0.08, 1])
    demos = toy_demos(n_demos=2, steps=3)
    plain = DemoDataset(demos, norm, 4, 64, CENTRE, augment=False)
    final = DemoDataset(demos, norm, 4, 64, CENTRE, augment=False, final_state=True)
    assert len(plain) == 6 and len(final) == 8           # + one finished state per demo
    assert (0, 3) in final.index and (0, 3) not in plain.index
    state, _, prev, chunk = final[final.index.index((0, 3))]
    np.testing.assert_array_equal(chunk[:, 5].numpy(), [1, 1, 1, 1])     # nothing left to do
    np.testing.assert_allclose(state.numpy().mean(0), demos[0].states[3].mean(0), atol=2e-3)
    np.testing.assert_allclose(prev.numpy()[:5], norm.normalize(
        np.append(demos[0].actions[2], -1))[:5], atol=1e-6)    # after the last grasp


def test_rotation_range_limits_the_augmentation():
    norm = MinMaxNormalizer([0.5, -0.1, 0.11, -1.6, 0.0, -1], [0.7, 0.1, 0.15, 1.6, 0.08, 1])
    demos = toy_demos(n_demos=1, steps=3)
    first = demos[0].actions[0]
    for limit in (0, 10, 180):
        ds = DemoDataset(demos, norm, 4, 64, CENTRE, rotation_deg=limit)
        assert len(ds) == 3 * 360                       # 360 draws of each step, any range
        turns = []
        for item in range(0, 360, 7):                   # draws of step 0
            chunk = norm.denormalize(ds[item][3].numpy().astype(np.float64))
            turn = math.atan2(chunk[0, 1] - CENTRE[1], chunk[0, 0] - CENTRE[0]) - \
                math.atan2(first[1] - CENTRE[1], first[0] - CENTRE[0])
            turns.append(math.degrees(math.remainder(turn, 2 * math.pi)))
        assert max(abs(t) for t in turns) <= limit + 0.5, (limit, turns)
        if limit:
            assert max(abs(t) for t in turns) > 0.6 * limit, (limit, turns)
    with pytest.raises(ValueError, match="rotation_deg"):
        DemoDataset(demos, norm, 4, 64, CENTRE, rotation_deg=200)
    # With no rotation the draws still differ in the points drawn.
    ds = DemoDataset(demos, norm, 4, 64, CENTRE, rotation_deg=0)
    assert not torch.equal(ds[0][0], ds[1][0])


def test_separate_goal_encoder_is_trained_and_saved(tmp_path):
    with pytest.raises(PolicyConfigError, match="goal_encoder: must be one of shared, separate"):
        config_from_dict({**TINY, "goal_encoder": "twin"})
    policy = tiny_policy(goal_encoder="separate")
    assert tiny_policy().goal_encoder is None               # the paper's: one shared encoder
    s = torch.rand(3, 128, 3) * 0.05 + 0.1
    policy.loss(s, s.flip(0), torch.zeros(3, 6), torch.rand(3, 4, 6) * 2 - 1).backward()
    grads = [p.grad for p in policy.goal_encoder.parameters()]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
    save_checkpoint(tmp_path / "ck", policy.eval())
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert loaded.cfg.goal_encoder == "separate"
    for a, b in zip(loaded.goal_encoder.state_dict().values(),
                    policy.goal_encoder.state_dict().values()):
        torch.testing.assert_close(a, b)


STEPS_TO_OVERFIT = 900


def test_tiny_model_overfits_a_few_demos(tmp_path):
    demos = toy_demos()
    steps = STEPS_TO_OVERFIT
    # No augmentation: every sample's points drawn once, so there is something to overfit.
    cfg = {"policy": TINY, "train": {"batch_size": 16, "lr": 1.5e-3, "weight_decay": 1e-6,
                                     "warmup_steps": 20, "steps": steps, "ema_power": 0.75,
                                     "val_every": steps, "save_every": steps, "seed": 0,
                                     "final_state": True, "augment": False}}
    summary = train(cfg, "toy", tmp_path / "ckpt", device="cpu", progress=False, demos=demos)
    assert summary["loss"] < 0.05, summary
    pred = CheckpointPredictor(tmp_path / "ckpt", sampler="ddpm")
    errors = []
    for d in demos:
        for j in range(len(d.actions)):
            prev = d.actions[j - 1] if j else None
            p = pred.predict(d.states[j], d.goal, prev, seed=1)
            errors.append(np.abs(p.chunk[0, :5] - d.actions[j])[[0, 1, 4]].max())
    # With the reference sampler (DDPM-100) the first action of every demonstrated state is
    # reproduced within 1.5 cm on x, y and width (measured here: 0.3-14 mm, median ~4 mm).
    assert max(errors) < 0.015 and np.median(errors) < 0.007, errors
    # final_state: at each finished shape the policy says done, with no grasp left.
    for d in demos:
        p = pred.predict(d.states[-1], d.goal, d.actions[-1], seed=1)
        assert p.done and len(p.grasps) == 0, p.chunk
    log = (tmp_path / "ckpt" / "train_log.csv").read_text().splitlines()
    assert log[0] == "step,loss,val_loss,lr,seconds" and len(log) == steps + 1
    # The offline probes (sculpt-probe-policy) of the demonstrations in the authors' layout,
    # demo 1 held out: the overfit policy's first yaws are the demonstrated ones, it follows
    # its goal, and it stops at the finished shape and nowhere before.
    for k, d in enumerate(demos):
        write_demo(tmp_path / "demos", "X", "Train" if k == 0 else "Test", k, d.states,
                   d.actions, d.goal)
    probe_main([f"{tmp_path / 'ckpt'}?sampler=ddpm", "--data", str(tmp_path / "demos"),
                "--samples", "2", "--json", str(tmp_path / "probe.json")])
    result = json.loads((tmp_path / "probe.json").read_text())[f"{tmp_path / 'ckpt'}?sampler=ddpm"]
    assert result["X"]["yaw_off_deg"] < 8, result     # the demo's yaws are 23 deg apart
    assert result["X"]["goal"] == {"confusion": {"X": 2}, "follows": 1.0}
    assert result["X"]["stops_now"] == {"fresh": 0.0, "between": 0.0, "finished": 1.0}
    assert result["X"]["ends_early"] == 0.0
    # ... and at every state on the way its next grasp is nearer the demonstrator's than half
    # the 23 deg between the demonstrated yaws (measured 5-8 deg)
    assert result["X"]["next_grasp"]["yaw_off_deg"] < 11, result
    assert len(result["X"]["next_grasp"]["yaw_off_by_step"]) == len(demos[1].actions)


def test_probe_measures_yaw_modulo_a_half_turn_and_classifies_grasps():
    np.testing.assert_allclose(yaw_off_deg(np.radians([89.6, 0.0, 30.0]), np.radians([-89.7, 45, -45])),
                               [0.7, 45.0, 15.0], atol=1e-9)
    line = np.array([[0.6, 0.0, 0.13, math.pi / 2 - 0.01, 0.03]])
    x = np.array([[0.6, 0.0, 0.13, math.pi / 4, 0.04], [0.6, 0.0, 0.13, -math.pi / 4, 0.04]])
    classify = GraspClassifier({"Line": line, "X": x})
    assert classify([0.6, 0.0, 0.13, -math.pi / 2 + 0.02, 0.031]) == "Line"   # across the wrap
    assert classify([0.61, 0.0, 0.13, -0.7, 0.038]) == "X"


def test_next_grasp_error_takes_the_nearest_grasp_still_to_come():
    remaining = np.array([[0.60, 0.02, 0.13, math.radians(45), 0.040],
                          [0.62, -0.02, 0.13, math.radians(-45), 0.020]])
    # the second pinch, 10 deg and 3 mm off, across nothing: matched to the pinch
    yaw, xy, width = next_grasp_error([0.62, -0.017, 0.13, math.radians(-55), 0.022], remaining)
    assert (round(yaw, 6), round(xy, 6), round(width, 6)) == (10.0, 3.0, 2.0)
    # a squeeze at +89 deg against one at -89 deg is 2 deg off (the half-turn symmetry)
    assert next_grasp_error([0.6, 0, 0.13, math.radians(89), 0.03],
                            [[0.6, 0, 0.13, math.radians(-89), 0.03]])[0] == pytest.approx(2.0)


def test_checkpoint_save_load_gives_identical_predictions(tmp_path):
    policy = tiny_policy().eval()
    save_checkpoint(tmp_path / "c", policy, meta={"note": "test"})
    loaded, meta = load_checkpoint(tmp_path / "c")
    assert meta == {"note": "test"}
    s = torch.rand(1, 128, 3) * 0.05 + torch.tensor([0.6, 0, 0.12])
    prev = torch.zeros(1, 6)
    a = policy.sample(s, s, prev, torch.Generator().manual_seed(3))
    b = loaded.sample(s, s, prev, torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "nothing")


def test_official_pointbert_checkpoint_layout_loads(tmp_path):
    enc = PointBERT(config_from_dict(TINY).encoder)
    other = PointBERT(config_from_dict(TINY).encoder)
    weights = {f"module.transformer_q.{k}": v.clone() + 1.0 for k, v in
               other.state_dict().items() if not k.startswith("head.")}
    weights["module.transformer_q.cls_head_finetune.0.weight"] = torch.zeros(3)
    torch.save({"base_model": weights, "epoch": 300}, tmp_path / "Point-BERT.pth")
    report = load_pointbert_checkpoint(enc, tmp_path / "Point-BERT.pth")
    assert "blocks.blocks.0.attn.qkv.weight" in report["loaded"]
    assert "cls_token" in report["loaded"] and "encoder.first_conv.0.weight" in report["loaded"]
    assert all(k.startswith("head.") for k in report["missing"]) and report["missing"]
    assert report["unexpected"] == ["cls_head_finetune.0.weight"]
    torch.testing.assert_close(enc.cls_token, other.cls_token + 1.0)


def test_dataset_layout_round_trip(tmp_path):
    demo = toy_demos(1)[0]
    write_demo(tmp_path, "X", "Train", 0, demo.states, demo.actions)
    np.save(tmp_path / "X" / "goal.npy", demo.goal)
    (read,) = read_demos(tmp_path)
    np.testing.assert_allclose(read.actions, demo.actions)
    np.testing.assert_array_equal(read.states, demo.states)
    raw = np.load(tmp_path / "X" / "Train" / "Trajectory0" / "action1.npy")
    # On disk the authors' rz: the hand's rotation from home (deg), closing yaw - 90 deg.
    assert raw[3] == pytest.approx(math.degrees(hand_rotation(demo.actions[1, 3])))


def test_dataset_items_are_normalised_and_augmented():
    demos = toy_demos()
    norm = MinMaxNormalizer([0.5, -0.1, 0.1, -1.6, 0.0, -1], [0.7, 0.1, 0.2, 1.6, 0.08, 1])
    ds = DemoDataset(demos, norm, 4, 128, CENTRE, augment=True)
    assert len(ds) == 360 * 6
    s, g, prev, chunk = ds[5]
    assert s.shape == (128, 3) and chunk.shape == (4, 6) and prev.shape == (6,)
    assert (chunk.abs() <= 1.0001).all()
    # step 0: the authors' home pose (test_training_options.py checks its values), flag -1
    assert prev[5] == -1 and prev.abs().sum() > 1


def test_act_style_latent_reads_no_cloud_unless_configured():
    # cvae_input actions (the original ACT's): z is inferred from the previous action and
    # the demonstrated chunk only, so the KL term cannot reach the point-cloud encoder.
    block = torch.rand(2, 128, 3) * 0.05 + torch.tensor([0.6, 0, 0.12])
    other = torch.rand(2, 128, 3) * 0.03 + torch.tensor([0.6, 0, 0.12])
    acts, prev = torch.rand(2, 4, 6) * 2 - 1, torch.zeros(2, 6)
    moved = {}
    for reads in ("actions", "observation"):
        torch.manual_seed(0)
        act = build_policy(config_from_dict({**TINY_ACT, "cvae_input": reads}), NORM).eval()
        with torch.no_grad():
            mu = [act.style_latent(act._obs_tokens(c, c, prev), acts)[0] for c in (block, other)]
        moved[reads] = (mu[0] - mu[1]).abs().max().item()
    assert moved["actions"] == 0 and moved["observation"] > 1e-4, moved
    with pytest.raises(PolicyConfigError, match="cvae_input: must be one of"):
        config_from_dict({**TINY_ACT, "cvae_input": "clouds"})
    # checkpoints written before the option were trained with the clouds in the CVAE, and
    # named ACT's fields act_*
    legacy = {**{k: v for k, v in TINY_ACT.items() if k not in ("dim_model", "cvae_input")},
              "act_dim": 32, **{k: TINY[k] for k in ("down_dims", "train_steps", "sampler")}}
    assert config_from_dict(legacy, saved=True).cvae_input == "observation"
    assert config_from_dict(legacy, saved=True).dim_model == 32
    assert CHECKPOINT_DEFAULTS["cvae_input"] == "observation"


MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize("name", sorted(p.name for p in MODELS.iterdir()
                                        if (p / "config.json").is_file()))
def test_every_shipped_checkpoint_loads_as_its_kind_and_answers(name):
    """The checkpoints in models/ (most written before the per-kind configs: every kind's
    keys in one config.json, ACT's named act_*; the image ones after) each load into their
    kind's validated config and answer one prediction (one denoising pass, to keep it fast)."""
    from sculpt_core.cell_config import load_cell
    from sculpt_policy.synthetic import synthetic_clouds
    saved = json.loads((MODELS / name / "config.json").read_text())["policy"]
    predictor = CheckpointPredictor(MODELS / name)
    cfg = predictor.policy.cfg
    assert cfg.kind == saved.get("kind", "diffusion") and cfg.name == saved["name"]
    assert cfg.num_points == saved["num_points"] and cfg.horizon == saved["horizon"]
    if cfg.kind == "diffusion":
        assert isinstance(cfg, DiffusionConfig) and cfg.consensus == saved.get("consensus", 1)
        predictor = predictor.with_sampling(sampler="ddim", steps=1, consensus=1)
    else:
        assert cfg.dim_model == saved.get("dim_model", saved.get("act_dim"))
        assert cfg.cvae_input == saved.get("cvae_input", saved.get("act_cvae_input"))
    assert cfg.observation == saved.get("observation", "cloud")
    state, goal = synthetic_clouds(0, load_cell())
    prediction = predictor.predict(state, goal, None, seed=1)
    assert prediction.chunk.shape == (cfg.horizon, 6) and np.isfinite(prediction.chunk).all()
