"""DDPM training noise and DDPM / DDIM / consistency sampling, written out (no `diffusers`
dependency).

Why our own: the maths is ~60 lines, we need only the squared-cosine schedule with epsilon
prediction and sample clipping, and owning it keeps inference free of a large dependency whose
scheduler API changes between releases; the tests check it against closed forms.
"""
from __future__ import annotations

import math

import torch


def squared_cosine_betas(steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """The 'squaredcos_cap_v2' schedule (Nichol & Dhariwal 2021)."""
    def alpha_bar(t):
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
    return torch.tensor([min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), max_beta)
                         for i in range(steps)], dtype=torch.float64)


class NoiseSchedule:
    def __init__(self, train_steps: int = 100, clip_sample: float = 1.0):
        self.train_steps = train_steps
        self.clip = clip_sample
        self.betas = squared_cosine_betas(train_steps)
        self.alphas = 1 - self.betas
        self.alpha_bar = torch.cumprod(self.alphas, 0)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor):
        ab = self.alpha_bar.to(x0.device)[t].to(x0.dtype).view(-1, *[1] * (x0.dim() - 1))
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def _x0(self, x, eps, ab):
        x0 = (x - (1 - ab).sqrt() * eps) / ab.sqrt()
        return x0.clamp(-self.clip, self.clip) if self.clip else x0

    def ddim_step(self, x, eps, ab, ab_prev):
        """Deterministic DDIM (eta = 0) from alpha_bar ``ab`` to ``ab_prev`` (scalars or
        per-sample, broadcast over x): the direction recomputed from the clipped x0."""
        x0 = self._x0(x, eps, ab)
        eps = (x - ab.sqrt() * x0) / (1 - ab).sqrt()
        return ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps

    @torch.no_grad()
    def sample(self, model, shape, cond, generator: torch.Generator | None = None,
               sampler: str = "ddim", steps: int | None = None,
               noise: torch.Tensor | None = None) -> torch.Tensor:
        """model(x, t (B,), cond) -> eps. DDPM uses all train steps; DDIM ``steps`` of them.
        ``noise``: the start (drawn from ``generator`` otherwise)."""
        device = cond.device
        x = noise.to(device) if noise is not None else \
            torch.randn(shape, generator=generator, device="cpu").to(device)
        if sampler == "ddpm":
            timesteps = list(range(self.train_steps - 1, -1, -1))
        elif sampler == "ddim":
            # "Leading" spacing as diffusers: (n-1)*stride .. stride, 0. Starting at T-1
            # instead, where alpha_bar ~ 2e-7, turns the first x0 estimate into clipped noise
            # that deterministic DDIM never recovers from (measured: 1-2 cm off on demos).
            n = max(1, min(steps or 10, self.train_steps))
            stride = self.train_steps // n
            timesteps = [k * stride for k in range(n - 1, -1, -1)]
        else:
            raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {sampler!r}")
        if sampler == "ddim":
            return self._ddim(model, x, timesteps, cond)
        ab_all = self.alpha_bar.to(device)
        for t in timesteps:
            tt = torch.full((shape[0],), t, device=device, dtype=torch.long)
            eps = model(x, tt, cond).float()
            ab = ab_all[t].float()
            # DDPM posterior mean + noise
            x0 = self._x0(x, eps, ab)
            ab_prev = ab_all[t - 1].float() if t > 0 else torch.tensor(1.0, device=device)
            beta = self.betas[t].float().to(device)
            alpha = 1 - beta
            mean = (ab_prev.sqrt() * beta / (1 - ab)) * x0 + \
                (alpha.sqrt() * (1 - ab_prev) / (1 - ab)) * x
            if t > 0:
                var = beta * (1 - ab_prev) / (1 - ab)
                z = torch.randn(shape, generator=generator, device="cpu").to(device)
                x = mean + var.clamp(min=1e-20).sqrt() * z
            else:
                x = mean
        return x

    @torch.no_grad()
    def refine(self, model, x0, t: int, cond, generator: torch.Generator | None = None,
               steps: int = 1):
        """x0 re-noised to step t and denoised by ``steps`` deterministic DDIM passes of the
        noise net ``model`` (t, then evenly down, into 0): SDEdit at low noise, which keeps the
        mode of a chunk that lies near the data (a consistency net's one-pass sample) and
        gives it the noise net's own detail."""
        z = torch.randn(x0.shape, generator=generator, device="cpu").to(x0.device)
        ab = self.alpha_bar.to(x0.device)[t].float()
        x = ab.sqrt() * x0 + (1 - ab).sqrt() * z
        return self._ddim(model, x, [int(round(t * (1 - k / steps))) for k in range(steps)], cond)

    def _ddim(self, model, x, timesteps: list[int], cond) -> torch.Tensor:
        """Deterministic DDIM from x at timesteps[0] through the rest into t = 0 (the last
        step lands on the clipped x0 estimate)."""
        ab_all = self.alpha_bar.to(x.device)
        one = torch.tensor(1.0, device=x.device)
        for i, t in enumerate(timesteps):
            tt = torch.full((x.shape[0],), t, device=x.device, dtype=torch.long)
            eps = model(x, tt, cond).float()
            ab_prev = ab_all[timesteps[i + 1]].float() if i + 1 < len(timesteps) else one
            x = self.ddim_step(x, eps, ab_all[t].float(), ab_prev)
        return x

    def consistency_x0(self, model, x, t: torch.Tensor, cond) -> torch.Tensor:
        """A consistency net's clean chunk from x at steps t (B,): its output read as the
        velocity v, x0 = sqrt(ab) x - sqrt(1 - ab) v (unclipped: training differentiates it).
        Read as noise instead, x0 = (x - sqrt(1 - ab) eps) / sqrt(ab) multiplies the output's
        error by 1 / sqrt(ab), 16 at t = 95: the one-pass map learnt slowly (levers.md)."""
        ab = self.alpha_bar.to(x.device)[t].to(x.dtype).view(-1, *[1] * (x.dim() - 1))
        return ab.sqrt() * x - (1 - ab).sqrt() * model(x, t, cond).to(x.dtype)

    def consistency_steps(self, steps: int, t_max: int) -> list[int]:
        """The diffusion steps of a ``steps``-pass consistency sample: t_max, then evenly
        down towards 0 (each pass after the first re-noises the last clean estimate)."""
        return [int(round(t_max * (1 - k / steps))) for k in range(steps)]

    @torch.no_grad()
    def consistency_sample(self, model, shape, cond, generator: torch.Generator | None,
                           steps: int, t_max: int) -> torch.Tensor:
        """Multistep consistency sampling (Song et al. 2023, Alg. 1): x0 = f(noise, t_max),
        then for each later step x0 = f(noise x0 to t, t); clipped as the samplers above."""
        device = cond.device
        x = torch.randn(shape, generator=generator, device="cpu").to(device)
        ab_all = self.alpha_bar.to(device)
        x0 = None
        for t in self.consistency_steps(steps, t_max):
            if x0 is not None:
                z = torch.randn(shape, generator=generator, device="cpu").to(device)
                ab = ab_all[t].float()
                x = ab.sqrt() * x0 + (1 - ab).sqrt() * z
            tt = torch.full((shape[0],), t, device=device, dtype=torch.long)
            x0 = self.consistency_x0(model, x, tt, cond).float()
            if self.clip:
                x0 = x0.clamp(-self.clip, self.clip)
        return x0
