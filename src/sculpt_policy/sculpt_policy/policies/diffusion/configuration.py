"""The diffusion policy's configuration: the shared parts (policies/configuration.py), the
conditional U-Net and the denoising schedule and sampler (and the consistency net distilled
from it, sculpt_policy.distill)."""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core.schema import IntList, setting

from ..configuration import (RESAMPLES, PolicyConfig, PolicyConfigError, Sampling,
                             _check_consensus, _check_pick, _check_resample, _no_latent)

SAMPLERS = ("ddpm", "ddim", "consistency")


@dataclass(frozen=True)
class DiffusionConfig(PolicyConfig):
    kind = "diffusion"

    down_dims: IntList = setting(default_factory=lambda: [256, 512, 1024],
                                 description="U-Net channels per level")
    kernel_size: int = setting(5, minimum=1, description="U-Net convolution kernel")
    n_groups: int = setting(8, minimum=1, description="GroupNorm groups")
    step_embed_dim: int = setting(256, minimum=2, description="diffusion-step embedding")
    train_steps: int = setting(100, minimum=1, description="DDPM training steps (squared "
                               "cosine schedule, epsilon prediction)")
    sampler: str = setting("ddim", choices=SAMPLERS, description=(
        "inference sampler: ddpm (all train steps, the paper's), ddim (inference_steps) or "
        "consistency (inference_steps passes of the distilled consistency net)"))
    inference_steps: int = setting(8, minimum=1, description="ddim or consistency steps")
    consistency: bool = setting(False, description=(
        "the checkpoint holds a consistency net distilled from its noise net (sculpt-distill)"))
    consistency_t_max: int = setting(95, minimum=1, description=(
        "the diffusion step a consistency sample starts from (pure noise stands for it)"))
    consensus: int = setting(1, minimum=1, description=(
        "chunks sampled per prediction in one batch, the one in the densest mode executed "
        "(1: the paper's one sample)"))
    consensus_resample: str = setting("each", choices=RESAMPLES, description=(
        "consensus: each chunk conditioned on its own resampling of the clouds (each: K "
        "encodings) or all on one (once: one encoding, the chunks differ in their noise)"))
    refine: int = setting(0, minimum=0, description=(
        "the executed chunk re-noised to this diffusion step and denoised by refine_steps "
        "DDIM passes of the noise net (0: executed as sampled); applies to the default "
        "sampler and steps, a spec that sets sampler or steps refines only with its own "
        "refine=T"))
    refine_steps: int = setting(1, minimum=1, description="noise-net passes of refine")
    check_stop: int = setting(0, minimum=0, description=(
        "a chunk that stops (the done token) is sampled again with this consensus by the "
        "noise net (check_steps) and that answer executed (0: not checked); applies to the "
        "default sampler and steps, as refine does"))
    check_steps: int = setting(0, minimum=0, description=(
        "check_stop's DDIM steps (0: DDPM over every train step)"))

    def check(self, key: str) -> None:
        if self.inference_steps > self.train_steps:
            raise PolicyConfigError(f"{key}.inference_steps: at most train_steps "
                                    f"({self.train_steps}), got {self.inference_steps}")
        if self.consistency and self.consistency_t_max >= self.train_steps:
            raise PolicyConfigError(f"{key}.consistency_t_max: below train_steps "
                                    f"({self.train_steps}), got {self.consistency_t_max}")
        if self.sampler == "consistency" and not self.consistency:
            raise PolicyConfigError(f"{key}.sampler: consistency needs a distilled "
                                    "consistency net (consistency: true, sculpt-distill)")
        if self.refine >= self.train_steps:
            raise PolicyConfigError(f"{key}.refine: below train_steps ({self.train_steps}), "
                                    f"got {self.refine}")
        if self.check_steps > self.train_steps:
            raise PolicyConfigError(f"{key}.check_steps: at most train_steps "
                                    f"({self.train_steps}), got {self.check_steps}")
        if self.refine_steps > max(1, self.refine):
            raise PolicyConfigError(f"{key}.refine_steps: at most refine ({self.refine}), got "
                                    f"{self.refine_steps}")

    def sampling(self, sampler: str | None = None, steps: int | None = None,
                 consensus: int | None = None, pick: str = "densest",
                 latent: str | None = None, resample: str | None = None,
                 refine: int | None = None, refine_steps: int | None = None,
                 check_stop: int | None = None, check_steps: int | None = None,
                 where: str = "policy") -> Sampling:
        _no_latent(latent, self.kind, where)
        own = sampler is None and steps is None     # the config's refine: its sampler's
        if refine is None:
            refine = self.refine if own else 0
        elif isinstance(refine, bool) or not isinstance(refine, int) \
                or not 0 <= refine < self.train_steps:
            raise PolicyConfigError(f"{where}: refine must be a diffusion step 0 .. "
                                    f"{self.train_steps - 1}, got {refine!r}")
        if refine_steps is None:
            refine_steps = self.refine_steps if own and refine == self.refine else 1
        elif isinstance(refine_steps, bool) or not isinstance(refine_steps, int) \
                or not 1 <= refine_steps <= max(1, refine):
            raise PolicyConfigError(f"{where}: refine_steps must be 1 .. refine ({refine}), "
                                    f"got {refine_steps!r}")
        if check_stop is None:
            check_stop = self.check_stop if own else 0
        elif isinstance(check_stop, bool) or not isinstance(check_stop, int) or check_stop < 0:
            raise PolicyConfigError(f"{where}: check_stop must be a consensus >= 0 (0: not "
                                    f"checked), got {check_stop!r}")
        if check_steps is None:
            check_steps = self.check_steps if own else 0
        elif isinstance(check_steps, bool) or not isinstance(check_steps, int) \
                or not 0 <= check_steps <= self.train_steps:
            raise PolicyConfigError(f"{where}: check_steps must be 0 (DDPM) .. "
                                    f"{self.train_steps}, got {check_steps!r}")
        if check_steps == self.train_steps:
            check_steps = 0                 # every step: DDPM's chain
        if sampler is not None and sampler not in SAMPLERS:
            raise PolicyConfigError(f"{where}: sampler must be one of {SAMPLERS}, got "
                                    f"{sampler!r}")
        if sampler == "consistency" and not self.consistency:
            raise PolicyConfigError(f"{where}: sampler=consistency needs a checkpoint with a "
                                    "distilled consistency net (sculpt-distill)")
        effective = sampler or self.sampler
        if sampler is None and effective == "ddpm" and steps is not None \
                and steps != self.train_steps:
            effective = "ddim"      # steps=K on a DDPM checkpoint: K DDIM steps (1: one pass)
        if steps is not None:
            if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
                raise PolicyConfigError(f"{where}: steps must be a whole number >= 1, got "
                                        f"{steps!r}")
            if effective == "ddpm" and steps != self.train_steps:
                raise PolicyConfigError(f"{where}: ddpm runs all {self.train_steps} train "
                                        f"steps; steps={steps} needs sampler=ddim")
            if effective in ("ddim", "consistency") and steps > self.train_steps:
                raise PolicyConfigError(f"{where}: {effective} steps={steps} exceeds the "
                                        f"model's {self.train_steps} train steps")
        run = self.train_steps if effective == "ddpm" else (steps or self.inference_steps)
        k = self.consensus if consensus is None else _check_consensus(consensus, where)
        return Sampling(effective, run, k, _check_pick(pick, where),
                        resample=_check_resample(resample, where, self.consensus_resample),
                        refine=refine, refine_steps=refine_steps, check_stop=check_stop,
                        check_steps=check_steps if check_stop else 0)
