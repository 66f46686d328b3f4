"""The optimisation loop: modified REPS over sliding windows (seed sections 3.1.2-3.1.3).

`optimize` knows nothing of scenes, robots or logging: it receives the demonstration
distribution, a per-step reward callable and an optional per-iteration callback.

Two ways to run the windows (``WindowConfig.coupled``):

* **coupled** (default, ours). One global Gaussian q. Every iteration draws N whole
  trajectories from q, gives each window its own reward (the sum of the per-step rewards
  over its steps), its own dual, eta and update (all windows as one batched step), couples
  the windows' weights per obstacle encounter (`optim.coupling`: shared weights, one side
  of the obstacle), and re-assembles the W updated windows into one global Gaussian by a
  consensus step (``WindowConfig.consensus``): by default (``"average"``) the averaging of
  eq. 3.25, repaired to the nearest positive definite matrix; ``"global"`` instead takes
  one update of the global Gaussian in information form from the windows' duals, capped
  towards d by ``amax`` near obstacles (`optim.consensus`: it keeps the demos'
  correlations; the configs use it in joint space, `config.schema.check_choices` says why
  not in task space).
  Every iteration therefore optimises the very distribution it samples from, and
  the windows cannot drift apart. Measured on LASA heee (window 11, obstacle on the demo
  mean): re-assembling with the Gauss-Markov ``chain`` instead amplifies the remaining
  small disagreements through its regressions (collision-free 0.29 against 0.997).
* **independent** (the seed's pseudo code). Every window has its own policy and samples and
  is optimised on its own; the windows are merged once at the end with ``merge.kind``.

In both modes ``merge.kind`` builds the returned distribution from the final windows.

**Warm start** (ours; the seed's "dynamic obstacles" future work, `optim.warm_start`):
``init`` and ``eta_init`` continue from a previous result, and ``reoptimize`` names the
windows to optimise; the others are *kept*: their step is replaced by their initial
distribution in every consensus, so they act as boundary conditions, and a kept window
that shares no step with a re-optimised one is returned exactly as it came in. (An
iteration in which no rollout is penalised anywhere still takes the exact global step
towards d described below, which moves every window: per window, the interpolations
would lose the demos' correlations, measured: KL to d rising from 3800 to 5500 over 10
updates after an obstacle left.) A
``time_budget`` stops the loop early (status ``"time_budget"``) and returns the
distribution whose rollouts scored best, as for an infeasible run.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor
from tqdm.auto import tqdm

from torch_demoopt.distributions.fit import uncorrelated_start
from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.optim.consensus import GlobalConsensus
from torch_demoopt.optim.coupling import shared_weights
from torch_demoopt.optim.deformation import optimize_deformation
from torch_demoopt.optim.history import (
    HISTORY_TAGS,
    check_reward,
    converged,
    record_iteration,
)
from torch_demoopt.optim.merge import MERGES, MergeInfo, average_merge, chain_merge, merge_windows
from torch_demoopt.optim.reps import DemoTarget, reps_step
from torch_demoopt.optim.windows import Windows

# per-step rewards: trajectories (N, T', D) -> (N, T'); must be pointwise in time
RewardFn = Callable[[Tensor], Tensor]
Callback = Callable[[int, dict, Tensor], None]


@dataclass
class OptimizerConfig:
    """Parameters of the modified REPS (names are the Hydra keys `optimizer.*`).

    B: weight of KL(p || d) against the reward (seed eq. 3.3).
    epsilon: bound on KL(p || q) per window and iteration [nats] (policy=deformation: a
        step that moves n time steps is bounded by epsilon * max(1, n / S)).
    samples: rollouts per iteration (N); policy=deformation: the update fits up to N of
        the rollouts with a penalty and up to N of those without (module optim.deformation).
    rollouts: policy=deformation: rollouts whose reward is evaluated per iteration (>= N).
    iterations: iteration cap.
    zeta: exploration added to diag(Sigma_D) at the start, relative to the data variance.
    tol: the run counts as converged when the mean expected reward and the mean KL to the
        demos over the last `patience` iterations both differ from the block before by at
        most this fraction (of their size, floor 1); with policy=deformation also when
        they differ by at most two standard errors of their noise; 0: never converged.
    patience: block length for the convergence test (policy=deformation: also the number
        of last iterates averaged). The seed's algorithm as the gaussian policy runs it is
        the Hydra preset ``optimizer=gaussian`` (B = 1).
    zeta: gaussian policy only (the deformation starts at d itself).
    policy: "deformation" (the default: q is a smooth deformation of d and the seed's
        problem 3.3 is solved inside that family, `optim.deformation`) or "gaussian" (a
        full trajectory Gaussian per window, the seed's weighted ML update, eqs. 3.21-3.23,
        with the coupled or independent windows and merges below).
    """

    B: float = 0.05
    epsilon: float = 2.0
    samples: int = 200
    rollouts: int = 1000
    iterations: int = 100
    zeta: float = 0.1
    tol: float = 1e-3
    patience: int = 10
    policy: str = "deformation"


POLICIES = ("gaussian", "deformation")
CONSENSUS = ("average", "global")


@dataclass
class WindowConfig:
    """size: points (11) or fraction of T ("3/15"); stride: steps between window starts;
    coupled: optimise all windows on shared samples of one global policy (ours) or
    independently (the seed);
    consensus (coupled only): how the window updates become the next global policy,
    "average" (eq. 3.25 + nearest-PD repair) or "global" (`optim.consensus`);
    amax: with "global", the largest a = B / (B + eta) a window that sees a penalty takes
    towards d per iteration, in (0, 1] (1: no cap)."""

    size: str = "11"
    stride: int = 1
    coupled: bool = True
    consensus: str = "average"
    amax: float = 0.01


@dataclass
class MergeConfig:
    """kind: "chain" (ours), "average" (eq. 3.25) or "blend" (seed pseudo code).
    samples / mismatch: used by "blend": samples per window, and the largest L1 mismatch of
    a matched pair of overlapping pieces, in multiples of the mean mismatch, that blends."""

    kind: str = "chain"
    samples: int = 1000
    mismatch: float = 3.0


@dataclass
class OptimizationResult:
    """What `optimize` returns.

    final: merged optimised distribution, mean (T, D), covariance (T*D, T*D).
    demos: the demonstration distribution d it was optimised against.
    initial: the starting policy.
    windows: the final window distributions, batch (W,).
    history: per-iteration tensors (iterations,), keyed by TensorBoard tag.
    status: "converged", "max_iterations", "time_budget" (stopped by `time_budget`; the
        distribution whose rollouts scored the highest mean reward is returned), "stopped"
        (`optimize`'s ``stop`` said so: that iteration's distribution is returned),
        "unchanged" (a warm start with no window to re-optimise: `final` is `init`), or
        "infeasible" when not one rollout of the last
        `patience` iterations was free of penalties (meaningful for penalty rewards such as
        the obstacle hinge of eq. 3.2, whose rewards are zero where nothing is violated);
        an infeasible run returns the distribution whose rollouts scored the highest mean
        reward, not the last one.
    """

    final: TrajectoryGaussian
    demos: TrajectoryGaussian
    initial: TrajectoryGaussian
    windows: TrajectoryGaussian
    window_starts: Tensor
    history: dict[str, Tensor]
    status: str
    iterations: int
    seconds: float
    merge: MergeInfo
    eta: Tensor = field(repr=False, default=None)
    reoptimized: Tensor = field(repr=False, default=None)  # (W,) bool, windows optimised

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def __repr__(self) -> str:  # the dataclass one prints every tensor (tens of kB)
        return (
            f"OptimizationResult(status={self.status!r}, iterations={self.iterations}, "
            f"seconds={self.seconds:.3f}, T={self.final.T}, D={self.final.D}, "
            f"windows={self.windows.mean.shape[0]}x{self.windows.T}, merge={self.merge.kind!r})"
        )


def validate(
    config: OptimizerConfig, window: WindowConfig, merge: MergeConfig, T: int, D: int
) -> Windows:  # noqa: N803
    """Check every parameter against the problem; return the window layout."""
    if not (isinstance(config.B, (int, float)) and math.isfinite(config.B) and config.B >= 0):
        raise UserInputError(f"optimizer.B={config.B!r} must be a finite number >= 0")
    if not (math.isfinite(config.epsilon) and config.epsilon > 0):
        raise UserInputError(f"optimizer.epsilon={config.epsilon} must be > 0 (a KL bound in nats)")
    if config.iterations < 1:
        raise UserInputError(f"optimizer.iterations={config.iterations} must be >= 1")
    if config.patience < 1 or not (math.isfinite(config.tol) and config.tol >= 0):
        raise UserInputError(
            f"optimizer.patience={config.patience} must be >= 1 and optimizer.tol={config.tol} "
            "a finite number >= 0 (0: never converged, run all iterations)"
        )
    if config.policy not in POLICIES:
        raise UserInputError(
            f"optimizer.policy={config.policy!r} is unknown; choose one of {list(POLICIES)}"
        )
    windows = Windows.build(T, window.size, window.stride)
    if window.consensus == "auto":
        raise UserInputError(
            "window.consensus=auto is resolved from the experiment's space by "
            "torch_demoopt.config.check_choices (the entry points call it); pass 'average' "
            "or 'global' to optimize()"
        )
    if window.consensus not in CONSENSUS:
        raise UserInputError(
            f"window.consensus={window.consensus!r} is unknown; choose one of {list(CONSENSUS)}"
        )
    if window.consensus == "global" and not window.coupled:
        raise UserInputError(
            "window.consensus='global' needs window.coupled=true: independent windows are "
            "merged once at the end (merge.kind) and have no consensus step"
        )
    amax = window.amax
    if not (
        isinstance(amax, (int, float))
        and not isinstance(amax, bool)
        and math.isfinite(amax)
        and 0.0 < amax <= 1.0
    ):
        raise UserInputError(
            f"window.amax={amax!r} must be a number in (0, 1]: the largest exponent "
            f"B / (B + eta) towards the demonstrations that a window seeing a penalty takes "
            f"per iteration with window.consensus=global (default 0.01; 1: no cap)"
        )
    dim = windows.size * D
    if config.policy == "deformation" and not window.coupled:
        raise UserInputError(
            "window.coupled=false (the seed's independent windows, merged by merge.kind) is "
            "a setting of the full-Gaussian policy: add optimizer.policy=gaussian (the seed "
            "itself: optimizer.policy=gaussian optimizer.B=1 window.coupled=false)"
        )
    if config.policy == "deformation" and config.samples < 2:
        raise UserInputError(f"optimizer.samples={config.samples} must be >= 2")
    if config.policy == "deformation" and config.rollouts < config.samples:
        raise UserInputError(
            f"optimizer.rollouts={config.rollouts} must be >= optimizer.samples="
            f"{config.samples} (the rollouts evaluated per iteration, of which the update "
            "fits up to `samples` with a penalty and `samples` without)"
        )
    if config.policy == "gaussian" and config.samples <= dim:
        raise UserInputError(
            f"optimizer.samples={config.samples} must exceed the window dimension "
            f"{windows.size} steps x {D} DoF = {dim}, or the covariance update is singular"
        )
    if merge.kind not in MERGES:
        raise UserInputError(f"merge.kind={merge.kind!r} is unknown; choose one of {list(MERGES)}")
    if merge.kind == "blend" and merge.samples < 2:
        raise UserInputError(f"merge.samples={merge.samples} must be >= 2")
    if merge.kind == "blend" and not (math.isfinite(merge.mismatch) and merge.mismatch > 0):
        raise UserInputError(
            f"merge.mismatch={merge.mismatch} must be a finite number > 0 (a matched pair "
            "of overlapping pieces is blended while its L1 mismatch is at most this many "
            "times the mean mismatch; default 3)"
        )
    return windows


def optimize(
    demos: TrajectoryGaussian,
    reward_fn: RewardFn,
    config: OptimizerConfig | None = None,
    window: WindowConfig | None = None,
    merge: MergeConfig | None = None,
    generator: torch.Generator | None = None,
    init: TrajectoryGaussian | None = None,
    callback: Callback | None = None,
    progress: bool = False,
    project: Callable[[Tensor], Tensor] | None = None,
    eta_init: Tensor | None = None,
    reoptimize: Tensor | None = None,
    time_budget: float | None = None,
    stop: Callable[[TrajectoryGaussian], bool] | None = None,
) -> OptimizationResult:
    """Optimise a trajectory distribution to maximise reward while staying close to `demos`.

    Args:
        demos: d, mean (T, D), covariance (T*D, T*D).
        reward_fn: (N, T', D) trajectories -> (N, T') per-step rewards, a torch.Tensor.
            Pointwise in time (step t's reward depends on x[:, t] only). Zero where nothing
            is violated and negative costs elsewhere, as the obstacle hinge of eq. 3.2:
            r != 0 marks a penalised step (the active coordinates, the coupling, status
            "infeasible"; a warning says so when no step is ever zero). It is called with
            whole trajectories (T' = T) in coupled mode, also for (G, T, D) probes of the
            coupling, and with (W*N, S, D) windows in independent mode; with
            policy=deformation on the (N, T', D) steps an update moves, and it must be
            differentiable by autograd (a reward that needs whole trajectories sets an
            attribute ``pointwise = False``).
        config, window, merge: parameters (defaults: the dataclass defaults).
        generator: randomness of the rollouts.
        init: starting policy; default: demo mean with diag(Sigma_D) + zeta (seed 3.1.3).
        callback: called after every iteration with (iteration, stats, samples).
        progress: show a progress bar (on a terminal only: none when stderr is a file or pipe).
        project: maps sampled trajectories (..., T', D) onto the feasible set before they
            are evaluated and used, e.g. clipping to joint limits (the seed's section 3.3.2,
            as in STOMP: "the noisy rollouts are cut at the limits"); the weighted updates
            are then convex combinations of feasible rollouts.
        eta_init: (W,) dual variables to start the dual solver from (a previous result's
            `eta`); default: solved from scratch.
        reoptimize: (W,) bool, the windows to optimise (coupled mode); the others keep
            their distribution under `init` (module docstring). Default: all windows.
        time_budget: wall-clock deadline [s] from the call: the loop stops (status
            "time_budget") when another iteration as long as the last one would pass it.
        stop: policy=deformation only: called after every iteration with that iteration's
            distribution; when it returns True the run ends there (status "stopped") and
            returns that distribution (e.g. the refinement of a conditioned ProMP, done as
            soon as its samples clear the arm).
    """
    config = config or OptimizerConfig()
    window = window or WindowConfig()
    merge = merge or MergeConfig()
    _check_arguments(demos, config, window, merge, generator, init)
    if time_budget is not None and not (math.isfinite(time_budget) and time_budget > 0):
        raise UserInputError(f"time_budget={time_budget!r} must be a number of seconds > 0")
    if stop is not None and config.policy != "deformation":
        raise UserInputError(
            f"stop= is supported with optimizer.policy=deformation only, not {config.policy!r}"
        )
    T, D = demos.T, demos.D  # noqa: N806
    windows = validate(config, window, merge, T, D)
    W, S, N = windows.W, windows.size, config.samples  # noqa: N806
    m = S * D
    start_time = time.perf_counter()
    if config.policy == "deformation":
        return _optimize_deformation(
            demos,
            reward_fn,
            config,
            windows,
            generator,
            init,
            callback,
            progress,
            project,
            eta_init,
            reoptimize,
            time_budget,
            start_time,
            stop,
        )

    q0 = init if init is not None else uncorrelated_start(demos, config.zeta)
    d_w = demos.windows(windows.starts.to(demos.mean.device), S)
    target = DemoTarget.from_moments(d_w.flat_mean, d_w.covariance)
    demo_chain, _ = chain_merge(d_w.flat_mean, d_w.covariance, windows, D)
    chain_target = DemoTarget.from_moments(demo_chain.flat_mean[None], demo_chain.covariance[None])
    eta_global = None
    steps = windows.steps().to(demos.mean.device)

    q_global = q0
    q_w = q0.windows(windows.starts.to(demos.mean.device), S)
    q_w0 = q_w
    eta_init = _check_window_vector(eta_init, W, "eta_init", torch.float)
    if eta_init is not None:
        eta_init = eta_init.to(dtype=demos.mean.dtype, device=demos.mean.device)
    eta = eta_init
    keep, exact = _kept_windows(reoptimize, windows, window.coupled, demos.mean.device)
    if keep is not None and bool(keep.all()):  # a warm start with nothing to do
        return _unchanged_result(demos, q0, q_w, windows, eta, start_time)
    consensus = None
    if window.coupled and window.consensus == "global":
        consensus = GlobalConsensus.build(d_w, target, windows, window.amax, keep, q_w0, eta_init)
    best_reward, best_q_w = -math.inf, q_w
    hist: dict[str, list[float]] = {k: [] for k in HISTORY_TAGS}
    status = "max_iterations"
    it = 0
    longest = 0.0  # the longest iteration so far [s]
    bar = tqdm(
        range(config.iterations), disable=None if progress else True, desc="REPS", leave=False
    )
    for it in bar:
        iteration_start = time.perf_counter()
        if window.coupled:
            x = q_global.sample(N, generator)  # (N, T, D)
            if project is not None:
                x = project(x)
            r = reward_fn(x)  # (N, T)
            check_reward(r, (N, T))
            reward = windows.sum_over_windows(r)  # (W, N)
            active_t = (r != 0).any(0)  # (T,)
            active = active_t[steps]  # (W, S)
            xw = windows.gather(x).reshape(W, N, m)
            total_reward = r.sum(-1).mean().detach()
            couple = shared_weights(x, active_t, windows, q_global.mean, reward_fn)
        else:
            xw4 = q_w.sample(N, generator)  # (W, N, S, D)
            if project is not None:
                xw4 = project(xw4)
            r = reward_fn(xw4.reshape(W * N, S, D))
            check_reward(r, (W * N, S))
            r = r.reshape(W, N, S)
            reward = r.sum(-1)
            active = (r != 0).any(1)  # (W, S)
            xw = xw4.reshape(W, N, m)
            x = xw4
            couple = None  # the seed's independent windows: nothing shared
            total_reward = (reward.mean(1).sum() * T / (W * S)).detach()  # window sums, rescaled
        if it == 0 and bool((r != 0).all()):
            warnings.warn(
                "every step of every rollout is penalised (reward != 0) in the first "
                "iteration: either the scene blocks the whole trajectory, or reward_fn is not "
                "zero where nothing is violated; optimize reads r != 0 as a penalised step "
                "(active coordinates, coupling, status 'infeasible'), so return 0 there and "
                "negative costs elsewhere, as the obstacle reward of eq. 3.2 does",
                stacklevel=2,
            )
        active = active.repeat_interleave(D, dim=-1)  # (W, m)
        if float(total_reward) >= best_reward:  # the policy these rollouts came from
            best_reward, best_q_w = float(total_reward), q_w
        # The update is pure tensor algebra: without autograd's bookkeeping of versions and
        # views (inference mode) the small operations it consists of run 10-15 % faster
        # (benchmarks/run.py); rewards are evaluated outside it (`coupling`).
        with torch.inference_mode():
            if window.coupled and not bool(active.any()):
                # No sample is penalised anywhere: every window's update is its analytic
                # interpolation towards d. Done per window, the interpolations of overlapping
                # marginals disagree slightly and the consensus loses the demos' correlations;
                # done once for the whole trajectory against the windowed demo target (the
                # Gauss-Markov chain of d's windows) it is exact and consistent, and converges
                # to that target (measured on heee, window 11: KL to d 31 instead of 2300).
                new_mean, new_cov, info = reps_step(
                    x.reshape(1, N, T * D),
                    torch.zeros_like(total_reward).expand(1, N),
                    torch.zeros(1, T * D, dtype=torch.bool, device=x.device),
                    q_global.flat_mean[None],
                    q_global.covariance[None],
                    chain_target,
                    config.B,
                    config.epsilon * T / S,  # the bound of the ~T/S windows the trajectory spans
                    eta_global,
                )
                eta_global = info.eta
                q_global = TrajectoryGaussian.from_flat(new_mean[0], new_cov[0], D)
                q_w = q_global.windows(windows.starts.to(demos.mean.device), S)
                kl_d = q_global.kl(demos)
            elif consensus is not None:  # window.consensus == "global"
                q_global, info = consensus.step(
                    x, r, q_global, config.B, config.epsilon, eta, couple
                )
                eta = info.eta
                q_w = q_global.windows(windows.starts.to(demos.mean.device), S)
                kl_d = q_global.kl(demos)
            else:
                new_mean, new_cov, info = reps_step(
                    xw,
                    reward,
                    active,
                    q_w.flat_mean,
                    q_w.covariance,
                    target,
                    config.B,
                    config.epsilon,
                    eta,
                    couple,
                    window.coupled,
                )
                eta = info.eta
                if keep is not None:  # kept windows enter every consensus unchanged
                    k = keep[:, None]
                    new_mean = torch.where(k, q_w0.flat_mean, new_mean)
                    new_cov = torch.where(k[..., None], q_w0.covariance, new_cov)
                    eta = torch.where(keep, eta_init, eta) if eta_init is not None else eta
                if window.coupled:
                    q_global, _ = average_merge(new_mean, new_cov, windows, D)  # consensus
                    q_w = q_global.windows(windows.starts.to(demos.mean.device), S)
                    kl_d = q_global.kl(demos)
                else:
                    q_w = TrajectoryGaussian.from_flat(new_mean, new_cov, D)
                    kl_d = q_w.kl(d_w).sum()
        stats = {
            "reward/mean": float(total_reward),
            "kl/demos": float(kl_d),
            "reps/eta": float(info.eta.mean()),
            "reps/ess": float(info.ess.min()),
            "reps/kl_step": float(info.kl_step.max()),
            "reps/step_fraction": float(info.step_fraction.min()),
            # rollouts without any penalty (every per-step reward zero)
            "reward/free_fraction": float((r == 0).all(-1).double().mean()),
        }
        record_iteration(hist, stats, it, x, callback, bar if progress else None)
        if converged(hist, config.patience, config.tol):
            status = "converged"
            break
        if time_budget is not None:  # stop unless one more iteration as long as any so far fits
            now = time.perf_counter()
            longest = max(longest, now - iteration_start)
            if now + longest > start_time + time_budget:
                status = "time_budget"
                break
    if max(hist["reward/free_fraction"][-config.patience :]) == 0.0:
        status = "infeasible"  # not one penalty-free rollout lately: the scene wins
        q_w = best_q_w  # return the best distribution found: highest expected reward
    elif status == "time_budget":
        q_w = best_q_w
    bar.close()
    if exact is not None:  # bit-exact reuse of the windows the change did not reach
        q_w = _restore(q_w, q_w0, exact)
    q_w, eta = _ordinary(q_w), _ordinary(eta)

    final, merge_info = merge_windows(
        merge.kind,
        q_w.flat_mean,
        q_w.covariance,
        windows,
        D,
        generator,
        merge.samples,
        merge.mismatch,
    )
    return OptimizationResult(
        final=final,
        demos=demos,
        initial=q0,
        windows=q_w,
        window_starts=windows.starts,
        history={k: torch.tensor(v, dtype=torch.float64) for k, v in hist.items()},
        status=status,
        iterations=it + 1,
        seconds=time.perf_counter() - start_time,
        merge=merge_info,
        eta=eta,
        reoptimized=None if keep is None else ~keep,
    )


def _optimize_deformation(
    demos,
    reward_fn,
    config,
    windows,
    generator,
    init,
    callback,
    progress,
    project,
    eta_init,
    reoptimize,
    time_budget,
    start_time,
    stop=None,
) -> OptimizationResult:
    """optimizer.policy=deformation (`optim.deformation`), wrapped as an OptimizationResult:
    `windows` are the final distribution's windows, `merge.kind` is "deformation"."""
    if init is not None and not (
        init is demos
        or (torch.equal(init.mean, demos.mean) and torch.equal(init.covariance, demos.covariance))
    ):
        raise UserInputError(
            "init (a warm start) is not supported with optimizer.policy=deformation yet: its "
            "policy always starts at the demonstrations' d; use optimizer.policy=gaussian"
        )
    for value, name in ((eta_init, "eta_init"), (reoptimize, "reoptimize")):
        if value is not None:
            raise UserInputError(
                f"{name} (a warm start) is not supported with optimizer.policy=deformation "
                "yet; use optimizer.policy=gaussian"
            )
    theta, family, hist, status, iterations = optimize_deformation(
        demos,
        reward_fn,
        config,
        windows.size,
        generator,
        callback,
        progress,
        project,
        time_budget,
        stop,
    )
    final = _ordinary(family.gaussian(theta))
    starts = windows.starts.to(demos.mean.device)
    return OptimizationResult(
        final=final,
        demos=demos,
        initial=demos,
        windows=final.windows(starts, windows.size),
        window_starts=windows.starts,
        history={k: torch.tensor(v, dtype=torch.float64) for k, v in hist.items()},
        status=status,
        iterations=iterations,
        seconds=time.perf_counter() - start_time,
        merge=MergeInfo("deformation"),
        eta=None,
    )


def _check_arguments(demos, config, window, merge, generator, init) -> None:
    """Types and shapes of `optimize`'s arguments, before anything is computed."""
    for value, cls, name in (
        (demos, TrajectoryGaussian, "demos"),
        (config, OptimizerConfig, "config"),
        (window, WindowConfig, "window"),
        (merge, MergeConfig, "merge"),
    ):
        if not isinstance(value, cls):
            hint = {
                "demos": " (fit_trajectory_gaussian(demos.positions) makes one)",
                "window": ' (e.g. WindowConfig(size="11"))',
            }.get(name, "")
            raise UserInputError(
                f"{name} must be {_article(cls.__name__)} {cls.__name__}, got "
                f"{type(value).__name__}{hint}"
            )
    if generator is not None and not isinstance(generator, torch.Generator):
        raise UserInputError(
            f"generator must be a torch.Generator (e.g. torch.Generator().manual_seed(0)), "
            f"got {type(generator).__name__}"
        )
    if init is not None:
        if not isinstance(init, TrajectoryGaussian):
            raise UserInputError(f"init must be a TrajectoryGaussian, got {type(init).__name__}")
        if (init.T, init.D) != (demos.T, demos.D) or init.mean.dim() != 2:
            raise UserInputError(
                f"init has mean {tuple(init.mean.shape)}; it must match the demos' "
                f"({demos.T}, {demos.D}) (T steps, D DoF)"
            )
        if init.mean.dtype != demos.mean.dtype or init.mean.device != demos.mean.device:
            raise UserInputError(
                f"init is {init.mean.dtype} on {init.mean.device}, the demos "
                f"{demos.mean.dtype} on {demos.mean.device}: convert one with .to(dtype, device)"
            )


def _article(word: str) -> str:
    return "an" if word[0] in "AEIOU" else "a"


def _check_window_vector(value: Tensor | None, W: int, what: str, kind) -> Tensor | None:  # noqa: N803
    if value is None:
        return None
    value = torch.as_tensor(value)
    if tuple(value.shape) != (W,):
        raise UserInputError(
            f"{what} must have one entry per window, shape ({W},), got {tuple(value.shape)}"
        )
    if kind is torch.float and not bool(torch.isfinite(value).all() and (value >= 0).all()):
        raise UserInputError(f"{what} must be finite and >= 0")
    return value


def _kept_windows(
    reoptimize: Tensor | None, windows: Windows, coupled: bool, device
) -> tuple[Tensor | None, Tensor | None]:
    """(keep, exact): windows not re-optimised, and those of them sharing no step with a
    re-optimised window (returned bit-exactly). (None, None) when all are optimised."""
    if reoptimize is None:
        return None, None
    reopt = _check_window_vector(reoptimize, windows.W, "reoptimize", bool).to(device)
    if reopt.dtype != torch.bool:
        raise UserInputError(f"reoptimize must be a bool tensor, got {reopt.dtype}")
    if bool(reopt.all()):
        return None, None
    if not coupled:
        raise UserInputError(
            "reoptimize (a warm start of some windows) needs coupled windows (window.coupled=true)"
        )
    steps = windows.steps().to(device)  # (W, S)
    touched = torch.zeros(windows.T, dtype=torch.bool, device=device)
    touched[steps[reopt].reshape(-1)] = True
    exact = ~reopt & ~touched[steps].any(-1)
    return ~reopt, exact


def _ordinary(value):
    """A tensor (or the Gaussian of tensors) made in inference mode as an ordinary one, so
    a caller can use it with autograd or modify it in place."""
    if isinstance(value, TrajectoryGaussian):
        return TrajectoryGaussian(_ordinary(value.mean), _ordinary(value.covariance))
    if isinstance(value, Tensor) and value.is_inference():
        return value.clone()
    return value


def _restore(
    q_w: TrajectoryGaussian, q_w0: TrajectoryGaussian, exact: Tensor
) -> TrajectoryGaussian:
    e = exact[:, None, None]
    mean = torch.where(e, q_w0.mean, q_w.mean)
    cov = torch.where(e, q_w0.covariance, q_w.covariance)
    return TrajectoryGaussian(mean, cov)


def _unchanged_result(demos, q0, q_w, windows, eta, start_time) -> OptimizationResult:
    empty = torch.zeros(0, dtype=torch.float64)
    return OptimizationResult(
        final=q0,
        demos=demos,
        initial=q0,
        windows=q_w,
        window_starts=windows.starts,
        history={k: empty for k in HISTORY_TAGS},
        status="unchanged",
        iterations=0,
        seconds=time.perf_counter() - start_time,
        merge=MergeInfo("unchanged"),
        eta=eta,
        reoptimized=torch.zeros(windows.W, dtype=torch.bool, device=q0.mean.device),
    )
