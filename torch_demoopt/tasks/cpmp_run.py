"""CPMP as the optimiser of the experiment entry point (``experiments/optimize.py method=cpmp``).

`cpmp_optimization` runs the Constrained-ProMP baseline (`torch_demoopt.baselines.cpmp`) on
a task's demonstrations and distance field and wraps its result into the optimiser's
`OptimizationResult`, so that everything after the optimisation (metrics.json with
`compute_metrics`' keys, figures, the ProMP stage of tasks with goals, result.pt read by
`load_result`) runs unchanged, as for method=reps. The fields:

- ``final``: CPMP's adapted ProMP at the T steps (eq. 2.15, with sigma_y).
- ``demos`` and ``initial``: the task's demonstration distribution d (the one method=reps
  is measured against). CPMP itself starts from, and measures its KL against, the demos'
  ProMP d_w, which is not d: ``kl_to_demos`` compares with d, the weight-space
  KL(q_w || d_w) is the history's ``cpmp/kl`` (and `cpmp_record`'s ``kl_weights``).
- ``windows``: the window marginals of ``final`` for the configured ``window.size`` /
  ``window.stride`` (CPMP has no windows; the layout only sets the metrics' S).
- ``status``, ``iterations`` (outer, augmented-Lagrangian iterations), ``seconds``
  (the solve, without the per-iteration monitoring below) from `CPMPResult`;
  ``merge`` = ``MergeInfo("cpmp")``, ``eta`` None.
- ``history``, one value per outer iteration:

  - ``reward/mean``: mean over ``samples`` samples of q_i of the summed per-step reward
    (the task's reward of eq. 3.2, as REPS logs it); ``reward/free_fraction``: the
    fraction of them without any penalised step.
  - ``kl/demos``: KL(q_i || d) over the whole trajectory [nats], as for REPS (its last
    value is metrics.json's ``kl_to_demos``).
  - ``reps/kl_step``: KL(q_i || q_{i-1}) over the whole trajectory [nats] (q_{-1} = d_w
    at the T steps, CPMP's start).
  - ``reps/eta`` = 0 (CPMP has no KL bound per step, so no dual of one),
    ``reps/ess`` = ``samples`` (the monitoring samples are unweighted) and
    ``reps/step_fraction`` = 1 (every inner solve is taken whole): constants, kept so that
    runs of both methods have the same tags.
  - ``cpmp/<key>``: CPMP's own history (`CPMPResult.history`): ``cpmp/kl`` KL(q_w || d_w)
    [nats], ``cpmp/max_violation`` [world units], ``cpmp/max_probability``,
    ``cpmp/rho``, ``cpmp/multiplier_max``, ``cpmp/inner_iterations``.

The monitoring samples come from `generator`; CPMP itself draws none (it is
deterministic), so the seed changes the history's sampled entries and the metrics' samples,
never the result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch
from torch import Tensor

from torch_demoopt.baselines.cpmp import (
    CPMPConfig,
    CPMPResult,
    constrained_promp,
    fit_demos_promp,
    validate,
)
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.merge import MergeInfo
from torch_demoopt.optim.optimize import HISTORY_TAGS, OptimizationResult, WindowConfig
from torch_demoopt.optim.windows import Windows
from torch_demoopt.promp.pipeline import trajectory_gaussian

__all__ = ["MONITOR_SAMPLES", "cpmp_optimization", "cpmp_record"]

# samples of q per outer iteration for the sampled history entries (reward, free fraction)
MONITOR_SAMPLES = 200

Callback = Callable[[int, dict, Tensor], None]


def cpmp_optimization(
    demos: Tensor,
    demo_dist: TrajectoryGaussian,
    reward_fn: Callable[[Tensor], Tensor],
    sdf: Callable[[Tensor], Tensor],
    safety_radius: float,
    config: CPMPConfig | None = None,
    window: WindowConfig | None = None,
    generator: torch.Generator | None = None,
    callback: Callback | None = None,
    progress: bool = False,
    samples: int = MONITOR_SAMPLES,
) -> tuple[OptimizationResult, CPMPResult]:
    """Run CPMP and wrap it as an `OptimizationResult` (module docstring).

    Args:
        demos: (K, T, D) time-normalised demonstrations [world units], those d was fitted to.
        demo_dist: d, mean (T, D), covariance (T*D, T*D).
        reward_fn: (N, T, D) trajectories -> (N, T) per-step rewards (history only).
        sdf: (..., D) -> (...) signed distance [world units], differentiable (CPMP's
            constraint).
        safety_radius: r [world units]: CPMP bounds P(sdf(x_t) - r <= 0) by cpmp.alpha.
        config: CPMP's parameters (default `CPMPConfig()`).
        window: the window layout of ``windows`` (default `WindowConfig()`).
        generator: randomness of the monitoring samples.
        callback: called after every outer iteration with (iteration, the history entries
            of that iteration, (samples, T, D) monitoring samples of q_i), as `optimize`'s.
        progress: show a progress bar.
        samples: monitoring samples per outer iteration, >= 1.
    Returns:
        the `OptimizationResult` and CPMP's own `CPMPResult`.
    Raises:
        UserInputError: bad parameters (``cpmp.<key>``, ``window.*``) or demos that do not
            match d.
    """
    config = CPMPConfig() if config is None else config
    window = WindowConfig() if window is None else window
    validate(config)
    T, D = demo_dist.T, demo_dist.D  # noqa: N806
    if not isinstance(demos, Tensor) or demos.dim() != 3 or tuple(demos.shape[1:]) != (T, D):
        shape = tuple(demos.shape) if isinstance(demos, Tensor) else type(demos).__name__
        raise UserInputError(
            f"demos must be the (K, T={T}, D={D}) demonstrations d was fitted to, got {shape}"
        )
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise UserInputError(f"samples={samples!r} must be an int >= 1")
    windows = Windows.build(T, window.size, window.stride)  # before the solve: a bad layout
    demos = demos.to(demo_dist.mean)

    hist: dict[str, list[float]] = {k: [] for k in HISTORY_TAGS}
    # the KLs in float64 whatever the dtype: d_w at the T steps is nearly singular with few
    # demos (float32 fails its Cholesky on the LASA letters), and they are monitoring only
    f64 = torch.float64
    d64 = demo_dist.to(dtype=f64)
    previous = [trajectory_gaussian(fit_demos_promp(demos.to(f64), config), T)]  # q_{-1}: d_w

    def monitor(iteration: int, stats: dict, q: TrajectoryGaussian) -> None:
        with torch.no_grad():
            x = q.sample(samples, generator)  # (samples, T, D)
            r = reward_fn(x)  # (samples, T)
            q64 = q.to(dtype=f64)
            row = {
                "reward/mean": float(r.sum(-1).mean()),
                "kl/demos": float(q64.kl(d64)),
                "reps/eta": 0.0,
                "reps/ess": float(samples),
                "reps/kl_step": float(q64.kl(previous[0])),
                "reps/step_fraction": 1.0,
                "reward/free_fraction": float((r == 0).all(-1).double().mean()),
                **{f"cpmp/{k}": float(v) for k, v in stats.items()},
            }
        previous[0] = q64
        for k, v in row.items():
            hist.setdefault(k, []).append(v)
        if callback is not None:
            callback(iteration, row, x)

    res = constrained_promp(demos, sdf, config, safety_radius, callback=monitor, progress=progress)
    final = res.distribution
    starts = windows.starts.to(final.mean.device)
    result = OptimizationResult(
        final=final,
        demos=demo_dist,
        initial=demo_dist,
        windows=final.windows(starts, windows.size),
        window_starts=windows.starts,
        history={k: torch.tensor(v, dtype=torch.float64) for k, v in hist.items()},
        status=res.status,
        iterations=res.iterations,
        seconds=res.seconds,
        merge=MergeInfo("cpmp"),
    )
    return result, res


def cpmp_record(res: CPMPResult, safety_radius: float) -> dict:
    """CPMP's own result as plain containers and CPU tensors (result.pt ``extra["cpmp"]``).

    Keys: "config" (`CPMPConfig` as a dict), "safety_radius" [world units], "status",
    "kl_weights" KL(q_w || d_w) [nats], "max_violation" [world units], "probabilities",
    "margins", "multipliers" (T,), "promp" and "demos_promp": {"mu_w" (M,), "sigma_w"
    (M, M), "sigma_y" (D,), "basis" (its state dict)}, weights DoF-major.
    """

    def promp(p) -> dict:
        return {
            "mu_w": p.mu_w.detach().cpu(),
            "sigma_w": p.sigma_w.detach().cpu(),
            "sigma_y": p.sigma_y.detach().cpu(),
            "basis": p.basis.state_dict(),
        }

    return {
        "config": dataclasses.asdict(res.config),
        "safety_radius": float(safety_radius),
        "status": str(res.status),
        "kl_weights": float(res.kl),
        "max_violation": float(res.max_violation),
        "probabilities": res.probabilities.detach().cpu(),
        "margins": res.margins.detach().cpu(),
        "multipliers": res.multipliers.detach().cpu(),
        "promp": promp(res.promp),
        "demos_promp": promp(res.demos_promp),
    }
