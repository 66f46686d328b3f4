"""The 1-D example of seed section 4.2 (Fig. 4.2): obstacle avoidance, then ProMP conditioning.

    python experiments/promp_1d.py
    python experiments/promp_1d.py 'obstacles=[[0.5, 1.0, 0.12]]' 'via_points=[[0.8, 0.9]]'

Smooth 1-D demonstrations (`demos.synthetic.smooth_1d`, a bump over the phase) meet an
obstacle they never saw: a disc in the (phase, y) plane, ``[phase, y, radius]``. Each
panel of the figure is one obstacle: the demos' ProMP (blue), the ProMP of the
distribution optimised around the obstacle (red, modified REPS over sliding windows, the
per-step reward of eq. 3.2 with the distance to the disc), and that optimised ProMP
conditioned on each via point ``[phase, y]`` (black crosses; shades of green) with eqs.
2.16-2.19. The obstacle enters only through the optimisation; conditioning keeps avoiding
it wherever the via point leaves room.

The obstacle depends on time, so the reward needs whole trajectories: the coupled windows
(``window.coupled=true``, the default) give it them.

Writes into the Hydra run directory (outputs/<date>/<time>/): ``promp_1d.png`` and
``metrics.json`` (per panel: collision-free rate of 1000 samples of the demos', the
optimised and every conditioned ProMP, and each conditioned mean's error at its via point).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from torch_demoopt.distributions.fit import Regularization
from torch_demoopt.optim.optimize import MergeConfig, OptimizerConfig, WindowConfig
from torch_demoopt.promp.pipeline import ProMPConfig

log = logging.getLogger(__name__)


@dataclass
class Promp1DConfig:
    """seed: of the demos, the optimisation and the samples. demos: K. points: T.
    obstacles: one panel per disc [phase, y, radius]. via_points: [phase, y], each one a
    separate conditioning. safety_radius: eps_dist of eq. 3.2. obstacle_weight: reward
    weight. samples: samples drawn per ProMP for the figure. The remaining groups are those
    of experiments/optimize.py."""

    seed: int = 0
    demos: int = 10
    points: int = 41
    obstacles: list[Any] = field(default_factory=lambda: [[0.5, 1.0, 0.12], [0.3, 0.75, 0.1]])
    via_points: list[Any] = field(default_factory=lambda: [[0.8, 0.9], [1.0, 0.3]])
    safety_radius: float = 0.03
    obstacle_weight: float = 100.0
    samples: int = 15
    regularization: Regularization = field(default_factory=Regularization)
    # B = 10 rather than the default 1: with this toy's reward scale, B = 1 buys the last
    # collisions with large deviations far from the obstacle (the start moves by several
    # demo standard deviations); B = 10 keeps start and end with the demonstrations.
    optimizer: OptimizerConfig = field(default_factory=lambda: OptimizerConfig(B=10.0))
    window: WindowConfig = field(default_factory=WindowConfig)
    merge: MergeConfig = field(default_factory=MergeConfig)
    promp: ProMPConfig = field(default_factory=lambda: ProMPConfig(observation_std=0.01))


ConfigStore.instance().store(name="promp_1d", node=Promp1DConfig)


def disc_reward(center, radius: float, safety_radius: float, weight: float, T: int):  # noqa: N803
    """Per-step reward of eq. 3.2 for a disc in the (phase, y) plane; (N, T, 1) -> (N, T)."""
    import torch

    from torch_demoopt.costs.obstacle import ObstacleReward
    from torch_demoopt.errors import UserInputError
    from torch_demoopt.scene import Sphere

    disc = Sphere(tuple(center), radius)

    def sdf(x):
        if x.shape[-2] != T:
            raise UserInputError(
                "the 1-D obstacle depends on time and needs whole trajectories; use "
                "window.coupled=true"
            )
        z = torch.linspace(0.0, 1.0, T, dtype=x.dtype, device=x.device)
        pts = torch.stack([z.expand(x.shape[:-1]), x[..., 0]], dim=-1)  # (..., T, 2)
        return disc.sdf(pts)

    reward = ObstacleReward(sdf, safety_radius, weight)
    reward.pointwise = False  # the phase is the step index: whole trajectories only
    return sdf, reward


def run(cfg: Promp1DConfig, out: Path) -> dict:
    import torch

    from torch_demoopt.costs.obstacle import collision_free
    from torch_demoopt.demos import smooth_1d
    from torch_demoopt.distributions.fit import fit_trajectory_gaussian
    from torch_demoopt.errors import UserInputError
    from torch_demoopt.io import write_json
    from torch_demoopt.optim.optimize import optimize
    from torch_demoopt.promp.pipeline import promp_from_distribution, trajectory_gaussian
    from torch_demoopt.viz.figures import _band, _figure, save_figures

    torch.set_num_threads(1)
    if not cfg.obstacles:
        raise UserInputError("obstacles must list at least one disc [phase, y, radius].")
    demos = smooth_1d(cfg.demos, cfg.points, torch.Generator().manual_seed(cfg.seed))
    d = fit_trajectory_gaussian(demos.positions, cfg.regularization)
    T = cfg.points  # noqa: N806
    demo_promp = promp_from_distribution(d, cfg.promp)
    demo_traj = trajectory_gaussian(demo_promp, T)
    fig, axes = _figure(1, len(cfg.obstacles), size=(5.5 * len(cfg.obstacles), 4.2))
    greens = ("tab:green", "darkgreen", "olive", "lime")
    metrics: dict = {}
    for i, ob in enumerate(cfg.obstacles):
        if len(ob) != 3:
            raise UserInputError(f"obstacles[{i}]={list(ob)} must be [phase, y, radius].")
        sdf, reward = disc_reward(ob[:2], float(ob[2]), cfg.safety_radius, cfg.obstacle_weight, T)
        res = optimize(
            d,
            reward,
            cfg.optimizer,
            cfg.window,
            cfg.merge,
            generator=torch.Generator().manual_seed(cfg.seed + 1),
        )
        opt = promp_from_distribution(res.final, cfg.promp)
        g = torch.Generator().manual_seed(cfg.seed + 2)
        entry = {
            "obstacle": list(ob),
            "collision_free_demos": float(
                collision_free(demo_traj.sample(1000, g), sdf).double().mean()
            ),
            "collision_free_optimised": float(
                collision_free(trajectory_gaussian(opt, T).sample(1000, g), sdf).double().mean()
            ),
            "status": res.status,
            "conditioned": [],
        }
        ax = axes[0, i]
        gauss = {
            "demos ProMP": (demo_traj, "tab:blue"),
            "optimised ProMP": (trajectory_gaussian(opt, T), "tab:red"),
        }
        for label, (tg, color) in gauss.items():
            _band(ax, tg, 0, label, color, alpha=0.2)
        for j, (z_v, y_v) in enumerate(cfg.via_points):
            cond = opt.condition(
                float(z_v),
                torch.tensor([float(y_v)], dtype=torch.float64),
                sigma_obs=cfg.promp.observation_std**2,
            )
            ct = trajectory_gaussian(cond, T)
            x = ct.sample(1000, g)
            mean_v = float(cond.marginals(torch.tensor([float(z_v)], dtype=torch.float64))[0][0, 0])
            entry["conditioned"].append(
                {
                    "via_point": [float(z_v), float(y_v)],
                    "collision_free": float(collision_free(x, sdf).double().mean()),
                    "via_point_error": abs(mean_v - float(y_v)),
                }
            )
            color = greens[j % len(greens)]
            for k in range(cfg.samples):
                ax.plot(range(T), x[k, :, 0].numpy(), color=color, lw=0.6, alpha=0.4)
            ax.plot(
                range(T), ct.mean[:, 0].numpy(), color=color, lw=1.8, label=f"conditioned {j + 1}"
            )
            ax.plot([float(z_v) * (T - 1)], [float(y_v)], "kx", ms=9, mew=2)
        from matplotlib.patches import Ellipse

        # the disc lives in (phase, y); the x axis shows time steps = phase * (T - 1)
        for r, kw in (
            (ob[2], {"color": "0.3", "alpha": 0.6}),
            (ob[2] + cfg.safety_radius, {"fill": False, "ls": "--", "color": "0.3"}),
        ):
            ax.add_patch(Ellipse((ob[0] * (T - 1), ob[1]), 2 * r * (T - 1), 2 * r, **kw))
        ax.set_title(f"({chr(97 + i)}) obstacle at phase {ob[0]}, y = {ob[1]}")
        ax.set_xlabel("time step")
        ax.set_ylabel("y [a.u.]")
        ax.legend(fontsize="x-small")
        metrics[f"panel_{chr(97 + i)}"] = entry
        log.info("panel %s: %s", chr(97 + i), json.dumps(entry))
    save_figures(out, {"promp_1d": fig})
    write_json(out / "metrics.json", metrics)
    return metrics


@hydra.main(config_path=None, config_name="promp_1d", version_base="1.3")
def main(cfg) -> None:
    out = Path(HydraConfig.get().runtime.output_dir)
    run(OmegaConf.to_object(cfg), out)
    log.info("wrote %s", out / "promp_1d.png")


if __name__ == "__main__":
    main()
