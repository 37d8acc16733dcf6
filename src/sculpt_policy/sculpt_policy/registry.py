"""Policies by spec, for policy_server and sculpt-eval.

  <checkpoint dir>        the diffusion policy or ACT (a directory written by sculpt-train)
  <checkpoint dir>?sampler=ddpm|ddim|consistency&steps=K
                          a diffusion checkpoint with another sampler than its config.json's:
                          ddpm (all train steps, as the paper; steps, if given, must equal
                          them), ddim with K steps (1 <= K <= train steps) or, in a checkpoint
                          of sculpt-distill, its consistency net in K passes
  <checkpoint dir>?steps=K
                          K passes of the default sampler; on a DDPM default, K DDIM steps
                          (steps=1&consensus=1: one network pass of any checkpoint)
  <checkpoint dir>?consensus=K
                          K chunks sampled in one batch, the densest one executed
                          (checkpoint_predictor.py; default: config.json's
                          policy.consensus); combines with sampler/steps
  <checkpoint dir>?consensus=K&resample=once
                          the clouds resampled and encoded once, the K chunks differing in
                          their noise alone (default: config.json's policy.consensus_resample,
                          each: every chunk its own resampling, K encodings)
  <checkpoint dir>?consensus=K&pick=mode_mean
                          the mean of the densest chunk and its nearest others executed
  <checkpoint dir>?refine=T[&refine_steps=N]
                          the executed chunk re-noised to diffusion step T and denoised by N
                          DDIM passes of the noise net (default 1; after a consistency pass:
                          the noise net's detail on the consistency net's mode)
  <checkpoint dir>?check_stop=K[&check_steps=S]
                          a chunk that stops is sampled again with consensus K by the noise
                          net, DDPM over every train step (or S DDIM steps), and that answer
                          executed: a fast sampler's stop decided by the teacher (0: not
                          checked; default: config.json's)
  <act checkpoint>?latent=prior[&consensus=K]
                          ACT's style latent drawn from its prior (default zero, the paper's);
                          with consensus, K styles decoded and the densest executed
  <checkpoint dir>?ensemble=M
                          ACT's temporal ensembling (temporal_ensemble.py): asked every step,
                          every chunk's prediction for the step averaged, weights exp(-M i)
  heuristic[:auto|radial|linear]   the paper's heuristic (auto: the mode by the goal's shape)
  vinn:<checkpoint dir>:<dataset dir>   nearest neighbours in that checkpoint's latent space
"""
from __future__ import annotations

from sculpt_core.cell_config import CellConfig, load_cell
from sculpt_core.paths import model_path


SPEC_OPTIONS = ("sampler", "steps", "consensus", "pick", "latent", "resample", "refine",
                "refine_steps", "check_stop", "check_steps", "ensemble")


def split_spec_options(spec: str) -> tuple[str, dict]:
    """'models/compact?sampler=ddim&steps=10' -> ('models/compact', {'sampler': 'ddim',
    'steps': 10}); ValueError naming the spec for an unknown option or a bad value."""
    base, sep, query = spec.partition("?")
    options = {}
    if not sep:
        return base, options
    for item in filter(None, query.split("&")):
        key, eq, value = item.partition("=")
        if not eq or key not in SPEC_OPTIONS:
            raise ValueError(f"policy {spec!r}: option {item!r} is not one of "
                             f"{'=..., '.join(SPEC_OPTIONS)}=...")
        if key in options:
            raise ValueError(f"policy {spec!r}: option {key!r} given twice")
        if key in ("steps", "consensus", "refine_steps"):
            if not value.isdigit() or int(value) < 1:
                raise ValueError(f"policy {spec!r}: {key} must be a whole number >= 1, "
                                 f"got {value!r}")
            options[key] = int(value)
        elif key in ("refine", "check_stop", "check_steps"):
            if not value.isdigit():
                what = "a consensus" if key == "check_stop" else "a diffusion step"
                raise ValueError(f"policy {spec!r}: {key} must be {what} >= 0, "
                                 f"got {value!r}")
            options[key] = int(value)
        elif key == "ensemble":
            try:
                options[key] = float(value)
            except ValueError:
                options[key] = -1.0
            if not options[key] >= 0 or options[key] == float("inf"):
                raise ValueError(f"policy {spec!r}: ensemble must be a decay >= 0, got "
                                 f"{value!r}")
        else:
            options[key] = value
    return base, options


def make_predictor(spec: str, device: str = "cpu", cell: CellConfig | None = None):
    """The Predictor (prediction.py) a spec names."""
    spec, options = split_spec_options(spec)
    kind, _, arg = spec.partition(":")
    if options and kind in ("heuristic", "vinn"):
        raise ValueError(f"policy {spec!r}: {kind} has no sampler; sampler/steps/consensus/"
                         f"pick/latent/ensemble apply to checkpoints only")
    if kind == "heuristic":
        from .baselines.heuristic import HeuristicPolicy
        return HeuristicPolicy(arg or "auto", cell or load_cell())
    if kind == "vinn":
        ckpt, sep, data = arg.partition(":")
        if not sep:
            raise ValueError(f"policy {spec!r}: vinn needs vinn:<checkpoint>:<dataset>")
        from .baselines.vinn import VINNPolicy
        return VINNPolicy(model_path(ckpt), model_path(data),
                          centre_xy=(cell or load_cell()).stage.centre)
    from .checkpoint_predictor import CheckpointPredictor
    path = model_path(spec)
    if not (path / "config.json").is_file():
        raise ValueError(f"policy {spec!r}: no checkpoint at {path} (and not a baseline name)")
    ensemble = options.pop("ensemble", None)
    predictor = CheckpointPredictor(path, device=device, **options)
    if ensemble is None:
        return predictor
    from .temporal_ensemble import TemporalEnsemble
    return TemporalEnsemble(predictor, ensemble)


def set_torch_threads(threads: int) -> None:
    """The threads torch computes policies with in this process. Its results depend on them
    (two threads and one gave other diffusion episodes on one seed): evaluations fix one."""
    import torch
    torch.set_num_threads(threads)
