"""What every policy kind's configuration has (the encoder, the points it reads, the chunk,
the conditioning), validated by sculpt_core.schema; each kind adds its own
(policies/<kind>/configuration.py). Saved in every checkpoint's config.json."""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core import schema
from sculpt_core.schema import setting

from ..image_encoder import ImageEncoderConfig
from ..pointbert import EncoderConfig

ACTION_DIM = 6      # x, y, z, yaw, width, stop flag
FIRST_PREVIOUS = ("home", "zeros")
GOAL_ENCODERS = ("shared", "separate")
OBSERVATIONS = ("cloud", "image")
CONSENSUS_PICKS = ("densest", "mode_mean")
RESAMPLES = ("each", "once")      # consensus: each chunk its own point resampling, or one
LATENTS = ("zero", "prior")       # ACT's style latent at inference


class PolicyConfigError(schema.ConfigError):
    """A policy config (a preset's ``policy:`` section, a checkpoint's config.json or a spec's
    options) is malformed; the message names the key."""


@dataclass(frozen=True)
class Sampling:
    """How a checkpoint samples at inference: what its config says, or a spec's options."""

    sampler: str | None = None       # diffusion: ddpm | ddim (None: no denoising)
    steps: int | None = None         # denoising steps run
    consensus: int = 1               # chunks sampled per prediction (the densest executed)
    pick: str = "densest"            # densest | mode_mean
    latent: str = "zero"             # ACT: z = 0 (the paper's) or drawn from the prior
    resample: str = "each"           # consensus: clouds resampled (and encoded) per chunk or once
    refine: int = 0                  # diffusion: the executed chunk re-noised to this step and
    refine_steps: int = 1            # denoised by this many noise-net passes (0: none)
    check_stop: int = 0              # diffusion: a chunk that stops is sampled again with this
    check_steps: int = 0             # consensus by check_steps DDIM steps (0: DDPM, every train
                                     # step), and that answer is executed (check_stop 0: not)

    @property
    def name(self) -> str:
        if not self.sampler:
            return "deterministic"
        refined = f" refine-{self.refine}/{self.refine_steps}" if self.refine else ""
        check = f"ddim-{self.check_steps}" if self.check_steps else "ddpm"
        checked = f" stop checked by {check} x{self.check_stop}" if self.check_stop else ""
        return f"{self.sampler}-{self.steps}{refined}{checked}"


@dataclass(frozen=True)
class PolicyConfig:
    kind = "policy"                  # each kind's class sets its own (not a field)

    name: str = setting("paper", description="the policy's name (logs, checkpoints)")
    encoder: EncoderConfig = setting(default_factory=EncoderConfig,
                                     description="the PointBERT encoder of state and goal")
    num_points: int = setting(2048, minimum=1, description="points sampled from each cloud")
    horizon: int = setting(4, minimum=1, description="grasps per predicted chunk")
    cloud_scale: float = setting(0.1, above=0.0, unit="m", description=(
        "clouds are centred on the state's centroid and divided by this (conditioning.py)"))
    first_previous: str = setting("home", choices=FIRST_PREVIOUS, description=(
        "the previous-action input before the first grasp: the authors' home pose, or zeros "
        "(checkpoints written before this option)"))
    goal_encoder: str = setting("shared", choices=GOAL_ENCODERS, description=(
        "the goal's encoder: the state's PointBERT (the paper's) or one of its own"))
    observation: str = setting("cloud", choices=OBSERVATIONS, description=(
        "what the encoder reads: the cloud (PointBERT, ``encoder``) or the cloud rendered to "
        "an image from a fixed camera (ResNet-18, ``image``: the paper's image baselines)"))
    image: ImageEncoderConfig = setting(default_factory=ImageEncoderConfig, description=(
        "the image observation and its encoder (observation: image)"))

    @property
    def cloud_latent_dim(self) -> int:
        """The encoder's output per cloud (PointBERT's or the image encoder's)."""
        return self.image.latent_dim if self.observation == "image" else self.encoder.latent_dim

    def to_dict(self) -> dict:
        return {**schema.to_dict(self), "kind": self.kind}

    def sampling(self, sampler: str | None = None, steps: int | None = None,
                 consensus: int | None = None, pick: str = "densest",
                 latent: str | None = None, resample: str | None = None,
                 refine: int | None = None, refine_steps: int | None = None,
                 check_stop: int | None = None, check_steps: int | None = None,
                 where: str = "policy") -> Sampling:
        """The inference options with a spec's overrides, validated against this model
        (PolicyConfigError naming ``where``). A kind that decodes one chunk deterministically
        takes none."""
        _no_latent(latent, self.kind, where)
        _no_refine(refine, refine_steps, self.kind, where)
        _no_check_stop(check_stop, check_steps, self.kind, where)
        _check_resample(resample, where)
        if sampler is not None or steps not in (None, 1):      # steps=1: its one pass
            raise PolicyConfigError(f"{where}: the {self.kind} policy has no sampler "
                                    "(sampler/steps apply to diffusion checkpoints)")
        if consensus is not None:
            _check_consensus(consensus, where)
            if consensus > 1:
                raise PolicyConfigError(f"{where}: consensus needs a diffusion checkpoint (the "
                                        f"{self.kind} policy decodes one chunk "
                                        "deterministically)")
        _check_pick(pick, where)
        if pick != "densest":
            raise PolicyConfigError(f"{where}: pick={pick} needs a diffusion checkpoint "
                                    "(consensus)")
        return Sampling()


def _check_consensus(consensus, where: str) -> int:
    if isinstance(consensus, bool) or not isinstance(consensus, int) or consensus < 1:
        raise PolicyConfigError(f"{where}: consensus must be a whole number >= 1, got "
                                f"{consensus!r}")
    return consensus


def _no_refine(refine, refine_steps, kind: str, where: str) -> None:
    if refine not in (None, 0) or refine_steps is not None:
        raise PolicyConfigError(f"{where}: refine applies to diffusion checkpoints (the {kind} "
                                "policy has no noise net)")


def _no_check_stop(check_stop, check_steps, kind: str, where: str) -> None:
    if check_stop not in (None, 0) or check_steps is not None:
        raise PolicyConfigError(f"{where}: check_stop applies to diffusion checkpoints (the "
                                f"{kind} policy has no DDPM sampler)")


def _no_latent(latent, kind: str, where: str) -> None:
    if latent is not None:
        raise PolicyConfigError(f"{where}: latent applies to ACT checkpoints (the {kind} "
                                "policy has no style latent)")


def _check_resample(resample, where: str, default: str = "each") -> str:
    if resample is None:
        return default
    if resample not in RESAMPLES:
        raise PolicyConfigError(f"{where}: resample must be one of {RESAMPLES}, got "
                                f"{resample!r}")
    return resample


def _check_pick(pick, where: str) -> str:
    if pick not in CONSENSUS_PICKS:
        raise PolicyConfigError(f"{where}: pick must be one of {CONSENSUS_PICKS}, got {pick!r}")
    return pick
