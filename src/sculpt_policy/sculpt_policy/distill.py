"""sculpt-distill: a consistency net distilled from a diffusion checkpoint, for answers in one
or two network passes (Consistency Policy, Prasad et al. 2024; consistency distillation, Song
et al. 2023, on our DDPM schedule).

    sculpt-distill --teacher models/compact --data DATA_DIR --out CKPT_DIR [--steps 3000]
        [--batch 64] [--lr 1e-4] [--skip 5] [--t-max 95] [--target-decay 0.95]
        [--sampler-steps 2] [--consensus 8] [--resample each|once] [--draws 16] [--fp16]
        [--keep-teacher-default]

The student starts as a copy of the teacher's noise net; the encoder and the noise net stay
frozen (the encoder's observations of ``--draws`` point resamplings of every demonstration step
are computed once: the student's steps run U-Net passes only). Each step draws chunks x0,
a step pair (t_lo, t_hi) on the grid 0, skip, ..., t_max, noises x0 to t_hi, takes one DDIM
step of the teacher to t_lo and trains the student's clean estimate at t_hi to equal the
target net's at t_lo (the chunk itself at t_lo = 0: the boundary condition); the target net
is an EMA of the student (``--target-decay``). The checkpoint written holds the teacher whole
plus the consistency net (``consistency: true``), its default sampler consistency with
``--sampler-steps`` passes and ``--consensus`` chunks (``--resample once``: the K chunks
conditioned on one encoded resampling); ``?sampler=ddpm`` still runs the teacher.
``--keep-teacher-default``: the checkpoint samples as its teacher did unless a spec asks for
``?sampler=consistency`` (how models/compact ships it: the distilled net is its fast option).
CKPT_DIR/distill_log.csv: step, loss, seconds.
"""
from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from sculpt_core.cell_config import load_cell
from sculpt_core.demo_files import read_demos

from .checkpoint import load_checkpoint, save_checkpoint
from .policies import ACTION_DIM, build_policy
from .training_samples import DemoDataset


def step_pairs(skip: int, t_max: int) -> torch.Tensor:
    """(n, 2) adjacent (t_lo, t_hi) on the grid 0, skip, ..., t_max."""
    grid = list(range(0, t_max + 1, skip))
    if grid[-1] != t_max:
        grid.append(t_max)
    return torch.tensor([grid[:-1], grid[1:]]).T


def teacher_ddim_step(schedule, noise_net, x_hi, t_hi, t_lo, obs) -> torch.Tensor:
    """One deterministic DDIM step of the teacher from t_hi to t_lo (per sample)."""
    ab = schedule.alpha_bar.to(x_hi.device)
    ab_hi, ab_lo = (ab[t].float().view(-1, 1, 1) for t in (t_hi, t_lo))
    return schedule.ddim_step(x_hi, noise_net(x_hi, t_hi, obs).float(), ab_hi, ab_lo)


def observation_bank(policy, dataset, draws: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The frozen encoder's observations and the chunks of ``draws`` point resamplings of
    every (demonstration, step): computed once, the student's training reads only these."""
    items = [pair * dataset.rotations + k for pair in range(len(dataset.index))
             for k in range(min(draws, dataset.rotations))]
    loader = torch.utils.data.DataLoader(torch.utils.data.Subset(dataset, items), batch_size=128)
    obs, chunks = [], []
    with torch.no_grad():
        for state, goal, prev, chunk in loader:
            obs.append(policy.observation(state, goal, prev))
            chunks.append(chunk)
    return torch.cat(obs), torch.cat(chunks)


def teacher_pairs(policy, obs_bank: torch.Tensor, count: int, teacher_steps: int,
                  t_max: int, generator: torch.Generator, batch: int = 1024):
    """``count`` (observation index, start noise, the teacher's DDIM sample from it): the
    targets of the one-pass map from t_max. The DDIM schedule of ``teacher_steps`` must start
    at t_max (leading spacing: (n - 1) * train_steps / n)."""
    first = (teacher_steps - 1) * (policy.cfg.train_steps // teacher_steps)
    if first != t_max:
        raise ValueError(f"DDIM-{teacher_steps} starts at t={first}, not t_max={t_max}")
    index = torch.randint(len(obs_bank), (count,), generator=generator)
    noise = torch.randn((count, policy.cfg.horizon, ACTION_DIM), generator=generator)
    clean = torch.empty_like(noise)
    with torch.no_grad():
        for lo in range(0, count, batch):
            part = slice(lo, lo + batch)
            clean[part] = policy.schedule.sample(
                policy.noise_net, noise[part].shape, obs_bank[index[part]], sampler="ddim",
                steps=teacher_steps, noise=noise[part])
    return index, noise, clean


def distill(teacher_dir: Path, data: Path, out: Path, steps: int = 3000, batch: int = 64,
            lr: float = 1e-4, skip: int = 5, t_max: int = 95, target_decay: float = 0.95,
            sampler_steps: int = 2, consensus: int | None = None, seed: int = 0,
            draws: int = 16, pairs_count: int = 16384, teacher_steps: int = 20,
            init_from: Path | None = None, progress: bool = True,
            resample: str | None = None, fp16: bool = False,
            keep_teacher_default: bool = False, refine: int = 0,
            refine_steps: int = 1, check_stop: int = 0, check_steps: int = 0) -> dict:
    teacher, meta = load_checkpoint(teacher_dir)
    cfg = teacher.cfg
    if cfg.kind != "diffusion":
        raise ValueError(f"{teacher_dir}: a diffusion checkpoint is needed, got {cfg.kind}")
    torch.manual_seed(seed)
    student_cfg = dataclasses.replace(cfg, consistency=True, consistency_t_max=t_max)
    if not keep_teacher_default:
        student_cfg = dataclasses.replace(
            student_cfg, sampler="consistency", inference_steps=sampler_steps,
            consensus=consensus or cfg.consensus,
            consensus_resample=resample or cfg.consensus_resample, refine=refine,
            refine_steps=refine_steps, check_stop=check_stop, check_steps=check_steps)
    student_cfg.check("policy")
    policy = build_policy(student_cfg, teacher.normalizer)
    missing = policy.load_state_dict(teacher.state_dict(), strict=False).missing_keys
    assert all(k.startswith("consistency_net.") for k in missing), missing
    start = load_checkpoint(init_from)[0].consistency_net if init_from else teacher.noise_net
    policy.consistency_net.load_state_dict(start.state_dict())
    policy.requires_grad_(False).eval()
    student = policy.consistency_net.requires_grad_(True).train()
    target = copy.deepcopy(student).requires_grad_(False).eval()

    train_cfg = (meta.get("config") or {}).get("train") or {}
    demos = [d for d in read_demos(data, shapes=train_cfg.get("shapes")) if d.split == "Train"]
    if not demos:
        raise ValueError(f"no Train demonstrations in {data}")
    dataset = DemoDataset(demos, policy.normalizer, cfg.horizon, cfg.num_points,
                          load_cell().stage.centre_xy, augment=True, seed=seed,
                          first_previous=cfg.first_previous,
                          final_state=bool(train_cfg.get("final_state", False)),
                          rotation_deg=int(train_cfg.get("rotation_deg", 180)))
    obs_bank, chunk_bank = observation_bank(policy, dataset, draws)
    generator = torch.Generator().manual_seed(seed)
    t_pairs = time.perf_counter()
    pair_obs, pair_noise, pair_clean = teacher_pairs(policy, obs_bank, pairs_count,
                                                     teacher_steps, t_max, generator)
    pair_seconds = time.perf_counter() - t_pairs
    t_start = torch.full((batch,), t_max, dtype=torch.long)
    opt = torch.optim.AdamW(student.parameters(), lr=lr, weight_decay=1e-6)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    pairs = step_pairs(skip, t_max)
    schedule = policy.schedule
    out.mkdir(parents=True, exist_ok=True)
    log_file = open(out / "distill_log.csv", "w", newline="")
    log = csv.writer(log_file)
    log.writerow(["step", "loss", "seconds"])
    t0, losses = time.perf_counter(), []
    bar = tqdm(total=steps, desc=f"distill {cfg.name}", unit="step", disable=not progress)
    for step in range(1, steps + 1):
        with torch.no_grad():
            pick = torch.randint(len(obs_bank), (batch,))
            obs, chunk = obs_bank[pick], chunk_bank[pick]
            lo, hi = pairs[torch.randint(len(pairs), (batch,))].T
            x_hi = schedule.add_noise(chunk, torch.randn_like(chunk), hi)
            x_lo = teacher_ddim_step(schedule, policy.noise_net, x_hi, hi, lo, obs)
            aim = schedule.consistency_x0(target, x_lo, lo, obs)
            aim = torch.where((lo == 0).view(-1, 1, 1), x_lo, aim)    # f(x, 0) = x
            pick = torch.randint(pairs_count, (batch,))
        # Consistency along the teacher's trajectories, and the one-pass map from t_max to
        # the teacher's many-step sample (the first pass of every consistency sample).
        loss = torch.nn.functional.mse_loss(schedule.consistency_x0(student, x_hi, hi, obs),
                                            aim) + torch.nn.functional.mse_loss(
            schedule.consistency_x0(student, pair_noise[pick], t_start,
                                    obs_bank[pair_obs[pick]]), pair_clean[pick])
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(student.parameters(), 1.0)
        opt.step()
        sched.step()
        with torch.no_grad():
            for e, p in zip(target.parameters(), student.parameters()):
                e.lerp_(p, 1 - target_decay)
        losses.append(float(loss.detach()))
        log.writerow([step, f"{losses[-1]:.6f}", f"{time.perf_counter() - t0:.2f}"])
        bar.update()
        bar.set_postfix(loss=f"{np.mean(losses[-50:]):.4f}")
    bar.close()
    log_file.close()
    policy.eval()
    summary = {"teacher": str(teacher_dir), "data": str(data), "steps": steps, "batch": batch,
               "draws": draws, "observations": len(obs_bank), "pairs": pairs_count,
               "teacher_steps": teacher_steps, "pair_seconds": pair_seconds,
               "init_from": str(init_from) if init_from else None,
               "lr": lr, "skip": skip, "t_max": t_max, "target_decay": target_decay,
               "final_loss": float(np.mean(losses[-50:])),
               "seconds": time.perf_counter() - t0}
    save_checkpoint(out, policy, meta={**meta, "distill": summary}, fp16=fp16)
    return summary


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--teacher", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--skip", type=int, default=5, help="grid spacing of the step pairs")
    parser.add_argument("--t-max", type=int, default=95)
    parser.add_argument("--target-decay", type=float, default=0.95)
    parser.add_argument("--sampler-steps", type=int, default=2,
                        help="the written checkpoint's default consistency passes")
    parser.add_argument("--consensus", type=int, help="its default consensus (the teacher's)")
    parser.add_argument("--resample", choices=("each", "once"),
                        help="its default consensus_resample (the teacher's)")
    parser.add_argument("--fp16", action="store_true",
                        help="store the weights as float16 (as models/ ships them)")
    parser.add_argument("--refine", type=int, default=0,
                        help="its default refine: the executed chunk re-noised to this step "
                             "and denoised by the teacher (0: none)")
    parser.add_argument("--refine-steps", type=int, default=1,
                        help="its default refine_steps: the teacher's DDIM passes of refine")
    parser.add_argument("--check-stop", type=int, default=0,
                        help="its default check_stop: a chunk that stops sampled again by the "
                             "teacher with this consensus (0: not checked)")
    parser.add_argument("--check-steps", type=int, default=0,
                        help="its default check_steps: that check's DDIM steps (0: DDPM)")
    parser.add_argument("--keep-teacher-default", action="store_true",
                        help="sample as the teacher by default (the net: ?sampler=consistency)")
    parser.add_argument("--draws", type=int, default=16,
                        help="point resamplings of each demonstration step encoded")
    parser.add_argument("--pairs", type=int, default=16384,
                        help="(noise, teacher sample) pairs of the one-pass map")
    parser.add_argument("--teacher-steps", type=int, default=20,
                        help="the teacher's DDIM steps for those samples (from --t-max)")
    parser.add_argument("--init-from", type=Path,
                        help="start the student from this distilled checkpoint's net")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    summary = distill(args.teacher, args.data, args.out, args.steps, args.batch, args.lr,
                      args.skip, args.t_max, args.target_decay, args.sampler_steps,
                      args.consensus, args.seed, args.draws, args.pairs, args.teacher_steps,
                      args.init_from, resample=args.resample, fp16=args.fp16,
                      keep_teacher_default=args.keep_teacher_default, refine=args.refine,
                      refine_steps=args.refine_steps, check_stop=args.check_stop,
                      check_steps=args.check_steps)
    print(f"wrote {args.out}: final loss {summary['final_loss']:.5f} after {summary['steps']} "
          f"steps ({summary['seconds'] / 60:.1f} min)")


if __name__ == "__main__":
    main()
