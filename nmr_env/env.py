"""PettingZoo parallel environment: leader-follower formation of wheel-level robots."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import engine as E
from .controller import ComputedTorqueController, Controller
from .metrics import summarize
from .scenario import ScenarioConfig
from .trigger import TriggerConfig

__all__ = ["OBSERVATION_FIELDS", "EnvConfig", "FormationEnv", "RewardWeights", "resolve_controller"]

_STATUS_NAMES = {E.RUNNING: "truncated", E.VIOLATED: "violated", E.DIVERGED: "diverged",
                 E.BARRIER_EXIT: "barrier_exit"}

OBSERVATION_FIELDS = (
    "z_d/kb_d", "z_phi/kb_phi", "(v-alpha_v)/v_scale", "(omega-alpha_omega)/omega_scale",
    "v/v_scale", "omega/omega_scale", "v_parent/v_scale", "omega_parent/omega_scale",
    "sin(gamma)", "cos(gamma)", "w_v/tau_scale", "w_omega/tau_scale", "u_v/tau_scale",
    "u_omega/tau_scale", "margin_v", "margin_omega",
)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward (see :class:`FormationEnv`, Rewards).

    The defaults are those the shipped policy was trained with (``configs/ppo_residual.yaml``):
    with ``error = 1`` most of the expert's return was trigger cost, and a violation penalty of
    10 cost less than the rest of an episode, so a policy could learn to end episodes early.
    """

    error: float = 20.0
    """On the mean of ``(z_d/kb_d)^2 + (z_phi/kb_phi)^2`` over the control period."""
    barrier: float = 0.1
    """On the mean BLF value ``V_11 + V_12`` (14)-(15), capped at 10 each."""
    trigger: float = 0.01
    """Per trigger event (either channel) during the control period."""
    effort: float = 0.001
    """On ``|a|^2`` of the normalised residual action."""
    violation: float = 200.0
    """Subtracted once from the follower that ends the episode (see Episode End); larger than what
    the rest of an episode costs, so ending early never pays."""
    smoothness: float = 0.0
    """On ``|a - a_prev|^2``, the change of the normalised residual since the last agent step: a
    residual that moves every period moves the command, and so triggers events."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"reward weight {f.name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class EnvConfig:
    """Everything of the env that is not the world (the world is :class:`ScenarioConfig`).

    Args:
        decimation: physics steps per agent step (control period = ``decimation * dt``).
        residual_limit: ``(lim_v, lim_omega)`` [N m] that scale an action in ``[-1, 1]^2``.
        reward: :class:`RewardWeights`.
        trigger: :class:`nmr_env.trigger.TriggerConfig` of the actuator channel; ``None`` =
            the named expert's own trigger (e.g. ``every_sample`` for ``"paper_continuous"``),
            else the paper's relative rule.
        base_controller: the expert: a :class:`nmr_env.controller.Controller`, a name
            (``"paper"`` and the other names of :func:`baselines.make_baseline`,
            ``"computed_torque"``) or ``None`` (the action is the full torque).
        tau_max: wheel torque saturation [N m] (``inf`` = none, the paper's setting).
        obs_k_d, obs_k_phi: gains of the virtual controls (16)-(17) in the observation.
        v_scale, omega_scale, tau_scale: observation scales [m/s, rad/s, N m].
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
    """

    decimation: int = 20
    residual_limit: tuple[float, float] = (5.0, 5.0)
    reward: RewardWeights = RewardWeights()
    trigger: TriggerConfig | None = None
    base_controller: Any = "paper"
    tau_max: float = math.inf
    obs_k_d: float = 9.0
    obs_k_phi: float = 9.0
    v_scale: float = 1.0
    omega_scale: float = 1.0
    tau_scale: float = 10.0
    render_mode: str | None = None

    def __post_init__(self):
        if isinstance(self.decimation, bool) or not isinstance(self.decimation, (int, np.integer)) \
                or self.decimation < 1:
            raise ValueError(f"decimation must be a positive integer, got {self.decimation!r}")
        lim = tuple(float(x) for x in np.broadcast_to(self.residual_limit, (2,)))
        if not all(math.isfinite(x) and x > 0 for x in lim):
            raise ValueError(f"residual_limit must be two positive numbers, got {self.residual_limit}")
        object.__setattr__(self, "residual_limit", lim)
        if isinstance(self.reward, Mapping):
            object.__setattr__(self, "reward", RewardWeights(**self.reward))
        if isinstance(self.trigger, Mapping):
            object.__setattr__(self, "trigger", TriggerConfig(**self.trigger))
        for name in ("obs_k_d", "obs_k_phi", "v_scale", "omega_scale", "tau_scale", "tau_max"):
            v = getattr(self, name)
            if not (v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        if self.render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {self.render_mode!r}")


def resolve_controller(spec: Any, nominal=None) -> tuple[Controller | None, TriggerConfig]:
    """``(controller, its trigger)`` from a name, an instance or ``None``.

    Names are those of :func:`baselines.make_baseline` (which also fixes the trigger rule) and
    ``"computed_torque"``; an instance or ``None`` comes with the paper's relative rule.
    """
    if spec is None or isinstance(spec, Controller):
        return spec, TriggerConfig()
    if isinstance(spec, str):
        if spec == "computed_torque":
            ctrl = ComputedTorqueController() if nominal is None else ComputedTorqueController(nominal=nominal)
            return ctrl, TriggerConfig()
        from baselines import PaperControllerConfig, make_baseline

        config = PaperControllerConfig() if nominal is None else PaperControllerConfig(nominal=nominal)
        return make_baseline(spec, config)
    raise TypeError(
        f"base_controller must be None, a name or a Controller (name, kernel, params, state_size), "
        f"got {type(spec).__name__}"
    )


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
    rw = config.reward
    engine = E.Engine(
        scenario.spec, controller, trigger, n_teams=n_teams, dt=scenario.dt, tau_max=config.tau_max,
        scales=(config.obs_k_d, config.obs_k_phi, config.v_scale, config.omega_scale, config.tau_scale),
        weights=(rw.error, rw.barrier, rw.trigger, rw.effort, rw.violation, *config.residual_limit,
                 rw.smoothness),
    )
    return engine, controller, trigger


def merge_configs(scenario, config, kwargs) -> tuple[ScenarioConfig, EnvConfig]:
    """Apply flat keyword overrides to the two config objects (unknown names fail loudly)."""
    scen_kw, env_kw = split_kwargs(kwargs)
    scenario = scenario or ScenarioConfig()
    if scen_kw:
        scenario = replace(scenario, **scen_kw)
    config = config or EnvConfig()
    if env_kw:
        config = replace(config, **env_kw)
    return scenario, config


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of one agent's observation (see the table in :class:`FormationEnv`); the
    same for every follower, since the errors are normalised by its barrier bounds."""
    low = np.full(E.OBS_DIM, -np.inf, np.float32)
    high = np.full(E.OBS_DIM, np.inf, np.float32)
    for k in (0, 1, 8, 9, 14, 15):
        low[k], high[k] = -1.0, 1.0
    return low, high


def episode_track(scenario: ScenarioConfig, decimation: int) -> tuple[np.ndarray, int]:
    """The leader track of an episode (padded to whole control periods) and the agent steps."""
    n_agent_steps = math.ceil(scenario.n_steps / decimation)
    return scenario.leader_track(extra_steps=n_agent_steps * decimation - scenario.n_steps), n_agent_steps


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

    ## Observation Space

    ``Box(low, high, (16,), float32)`` per agent, measured at the end of the control period
    (``kb`` are the barrier bounds, ``alpha`` the virtual controls (16)-(17) with gains
    ``obs_k_d``, ``obs_k_phi``; scales default to 1 m/s, 1 rad/s, 10 N m). Entries 0-1 lie in
    ``(-1, 1)`` during an episode (the barrier set); in the terminal observation of an ended
    episode they are clipped to ``[-1, 1]``, and non-finite values of a diverged state read 0:

    | Num | Observation                                   | Min   | Max  | Unit |
    |-----|-----------------------------------------------|-------|------|------|
    | 0   | distance error ``z_d / kb_d``                 | -1    | 1    | - |
    | 1   | bearing error ``z_phi / kb_phi``              | -1    | 1    | - |
    | 2   | ``(v - alpha_v) / v_scale``                   | -Inf  | Inf  | - |
    | 3   | ``(omega - alpha_omega) / omega_scale``       | -Inf  | Inf  | - |
    | 4   | own ``v / v_scale``                           | -Inf  | Inf  | - |
    | 5   | own ``omega / omega_scale``                   | -Inf  | Inf  | - |
    | 6   | parent's ``v_j / v_scale`` (signed)           | -Inf  | Inf  | - |
    | 7   | parent's ``omega_j / omega_scale``            | -Inf  | Inf  | - |
    | 8   | ``sin(gamma)``, ``gamma = phi + psi_i - psi_j`` | -1  | 1    | - |
    | 9   | ``cos(gamma)``                                | -1    | 1    | - |
    | 10  | expert command ``w_v / tau_scale`` (last sample) | -Inf | Inf | - |
    | 11  | expert command ``w_omega / tau_scale``        | -Inf  | Inf  | - |
    | 12  | held torque ``u_v / tau_scale``               | -Inf  | Inf  | - |
    | 13  | held torque ``u_omega / tau_scale``           | -Inf  | Inf  | - |
    | 14  | trigger margin ``v``: ``1 - |w+res-u| / (lam |u| + lam2)``, clipped | -1 | 1 | - |
    | 15  | trigger margin ``omega`` (0 under ``every_sample``) | -1 | 1 | - |

    ## Rewards

    Per agent and control period (means over its physics samples)::

        r = -( error   * mean((z_d/kb_d)^2 + (z_phi/kb_phi)^2)
             + barrier * mean(V_11 + V_12)          # BLFs (14)-(15), each capped at 10
             + trigger * (events in the period)     # both channels
             + effort  * |a|^2
             + smoothness * |a - a_prev|^2 )       # a_prev = 0 at the first step
            - violation * [this follower left (7)-(8)]

    Weights are :class:`RewardWeights`. At the end of an episode ``info[agent]`` also holds
    ``episode_metrics`` (this follower's SPEC section 6 metrics), ``episode_team`` (team totals)
    and ``status``. ``info[agent]["cost"]`` is the Safety-Gymnasium style
    constraint cost: 1.0 at the step this follower ends the episode (leaves (7)-(8) or the
    barrier set, or diverges), else 0.0; ``violation`` is subtracted from that follower.

    ## Starting State

    The leader starts on its trajectory at ``t = 0``; follower ``i`` starts ``spacing[i]`` behind
    its parent along ``-psi0(0)`` with heading ``psi0(0) + heading_offsets[i]`` (the paper
    scenario's feasible reading, SPEC section 5), at rest. ``position_noise``/``heading_noise``
    randomise the poses, ``param_spread`` the true plant parameters and
    ``disturbance_random`` the wheel disturbances, all from the reset seed. Infeasible starts
    raise ``ValueError`` at construction.

    ## Episode End

    - Termination (all agents): any follower leaves the constraint set (7)-(8); or leaves the
      barrier set ``|z_d| < kb_d``, ``|z_phi| < kb_phi`` (tighter than (7)-(8) only for
      asymmetric constraints, where the BLF laws are undefined); or the state becomes
      non-finite. ``info[agent]["status"]`` says which (``"violated"``, ``"barrier_exit"``,
      ``"diverged"``).
    - Truncation (all agents): ``episode_seconds`` elapsed (default 20 s = 1000 agent steps).

    ## Arguments

    ``parallel_env(**kwargs)``: any field of :class:`nmr_env.scenario.ScenarioConfig`
    (``n_followers``, ``parents``, ``d_des``, ``phi_des``, ``d_col``, ``d_con``, ``phi_con``,
    ``leader``, ``episode_seconds``, ``dt``, perturbation and disturbance settings, ...) or of
    :class:`EnvConfig` (``decimation``, ``residual_limit``, ``reward``, ``trigger``,
    ``base_controller``, ``render_mode``, ...), or ``scenario=``/``config=`` objects with
    keywords overriding their fields. Unknown keywords raise ``TypeError``.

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
        self._decimation = int(config.decimation)
        # The leader is sampled once for the whole episode (plus the tail of the last period).
        self._track, self._n_agent_steps = episode_track(scenario, self._decimation)
        self._obs_space = spaces.Box(*observation_bounds(), dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self._agent_step = 0
        self._trail: list[np.ndarray] = []
        self._fig = None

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
        eng.reset_team(0, ep.states, ep.plant_rows, ep.dist_rows)
        eng.measure(self._track)
        self._agent_step = 0
        self.agents = list(self.possible_agents)
        self._trail = [self._positions()]
        obs = eng.obs[0].copy()
        infos = {a: {} for a in self.agents}
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _parse_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        if len(actions) != len(self.agents) or any(a not in actions for a in self.agents):
            missing = [a for a in self.agents if a not in actions]
            extra = [a for a in actions if a not in self._index or a not in self.agents]
            raise ValueError(f"actions must cover exactly the live agents; missing {missing}, unknown {extra}")
        rows, bad = [], {}
        for a in self.agents:
            try:
                row = np.asarray(actions[a], dtype=np.float64)
            except (ValueError, TypeError):
                raise ValueError(f"each action must be a sequence of 2 numbers; {a} got {actions[a]!r}") from None
            if row.shape != (2,):
                bad[a] = row.shape
            rows.append(row)
        if bad:
            raise ValueError(f"each action must have shape (2,), got {bad}")
        act = np.stack(rows)
        if not np.isfinite(act).all():
            bad = [a for a, row in zip(self.agents, act, strict=True) if not np.isfinite(row).all()]
            raise ValueError(f"non-finite action for {bad}: {[actions[a] for a in bad]}")
        return np.clip(act, -1.0, 1.0, out=act)

    def step(self, actions):
        if not self.agents:
            if self._agent_step == 0 and not self._trail:
                raise RuntimeError("step() called before reset(); call reset() first")
            raise RuntimeError("step() called after the episode ended; call reset() first")
        act = self._parse_actions(actions)
        eng = self.engine
        np.multiply(act, self._limits, out=eng.residual[0])
        eng.advance(self._track, self._decimation)
        self._agent_step += 1
        status = int(eng.status[0])
        terminated = status != E.RUNNING
        truncated = not terminated and self._agent_step >= self._n_agent_steps
        agents = self.agents
        obs = eng.obs[0].copy()
        rew = eng.reward[0].tolist()
        rec = eng.record[0]
        viol = (eng.metrics[0, :, E.MT_STOP] > 0).tolist()
        events = eng.chunk[0, :, E.CH_EVENTS].tolist()
        observations = {a: obs[i] for i, a in enumerate(agents)}
        rewards = dict(zip(agents, rew, strict=True))
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        zd, zphi = rec[:, E.R_ZD].tolist(), rec[:, E.R_ZPHI].tolist()
        held = eng.held[0].tolist()
        infos = {
            a: {"cost": 1.0 if viol[i] else 0.0, "z_d": zd[i], "z_phi": zphi[i],
                "events": events[i], "tau_v": held[i][0], "tau_omega": held[i][1]}
            for i, a in enumerate(agents)
        }
        if terminated or truncated:
            per, team = summarize(eng.metrics[0], rec, self.scenario.spec, self.scenario.dt)
            for i, a in enumerate(agents):
                infos[a]["episode_metrics"] = per[i]
                infos[a]["episode_team"] = team
                infos[a]["status"] = _STATUS_NAMES[status]
            self.agents = []
        if self.render_mode is not None:
            self._trail.append(self._positions())
            if self.render_mode == "human":
                self.render()
        return observations, rewards, terms, truncs, infos

    def episode_metrics(self) -> tuple[list[dict[str, float]], dict[str, float]]:
        """SPEC section 6 metrics of the episode so far: per follower, and team totals."""
        return summarize(self.engine.metrics[0], self.engine.record[0], self.scenario.spec,
                         self.scenario.dt)

    @property
    def time(self) -> float:
        return float(self.engine.time[0])

    def _positions(self) -> np.ndarray:
        k = min(self._agent_step * self._decimation, len(self._track) - 1)
        lead = self._track[k, :3]
        return np.vstack([lead, self.engine.states[0, :, :3]])

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from .render import draw_frame

        self._fig, frame = draw_frame(self._fig, np.array(self._trail), self.scenario.spec,
                                      self.time, self.render_mode)
        return frame

    def close(self):
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
