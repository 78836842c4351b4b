"""PettingZoo parallel environment: leader-follower formation of wheel-level robots."""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import engine as E
from .checks import integer, real, reals
from .controller import Controller
from .detmath import exp_array
from .layout import R
from .metrics import summarize
from .named_scenarios import scenario as named_scenario
from .observation import OBSERVATION_FIELDS, bounds
from .registry import CONTROLLERS, TRIGGERS
from .reward import REWARD_TERMS, RewardWeights
from .scenario import ScenarioConfig
from .state import state_space, team_state
from .trigger import TriggerConfig

_LN10 = 2.302585092994046

__all__ = ["OBSERVATION_FIELDS", "EnvConfig", "FormationEnv", "RewardWeights", "resolve_controller"]

STATUS_NAMES = {E.RUNNING: "truncated", E.VIOLATED: "violated", E.DIVERGED: "diverged",
                E.BARRIER_EXIT: "barrier_exit", E.COLLIDED: "collided"}
_STATUS_NAMES = STATUS_NAMES
# the engine rows of the per-step info (FormationEnv.step): z_d, z_phi, events, tau_v, tau_omega, contact, near
_INFO_COLUMNS = [R.z_d, R.z_phi, R.call_events, R.u_v, R.u_omega, R.call_contact, R.near]


def _trigger_of(value: Any) -> TriggerConfig | None:
    """A trigger rule from ``None``, a :class:`TriggerConfig`, a registered name or a mapping
    (``{"mode": "dynamic", "beta": 5.0}``).

    Names come from files too (training configs, model directories), so a ``module:factory`` path
    is refused here (:mod:`nmr_env.registry`); a rule of your own is registered or passed as itself.
    """
    if value is None or isinstance(value, TriggerConfig):
        return value
    if isinstance(value, str):
        field, name, kwargs = "trigger", value, {}
    elif isinstance(value, Mapping):
        kwargs = dict(value)
        field, name = "trigger.mode", kwargs.pop("mode", "relative")
    else:
        raise TypeError(f"trigger must be None, a TriggerConfig, a rule name or a mapping, got "
                        f"{type(value).__name__} {value!r}")
    try:
        factory = TRIGGERS.factory(name)
    except (TypeError, ValueError) as e:
        raise type(e)(f"{field} = {name!r}: {e}") from None
    try:
        rule = factory(**kwargs)
    except (TypeError, ValueError) as e:  # an unknown or bad parameter of the rule: name where it came from
        raise type(e)(f"{field} = {name!r} with {kwargs}: {e}") from None
    if not isinstance(rule, TriggerConfig):
        raise TypeError(f"{field} = {name!r}: its factory returned {type(rule).__name__}, not a TriggerConfig")
    return rule


@dataclass(frozen=True)
class EnvConfig:
    """Everything of the env that is not the world (the world is :class:`ScenarioConfig`).

    Args:
        decimation: physics steps per agent step (control period = ``decimation * dt``).
        residual_limit: ``(lim_v, lim_omega)`` [N m] that scale an action in ``[-1, 1]^2``.
        reward: :class:`nmr_env.reward.RewardWeights` (or a mapping of its fields).
        trigger: the actuator channel's rule: a :class:`nmr_env.trigger.TriggerConfig`, a rule
            name of :mod:`nmr_env.registry` or a mapping (``{"mode": "dynamic", "beta": 5.0}``);
            ``None`` = the expert's own rule (e.g. ``every_sample`` for ``"paper_continuous"``),
            else the paper's relative rule.
        base_controller: the expert: a :class:`nmr_env.controller.Controller`, a name registered
            in :mod:`nmr_env.registry` (``"paper"``, ``"computed_torque"``, ...; a ``"module:factory"``
            path is refused, since names come from files too: register it first), or ``None`` (the
            action is the full torque).
        tau_max: wheel torque saturation [N m] (``inf`` = none, the paper's setting), or one per
            follower.
        obs_k_d, obs_k_phi: gains of the virtual controls (16)-(17) in the observation.
        v_scale, omega_scale, tau_scale: observation scales [m/s, rad/s, N m].
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        observe_channel: append what the follower knows of its link to the observation
            (``parent_msg_age``, ``comm_events``; Observation Space).
        cost_margin: ``|z|/kb`` above which a sample costs (``info[agent]["cost"]``, :mod:`nmr_env.cost`).
        terminate_on_violation: a violation of (7)-(8) or a barrier exit ends the episode. ``False``
            (only with ``base_controller=None``: the expert's laws are undefined outside the barrier
            set) lets the agents go on and pay the cost.
        terminate_on_collision: contact between two robots (closer than ``2 robot_radius``) ends the
            episode (status ``"collided"``).
        trigger_action: the agent also chooses each channel's trigger threshold: the action has
            four entries, the last two ``a`` in ``[-1, 1]`` scaling the rule's threshold by ``10**s``,
            ``s`` mapped affinely from ``a`` onto ``trigger_exponents`` (Action Space).
        trigger_exponents: ``(s_low, s_high)``, the range of the threshold exponent ``s`` (default
            ``(-1, 1)``: 0.1 to 10 times the rule's threshold, ``s = a``); a stronger base controller
            whose good thresholds lie 20-100 times above the paper's wants ``(-1, 2)``. Each in
            ``[-6, 6]``, ``s_low < s_high``; only with ``trigger_action``.
    """

    decimation: int = 20
    residual_limit: tuple[float, float] = (5.0, 5.0)
    reward: RewardWeights = RewardWeights()
    trigger: TriggerConfig | None = None
    base_controller: Any = "paper"
    tau_max: float | tuple[float, ...] = math.inf
    obs_k_d: float = 9.0
    obs_k_phi: float = 9.0
    v_scale: float = 1.0
    omega_scale: float = 1.0
    tau_scale: float = 10.0
    render_mode: str | None = None
    observe_channel: bool = False
    cost_margin: float = 0.8
    terminate_on_violation: bool = True
    terminate_on_collision: bool = False
    trigger_action: bool = False
    trigger_exponents: tuple[float, float] = (-1.0, 1.0)

    def __post_init__(self):
        for name in ("observe_channel", "terminate_on_violation", "terminate_on_collision", "trigger_action"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        ex = reals("trigger_exponents", self.trigger_exponents)
        if ex.shape != (2,) or not np.all(np.abs(ex) <= TRIGGER_EXPONENT_BOUND) or not ex[0] < ex[1]:
            raise ValueError(f"trigger_exponents must be two numbers (s_low, s_high) with s_low < s_high, each "
                             f"in [-{TRIGGER_EXPONENT_BOUND:g}, {TRIGGER_EXPONENT_BOUND:g}], "
                             f"got {self.trigger_exponents!r}")
        object.__setattr__(self, "trigger_exponents", (float(ex[0]), float(ex[1])))
        if not self.trigger_action and self.trigger_exponents != (-1.0, 1.0):
            raise ValueError(f"trigger_exponents = {self.trigger_exponents!r} needs trigger_action=True "
                             "(without it the agent chooses no threshold)")
        real("cost_margin", self.cost_margin, lambda v: 0.0 < v <= 1.0, "a number in (0, 1]")
        if isinstance(self.decimation, bool) or not isinstance(self.decimation, (int, np.integer)) \
                or self.decimation < 1:
            raise ValueError(f"decimation must be a positive integer, got {self.decimation!r}")
        lim = reals("residual_limit", self.residual_limit)
        if lim.shape not in ((), (2,)) or not np.all(lim > 0):
            raise ValueError(f"residual_limit must be a positive number or two of them (lim_v, lim_omega) [N m], "
                             f"got {self.residual_limit!r}")
        object.__setattr__(self, "residual_limit", tuple(float(x) for x in np.broadcast_to(lim, (2,))))
        if isinstance(self.reward, Mapping):
            unknown = sorted(set(self.reward) - set(REWARD_TERMS))
            if unknown:
                raise ValueError(f"unknown reward term(s) {unknown}; terms: {list(REWARD_TERMS)}")
            object.__setattr__(self, "reward", RewardWeights(**self.reward))
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"reward must be a RewardWeights or a mapping of its terms {list(REWARD_TERMS)}, got "
                             f"{self.reward!r}")
        object.__setattr__(self, "trigger", _trigger_of(self.trigger))
        for name in ("obs_k_d", "obs_k_phi", "v_scale", "omega_scale", "tau_scale"):
            real(name, getattr(self, name), lambda v: v > 0, "a finite number > 0")  # inf would zero a column
        if isinstance(self.tau_max, (tuple, list, np.ndarray)):
            limits = [real(f"tau_max[{k}]", v, lambda v: v > 0, "a number > 0 (inf: no saturation)", finite=False)
                      for k, v in enumerate(self.tau_max)]
            if not limits:
                raise ValueError("tau_max must be a number or one per follower, got an empty sequence")
            object.__setattr__(self, "tau_max", tuple(limits))
        else:
            real("tau_max", self.tau_max, lambda v: v > 0, "a number > 0 (inf: no saturation)", finite=False)
        if self.render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {self.render_mode!r}")


def _accepts(factory, name: str) -> bool:
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return True
    return any(p.name == name or p.kind is p.VAR_KEYWORD for p in params)


def resolve_controller(spec: Any, nominal=None) -> tuple[Controller | None, TriggerConfig]:
    """``(controller, its trigger)`` from a registered name (never a ``"module:factory"`` path: see
    :mod:`nmr_env.registry`), an instance or ``None``.

    A name is built by its factory with ``nominal=`` (when it takes it); the trigger is the
    controller's ``trigger`` attribute, or the paper's relative rule.
    """
    if spec is None:
        return None, TriggerConfig()
    if isinstance(spec, str):
        try:
            factory = CONTROLLERS.factory(spec)  # no module paths: the name may come from a file
        except (TypeError, ValueError) as e:
            raise type(e)(f"base_controller = {spec!r}: {e}") from None
        kwargs = {"nominal": nominal} if nominal is not None and _accepts(factory, "nominal") else {}
        spec = factory(**kwargs)
    if not isinstance(spec, Controller):
        raise TypeError(
            f"base_controller must be None, a name or a Controller (name, kernel, params, state_size), "
            f"got {type(spec).__name__}"
        )
    trigger = getattr(spec, "trigger", None)
    return spec, trigger if isinstance(trigger, TriggerConfig) else TriggerConfig()


def split_kwargs(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Route flat keyword arguments to ScenarioConfig and EnvConfig; unknown names fail loudly."""
    scen_names = ScenarioConfig.field_names()
    env_names = {f.name for f in fields(EnvConfig)}
    unknown = sorted(set(kwargs) - scen_names - env_names)
    if unknown:
        raise TypeError(
            f"unknown argument(s) {unknown}; valid: {sorted(scen_names | env_names | {'scenario', 'config'})}"
        )
    return ({k: v for k, v in kwargs.items() if k in scen_names},
            {k: v for k, v in kwargs.items() if k in env_names})


def make_engine(scenario: ScenarioConfig, config: EnvConfig, n_teams: int):
    """``(engine, controller, trigger)`` for ``n_teams`` teams of this scenario and config."""
    controller, expert_trigger = resolve_controller(config.base_controller, nominal=scenario.plant)
    trigger = config.trigger or expert_trigger
    if isinstance(config.tau_max, tuple) and len(config.tau_max) != scenario.n_followers:
        raise ValueError(f"tau_max must be a number or one per follower ({scenario.n_followers}), got "
                         f"{len(config.tau_max)}: {config.tau_max}")
    task = E.TaskOptions(scales=(config.obs_k_d, config.obs_k_phi, config.v_scale, config.omega_scale,
                                 config.tau_scale), reward=config.reward, action_scale=config.residual_limit,
                         observe_channel=config.observe_channel, cost_margin=config.cost_margin,
                         terminate_on_violation=config.terminate_on_violation,
                         terminate_on_collision=config.terminate_on_collision,
                         trigger_action=config.trigger_action)
    engine = E.Engine(scenario.spec, controller, trigger, n_teams=n_teams, dt=scenario.dt, tau_max=config.tau_max,
                      sensing=scenario.sensing, channel=scenario.channel, task=task,
                      robot_radius=scenario.radius, steady_after=scenario.steady_after)
    return engine, controller, trigger


def merge_configs(scenario, config, kwargs) -> tuple[ScenarioConfig, EnvConfig]:
    """Apply flat keyword overrides to the two config objects (unknown names fail loudly); a
    ``scenario`` name is one of :mod:`nmr_env.named_scenarios`. ``max_cycles`` (agent steps, as
    PettingZoo's own envs take it) sets ``episode_seconds = max_cycles * decimation * dt``."""
    kwargs = dict(kwargs)
    max_cycles = kwargs.pop("max_cycles", None)
    if max_cycles is not None and "episode_seconds" in kwargs:
        raise ValueError(f"max_cycles={max_cycles!r} and episode_seconds={kwargs['episode_seconds']!r} both set the "
                         "episode's length; give one of them")
    if isinstance(scenario, str):
        scenario = named_scenario(scenario)
    if scenario is not None and not isinstance(scenario, ScenarioConfig):
        raise TypeError(f"scenario must be a ScenarioConfig, a scenario name or None, got {type(scenario).__name__} "
                        f"{scenario!r}")
    if config is not None and not isinstance(config, EnvConfig):
        raise TypeError(f"config must be an EnvConfig (or None), got {type(config).__name__} {config!r}")
    scen_kw, env_kw = split_kwargs(kwargs)
    scenario = scenario or ScenarioConfig()
    if scen_kw:
        scenario = replace(scenario, **scen_kw)
    config = config or EnvConfig()
    if env_kw:
        config = replace(config, **env_kw)
    if max_cycles is not None:
        cycles = integer("max_cycles", max_cycles, 1)
        scenario = replace(scenario, episode_seconds=cycles * config.decimation * scenario.dt)
    return scenario, config


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of one agent's observation (:data:`nmr_env.observation.OBSERVATION`)."""
    return bounds()


def episode_track(scenario: ScenarioConfig, decimation: int) -> tuple[np.ndarray, int]:
    """The leader track of an episode (padded to whole control periods) and the agent steps."""
    n_agent_steps = math.ceil(scenario.n_steps / decimation)
    return scenario.leader_track(extra_steps=n_agent_steps * decimation - scenario.n_steps), n_agent_steps


ACTION_DIM_TRIGGER = 4
"""Action entries with ``trigger_action``: the residual, then the two threshold exponents."""


TRIGGER_EXPONENT_BOUND = 6.0
"""Largest ``|s|`` of :attr:`EnvConfig.trigger_exponents` (a threshold factor of 1e-6 to 1e6)."""


class ExponentMap(NamedTuple):
    """The threshold exponent ``s = middle + half a`` of a trigger action ``a`` (Action Space)."""

    middle: float
    half: float


def exponent_map(exponents: tuple[float, float]) -> ExponentMap:
    """The :class:`ExponentMap` of the range ``exponents`` (:attr:`EnvConfig.trigger_exponents`):
    ``(0, 1)`` for the default ``(-1, 1)``, for which ``s`` is ``a`` to the bit."""
    low, high = exponents
    return ExponentMap(0.5 * (low + high), 0.5 * (high - low))


DEFAULT_EXPONENTS = ExponentMap(0.0, 1.0)
"""The map of the default range (-1, 1): ``s = a``."""


def apply_actions(engine: E.Engine, act: np.ndarray, limits: np.ndarray,
                  exponents: ExponentMap = DEFAULT_EXPONENTS) -> None:
    """Write clipped actions ``act`` (``(n, 2 or 4)`` of team 0, or ``(B, n, 2 or 4)`` of every team) into the
    engine: the residual ``act[..., :2] * limits`` [N m] and, with four entries, the threshold
    factors ``10**s``, ``s = middle + half act[..., 2:]`` (an :class:`ExponentMap`, not the range)."""
    view = engine.residual[0] if act.ndim == 2 else engine.residual
    np.multiply(act[..., :2], limits, out=view)
    if act.shape[-1] == ACTION_DIM_TRIGGER:
        m, h = exponents.middle, exponents.half
        scale = engine.view("trigger_scale")
        # 10**s, the same bits everywhere; m + 1 * a is a to the bit (a zero a gives 0 either way)
        scale[0 if act.ndim == 2 else slice(None)] = exp_array((m + h * act[..., 2:]) * _LN10)


def episode_reward_terms(engine: E.Engine, b: int) -> list[dict[str, float]]:
    """Per follower of team ``b``: each reward term's sum over the episode so far (they add up to
    the episode return)."""
    return [dict(zip(REWARD_TERMS, row, strict=True)) for row in engine.episode_reward_terms[b].tolist()]


class FormationEnv(ParallelEnv):
    """
    ## Description

    A leader robot follows a prescribed trajectory; ``n`` differential-drive followers keep a
    formation behind it, each relative to its parent in a tree (default: a chain). Each
    follower is a full wheel-level Euler-Lagrange robot (paper eq. 1, RK4 at ``dt = 1 ms``).
    Its wheels are driven through an event-triggered actuator channel: the command is sent
    only when it has moved far enough from the held value (eqs. 26-29). An expert controller
    (by default the paper's fuzzy-adaptive barrier backstepping law) computes a command at
    every physics sample; the agents add a *residual* torque to it, held over the agent's
    control period. The task is to keep distance and bearing errors small, never leave the
    constraint set ``d_col < d < d_con``, ``|phi| < phi_con`` (7)-(8), and trigger rarely.

    Agents are ``follower_1 ... follower_n``; all share one observation and action layout,
    so one policy can serve every follower (parameter sharing).

    ## Action Space

    ``Box(-1, 1, (2,), float32)`` per agent: the residual ``(d_tau_v, d_tau_omega)`` scaled by
    ``residual_limit`` [N m] and added to the expert's command ``w`` *before* the trigger
    rule, held for ``decimation`` physics steps. With ``base_controller=None`` the scaled
    action is the whole torque command. Out-of-range actions are clipped to ``[-1, 1]``;
    NaN or infinite entries raise ``ValueError``.

    With ``trigger_action=True`` the action is ``Box(-1, 1, (4,), float32)``: the residual, then
    ``(a_v, a_omega)``, which scale each channel's trigger threshold by ``10**s`` over the period,
    ``s = m + h a`` with ``m, h`` the middle and half-width of ``trigger_exponents`` (default
    ``(-1, 1)``: ``s = a``, 0.1 to 10 times the rule's ``lambda |u| + lambda2``; 0 keeps it): the
    agent decides how eagerly its actuator updates.

    ## Observation Space

    ``Box(low, high, (16,), float32)`` per agent (``(18,)`` with ``observe_channel=True``, which
    appends entries 16-17), measured at the end of the control period
    (``kb`` are the barrier bounds, ``alpha`` the virtual controls (16)-(17) with gains
    ``obs_k_d``, ``obs_k_phi``; scales default to 1 m/s, 1 rad/s, 10 N m). Entries 0-1 lie in
    ``(-1, 1)`` during an episode (the barrier set); in the terminal observation of an ended
    episode they are clipped to ``[-1, 1]``, and non-finite values of a diverged state read 0:

    | Num | Observation                                                             | Min  | Max | Unit |
    |-----|-------------------------------------------------------------------------|------|-----|------|
    | 0   | distance error ``z_d / kb_d``                                           | -1   | 1   | -    |
    | 1   | bearing error ``z_phi / kb_phi``                                        | -1   | 1   | -    |
    | 2   | ``(v - alpha_v) / v_scale``                                             | -Inf | Inf | -    |
    | 3   | ``(omega - alpha_omega) / omega_scale``                                 | -Inf | Inf | -    |
    | 4   | own ``v / v_scale``                                                     | -Inf | Inf | -    |
    | 5   | own ``omega / omega_scale``                                             | -Inf | Inf | -    |
    | 6   | parent's ``v_j / v_scale`` (signed)                                     | -Inf | Inf | -    |
    | 7   | parent's ``omega_j / omega_scale``                                      | -Inf | Inf | -    |
    | 8   | ``sin(gamma)``, ``gamma = phi + psi_i - psi_j``                         | -1   | 1   | -    |
    | 9   | ``cos(gamma)``                                                          | -1   | 1   | -    |
    | 10  | expert command ``w_v / tau_scale`` (last sample)                        | -Inf | Inf | -    |
    | 11  | expert command ``w_omega / tau_scale``                                  | -Inf | Inf | -    |
    | 12  | held torque ``u_v / tau_scale``                                         | -Inf | Inf | -    |
    | 13  | held torque ``u_omega / tau_scale``                                     | -Inf | Inf | -    |
    | 14  | ``tau_v`` trigger margin ``1 - abs(w + res - u) / (lam abs(u) + lam2)`` | -1   | 1   | -    |
    | 15  | ``tau_omega`` trigger margin (0 under ``every_sample``)                 | -1   | 1   | -    |
    | 16  | age of the parent information held (``observe_channel``)                | 0    | Inf | s    |
    | 17  | messages sent to the follower in the period (``observe_channel``)       | 0    | Inf | -    |

    ## State

    ``state()`` is the global state for a centralised critic (PettingZoo's convention),
    ``Box(low, high, (5 + 10 n,), float32)`` (``state_space``; :mod:`nmr_env.state`): the elapsed
    fraction of the episode and the leader's speed, angular velocity and heading, then for each
    follower its position relative to the leader [m], heading (cos, sin), own velocities, the
    normalised errors ``z_d / kb_d``, ``z_phi / kb_phi`` and the held torques:

    | Num | State | Unit |
    |-----|-------|------|
    | 0 | elapsed time / episode_seconds | - |
    | 1 | leader's signed speed / v_scale | - |
    | 2 | leader's angular velocity / omega_scale | - |
    | 3 | cos of the leader's heading | - |
    | 4 | sin of the leader's heading | - |
    | 5 + 10 i + 0 | follower i (0-based): x - x_leader | m |
    | 5 + 10 i + 1 | follower i (0-based): y - y_leader | m |
    | 5 + 10 i + 2 | follower i (0-based): cos of the heading | - |
    | 5 + 10 i + 3 | follower i (0-based): sin of the heading | - |
    | 5 + 10 i + 4 | follower i (0-based): v / v_scale | - |
    | 5 + 10 i + 5 | follower i (0-based): omega / omega_scale | - |
    | 5 + 10 i + 6 | follower i (0-based): z_d / kb_d (clipped) | - |
    | 5 + 10 i + 7 | follower i (0-based): z_phi / kb_phi (clipped) | - |
    | 5 + 10 i + 8 | follower i (0-based): held torque u_v / tau_scale | - |
    | 5 + 10 i + 9 | follower i (0-based): held torque u_omega / tau_scale | - |

    ## Rewards

    Per agent and control period (means over its physics samples), named terms
    (:mod:`nmr_env.reward`)::

        r = -( error      * mean((z_d/kb_d)^2 + (z_phi/kb_phi)^2)
             + barrier    * mean(V_11 + V_12)          # BLFs (14)-(15), each capped at 10
             + trigger    * (events in the period)     # both channels
             + effort     * |a|^2
             + smoothness * |a - a_prev|^2             # a_prev = 0 at the first step
             + comm       * (messages the parent sent on the link in the period) )
            - violation  * [this follower ended the episode]

    Weights are :class:`RewardWeights`. At the end of an episode ``info[agent]`` also holds
    ``episode_metrics`` (this follower's SPEC section 6 metrics), ``episode_team`` (team totals),
    ``reward_terms`` (each term's sum over the episode: they add up to the agent's return) and
    ``status``; ``violation`` is subtracted from the follower that ended it.

    ## Cost

    ``info[agent]["cost"]`` is the step's safety cost (Safety-Gymnasium's convention,
    :mod:`nmr_env.cost`): the fraction of the period's samples at which the follower's
    ``max(|z_d|/kb_d, |z_phi|/kb_phi)`` exceeds ``cost_margin`` (default 0.8), plus the fraction at
    which another robot is closer than two body radii (``robot_radius``, default the half track
    ``b``: the paper's ``d_col`` guards the parent only), plus 1.0 when the follower left (7)-(8) or
    ended the episode by diverging.
    ``info[agent]["contact"]`` says whether it touched another robot in the period and
    ``info[agent]["near"]`` [m] is its distance to the nearest other robot; the episode's sum is the
    metric ``cost``, the smallest distance ``min_distance``.

    ## Starting State

    The leader starts on its trajectory at ``t = 0``; follower ``i`` starts ``spacing[i]`` behind
    its parent along ``-(psi0(0) + phi_des[i])`` with heading ``psi0(0) + heading_offsets[i]`` (the paper
    scenario's feasible reading, SPEC section 5), at rest. ``position_noise``/``heading_noise``
    randomise the poses, ``param_spread`` the true plant parameters and
    ``disturbance_random`` the wheel disturbances, all from the reset seed. Infeasible starts
    raise ``ValueError`` at construction.

    ## Episode End

    - Termination (all agents): any follower leaves the constraint set (7)-(8); or leaves the
      barrier set ``|z_d| < kb_d``, ``|z_phi| < kb_phi`` (tighter than (7)-(8) only for
      asymmetric constraints, where the BLF laws are undefined); or the state becomes
      non-finite; or, with ``terminate_on_collision=True``, two robots touch. ``info[agent]["status"]``
      says which (``"violated"``, ``"barrier_exit"``, ``"diverged"``, ``"collided"``). With
      ``terminate_on_violation=False`` (no expert) a follower may leave (7)-(8) and the barrier
      set and come back; it pays the cost.
    - Truncation (all agents): ``episode_seconds`` elapsed (default 20 s = 1000 agent steps;
      ``max_cycles``).

    ## Arguments

    ``parallel_env(**kwargs)``: any field of :class:`nmr_env.scenario.ScenarioConfig`
    (``n_followers``, ``parents``, ``d_des``, ``phi_des``, ``d_col``, ``d_con``, ``phi_con``,
    ``leader``, ``episode_seconds``, ``dt``, perturbation and disturbance settings, ...) or of
    :class:`EnvConfig` (``decimation``, ``residual_limit``, ``reward``, ``trigger``,
    ``base_controller``, ``render_mode``, ...), or ``scenario=``/``config=`` objects with
    keywords overriding their fields; ``scenario`` may be a name of
    :mod:`nmr_env.named_scenarios` (``"tree_7"``, ``"latency_100ms"``, ...). Unknown keywords raise ``TypeError``.
    ``max_cycles`` gives the horizon in agent steps, as PettingZoo's own envs take it, instead of
    ``episode_seconds`` (``max_cycles * decimation * dt`` seconds; both at once is an error).
    ``observation_spaces`` / ``action_spaces`` are PettingZoo's dicts of the spaces.

    ## Version History

    - v0: initial release.
    """

    metadata = {"name": "formation_v0", "render_modes": ["human", "rgb_array"], "render_fps": 25,
                "is_parallelizable": True}

    def __init__(self, scenario: ScenarioConfig | None = None, config: EnvConfig | None = None,
                 **kwargs):
        scenario, config = merge_configs(scenario, config, kwargs)
        self.scenario, self.config = scenario, config
        self.render_mode = config.render_mode
        n = scenario.spec.n_followers
        self.possible_agents = [f"follower_{i}" for i in range(1, n + 1)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.engine, self.controller, self.trigger = make_engine(scenario, config, n_teams=1)
        self._limits = np.array(config.residual_limit)
        self._exponents = exponent_map(config.trigger_exponents)
        self._decimation = int(config.decimation)
        # The leader is sampled once for the whole episode (plus the tail of the last period).
        self._track, self._n_agent_steps = episode_track(scenario, self._decimation)
        self._obs_space = spaces.Box(*bounds(config.observe_channel), dtype=np.float32)
        self.state_space = state_space(n)
        self._act_dim = ACTION_DIM_TRIGGER if config.trigger_action else 2
        self._act_space = spaces.Box(-1.0, 1.0, (self._act_dim,), dtype=np.float32)
        # PettingZoo's dict attributes, holding the same objects observation_space(agent) returns
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self._rng = np.random.default_rng()
        self._agent_step = 0
        self._trail: list[np.ndarray] = []
        self._fig = None

    @property
    def max_cycles(self) -> int:
        """Agent steps of an episode that runs to its horizon (PettingZoo's ``max_cycles``).
        Setting it between episodes sets the horizon, as in PettingZoo's own envs (its
        ``parallel_api_test`` does so)."""
        return self._n_agent_steps

    @max_cycles.setter
    def max_cycles(self, cycles: int) -> None:
        if self.agents:
            raise RuntimeError("max_cycles sets the horizon: change it between episodes, not during one")
        self.scenario, _ = merge_configs(self.scenario, self.config, {"max_cycles": cycles})
        self._track, self._n_agent_steps = episode_track(self.scenario, self._decimation)

    # PettingZoo requires the same object on every call.
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        del options  # no reset options: the episode is fully described by the config and seed
        ep = self.scenario.build(self._rng)
        eng = self.engine
        eng.reset_team(0, ep.states, ep.plant_rows, ep.dist_rows, noise_seed=ep.noise_seed)
        eng.measure(self._track)
        self._agent_step = 0
        self.agents = list(self.possible_agents)
        self._trail = [self._positions()]
        obs = eng.obs[0].copy()
        infos = {a: {} for a in self.agents}
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _parse_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """The live agents' actions as an ``(n, 2)`` (``(n, 4)`` with ``trigger_action``) float64 array
        clipped to ``[-1, 1]``."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        agents = self.agents
        if len(actions) != len(agents) or any(a not in actions for a in agents):
            missing = [a for a in agents if a not in actions]
            extra = [a for a in actions if a not in self._index or a not in agents]
            raise ValueError(f"actions must cover exactly the live agents; missing {missing}, unknown {extra}")
        raw = [actions[a] for a in agents]
        try:
            act = np.asarray(raw)
        except (ValueError, TypeError):  # ragged
            act = None
        if act is None or act.dtype.kind not in "biuf" or act.shape != (len(agents), self._act_dim):
            self._reject(raw)
        act = act.astype(np.float64)
        if not np.isfinite(act).all():
            bad = [a for a, row in zip(agents, act, strict=True) if not np.isfinite(row).all()]
            raise ValueError(f"non-finite action for {bad}: {[actions[a] for a in bad]}")
        return np.clip(act, -1.0, 1.0, out=act)

    def _reject(self, raw: list[Any]) -> None:
        """Raise the error that says which agent's action is not two real numbers, and why."""
        shapes = {}
        for a, value in zip(self.agents, raw, strict=True):
            try:
                row = np.asarray(value)
            except (ValueError, TypeError):
                row = None
            if row is None or row.dtype.kind not in "biuf":
                raise ValueError(f"each action must be a sequence of {self._act_dim} numbers; {a} got {value!r}")
            if row.shape != (self._act_dim,):
                shapes[a] = row.shape
        raise ValueError(f"each action must have shape ({self._act_dim},), got {shapes}")

    def step(self, actions):
        if not self.agents:
            if self._agent_step == 0 and not self._trail:
                raise RuntimeError("step() called before reset(); call reset() first")
            raise RuntimeError("step() called after the episode ended; call reset() first")
        act = self._parse_actions(actions)
        eng = self.engine
        if self._act_dim == 2:
            np.multiply(act, self._limits, out=eng.residual[0])
        else:
            apply_actions(eng, act, self._limits, self._exponents)
        eng.advance(self._track, self._decimation)
        self._agent_step += 1
        status = int(eng.status[0])
        terminated = status != E.RUNNING
        truncated = not terminated and self._agent_step >= self._n_agent_steps
        agents = self.agents
        obs = eng.obs[0].copy()
        rows = eng.lanes[0][:, _INFO_COLUMNS].tolist()
        costs = eng.cost[0].tolist()
        observations = {a: obs[i] for i, a in enumerate(agents)}
        rewards = dict(zip(agents, eng.reward[0].tolist(), strict=True))
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        infos = {a: {"cost": c, "z_d": row[0], "z_phi": row[1], "events": row[2], "tau_v": row[3], "tau_omega": row[4],
                     "contact": row[5] > 0, "near": row[6]} for a, row, c in zip(agents, rows, costs, strict=True)}
        if terminated or truncated:
            per, team = summarize(eng.lanes[0], self.scenario.spec, self.scenario.dt)
            reward_terms = episode_reward_terms(eng, 0)
            for i, a in enumerate(agents):
                infos[a]["episode_metrics"] = per[i]
                infos[a]["episode_team"] = team
                infos[a]["reward_terms"] = reward_terms[i]
                infos[a]["status"] = STATUS_NAMES[status]
            self.agents = []
        if self.render_mode is not None:
            self._trail.append(self._positions())
            if self.render_mode == "human":
                self.render()
        return observations, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """The global state (``state_space``, see State): the leader and every follower, for a
        centralised critic."""
        if not self._trail:
            raise RuntimeError("state() called before reset(); call reset() first")
        eng = self.engine
        row = min(int(eng.step_count[0]), len(self._track) - 1)
        c = self.config
        return team_state(eng.lanes[:1], self._track[row][None], np.array([self.time / self.scenario.episode_seconds]),
                          (c.v_scale, c.omega_scale, c.tau_scale))[0]

    def episode_metrics(self) -> tuple[list[dict[str, float]], dict[str, float]]:
        """SPEC section 6 metrics of the episode so far: per follower, and team totals."""
        return summarize(self.engine.lanes[0], self.scenario.spec, self.scenario.dt)

    @property
    def time(self) -> float:
        return float(self.engine.time[0])

    def _positions(self) -> np.ndarray:
        k = min(self._agent_step * self._decimation, len(self._track) - 1)
        lead = self._track[k, :3]
        return np.vstack([lead, self.engine.states[0, :, :3]])

    def render(self):
        if not self._trail:
            raise RuntimeError("render() called before reset(); call reset() first")
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from .render import draw_frame

        self._fig, frame = draw_frame(self._fig, np.array(self._trail), self.scenario.spec,
                                      self.time, self.render_mode)
        return frame

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_fig"] = None  # a matplotlib figure is a window, not state; render() draws a new one
        return state

    def close(self):
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
