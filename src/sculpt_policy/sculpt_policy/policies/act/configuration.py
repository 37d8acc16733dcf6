"""ACT's configuration (the CVAE transformer of Zhao et al. 2023 on the shared point-cloud
latents): the shared parts (policies/configuration.py) and its transformer."""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core.schema import setting

from ..configuration import PolicyConfig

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
