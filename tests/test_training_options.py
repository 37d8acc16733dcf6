"""Training fidelity options: Point-BERT pretrained weights, the authors' fixed normaliser,
the authors' first-step previous action, fine-tuning, and the per-policy sampler."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from sculpt_policy.checkpoint import load_checkpoint, save_checkpoint
from sculpt_policy.checkpoint_predictor import densest_mode
from sculpt_policy.conditioning import normalise_previous
from sculpt_core.conventions import hand_rotation, yaw_difference, yaw_from_hand_rotation
from sculpt_core.demo_files import Demo, write_demo
from sculpt_policy.normalizer import (OFFICIAL_HIGH, OFFICIAL_LOW, MinMaxNormalizer,
                                      check_within, official_normalizer)
from sculpt_policy.pointbert import PointBERT, load_pointbert_checkpoint, map_pointbert_keys
from sculpt_policy.policies import PolicyConfigError, build_policy, config_from_dict
from sculpt_policy.policies.configuration import Sampling
from sculpt_policy.registry import make_predictor, split_spec_options
from sculpt_policy.train import main as train_main
from sculpt_policy.train import make_normalizer
from sculpt_policy.train_config import TrainConfigError, load_config
from sculpt_policy.training_samples import DemoDataset

from helpers import tiny

REPO = Path(__file__).resolve().parents[1]
# The tiny policy with two transformer blocks (Point-BERT blocks.1 loads) and 20 train steps.
TINY = {**tiny.TINY, "encoder": {**tiny.TINY["encoder"], "depth": 2}, "train_steps": 20,
        "inference_steps": 5}
CENTRE = tiny.CENTRE


# --- Point-BERT: a synthetic checkpoint with the official key names -----------------------

def official_transformer_keys(trans_dim, encoder_dims, depth, pointnet=(128, 256, 512),
                              num_tokens=64, cls_dim=16) -> dict:
    """name -> shape of the official MaskTransformer (Point-BERT models/Point_BERT.py and
    dvae.py's Encoder), written out from the official module definitions, not from ours."""
    d0, d1, d2 = pointnet
    shapes = {"cls_token": (1, 1, trans_dim), "mask_token": (1, 1, trans_dim),
              "cls_pos": (1, 1, trans_dim)}
    for conv, (cin, mid, cout) in {"first_conv": (3, d0, d1),
                                   "second_conv": (2 * d1, d2, encoder_dims)}.items():
        p = f"encoder.{conv}"
        shapes.update({f"{p}.0.weight": (mid, cin, 1), f"{p}.0.bias": (mid,),
                       f"{p}.1.weight": (mid,), f"{p}.1.bias": (mid,),
                       f"{p}.1.running_mean": (mid,), f"{p}.1.running_var": (mid,),
                       f"{p}.1.num_batches_tracked": (), f"{p}.3.weight": (cout, mid, 1),
                       f"{p}.3.bias": (cout,)})
    shapes.update({"reduce_dim.weight": (trans_dim, encoder_dims), "reduce_dim.bias": (trans_dim,),
                   "pos_embed.0.weight": (128, 3), "pos_embed.0.bias": (128,),
                   "pos_embed.2.weight": (trans_dim, 128), "pos_embed.2.bias": (trans_dim,),
                   "norm.weight": (trans_dim,), "norm.bias": (trans_dim,),
                   "lm_head.weight": (num_tokens, trans_dim), "lm_head.bias": (num_tokens,),
                   "cls_head.0.weight": (cls_dim, trans_dim), "cls_head.0.bias": (cls_dim,),
                   "cls_head.2.weight": (cls_dim, cls_dim), "cls_head.2.bias": (cls_dim,)})
    for i in range(depth):
        b = f"blocks.blocks.{i}"
        shapes.update({f"{b}.norm1.weight": (trans_dim,), f"{b}.norm1.bias": (trans_dim,),
                       f"{b}.attn.qkv.weight": (3 * trans_dim, trans_dim),   # qkv_bias=False
                       f"{b}.attn.proj.weight": (trans_dim, trans_dim),
                       f"{b}.attn.proj.bias": (trans_dim,),
                       f"{b}.norm2.weight": (trans_dim,), f"{b}.norm2.bias": (trans_dim,),
                       f"{b}.mlp.fc1.weight": (4 * trans_dim, trans_dim),
                       f"{b}.mlp.fc1.bias": (4 * trans_dim,),
                       f"{b}.mlp.fc2.weight": (trans_dim, 4 * trans_dim),
                       f"{b}.mlp.fc2.bias": (trans_dim,)})
    return shapes


def official_checkpoint(enc_cfg: dict, seed=0, **sizes) -> dict:
    """A Point-BERT.pth as the official pretraining saves it: {'base_model': state dict of
    Point_BERT under DataParallel ('module.'), with transformer_q, its momentum copy
    transformer_k (other values, must not load), the dVAE and the MoCo queue}."""
    sizes = sizes or dict(trans_dim=enc_cfg["trans_dim"], encoder_dims=enc_cfg["encoder_dims"],
                          depth=enc_cfg["depth"], pointnet=tuple(enc_cfg["pointnet_dims"]))
    gen = torch.Generator().manual_seed(seed)
    base = {}
    for name, shape in official_transformer_keys(**sizes).items():
        value = torch.randn(shape, generator=gen) if shape else torch.tensor(7)
        if name.endswith("running_var"):      # BatchNorm variances are positive
            value = value.abs() + 0.5
        base[f"module.transformer_q.{name}"] = value
        base[f"module.transformer_k.{name}"] = value + 100.0 if shape else value
    base["module.dvae.encoder.first_conv.0.weight"] = torch.zeros(128, 3, 1)
    base["module.queue"] = torch.zeros(16, 32)
    base["module.queue_ptr"] = torch.zeros(1, dtype=torch.long)
    return {"base_model": base, "epoch": 300, "optimizer": {}}


def test_official_key_names_map_to_the_query_encoder():
    mapped, dropped = map_pointbert_keys(official_checkpoint(TINY["encoder"])["base_model"])
    assert "blocks.blocks.1.attn.qkv.weight" in mapped and "cls_token" in mapped
    assert "encoder.second_conv.3.weight" in mapped and "mask_token" in mapped
    assert not any(k.startswith(("transformer_", "module.", "dvae", "queue")) for k in mapped)
    assert {"cls_head.0.weight", "queue", "queue_ptr", "dvae.encoder.first_conv.0.weight",
            "transformer_k.cls_token"} <= set(dropped)
    # Our own names (a checkpoint we saved) and the finetuned layout map to themselves.
    assert map_pointbert_keys({"base_model.norm.weight": 1, "norm.bias": 2})[0] == \
        {"norm.weight": 1, "norm.bias": 2}


def test_pointbert_checkpoint_loads_every_matching_tensor(tmp_path, capsys):
    ckpt = official_checkpoint(TINY["encoder"])
    torch.save(ckpt, tmp_path / "Point-BERT.pth")
    enc = PointBERT(config_from_dict(TINY).encoder)
    report = load_pointbert_checkpoint(enc, tmp_path / "Point-BERT.pth")
    base = ckpt["base_model"]
    for name, value in enc.state_dict().items():
        if name.startswith("head."):          # our projection head: not in Point-BERT
            assert name in report["missing"]
        else:                                  # from transformer_q, not its momentum copy
            torch.testing.assert_close(value, base[f"module.transformer_q.{name}"])
    assert report["missing"] == sorted(k for k in enc.state_dict() if k.startswith("head."))
    assert "mask_token" in report["unexpected"] and "lm_head.weight" in report["unexpected"]
    assert report["mismatched"] == []


def test_paper_sized_checkpoint_into_compact_encoder_reports_shape_mismatches(tmp_path):
    ckpt = official_checkpoint(TINY["encoder"], trans_dim=384, encoder_dims=256, depth=2)
    torch.save(ckpt, tmp_path / "Point-BERT.pth")
    enc = PointBERT(config_from_dict(TINY).encoder)
    report = load_pointbert_checkpoint(enc, tmp_path / "Point-BERT.pth")
    # Only the shape-independent first layer of the positional embedding fits (3 -> 128),
    # and the BatchNorm step counters (scalars).
    assert [k for k in report["loaded"] if not k.endswith("num_batches_tracked")] == \
        ["pos_embed.0.bias", "pos_embed.0.weight"]
    assert "cls_token: (1, 1, 384) vs (1, 1, 32)" in report["mismatched"]
    assert "cls_token" in report["missing"] and "cls_token" in report["unexpected"]


# --- demonstrations for the normaliser and the training run -------------------------------

def toy_demos(n=3, grasps=3, seed=0, z=0.14) -> list:
    rng = np.random.default_rng(seed)
    demos = []
    for k in range(n):
        states = (rng.normal(0, 0.015, (grasps + 1, 256, 3)) + [0.63, 0.0, 0.13]).astype(
            np.float32)
        actions = np.column_stack([rng.uniform(0.6, 0.66, grasps), rng.uniform(-0.03, 0.03, grasps),
                                   np.full(grasps, z), rng.uniform(-1.5, 1.5, grasps),
                                   rng.uniform(0.01, 0.04, grasps)])
        demos.append(Demo("X", "Train" if k < n - 1 else "Test", f"Trajectory{k}", states,
                          actions, states[-1].copy()))
    return demos


def test_official_normalizer_has_the_authors_ranges_and_checks_the_data():
    demos = toy_demos()
    norm = make_normalizer("official", demos, CENTRE, log=None)
    np.testing.assert_allclose(norm.low, OFFICIAL_LOW)
    np.testing.assert_allclose(norm.high, OFFICIAL_HIGH)
    # The authors' dataset.py: x 0.56..0.70 -> [-1, 1], width 0.005..0.05; closing yaw 0 is
    # rz = -90 deg, the low end of their rz range.
    np.testing.assert_allclose(norm.normalize(np.array([0.56, 0.062, 0.165, 0.0, 0.05, 1.0])),
                               [-1, 1, 1, -1, 1, 1], atol=1e-12)
    assert not np.allclose(make_normalizer("fitted", demos, CENTRE).low, OFFICIAL_LOW)
    low_z = toy_demos(z=0.118)            # our cell's squeezes go lower than the authors'
    with pytest.raises(ValueError, match=r"action dimension 2 \(z\).*\[0\.118, 0\.118\].*"
                                         r"range is \[0\.125, 0\.165\]"):
        make_normalizer("official", low_z[:2], CENTRE, also_check=low_z[2:], log=None)
    with pytest.raises(ValueError, match=r"dimension 4 \(width\).*\[0\.001, 0\.001\]"):
        check_within(official_normalizer(), [[0.6, 0.0, 0.14, 0.0, 0.001]])
    with pytest.raises(ValueError, match="normalizer must be one of"):
        make_normalizer("authors", demos, CENTRE)


# --- the first step's previous action --------------------------------------------------------

@pytest.mark.parametrize("rz_deg", [-89.0, -1.0, 0.0, 1.0, 89.0])
def test_official_normalizer_is_the_authors_linear_rz_and_round_trips_near_home(rz_deg):
    """The authors normalise rz (the hand's rotation from home) linearly over [-90, 90] deg:
    grasps either side of home are neighbours in the middle of [-1, 1], not at its two ends."""
    norm = official_normalizer()
    yaw = float(yaw_from_hand_rotation(math.radians(rz_deg)))      # our closing yaw
    action = np.array([0.6, 0.0, 0.14, yaw, 0.02, -1.0])
    normalized = norm.normalize(action)
    assert normalized[3] == pytest.approx(rz_deg / 90.0, abs=1e-12)
    back = norm.denormalize(normalized)
    np.testing.assert_allclose(back[[0, 1, 2, 4, 5]], action[[0, 1, 2, 4, 5]], atol=1e-12)
    assert yaw_difference(back[3], yaw) < 1e-12
    assert math.degrees(float(hand_rotation(back[3]))) == pytest.approx(rz_deg, abs=1e-9)


def expected_home(norm: MinMaxNormalizer) -> np.ndarray:
    """The authors' home pose (0.6, 0, 0.165, rz 0 -> closing yaw -90 deg, 0.05), normalised
    by hand (yaw in the normaliser's half-turn), stop flag -1."""
    home = norm.yaw_in_cut(np.array([0.6, 0.0, 0.165, -math.pi / 2, 0.05]))
    low, high = norm.low[:5], norm.high[:5]
    return np.append(2 * (home - low) / (high - low) - 1, -1.0)


def test_first_training_sample_conditions_on_the_home_pose():
    demos, norm = toy_demos(), official_normalizer()
    np.testing.assert_allclose(expected_home(norm), [-3 / 7, 0, 1, 0, 1, -1], atol=1e-12)
    items = DemoDataset(demos, norm, 4, 128, CENTRE, augment=True)
    assert len(items) == 360 * 9
    for item in (0, 5, 359):               # step 0 at rotations 0, 5, 359 degrees: unrotated
        prev = items[item][2].numpy()
        np.testing.assert_allclose(prev, expected_home(norm), atol=1e-6)
    later = DemoDataset(demos, norm, 4, 128, CENTRE, augment=False)[1][2].numpy()
    np.testing.assert_allclose(later, normalise_previous(norm, demos[0].actions[0]), atol=1e-6)
    old = DemoDataset(demos, norm, 4, 128, CENTRE, augment=False, first_previous="zeros")
    assert not old[0][2].any()


def condition_seen_by_noise_net(predictor, previous=None):
    """The previous-action slice of the conditioning vector the real U-Net receives."""
    seen = []
    hook = predictor.policy.noise_net.register_forward_hook(
        lambda module, args, out: seen.append(args[2].detach().clone()))
    try:
        state = np.random.default_rng(1).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]
        predictor.predict(state, state, previous, seed=3)
    finally:
        hook.remove()
    latent = predictor.policy.cfg.encoder.latent_dim
    return seen, seen[0][0, latent:latent + 6].numpy()


def test_inference_first_step_home_pose_and_old_checkpoints_keep_zeros(tmp_path):
    torch.manual_seed(0)
    norm = official_normalizer()
    path = save_checkpoint(tmp_path / "new", build_policy(config_from_dict(TINY), norm))
    new = make_predictor(str(path))
    assert new.policy.cfg.first_previous == "home"
    _, prev = condition_seen_by_noise_net(new)
    np.testing.assert_allclose(prev, expected_home(norm), atol=1e-6)
    grasp = [0.62, 0.01, 0.14, 0.3, 0.02]
    _, prev = condition_seen_by_noise_net(new, grasp)
    np.testing.assert_allclose(prev, normalise_previous(norm, grasp), atol=1e-6)
    # A checkpoint written before the option (no first_previous in config.json): zeros.
    doc = json.loads((path / "config.json").read_text())
    del doc["policy"]["first_previous"]
    (path / "config.json").write_text(json.dumps(doc))
    old = make_predictor(str(path))
    assert old.policy.cfg.first_previous == "zeros"
    _, prev = condition_seen_by_noise_net(old)
    np.testing.assert_array_equal(prev, np.zeros(6))


# --- the sampler per policy ------------------------------------------------------------------

def test_spec_sampler_and_steps_set_the_denoising_steps_run(tmp_path):
    torch.manual_seed(0)
    path = tiny.tiny_checkpoint(tmp_path / "tiny", config=TINY)
    runs = {"": 5, "?sampler=ddim&steps=3": 3, "?steps=7": 7, "?sampler=ddpm": 20,
            "?sampler=ddpm&steps=20": 20, "?sampler=ddim": 5}
    for options, calls in runs.items():
        predictor = make_predictor(f"{path}{options}")
        seen, _ = condition_seen_by_noise_net(predictor)
        assert len(seen) == calls, options
    assert make_predictor(f"{path}?sampler=ddpm").sampler_name == "ddpm-20"
    assert make_predictor(f"{path}?steps=3").sampler_name == "ddim-3"
    assert split_spec_options("models/compact?sampler=ddim&steps=10") == \
        ("models/compact", {"sampler": "ddim", "steps": 10})
    bad = {"?sampler=euler": "sampler must be one of", "?steps=0": "steps must be a whole",
           "?steps=two": "steps must be a whole", "?speed=2": "is not one of",
           "?sampler=ddpm&steps=10": "ddpm runs all 20 train steps",
           "?steps=21": "exceeds the model's 20 train steps",
           "?steps=3&steps=4": "given twice"}
    for options, message in bad.items():
        with pytest.raises(ValueError, match=message):
            make_predictor(f"{path}{options}")
    with pytest.raises(ValueError, match="heuristic has no sampler"):
        make_predictor("heuristic:radial?sampler=ddim")


def test_consensus_executes_the_chunk_in_the_densest_mode_of_k_samples(tmp_path):
    torch.manual_seed(0)
    path = tiny.tiny_checkpoint(tmp_path / "tiny", config=TINY)
    state = np.random.default_rng(1).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]
    plain, one = make_predictor(str(path)), make_predictor(f"{path}?consensus=1")
    np.testing.assert_array_equal(plain.predict(state, state, seed=3).chunk,
                                  one.predict(state, state, seed=3).chunk)
    predictor = make_predictor(f"{path}?consensus=5&steps=3")
    batches = []
    real_sample = predictor.policy.sample

    def recording_sample(*args, **kwargs):           # the real sampler, its batch kept
        out = real_sample(*args, **kwargs)
        batches.append(out.clone())
        return out

    predictor.policy.sample = recording_sample
    prediction = predictor.predict(state, state, seed=3)
    (batch,) = batches
    flat = batch.reshape(5, -1).numpy().astype(np.float64)
    assert len({row.tobytes() for row in flat}) == 5      # five different samples
    dist = np.linalg.norm(flat[:, None] - flat[None], axis=2)
    two_nearest = np.sort(dist, axis=1)[:, 1:3].sum(axis=1)       # (5 - 1) // 2 others
    want = predictor.policy.normalizer.denormalize(batch[int(two_nearest.argmin())].numpy()
                                                   .astype(np.float64))
    np.testing.assert_allclose(prediction.chunk[:, :5], want[:, :5], rtol=1e-5, atol=1e-6)
    # Two modes of three samples and one sample between them: a mode, not the medoid.
    modes = torch.tensor([[0.0], [0.01], [0.02], [0.5], [0.98], [0.99], [1.0]])[:, None, :]
    assert int(torch.cdist(modes[:, 0], modes[:, 0]).sum(1).argmin()) == 3   # the medoid
    assert int(densest_mode(modes)[0]) in (1, 5)
    assert sorted(densest_mode(modes).tolist()) in ([0, 1, 2], [4, 5, 6])
    # pick=mode_mean: the mean of the densest chunk and its two nearest, same batch.
    averaged = make_predictor(f"{path}?consensus=5&steps=3&pick=mode_mean")
    averaged.policy.sample = recording_sample
    prediction = averaged.predict(state, state, seed=3)
    batch = batches[-1]
    flat = batch.reshape(5, -1).numpy().astype(np.float64)
    dist = np.linalg.norm(flat[:, None] - flat[None], axis=2)
    densest = int(np.sort(dist, axis=1)[:, 1:3].sum(axis=1).argmin())
    nearest = np.sort(dist[densest])[1:3]
    members = [densest] + [int(j) for j in np.argsort(dist[densest])[1:3]
                           if dist[densest, j] <= 2 * np.median(nearest)]
    assert len(members) > 1                # so the mean is not the densest chunk itself
    want = averaged.policy.normalizer.denormalize(batch.numpy().astype(np.float64)[members]
                                                  .mean(axis=0))
    np.testing.assert_allclose(prediction.chunk[:, :5], want[:, :5], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="pick must be one of"):
        make_predictor(f"{path}?pick=median")
    bad = {"?consensus=0": "consensus must be a whole", "?consensus=x": "consensus must be"}
    for options, message in bad.items():
        with pytest.raises(ValueError, match=message):
            make_predictor(f"{path}{options}")
    act = {**tiny.TINY_ACT, "encoder": TINY["encoder"]}
    act_path = save_checkpoint(tmp_path / "act", build_policy(config_from_dict(act),
                                                              official_normalizer()))
    with pytest.raises(ValueError, match="consensus=3 needs latent=prior"):   # z = 0: 3 alike
        make_predictor(f"{act_path}?consensus=3")
    with pytest.raises(ValueError, match="pick=mode_mean needs consensus"):
        make_predictor(f"{act_path}?pick=mode_mean")
    with pytest.raises(PolicyConfigError, match="policy.consensus: unknown key"):
        config_from_dict(dict(act, consensus=3))          # ACT has no sampler to run 3 times


def test_consensus_resampled_once_encodes_one_observation_for_its_k_chunks(tmp_path):
    """?resample=once: one resampling of each cloud through the encoder (batch 1), the noise
    net conditioned on that observation for all K chunks, which differ by their noise; the
    default resamples and encodes per chunk."""
    torch.manual_seed(0)
    path = tiny.tiny_checkpoint(tmp_path / "tiny", config=TINY)
    state = np.random.default_rng(1).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]

    def seen(spec):
        predictor = make_predictor(spec)
        encoded, conditions = [], []
        hooks = [predictor.policy.encoder.register_forward_hook(
                     lambda _m, args, _o: encoded.append(args[0].shape[0])),
                 predictor.policy.noise_net.register_forward_hook(
                     lambda _m, args, out: conditions.append((args[2].clone(), out.clone())))]
        prediction = predictor.predict(state, state, seed=3)
        for hook in hooks:
            hook.remove()
        assert np.isfinite(prediction.chunk).all()
        return predictor, encoded, conditions

    once, encoded, conditions = seen(f"{path}?consensus=4&steps=2&resample=once")
    assert once.sampling.resample == "once" and len(conditions) == 2
    assert sum(encoded) == 2                       # state and goal, one resampling each
    for cond, eps in conditions:
        assert cond.shape[0] == 4 and torch.equal(cond, cond[:1].expand(4, -1))
        assert len({row.numpy().tobytes() for row in eps}) == 4     # four noises
    each, encoded, conditions = seen(f"{path}?consensus=4&steps=2")
    assert each.sampling.resample == "each" and sum(encoded) == 8
    assert len({row.numpy().tobytes() for row in conditions[0][0]}) == 4
    with pytest.raises(ValueError, match="resample must be one of"):
        make_predictor(f"{path}?resample=twice")
    assert make_predictor(f"{path}?steps=1&consensus=1&resample=once").consensus == 1


def test_consensus_is_the_checkpoints_default_and_a_spec_overrides_it(tmp_path):
    """config.json's consensus is what a plain spec runs; a checkpoint written before the
    option (no key) runs one sample; ?consensus=K overrides either."""
    torch.manual_seed(0)
    path = tiny.tiny_checkpoint(tmp_path / "tiny", config=TINY, consensus=4)
    assert json.loads((path / "config.json").read_text())["policy"]["consensus"] == 4
    assert make_predictor(str(path)).consensus == 4
    assert make_predictor(f"{path}?consensus=1").consensus == 1
    saved = json.loads((path / "config.json").read_text())
    del saved["policy"]["consensus"]
    (path / "config.json").write_text(json.dumps(saved))
    assert make_predictor(str(path)).consensus == 1
    assert make_predictor(f"{path}?consensus=6").consensus == 6
    for bad in (0, -2, 2.5, True):
        with pytest.raises(PolicyConfigError,
                           match="policy.consensus: (must be >= 1|expected an integer)"):
            config_from_dict(dict(TINY, consensus=bad))
    # The shipped multi-goal checkpoint: its teacher trained as compact.yaml says (DDPM-100 x 8,
    # still a spec away), its default the distilled net's one pass x 16, refined by the teacher
    # and its stops checked by DDIM-8 x 8 (README).
    assert load_config("policy/compact.yaml")["policy"]["consensus"] == 8
    assert make_predictor("models/compact").sampling == Sampling(
        "consistency", 1, 16, resample="once", refine=10, refine_steps=2, check_stop=8,
        check_steps=8)
    assert make_predictor("models/compact?sampler=ddpm&consensus=8&resample=each").sampling \
        == Sampling("ddpm", 100, 8)


# --- sculpt-train with both options, a few real steps -------------------------------------

def test_sculpt_train_from_pointbert_with_official_normalizer(tmp_path, capsys):
    data = tmp_path / "demos"
    for k, demo in enumerate(toy_demos(n=3)):
        write_demo(data, "X", demo.split, k, demo.states, demo.actions, goal=demo.goal)
    ckpt = official_checkpoint(TINY["encoder"], seed=4)
    torch.save(ckpt, tmp_path / "Point-BERT.pth")
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps({"policy": TINY, "train": {
        "batch_size": 4, "lr": 0.0, "weight_decay": 0.0, "steps": 3, "val_every": 3,
        "save_every": 100, "seed": 0, "shapes": ["x"]}}))
    base = ["--config", str(config), "--data", str(data), "--device", "cpu",
            "--pointbert", str(tmp_path / "Point-BERT.pth"), "--normalizer", "official"]
    # lr 0: the weights saved after 3 steps are the pretrained ones (the init reached training).
    train_main(base + ["--out", str(tmp_path / "frozen")])
    printed = capsys.readouterr().out
    assert "pointbert" in printed and "loaded" in printed and "missing" in printed
    assert "head.0.weight" in printed and "unexpected" in printed and "mask_token" in printed
    assert "transformer_k.* (" in printed      # the momentum copy summarised, not listed
    frozen, meta = load_checkpoint(tmp_path / "frozen")
    torch.testing.assert_close(frozen.encoder.blocks.blocks[1].attn.qkv.weight,
                               ckpt["base_model"]["module.transformer_q.blocks.blocks.1."
                                                  "attn.qkv.weight"])
    assert meta["normalizer"] == "official" and meta["pointbert"]["loaded"] > 0
    np.testing.assert_allclose(frozen.normalizer.low, OFFICIAL_LOW)
    assert frozen.cfg.first_previous == "home"
    # lr > 0: real training moves the pretrained weights, the losses stay finite.
    train_main(base + ["--out", str(tmp_path / "trained"), "--set", "train.lr=1e-3"])
    trained, meta = load_checkpoint(tmp_path / "trained")
    assert math.isfinite(meta["loss"]) and math.isfinite(meta["val_loss"])
    assert not torch.equal(trained.encoder.blocks.blocks[1].attn.qkv.weight,
                           frozen.encoder.blocks.blocks[1].attn.qkv.weight)
    # Data outside the official ranges stops before training, naming the dimension.
    low = tmp_path / "low"
    for k, demo in enumerate(toy_demos(n=2, z=0.118)):
        write_demo(low, "X", "Train", k, demo.states, demo.actions, goal=demo.goal)
    with pytest.raises(ValueError, match=r"action dimension 2 \(z\)"):
        train_main(["--config", str(config), "--data", str(low), "--out", str(tmp_path / "x"),
                    "--normalizer", "official", "--device", "cpu"])
    with pytest.raises(ValueError, match="no key matched the encoder"):
        torch.save({"base_model": {"module.other.weight": torch.zeros(2)}}, tmp_path / "bad.pth")
        train_main(base[:-4] + ["--pointbert", str(tmp_path / "bad.pth"),
                                "--out", str(tmp_path / "y")])


@pytest.mark.ros
def test_policy_server_serves_one_checkpoint_with_two_samplers(launch, ros_client, tmp_path):
    from helpers.ros_harness import REPO, node_command
    from sculpt_msgs.srv import PredictGrasps
    from sculpt_msgs_py.point_cloud2 import arrays_to_cloud

    torch.manual_seed(0)
    inside_workspace = MinMaxNormalizer([0.52, -0.08, 0.117, -1.57, 0.004, -1],
                                        [0.68, 0.08, 0.2, 1.57, 0.08, 1])
    path = save_checkpoint(tmp_path / "tiny", build_policy(config_from_dict(TINY),
                                                           inside_workspace))
    server = launch(node_command(
        "policy_server", params=REPO / "config" / "policy_server.yaml",
        ros_args=["-p", f"policies:=['fast={path}?sampler=ddim&steps=2', "
                        f"'paper={path}?sampler=ddpm&consensus=3']", "-p", "default_policy:=fast"]))
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    cloud = np.random.default_rng(0).normal(0, 0.02, (1024, 3)) + [0.6, 0.0, 0.12]
    for name in ("fast", "paper"):
        req = PredictGrasps.Request(policy=name, seed=3)
        req.state = arrays_to_cloud(cloud, "panda_link0", 1)
        req.goal = arrays_to_cloud(cloud, "panda_link0", 1)
        resp = ros_client.call(client, req)
        assert resp.success, resp.message
    assert "'fast': 'ddim-2', 'paper': 'ddpm-20 consensus 3'" in server.output()
    bad = launch(node_command(
        "policy_server", params=REPO / "config" / "policy_server.yaml",
        ros_args=["-p", f"policies:=['tiny={path}?sampler=euler']",
                  "-p", "default_policy:=tiny", "-p", "service:=/other"]), name="bad")
    assert bad.proc.wait(120) != 0
    assert "sampler must be one of" in bad.output()


def test_sculpt_train_init_from_fine_tunes_in_the_source_checkpoints_ranges(tmp_path, capsys):
    data = tmp_path / "demos"
    for k, demo in enumerate(toy_demos(n=3)):
        write_demo(data, "X", demo.split, k, demo.states, demo.actions, goal=demo.goal)
    for k, demo in enumerate(toy_demos(n=3, seed=7, z=0.125)):     # other ranges than X's
        write_demo(data, "Line", demo.split, k, demo.states, demo.actions, goal=demo.goal)
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps({"policy": TINY, "train": {
        "batch_size": 4, "lr": 1e-3, "weight_decay": 0.0, "steps": 3, "val_every": 3,
        "save_every": 100, "seed": 0, "shapes": ["x", "line"]}}))
    base = ["--config", str(config), "--data", str(data), "--device", "cpu"]
    train_main(base + ["--out", str(tmp_path / "source")])
    source, _ = load_checkpoint(tmp_path / "source")
    # lr 0 on Line only: the saved weights are the source's (BatchNorm statistics move in
    # training mode), the ranges are not refitted.
    train_main(base + ["--out", str(tmp_path / "tuned"), "--init-from", str(tmp_path / "source"),
                       "--set", "train.lr=0.0", "train.shapes=[line]", "policy.name=line_only",
                       "policy.sampler=ddpm"])
    assert f"init from {tmp_path / 'source'} (step 3)" in capsys.readouterr().out
    tuned, meta = load_checkpoint(tmp_path / "tuned")
    tuned_parameters = dict(tuned.named_parameters())
    for key, value in source.named_parameters():
        torch.testing.assert_close(tuned_parameters[key], value)
    np.testing.assert_allclose(tuned.normalizer.low, source.normalizer.low)
    refitted = make_normalizer("fitted", [d for d in toy_demos(n=3, seed=7, z=0.125)
                                          if d.split == "Train"], CENTRE, log=None)
    assert not np.allclose(refitted.low, source.normalizer.low)
    assert meta["init_from"] == {"path": str(tmp_path / "source"), "step": 3}
    assert meta["normalizer"] == "init_from"
    assert tuned.cfg.name == "line_only" and tuned.cfg.sampler == "ddpm"
    # From a distilled checkpoint (as single_cone from models/compact): its teacher's
    # weights, the consistency net left out.
    from sculpt_policy.distill import distill
    distill(tmp_path / "source", data, tmp_path / "distilled", steps=1, batch=4, skip=5,
            t_max=15, draws=1, pairs_count=4, teacher_steps=4, progress=False, refine=2)
    train_main(base + ["--out", str(tmp_path / "from_distilled"), "--init-from",
                       str(tmp_path / "distilled"), "--set", "train.lr=0.0"])
    from_distilled, _ = load_checkpoint(tmp_path / "from_distilled")
    assert from_distilled.consistency_net is None and from_distilled.cfg.refine == 0
    distilled_parameters = dict(from_distilled.named_parameters())
    for key, value in source.named_parameters():
        torch.testing.assert_close(distilled_parameters[key], value)
    # A config whose weights would mean something else stops before training, naming it.
    with pytest.raises(ValueError, match=r"differs from 'tiny' in horizon \(4 vs 8\)"):
        train_main(base + ["--out", str(tmp_path / "h8"), "--init-from", str(tmp_path / "source"),
                           "--set", "policy.horizon=8"])
    with pytest.raises(FileNotFoundError, match="not a checkpoint directory"):
        train_main(base + ["--out", str(tmp_path / "none"), "--init-from", str(data)])
    # Point-BERT weights would land on the encoder being fine-tuned: refused, not silently,
    # when the config is read (before any demonstration is).
    with pytest.raises(TrainConfigError, match="--pointbert .*: give one"):
        train_main(base + ["--out", str(tmp_path / "pb"), "--init-from", str(tmp_path / "source"),
                           "--pointbert", str(tmp_path / "Point-BERT.pth")])
    assert not (tmp_path / "pb" / "config.json").exists()


def test_resume_keeps_the_conditioning_a_run_was_trained_with(tmp_path):
    from sculpt_policy.train import resumed_config
    pcfg = config_from_dict(TINY)                       # the default now: home
    older = {k: v for k, v in pcfg.to_dict().items() if k != "first_previous"}
    (tmp_path / "config.json").write_text(json.dumps({"policy": older}))
    assert pcfg.first_previous == "home"
    assert resumed_config(pcfg, TINY, tmp_path).first_previous == "zeros"    # as it trained
    with pytest.raises(ValueError, match="trained with policy.first_previous=zeros"):
        resumed_config(pcfg, {**TINY, "first_previous": "home"}, tmp_path)
    assert resumed_config(pcfg, TINY, tmp_path / "new") is pcfg              # nothing saved


def test_torchrun_ddp_on_two_gloo_ranks_trains_a_checkpoint_that_serves(tmp_path):
    """`torchrun --nproc_per_node 2 sculpt-train` on CPU: DDP over gloo, rank 0 logs and saves;
    the checkpoint loads and predicts."""
    import socket
    import subprocess
    import sys
    data = tmp_path / "demos"
    for k, demo in enumerate(toy_demos(n=3)):
        write_demo(data, "X", demo.split, k, demo.states, demo.actions, goal=demo.goal)
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps({"policy": TINY, "train": {
        "batch_size": 4, "lr": 1e-3, "steps": 4, "val_every": 2, "save_every": 100, "seed": 0,
        "shapes": ["x"]}}))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bin_dir = Path(sys.executable).parent
    out = tmp_path / "ddp"
    run = subprocess.run(
        [str(bin_dir / "torchrun"), "--nproc_per_node=2", "--master_addr=127.0.0.1",
         f"--master_port={port}", str(bin_dir / "sculpt-train"), "--config", str(config),
         "--data", str(data), "--out", str(out), "--device", "cpu"],
        capture_output=True, text=True, timeout=300,
        env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    model, meta = load_checkpoint(out)
    assert meta["world_size"] == 2 and meta["step"] == 4 and math.isfinite(meta["loss"])
    rows = (out / "train_log.csv").read_text().splitlines()
    assert rows[0].startswith("step,") and [r.split(",")[0] for r in rows[1:]] == \
        ["1", "2", "3", "4"]                                   # one writer, every step once
    demo = toy_demos(n=1)[0]
    prediction = make_predictor(str(out)).predict(demo.states[0], demo.goal, None, seed=1)
    assert np.isfinite(prediction.chunk).all() and prediction.chunk.shape[1] == 6


def test_distilled_consistency_net_answers_in_one_pass_and_keeps_its_teacher(tmp_path):
    """sculpt-distill: the checkpoint it writes samples with the consistency net by default
    (its passes = its steps, none of the noise net), ``?steps=1&consensus=1`` is one network
    pass, ``?sampler=ddpm`` still runs the teacher, whose weights are kept as they were."""
    from sculpt_policy.distill import distill
    teacher = tiny.tiny_checkpoint(tmp_path / "teacher", config=TINY)
    for k, demo in enumerate(tiny.toy_demos(n_demos=3)):
        write_demo(tmp_path / "data", "X", "Train", k, demo.states, demo.actions, demo.goal)
    out = tmp_path / "distilled"
    summary = distill(teacher, tmp_path / "data", out, steps=12, batch=8, skip=5, t_max=15,
                      sampler_steps=2, consensus=4, draws=2, pairs_count=32, teacher_steps=4,
                      progress=False)
    assert math.isfinite(summary["final_loss"]) and summary["observations"] == 3 * 3 * 2
    assert len((out / "distill_log.csv").read_text().splitlines()) == 1 + 12

    def passes(spec):
        predictor = make_predictor(spec)
        calls = {"consistency": 0, "noise": 0}
        nets = {"consistency": predictor.policy.consistency_net,
                "noise": predictor.policy.noise_net}
        hooks = [net.register_forward_hook(
            lambda *_, key=key: calls.__setitem__(key, calls[key] + 1))
            for key, net in nets.items() if net is not None]
        state = np.random.default_rng(1).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]
        chunk = predictor.predict(state, state, None, seed=3).chunk
        for hook in hooks:
            hook.remove()
        assert np.isfinite(chunk).all()
        return predictor, calls

    default, calls = passes(str(out))
    assert default.sampler_name == "consistency-2" and default.consensus == 4
    assert calls == {"consistency": 2, "noise": 0}
    assert passes(f"{out}?steps=1&consensus=1")[1] == {"consistency": 1, "noise": 0}
    assert passes(f"{out}?sampler=ddpm")[1] == {"consistency": 0, "noise": 20}
    # A checkpoint without a consistency net: steps=1 is one DDIM pass (also from DDPM).
    assert passes(f"{teacher}?steps=1&consensus=1")[1] == {"consistency": 0, "noise": 1}
    ddpm = tiny.tiny_checkpoint(tmp_path / "ddpm", config={**TINY, "sampler": "ddpm"})
    assert passes(f"{ddpm}?steps=1&consensus=1")[1] == {"consistency": 0, "noise": 1}
    with pytest.raises(ValueError, match="distilled consistency net"):
        make_predictor(f"{teacher}?sampler=consistency")
    kept, _ = load_checkpoint(teacher)
    distilled, meta = load_checkpoint(out)
    for key, value in kept.noise_net.state_dict().items():
        assert torch.equal(distilled.noise_net.state_dict()[key], value), key
    assert meta["distill"]["teacher"] == str(teacher)
    # As models/compact was distilled: the teacher's default kept, the net on request, fp16.
    fast = distill(teacher, tmp_path / "data", tmp_path / "kept", steps=2, batch=8, skip=5,
                   t_max=15, draws=2, pairs_count=8, teacher_steps=4, progress=False,
                   fp16=True, keep_teacher_default=True)
    assert fast["steps"] == 2
    kept_default, calls = passes(str(tmp_path / "kept"))
    assert kept_default.sampling == make_predictor(str(teacher)).sampling
    assert calls == {"consistency": 0, "noise": 5}
    assert passes(f"{tmp_path / 'kept'}?sampler=consistency&steps=1&consensus=3&"
                  "resample=once")[1] == {"consistency": 1, "noise": 0}
    # refine=T: the executed chunk through one noise-net pass at step T, on its observation.
    refined, calls = passes(f"{out}?steps=1&consensus=4&resample=once&refine=3")
    assert calls == {"consistency": 1, "noise": 1}
    assert refined.sampler_name == "consistency-1 refine-3/1" and refined.sampling.refine == 3
    state = np.random.default_rng(1).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]
    plain = make_predictor(f"{out}?steps=1&consensus=4&resample=once")
    assert not np.allclose(refined.predict(state, state, None, seed=3).chunk,
                           plain.predict(state, state, None, seed=3).chunk)
    # As a checkpoint's default (sculpt-distill --refine): with its own sampler and steps
    # only, so steps=1&consensus=1 stays one pass.
    default_refined = distill(teacher, tmp_path / "data", tmp_path / "refined", steps=2,
                              batch=8, skip=5, t_max=15, sampler_steps=1, consensus=3,
                              draws=2, pairs_count=8, teacher_steps=4, progress=False, refine=2,
                              check_stop=2, check_steps=3)
    assert default_refined["steps"] == 2
    assert make_predictor(str(tmp_path / "refined")).sampling == Sampling(
        "consistency", 1, 3, refine=2, refine_steps=1, check_stop=2, check_steps=3)
    assert passes(f"{tmp_path / 'refined'}?check_stop=0")[1] == {"consistency": 1, "noise": 1}
    assert passes(f"{tmp_path / 'refined'}?steps=1&consensus=1")[1] == \
        {"consistency": 1, "noise": 0}
    assert passes(f"{out}?steps=1&consensus=2&refine=6&refine_steps=3")[1] == \
        {"consistency": 1, "noise": 3}
    # check_stop=K: a chunk that stops is answered by DDPM x K (same seed); one that goes on
    # is the fast sampler's own. The consistency net's stop-flag bias decides which it is.
    checked = make_predictor(f"{out}?steps=1&consensus=3&resample=once&check_stop=2")
    assert checked.sampler_name == "consistency-1 stop checked by ddpm x2"
    state = np.random.default_rng(4).normal(0, 0.01, (300, 3)) + [0.63, 0.0, 0.13]
    fast_sampler = checked.with_sampling(steps=1, consensus=3, resample="once")
    by_ddim = checked.with_sampling(steps=1, consensus=3, resample="once", check_stop=2,
                                    check_steps=3)
    assert by_ddim.sampler_name == "consistency-1 stop checked by ddim-3 x2"
    teachers = {checked: checked.with_sampling(sampler="ddpm", consensus=2, resample="each"),
                by_ddim: checked.with_sampling(sampler="ddim", steps=3, consensus=2,
                                               resample="each")}
    teacher_chunks = {p: t.predict(state, state, None, seed=5).chunk for p, t in teachers.items()}
    assert not np.array_equal(*teacher_chunks.values())
    for bias, stops in ((100.0, False), (-100.0, True)):      # v = +100: x0's flag clipped -1
        with torch.no_grad():
            checked.policy.consistency_net.final[1].bias[5] = bias
        own = fast_sampler.predict(state, state, None, seed=5)
        assert own.done == stops
        for predictor, chunk in teacher_chunks.items():
            answer = predictor.predict(state, state, None, seed=5)
            assert np.array_equal(answer.chunk, chunk if stops else own.chunk)
    for option, message in {"refine=20": "refine must be a diffusion step 0 .. 19",
                            "check_stop=x": "check_stop must be a consensus >= 0",
                            "check_stop=2&check_steps=21": r"check_steps must be 0 \(DDPM\) .. 20",
                            "refine=2&refine_steps=3": r"refine_steps must be 1 \.\. refine",
                            "refine_steps=0": "refine_steps must be a whole number",
                            "refine=-1": "refine must be a diffusion step >= 0",
                            "refine=x": "refine must be a diffusion step >= 0"}.items():
        with pytest.raises(ValueError, match=message):
            make_predictor(f"{out}?{option}")
    act = {**tiny.TINY_ACT, "encoder": TINY["encoder"]}
    act_path = save_checkpoint(tmp_path / "act", build_policy(config_from_dict(act),
                                                              official_normalizer()))
    with pytest.raises(ValueError, match="refine applies to diffusion checkpoints"):
        make_predictor(f"{act_path}?refine=3")
    with pytest.raises(ValueError, match="check_stop applies to diffusion checkpoints"):
        make_predictor(f"{act_path}?check_stop=8")
    with pytest.raises(PolicyConfigError, match="policy.refine: below train_steps"):
        config_from_dict({**TINY, "refine": 20})
    from safetensors import safe_open
    with safe_open(tmp_path / "kept" / "model.safetensors", "pt") as weights:
        assert {weights.get_tensor(k).dtype for k in weights.keys()
                if weights.get_tensor(k).is_floating_point()} == {torch.float16}
    with pytest.raises(ValueError, match="DDIM-5 starts at t=16, not t_max=15"):
        distill(teacher, tmp_path / "data", tmp_path / "bad", steps=1, batch=8, skip=5,
                t_max=15, teacher_steps=5, pairs_count=8, progress=False)
