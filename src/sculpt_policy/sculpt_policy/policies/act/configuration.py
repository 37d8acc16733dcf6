"""ACT's configuration (the CVAE transformer of Zhao et al. 2023 on the shared point-cloud
latents): the shared parts (policies/configuration.py) and its transformer."""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core.schema import setting

from ..configuration import (LATENTS, PolicyConfig, PolicyConfigError, Sampling,
                             _check_consensus, _check_pick, _check_resample, _no_check_stop,
                             _no_refine)

CVAE_INPUTS = ("actions", "observation")


@dataclass(frozen=True)
class ACTConfig(PolicyConfig):
    kind = "act"

    dim_model: int = setting(128, minimum=1, description="transformer width")
    layers: int = setting(2, minimum=1, description="encoder and decoder layers each")
    heads: int = setting(4, minimum=1, description="attention heads")
    latent_dim: int = setting(32, minimum=1, description="the CVAE's style latent")
    kl_weight: float = setting(10.0, minimum=0.0, description="KL term's weight in the loss")
    cvae_input: str = setting("actions", choices=CVAE_INPUTS, description=(
        "what the CVAE encoder (training only) reads besides the demonstrated chunk: the "
        "previous action (the original ACT's) or also the cloud latents (observation: "
        "checkpoints written before this option)"))

    def sampling(self, sampler: str | None = None, steps: int | None = None,
                 consensus: int | None = None, pick: str = "densest",
                 latent: str | None = None, resample: str | None = None,
                 refine: int | None = None, refine_steps: int | None = None,
                 check_stop: int | None = None, check_steps: int | None = None,
                 where: str = "policy") -> Sampling:
        """One deterministic decode with z = 0 (the paper's ACT), or ``latent=prior``: z drawn
        from the CVAE's prior N(0, I), one per chunk, so ``consensus=K`` decodes K styles and
        executes the densest (as the diffusion policy picks among its samples)."""
        _no_refine(refine, refine_steps, self.kind, where)
        _no_check_stop(check_stop, check_steps, self.kind, where)
        if sampler is not None or steps not in (None, 1):      # steps=1: its one pass
            raise PolicyConfigError(f"{where}: the act policy has no sampler (sampler/steps "
                                    "apply to diffusion checkpoints)")
        latent = latent or "zero"
        if latent not in LATENTS:
            raise PolicyConfigError(f"{where}: latent must be one of {LATENTS}, got {latent!r}")
        k = 1 if consensus is None else _check_consensus(consensus, where)
        if k > 1 and latent != "prior":
            raise PolicyConfigError(f"{where}: consensus={k} needs latent=prior (with z = 0 "
                                    "every chunk is the same decode)")
        if _check_pick(pick, where) != "densest" and k == 1:
            raise PolicyConfigError(f"{where}: pick={pick} needs consensus=K (and latent=prior)")
        return Sampling(None, None, k, pick, latent, _check_resample(resample, where))
