"""The policy's configuration (architecture, sampler, the points it reads), as saved in
every checkpoint's config.json. ``kind`` picks the model: the diffusion policy or ACT."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .pointbert import EncoderConfig

ACTION_DIM = 6      # x, y, z, yaw, width, stop flag
FIRST_PREVIOUS = ("home", "zeros")
GOAL_ENCODERS = ("shared", "separate")
# What a checkpoint's config.json means when it lacks a key added later: the behaviour it was
# trained with, not today's default.
CHECKPOINT_DEFAULTS = {"first_previous": "zeros", "act_cvae_input": "observation"}
ACT_CVAE_INPUTS = ("actions", "observation")


@dataclass
class PolicyConfig:
    name: str = "paper"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    num_points: int = 2048
    horizon: int = 4
    down_dims: list = field(default_factory=lambda: [256, 512, 1024])
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 256
    train_steps: int = 100
    sampler: str = "ddim"
    inference_steps: int = 8
    # Chunks sampled per prediction, the one in the densest mode executed (diffusion only;
    # checkpoint_predictor.py). 1 is the paper's one sample and what checkpoints written
    # before this option do; compact.yaml ships 8 (docs/eval/levers.md, stop 23).
    consensus: int = 1
    cloud_scale: float = 0.1
    kind: str = "diffusion"          # diffusion | act (the ACT baseline, sculpt_policy.act)
    act_dim: int = 128
    act_layers: int = 2
    act_heads: int = 4
    act_latent: int = 32
    act_kl_weight: float = 10.0
    # What ACT's CVAE encoder (training only) reads besides the demonstrated chunk: "actions",
    # the original ACT's (the previous action, its proprioception, and no camera features), or
    # "observation" (also the state and goal latents; checkpoints before this option; act.py).
    act_cvae_input: str = "actions"
    # The previous-action input when there is no previous grasp (the first step): "home" is
    # the authors' (their home pose, normalised, stop flag -1; conditioning.py); "zeros" is
    # what checkpoints written before this option used (mid-range, flag 0).
    first_previous: str = "home"
    # The goal cloud's encoder: "shared" (the paper's: the state's PointBERT) or "separate" (a
    # PointBERT of its own, trained only to tell goals apart; conditioning.py).
    goal_encoder: str = "shared"

    def __post_init__(self):
        if isinstance(self.consensus, bool) or not isinstance(self.consensus, int) \
                or self.consensus < 1:
            raise ValueError(f"policy config consensus must be a whole number >= 1, got "
                             f"{self.consensus!r}")
        if self.consensus > 1 and self.kind != "diffusion":
            raise ValueError(f"policy config consensus={self.consensus} needs kind diffusion "
                             f"(the {self.kind} policy decodes one chunk deterministically)")
        if self.act_cvae_input not in ACT_CVAE_INPUTS:
            raise ValueError(f"policy config act_cvae_input must be one of {ACT_CVAE_INPUTS}, "
                             f"got {self.act_cvae_input!r}")
        if self.goal_encoder not in GOAL_ENCODERS:
            raise ValueError(f"policy config goal_encoder must be one of {GOAL_ENCODERS}, "
                             f"got {self.goal_encoder!r}")
        if self.first_previous not in FIRST_PREVIOUS:
            raise ValueError(f"policy config first_previous must be one of {FIRST_PREVIOUS}, "
                             f"got {self.first_previous!r}")

    @classmethod
    def from_dict(cls, d: dict, missing: dict | None = None) -> "PolicyConfig":
        """``missing``: values for keys ``d`` lacks (CHECKPOINT_DEFAULTS for saved configs)."""
        d = {**(missing or {}), **d}
        enc = EncoderConfig(**d.pop("encoder", {}))
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown policy config keys: {sorted(unknown)}")
        return cls(encoder=enc, **d)

    def to_dict(self) -> dict:
        return asdict(self)
