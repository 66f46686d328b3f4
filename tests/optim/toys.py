"""Toy problems shared by the optimiser tests: smooth 2-D demos and a circle reward."""

import torch

from torch_demoopt.distributions.fit import fit_trajectory_gaussian

DT = torch.float64


def toy_demos(T: int, K: int = 6, spread: float = 1.0, seed: int = 0):  # noqa: N803
    """d of K smooth 2-D demos (T, 2): a sine arc with per-demo bumps and a little noise."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, T, dtype=DT)
    base = torch.stack([10 * t, 5 * torch.sin(torch.pi * t)], -1)  # (T, 2)
    k = torch.randn(K, 1, 2, generator=g, dtype=DT)
    bump = torch.sin(torch.pi * t)[None, :, None]
    x = base + spread * k * bump + 0.05 * torch.randn(K, T, 2, generator=g, dtype=DT)
    return fit_trajectory_gaussian(x)


def circle_reward(center, radius=0.4, eps=0.3, weight=100.0):
    """Per-step hinge reward of eq. 3.2 for a circle: (N, T, 2) -> (N, T)."""
    c = torch.as_tensor(center, dtype=DT)

    def reward(x):
        dist = (x - c).norm(dim=-1) - radius
        return -weight * torch.clamp(eps - dist, min=0) / eps

    return reward
