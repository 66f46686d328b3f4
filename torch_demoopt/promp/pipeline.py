"""ProMPs on an optimised trajectory distribution, conditioned on goals (seed chapter 4).

The seed's workflow (Fig. 4.1): demonstrations -> trajectory optimisation (modified REPS)
-> "maximum likelihood is used on the optimised trajectory distribution to compute a
ProMP" -> conditioning on via points (eqs. 2.16-2.19), e.g. the position of a box that
was never demonstrated (section 4.3.3).

Here the optimised distribution is a Gaussian N(mu, Sigma) over the T x D trajectory, so
the ML ProMP is its closed-form projection onto the basis (`ProMP.from_gaussian`, the
population version of fitting samples, see promp/promp.py). The demonstrations'
distribution d goes through the same projection, so "demos" and "optimised" ProMPs are
comparable, and each goal conditions both: the demos' conditioned ProMP is the reference
the optimised one is compared with (`metrics.conditioned_metrics`).

Conditioning is the online part of the method: one query is a (D x D) Cholesky solve and
a few (D*J)-sized products (see benchmarks/pick_place_timing.py).

Goals are observed at phase `phase` (1.0 = the end point) with an isotropic observation
noise of standard deviation `observation_std` [world units] on every DoF.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Optional

import torch
from torch import Tensor

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.promp.basis import GaussianBasis, linear_phase
from torch_demoopt.promp.promp import ProMP

__all__ = [
    "ProMPConfig",
    "ProMPStage",
    "check_goal_ids",
    "condition_on_goal",
    "goal_key",
    "promp_from_distribution",
    "run_promp_stage",
    "trajectory_gaussian",
]


@dataclass
class ProMPConfig:
    """The ProMP stage (Hydra keys ``promp.*``).

    enabled: run the stage when the task has goals (pick_place); the letter task has none.
    n_basis: J, Gaussian basis functions per DoF; null: J = T, one per time step, so the
        ProMP keeps the optimised distribution as it is. Fewer smooth it: what the basis
        cannot represent goes into sigma_y, and with it avoidance detours the optimiser
        found may be smoothed away.
    width: basis width h [phase^2]; null: the basis default (spacing of the centres^2).
    ridge: relative ridge factor of the projection (eq. 2.10), see promp/promp.py.
    sigma_w_reg: relative regulariser added to the projected weight covariance.
    condition_on: goals to condition on, 1-based (box numbers of the pick_place task).
    observation_std: standard deviation of the goal observation [world units], > 0.
    phase: phase at which the goal is observed, in [0, 1]; 1.0 = the end point.
    samples: samples of every conditioned ProMP drawn for its metrics.
    duration: seconds from phase 0 to 1 of the stage's ProMPs, > 0 [s]: the time base of
        their velocities (`ProMP.phase_speed`); the path does not depend on it.
    blend: null (none), or a goal switch {from: i, to: j, at: 0.5, width: 0.2}: the ProMP
        conditioned on box i blended into the one conditioned on box j around phase ``at``
        over ``width`` of phase (`promp.operations.blend`); its metrics go to
        metrics.json ``blend``.
    """

    enabled: bool = True
    n_basis: Optional[int] = None  # noqa: UP045
    width: Optional[float] = None  # noqa: UP045 - OmegaConf needs typing.Optional
    ridge: float = 1e-6
    sigma_w_reg: float = 1e-6
    condition_on: list[int] = field(default_factory=lambda: [4])
    observation_std: float = 0.001
    phase: float = 1.0
    samples: int = 1000
    duration: float = 1.0
    blend: Any = None  # a mapping; Any, so that Hydra accepts the new keys of an override

    def validate(self) -> None:
        if self.blend is not None:
            blend_settings(self.blend, self.phase)
        J = self.n_basis
        if J is not None and (isinstance(J, bool) or not isinstance(J, int) or J < 2):
            raise UserInputError(f"promp.n_basis={J!r} must be an integer >= 2 or null (= T).")
        if self.width is not None and not (math.isfinite(self.width) and self.width > 0):
            raise UserInputError(f"promp.width={self.width} must be > 0 [phase^2] or null.")
        if not (math.isfinite(self.observation_std) and self.observation_std > 0):
            raise UserInputError(
                f"promp.observation_std={self.observation_std} must be > 0 [world units]; use "
                "e.g. 0.001 for a goal known to 1 mm."
            )
        if not (math.isfinite(self.phase) and 0.0 <= self.phase <= 1.0):
            raise UserInputError(f"promp.phase={self.phase} must be in [0, 1] (1 = end point).")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise UserInputError(
                f"promp.duration={self.duration} must be > 0 [s] (the time of one movement)."
            )
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise UserInputError(f"promp.samples={self.samples!r} must be an integer >= 1.")


_BLEND_KEYS = {"from": None, "to": None, "at": 0.5, "width": 0.2}


def blend_settings(blend, phase: float = 1.0) -> dict:
    """``promp.blend`` checked and completed: {"from": i, "to": j, "at": z, "width": w}.

    Args:
        blend: the mapping of ``promp.blend``.
        phase: ``promp.phase``, where the goals are observed: the switch must be over by
            then, or the blend never reaches the box it switches to.

    Raises:
        UserInputError: unknown or missing keys, goals that are not ints, a switch that
            does not fit into [0, 1] or ends after ``phase``.
    """
    example = "e.g. promp.blend='{from: 2, to: 4, at: 0.5}'"
    try:
        given = dict(blend)
    except (TypeError, ValueError):
        raise UserInputError(f"promp.blend={blend!r} must be a mapping, {example}.") from None
    unknown = sorted(set(given) - set(_BLEND_KEYS))
    if unknown:
        raise UserInputError(
            f"promp.blend has unknown key(s) {unknown}; it takes from, to, at, width ({example})."
        )
    out = {**_BLEND_KEYS, **given}
    for key in ("from", "to"):
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise UserInputError(f"promp.blend.{key}={v!r} must be a box number ({example}).")
    if out["from"] == out["to"]:
        raise UserInputError(f"promp.blend goes from box {out['from']} to itself; pick two boxes.")
    try:
        out["at"], out["width"] = float(out["at"]), float(out["width"])
    except (TypeError, ValueError):
        raise UserInputError(f"promp.blend: at and width must be numbers ({example}).") from None
    from torch_demoopt.promp.operations import check_switch

    try:
        check_switch(out["at"], out["width"], "promp.blend")
    except UserInputError as err:
        raise UserInputError(f"{err} ({example})") from None
    end = out["at"] + out["width"] / 2
    if end >= float(phase):
        raise UserInputError(
            f"promp.blend switches until phase {end:g}, but the boxes are observed at "
            f"promp.phase={phase:g}: the blend would not reach box {out['to']}; switch "
            "earlier (a smaller at or width) or observe the goals later."
        )
    return out


def check_blend_goals(settings: dict, n_goals: int) -> list[int]:
    """The boxes of a goal switch, checked against 1..n_goals (named by their keys)."""
    for key in ("from", "to"):
        if not 1 <= settings[key] <= n_goals:
            raise UserInputError(
                f"promp.blend.{key}={settings[key]}: box {settings[key]} does not exist; the "
                f"task has boxes 1..{n_goals}."
            )
    return [settings["from"], settings["to"]]


def blend_key(settings: dict) -> str:
    """Name of a goal switch: ``"box_2_to_box_4"``."""
    return f"{goal_key(settings['from'])}_to_{goal_key(settings['to'])}"


def goal_key(index: int) -> str:
    """Name of goal `index` (1-based) in metrics.json and result.pt: ``"box_<index>"``."""
    return f"box_{int(index)}"


def promp_from_distribution(dist: TrajectoryGaussian, config: ProMPConfig | None = None) -> ProMP:
    """ML ProMP of a trajectory Gaussian (closed-form projection onto the basis).

    Args:
        dist: mean (T, D), covariance (T*D, T*D) time-major [world units].
        config: basis and regularisation (n_basis, width, ridge, sigma_w_reg).

    Returns:
        ProMP with J = config.n_basis (null: T) Gaussian basis functions per DoF,
        dtype/device of ``dist``; its phase runs linearly from 0 (t = 0) to 1 (t = T - 1)
        in ``config.duration`` seconds.
    """
    config = config or ProMPConfig()
    config.validate()
    basis = GaussianBasis(config.n_basis or dist.T, width=config.width)
    promp = ProMP.from_gaussian(
        dist.mean, dist.covariance, basis, ridge=config.ridge, sigma_w_reg=config.sigma_w_reg
    )
    return promp if config.duration == 1.0 else promp.time_scaled(config.duration)


def trajectory_gaussian(promp: ProMP, T: int) -> TrajectoryGaussian:  # noqa: N803
    """The ProMP's trajectory distribution at T linear phases (eq. 2.15, with sigma_y).

    Args:
        promp: the ProMP.
        T: number of time steps (phases linspace(0, 1, T)).

    Returns:
        TrajectoryGaussian, mean (T, D), covariance (T*D, T*D) time-major.
    """
    z = linear_phase(T, dtype=promp.dtype, device=promp.device)
    mean, cov = promp.trajectory_distribution(z)
    return TrajectoryGaussian(mean, cov)


def _goal_tensor(goal, promp: ProMP, where: str) -> Tensor:
    g = torch.as_tensor(goal, dtype=promp.dtype, device=promp.device)
    if g.shape != (promp.n_dofs,):
        raise UserInputError(
            f"{where}: a goal must have {promp.n_dofs} coordinates (one per DoF), got shape "
            f"{tuple(g.shape)}."
        )
    if not bool(torch.isfinite(g).all()):
        raise UserInputError(f"{where}: goal {g.tolist()} must be finite.")
    return g


def condition_on_goal(
    promp: ProMP, goal: Tensor, observation_std: float = 0.001, phase: float = 1.0
) -> ProMP:
    """Condition a ProMP on reaching `goal` at `phase` (eqs. 2.16-2.19).

    Args:
        promp: prior ProMP with D DoFs.
        goal: (D,) observed position [world units].
        observation_std: std of the observation noise on every DoF [world units], > 0.
        phase: phase of the observation [-], 1.0 = end point.

    Returns:
        The posterior ProMP.
    """
    g = _goal_tensor(goal, promp, "condition_on_goal")
    if not (math.isfinite(observation_std) and observation_std > 0):
        raise UserInputError(f"condition_on_goal: observation_std={observation_std} must be > 0.")
    return promp.condition(float(phase), g, sigma_obs=float(observation_std) ** 2)


@dataclass
class ProMPStage:
    """What `run_promp_stage` returns.

    optimised: ProMP of the optimised distribution.
    demos: ProMP of the demonstration distribution d (same basis).
    conditioned: goal key ("box_4") -> optimised ProMP conditioned on that goal.
    demos_conditioned: goal key -> demos' ProMP conditioned on the same goal.
    goals: goal key -> (D,) goal [world units].
    condition_seconds: mean wall time of one conditioning query [s].
    blended: the goal switch of ``promp.blend`` (key "box_2_to_box_4" -> ProMP), else {}.
    demos_blended: the same switch between the demos' conditioned ProMPs.
    blend: the switch's settings (`blend_settings`), or None.
    """

    optimised: ProMP
    demos: ProMP
    conditioned: dict[str, ProMP]
    demos_conditioned: dict[str, ProMP]
    goals: dict[str, Tensor]
    condition_seconds: float
    blended: dict[str, ProMP] = field(default_factory=dict)
    demos_blended: dict[str, ProMP] = field(default_factory=dict)
    blend: dict | None = None

    def state_dict(self) -> dict:
        """Plain containers and tensors (``torch.load(weights_only=True)`` reads it)."""
        return {
            "optimised": self.optimised.state_dict(),
            "demos": self.demos.state_dict(),
            "conditioned": {k: p.state_dict() for k, p in self.conditioned.items()},
            "demos_conditioned": {k: p.state_dict() for k, p in self.demos_conditioned.items()},
            "goals": {k: g.detach().cpu() for k, g in self.goals.items()},
            "blended": {k: p.state_dict() for k, p in self.blended.items()},
            "demos_blended": {k: p.state_dict() for k, p in self.demos_blended.items()},
            "blend": None if self.blend is None else dict(self.blend),
        }


def run_promp_stage(
    final: TrajectoryGaussian,
    demos: TrajectoryGaussian,
    goals: Tensor,
    config: ProMPConfig | None = None,
) -> ProMPStage:
    """Optimised and demo ProMPs, each conditioned on the chosen goals.

    Args:
        final: optimised distribution, mean (T, D), covariance (T*D, T*D).
        demos: demonstration distribution d, same shapes.
        goals: (B, D) all goals of the task [world units]; config.condition_on picks
            from them (1-based).
        config: the stage's parameters.

    Raises:
        UserInputError: bad parameters or a goal number outside 1..B.
    """
    config = config or ProMPConfig()
    config.validate()
    goals = torch.as_tensor(goals, dtype=final.mean.dtype, device=final.mean.device)
    if goals.ndim != 2 or goals.shape[1] != final.D or goals.shape[0] < 1:
        raise UserInputError(
            f"goals must have shape (B, D={final.D}), got {tuple(goals.shape)}; set task.boxes."
        )
    ids = check_goal_ids(config.condition_on, goals.shape[0])
    optimised = promp_from_distribution(final, config)
    demo_promp = promp_from_distribution(demos, config)
    conditioned, demos_conditioned, chosen = {}, {}, {}
    elapsed = 0.0
    for i in ids:
        key = goal_key(i)
        g = goals[i - 1]
        start = time.perf_counter()
        conditioned[key] = condition_on_goal(optimised, g, config.observation_std, config.phase)
        elapsed += time.perf_counter() - start
        demos_conditioned[key] = condition_on_goal(
            demo_promp, g, config.observation_std, config.phase
        )
        chosen[key] = g
    stage = ProMPStage(
        optimised=optimised,
        demos=demo_promp,
        conditioned=conditioned,
        demos_conditioned=demos_conditioned,
        goals=chosen,
        condition_seconds=elapsed / max(len(ids), 1),
    )
    if config.blend is not None:
        add_blend(
            stage,
            config,
            goals,
            lambda p, g: condition_on_goal(p, g, config.observation_std, config.phase),
        )
    return stage


def add_blend(stage: ProMPStage, config: ProMPConfig, goals: Tensor, condition) -> None:
    """Adds the goal switch of ``config.blend`` to `stage` (``blended``, ``demos_blended``,
    ``blend``): the optimised ProMP conditioned on each of the two boxes
    (``condition(promp, goal)``; added to ``conditioned`` where ``condition_on`` lacks
    them), blended (`promp.operations.blend`), and the same for the demos' ProMP."""
    settings = blend_settings(config.blend, config.phase)
    ids = check_blend_goals(settings, goals.shape[0])
    for i in ids:  # both boxes join the conditioned ones (their metrics and figures too)
        key = goal_key(i)
        if key not in stage.conditioned:
            stage.conditioned[key] = condition(stage.optimised, goals[i - 1])
            stage.demos_conditioned[key] = condition(stage.demos, goals[i - 1])
            stage.goals[key] = goals[i - 1]
    blend_conditioned(stage, settings)


def blend_conditioned(stage: ProMPStage, settings: dict) -> str:
    """Blends the stage's ProMPs conditioned on boxes ``settings["from"]`` and ``["to"]``
    (`promp.operations.blend`), the optimised and the demos' ones; sets ``stage.blended``,
    ``stage.demos_blended`` and ``stage.blend``, and returns the blend's key."""
    from torch_demoopt.promp.operations import blend

    a, b = goal_key(settings["from"]), goal_key(settings["to"])
    key = blend_key(settings)
    at, width = settings["at"], settings["width"]
    stage.blended[key] = blend(stage.conditioned[a], stage.conditioned[b], at=at, width=width)
    stage.demos_blended[key] = blend(
        stage.demos_conditioned[a], stage.demos_conditioned[b], at=at, width=width
    )
    stage.blend = settings
    return key


def check_goal_ids(condition_on: Sequence[int], n_goals: int) -> list[int]:
    """The goals of ``promp.condition_on`` as ints, checked against 1..n_goals.

    Raises:
        UserInputError: not a list of ints, a goal out of range, or a repeated goal.
    """
    try:
        ids = [int(i) for i in condition_on]
    except (TypeError, ValueError):
        raise UserInputError(
            f"promp.condition_on={condition_on!r} must be a list of goal numbers, e.g. [2, 5]."
        ) from None
    bad = [i for i in ids if not 1 <= i <= n_goals]
    if bad:
        raise UserInputError(
            f"promp.condition_on={ids}: goal(s) {bad} do not exist; the task has goals "
            f"1..{n_goals} (box numbers start at 1)."
        )
    if len(set(ids)) != len(ids):
        raise UserInputError(f"promp.condition_on={ids} lists a goal twice.")
    return ids
