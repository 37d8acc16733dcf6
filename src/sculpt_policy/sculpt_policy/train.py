"""sculpt-train: train a SculptDiff policy on demonstrations (SculptDiff dataset layout).

    sculpt-train --config policy/compact.yaml --data DATA_DIR --out CKPT_DIR \
        [--set train.steps=500 policy.encoder.depth=2 ...] [--resume] [--device auto|cpu|cuda]
        [--pointbert Point-BERT.pth] [--normalizer fitted|official] [--init-from CKPT]

``--pointbert``: start the encoder from Point-BERT pretrained weights (the official
checkpoint's key names; loaded, missing and unexpected keys are printed and saved in the
checkpoint's meta). ``--normalizer official``: the authors' fixed action ranges instead of
ranges fitted on the data; the data must fit them (else an error naming the dimension).
Both also as ``train.pointbert`` / ``train.normalizer`` in the config. ``--init-from CKPT``
(``train.init_from``): fine-tune, starting from another checkpoint's weights and its action
normaliser (the ranges those weights were trained in; the meta's ``normalizer`` says
``init_from``); the policy config must match it, and ``--pointbert`` is refused with it.

Several GPUs (or CPU processes): ``torchrun --nproc_per_node=N $(which sculpt-train) ...``
(DDP, NCCL on GPUs, gloo on CPUs; rank 0 logs and saves). Writes CKPT_DIR/{model.safetensors,
config.json, training_state.pt} (EMA weights are the ones saved for inference) and
CKPT_DIR/train_log.csv (step, loss, val_loss, lr, seconds).
"""
from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from tqdm import tqdm

from sculpt_core.cell_config import load_cell
from sculpt_core.demo_files import SHAPE_DIRS, read_demos
from sculpt_core.paths import model_path

from .checkpoint import load_training_state, save_checkpoint
from .normalizer import MinMaxNormalizer, check_within, fraction_outside, official_normalizer
from .pointbert import load_pointbert_checkpoint
from .policies import PolicyConfig, build_policy, config_from_dict
from .train_config import NORMALIZERS, YAW_CUTS, Preset, TrainConfig, load_config, \
    preset_from_dict
from .training_samples import DemoDataset, all_action_rows


class EMA:
    """Exponential moving average of weights, warm-up decay 1 - (1 + step)^-power (max 0.9999),
    as Diffusion Policy's EMAModel."""

    def __init__(self, model: torch.nn.Module, power: float = 0.75, max_decay: float = 0.9999):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay, self.step = power, max_decay, 0
        self._pairs = None           # (EMA tensor, model tensor) of every state entry

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        self.step += 1
        decay = min(self.max_decay, max(0.0, 1 - (1 + self.step) ** -self.power))
        if self._pairs is None:      # the same tensors every step: paired once
            self._pairs = list(zip(self.model.state_dict().values(), model.state_dict().values()))
        for e, p in self._pairs:
            if e.dtype.is_floating_point:
                e.lerp_(p, 1 - decay)       # decay * e + (1 - decay) * p
            else:
                e.copy_(p)


def cosine_with_warmup(warmup: int, total: int):
    def factor(step):
        if step < warmup:
            return (step + 1) / max(1, warmup)
        progress = (step - warmup) / max(1, total - warmup)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return factor


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


@dataclass
class Ranks:
    """This process in a torchrun job (or alone): its device, rank, and whether DDP runs."""

    device: torch.device
    rank: int = 0
    distributed: bool = False

    @classmethod
    def start(cls, device: str) -> "Ranks":
        dev = pick_device(device)
        if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
            return cls(dev)
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
        if dev.type == "cuda":
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(dev)
        return cls(dev, int(os.environ.get("RANK", "0")), True)

    @property
    def log(self):
        return print if self.rank == 0 else None


def resumed_config(pcfg: PolicyConfig, asked: dict, out_dir: Path) -> PolicyConfig:
    """A resumed run goes on conditioning as it was trained: a run saved before
    first_previous existed (zeros) is not switched to the home pose; asking for another
    value than the saved one is an error."""
    saved_doc = out_dir / "config.json"
    if not saved_doc.is_file():
        return pcfg
    saved = config_from_dict(json.loads(saved_doc.read_text())["policy"], saved=True)
    if saved.first_previous == pcfg.first_previous:
        return pcfg
    if "first_previous" in asked:
        raise ValueError(f"--resume: {out_dir} was trained with policy.first_previous="
                         f"{saved.first_previous}, the config asks for {pcfg.first_previous}")
    return dataclasses.replace(pcfg, first_previous=saved.first_previous)


def split_demos(tcfg: TrainConfig, data_dir, demos=None) -> tuple[list, list]:
    """(Train, Test) demonstrations of the shapes the config trains on."""
    shapes = [SHAPE_DIRS.get(s, s) for s in tcfg.shapes]
    demos = demos if demos is not None else read_demos(data_dir, shapes=shapes)
    train_demos = [d for d in demos if d.split == "Train"]
    if not train_demos:
        raise ValueError(f"no Train demonstrations in {data_dir} for shapes {shapes}")
    return train_demos, [d for d in demos if d.split == "Test"]


@dataclass
class Start:
    """Where a run starts: its policy config, normaliser (and what it is), the weights to load
    (a fine-tune's), the saved training state (a resume's), the meta entry of a fine-tune."""

    pcfg: PolicyConfig
    normalizer: MinMaxNormalizer
    normalizer_kind: str
    weights: dict | None = None
    state: dict | None = None
    init_from: dict | None = None


def starting_point(preset: Preset, train_demos, val_demos, out_dir: Path, resume: bool,
                   centre, log) -> Start:
    tcfg, pcfg = preset.train, preset.policy
    state = load_training_state(out_dir) if resume else None
    if state is not None:             # on resume the saved weights and ranges win
        return Start(resumed_config(pcfg, preset.raw.get("policy") or {}, out_dir),
                     MinMaxNormalizer.from_dict(state["normalizer"]), tcfg.normalizer,
                     state=state)
    if tcfg.init_from:
        init_from, normalizer, weights = read_init_checkpoint(tcfg.init_from, pcfg)
        # the source's ranges, not refitted on this data
        return Start(pcfg, normalizer, "init_from", weights, init_from=init_from)
    return Start(pcfg, make_normalizer(tcfg.normalizer, train_demos, centre,
                                       also_check=val_demos, log=log,
                                       rotation_deg=tcfg.rotation_deg, yaw_cut=tcfg.yaw_cut,
                                       min_position_span=tcfg.min_position_span),
                 tcfg.normalizer)


def train(cfg: dict | Preset, data_dir, out_dir, device="auto", resume=False, progress=True,
          demos=None) -> dict:
    """Train; returns a summary dict (final losses, seconds, samples/s). ``cfg``: a preset
    (or its raw mapping, validated here)."""
    preset = cfg if isinstance(cfg, Preset) else preset_from_dict(cfg)
    tcfg = preset.train
    ranks = Ranks.start(device)
    dev, rank = ranks.device, ranks.rank
    torch.manual_seed(tcfg.seed + rank)
    train_demos, val_demos = split_demos(tcfg, data_dir, demos)
    centre = load_cell().stage.centre_xy     # rotation augmentation about the stage axis
    out_dir = Path(out_dir)
    start_at = starting_point(preset, train_demos, val_demos, out_dir, resume, centre,
                              ranks.log)
    pcfg, normalizer, state = start_at.pcfg, start_at.normalizer, start_at.state
    model = build_policy(pcfg, normalizer)
    if start_at.weights is not None:
        model.load_state_dict(start_at.weights)    # fp16 copies into fp32 parameters
        if ranks.log:
            ranks.log(f"init from {start_at.init_from['path']} (step "
                      f"{start_at.init_from['step']}): its weights and action ranges")
    pointbert_report = None
    if tcfg.pointbert and state is None:      # on resume the saved weights win
        pointbert_report = init_encoder_from_pointbert(model, tcfg.pointbert, log=ranks.log)
    model = model.to(dev)
    ema = EMA(model, tcfg.ema_power)
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay,
                            foreach=True)           # one kernel per step, not per tensor
    steps = tcfg.steps
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_with_warmup(tcfg.warmup_steps, steps))
    start = 0
    if state is not None:
        model.load_state_dict(state["model"])
        ema.model.load_state_dict(state["ema"])
        ema.step = state["ema_step"]
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        start = state["step"]
    net = torch.nn.parallel.DistributedDataParallel(model) if ranks.distributed else model
    batch = tcfg.batch_size
    train_set = DemoDataset(train_demos, normalizer, pcfg.horizon, pcfg.num_points, centre,
                            augment=tcfg.augment, seed=tcfg.seed + 1000 * rank + start,
                            first_previous=pcfg.first_previous, final_state=tcfg.final_state,
                            rotation_deg=tcfg.rotation_deg)
    sampler = torch.utils.data.RandomSampler(train_set, replacement=True,
                                             num_samples=(steps - start) * batch)
    loader = torch.utils.data.DataLoader(train_set, batch_size=batch, sampler=sampler,
                                         num_workers=tcfg.num_workers, drop_last=True)
    val_set = DemoDataset(val_demos or train_demos, normalizer, pcfg.horizon, pcfg.num_points,
                          centre, augment=False, seed=12345, first_previous=pcfg.first_previous,
                          final_state=tcfg.final_state)
    log_path = out_dir / "train_log.csv"
    out_dir.mkdir(parents=True, exist_ok=True)
    new_log = not (resume and log_path.exists())
    # one writer: rank 0 logs what every rank's step did (DDP averages the gradients)
    log_file = open(log_path if rank == 0 else os.devnull, "w" if new_log else "a", newline="")
    log = csv.writer(log_file)
    if new_log:
        log.writerow(["step", "loss", "val_loss", "lr", "seconds"])
    t0 = time.perf_counter()
    last_loss, val_loss = float("nan"), float("nan")
    bar = tqdm(total=steps, initial=start, desc=f"train {pcfg.name}", unit="step",
               disable=not progress or rank != 0)
    step = start
    model.train()

    def checkpoint():
        if rank != 0:
            return
        save_checkpoint(out_dir, ema.model, meta={
            "step": step, "loss": last_loss, "val_loss": val_loss, "config": preset.raw,
            "data": str(data_dir), "normalizer": start_at.normalizer_kind,
            "pointbert": pointbert_report, "init_from": start_at.init_from,
            "world_size": torch.distributed.get_world_size() if ranks.distributed else 1},
            training_state={
                "model": model.state_dict(), "ema": ema.model.state_dict(),
                "ema_step": ema.step, "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(), "step": step,
                "normalizer": normalizer.to_dict()})

    for s, g, prev, chunk in loader:
        s, g, prev, chunk = s.to(dev), g.to(dev), prev.to(dev), chunk.to(dev)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=tcfg.bf16):
            loss = net(s, g, prev, chunk)     # forward() is the loss, so DDP syncs grads
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        ema.update(model)
        step += 1
        last_loss = float(loss.detach())
        if step % tcfg.val_every == 0 or step == steps:
            val_loss = validation_loss(ema.model, val_set, batch, dev)
        log.writerow([step, f"{last_loss:.6f}", f"{val_loss:.6f}",
                      f"{sched.get_last_lr()[0]:.3e}", f"{time.perf_counter() - t0:.2f}"])
        bar.set_postfix(loss=f"{last_loss:.4f}", val=f"{val_loss:.4f}")
        bar.update(1)
        if step % tcfg.save_every == 0:
            checkpoint()
    bar.close()
    log_file.close()
    checkpoint()
    seconds = time.perf_counter() - t0
    if ranks.distributed:
        torch.distributed.destroy_process_group()
    return {"steps": step, "loss": last_loss, "val_loss": val_loss, "seconds": seconds,
            "samples_per_s": (step - start) * batch / max(seconds, 1e-9)}


# Fields that change only how a policy samples, not what its weights mean; a distilled
# consistency net (sculpt-distill) is not fine-tuned: its weights are left out.
_SAMPLING_FIELDS = ("name", "sampler", "inference_steps", "consensus", "consensus_resample",
                    "refine", "refine_steps", "check_stop", "check_steps", "consistency",
                    "consistency_t_max")


def read_init_checkpoint(path, pcfg: PolicyConfig) -> tuple[dict, MinMaxNormalizer, dict]:
    """(meta entry {path, step}, normaliser, weights) of checkpoint ``path`` for fine-tuning a
    ``pcfg`` policy.
    Every field but the sampling ones must match: horizon or num_points would load into the
    same tensor shapes and mean something else, so shapes alone are not checked.
    ``path`` resolves as a policy spec does (``models/compact`` from anywhere)."""
    path = model_path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"--init-from {path}: not a checkpoint directory (no config.json)")
    doc = json.loads((path / "config.json").read_text())
    source = config_from_dict(doc["policy"], saved=True).to_dict()
    wanted = pcfg.to_dict()
    differ = sorted(k for k in set(source) | set(wanted)
                    if k not in _SAMPLING_FIELDS and source.get(k) != wanted.get(k))
    if differ:
        raise ValueError(f"--init-from {path}: its policy differs from {pcfg.name!r} in "
                         + ", ".join(f"{k} ({source.get(k)!r} vs {wanted.get(k)!r})"
                                     for k in differ))
    weights = {k: v for k, v in load_file(path / "model.safetensors").items()
               if not k.startswith("consistency_net.")}
    return ({"path": str(path), "step": doc.get("meta", {}).get("step")},
            MinMaxNormalizer.from_dict(doc["normalizer"]), weights)


def make_normalizer(kind: str, demos, centre_xy, also_check=(), log=print,
                    rotation_deg: int = 180, yaw_cut: str = "widest_gap",
                    min_position_span: float = 0.0) -> MinMaxNormalizer:
    """``fitted``: min-max of every action of ``demos`` under the rotations the augmentation
    draws (2 % margin), yaw cut in the widest empty arc of those yaws (``yaw_cut: widest_gap``,
    normalizer.py) or at the convention's -pi/2 (``convention``, checkpoints before the cut),
    x, y, z ranges at least ``min_position_span`` (m; ``train.min_position_span``, normalizer.py).
    ``official``: the authors' fixed ranges (rz linear, home in the middle); every recorded grasp of
    ``demos`` and ``also_check`` (the validation demos) must lie in them (ValueError
    naming the dimension and the data's range). Rotated copies may leave them (the authors'
    own augmentation does too); how many do is logged, the sampler clips those to the range."""
    if yaw_cut not in YAW_CUTS:
        raise ValueError(f"yaw_cut must be one of {YAW_CUTS}, got {yaw_cut!r}")
    rows = all_action_rows(demos, centre_xy, rotation_deg)
    if kind == "fitted":
        norm = MinMaxNormalizer.fit(rows, margin=0.02, cut_yaw=yaw_cut == "widest_gap",
                                    min_position_span=min_position_span)
        if log:
            log(f"normalizer fitted: yaw cut at {math.degrees(norm.yaw_cut):.1f} deg")
        return norm
    if kind != "official":
        raise ValueError(f"normalizer must be one of {NORMALIZERS}, got {kind!r}")
    normalizer = official_normalizer()
    checked = list(demos) + list(also_check)
    recorded = np.concatenate([d.actions for d in checked])
    check_within(normalizer, recorded, what=f"the recorded grasps of {len(checked)} demos")
    outside = fraction_outside(normalizer, rows)
    if log and outside:
        log(f"normalizer official: {outside:.1%} of the rotation-augmented actions leave the "
            f"official ranges (they normalise beyond [-1, 1])")
    return normalizer


# Parts of the pretraining model that are never ours: listed as one entry each in the log.
_DISCARDED_PARTS = ("transformer_k.", "dvae.")


def summarise_keys(keys) -> list:
    """Keys for the log: the momentum encoder and the dVAE as 'transformer_k.* (N)'."""
    out = [k for k in keys if not k.startswith(_DISCARDED_PARTS)]
    for part in _DISCARDED_PARTS:
        n = sum(k.startswith(part) for k in keys)
        if n:
            out.append(f"{part}* ({n})")
    return out


def init_encoder_from_pointbert(model, path, log=print) -> dict:
    """Load Point-BERT weights into ``model.encoder``; print what loaded and what did not.
    Raises if nothing loaded (a wrong file would otherwise train silently from scratch)."""
    path = Path(path)
    if model.cfg.observation == "image":
        raise ValueError("--pointbert: an image observation's encoder is a ResNet-18, not "
                         "Point-BERT")
    if not path.is_file():
        raise FileNotFoundError(f"--pointbert {path}: no such file")
    report = load_pointbert_checkpoint(model.encoder, path)
    if model.goal_encoder is not None:          # a separate goal encoder starts from it too
        model.goal_encoder.load_state_dict(model.encoder.state_dict())
    if not report["loaded"]:
        raise ValueError(f"--pointbert {path}: no key matched the encoder (unexpected: "
                         f"{report['unexpected'][:8]}...; shape mismatches: "
                         f"{report['mismatched'][:8]})")
    if log:
        total = len(model.encoder.state_dict())
        log(f"pointbert {path}: loaded {len(report['loaded'])} of {total} encoder tensors")
        for what in ("missing", "mismatched", "unexpected"):
            if report[what]:
                log(f"pointbert {what} ({len(report[what])}): "
                    f"{', '.join(summarise_keys(report[what]))}")
    # The meta keeps what did not load; the discarded pretraining parts only as a count.
    return {"path": str(path), "loaded": len(report["loaded"]), "missing": report["missing"],
            "mismatched": report["mismatched"], "unexpected": len(report["unexpected"])}


@torch.no_grad()
def validation_loss(model, dataset, batch: int, device, batches: int = 4) -> float:
    """Mean loss of the EMA model on held-out demos, same noise every time (comparable)."""
    model.eval()
    gen = torch.Generator().manual_seed(0)
    n = len(dataset)
    losses = []
    for b in range(batches):
        idx = [(b * batch + i) % n for i in range(min(batch, n))]
        items = [dataset[i] for i in idx]
        s, g, prev, chunk = (torch.stack(x).to(device) for x in zip(*items))
        losses.append(float(model.loss(s, g, prev, chunk, generator=gen)))
    return float(np.mean(losses))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Train a SculptDiff policy.")
    parser.add_argument("--config", default="policy/compact.yaml")
    parser.add_argument("--data", required=True, type=Path)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--pointbert", type=Path, metavar="PATH",
                        help="initialise the encoder from Point-BERT pretrained weights")
    parser.add_argument("--normalizer", choices=NORMALIZERS,
                        help="action ranges: fitted on the data (default) or the authors' "
                             "fixed ones (official)")
    parser.add_argument("--init-from", type=Path, metavar="CKPT",
                        help="fine-tune: start from this checkpoint's weights and action ranges")
    args = parser.parse_args(argv)
    cfg = load_config(args.config, args.set)
    if args.init_from:
        cfg["train"]["init_from"] = str(args.init_from)
    if args.pointbert:
        cfg["train"]["pointbert"] = str(args.pointbert)
    if args.normalizer:
        cfg["train"]["normalizer"] = args.normalizer
    summary = train(preset_from_dict(cfg), args.data, args.out, args.device, args.resume)
    print(f"trained {summary['steps']} steps in {summary['seconds']:.0f} s "
          f"({summary['samples_per_s']:.1f} samples/s): loss {summary['loss']:.4f}, "
          f"val_loss {summary['val_loss']:.4f} -> {args.out}")


if __name__ == "__main__":
    main()
