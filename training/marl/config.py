"""The configuration of a MAPPO or IPPO run: the shared PPO fields, the env, the bookkeeping."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nmr_env.env import split_kwargs
from nmr_env.scenario import ScenarioConfig

from ..config import (
    ConfigError,
    NormalizeConfig,
    PPOFields,
    check,
    check_run_fields,
    from_dict,
    read_yaml_mapping,
    validate_env_kwargs,
)

__all__ = ["ALGOS", "MARLConfig", "MARLPPOConfig", "load_marl_config"]

ALGOS = ("mappo", "ippo")


@dataclass(frozen=True)
class MARLPPOConfig(PPOFields):
    """PPO hyper-parameters shared by MAPPO and IPPO (:class:`training.config.PPOFields`, as SB3's)."""

    n_steps: int = 256
    """Agent steps collected per team between updates (rollout = n_steps * teams * followers)."""
    batch_size: int = 1024
    """Minibatch size in agent samples (a multiple of the follower count: whole team-steps)."""
    vf_coef: float = 0.5
    """Value loss coefficient (squared error, as SB3)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of both the actor and the critic (separate networks)."""
    zero_init_residual: bool = True
    """Zero the actor's output layer so the initial mean action is exactly 0 (= the expert)."""


@dataclass(frozen=True)
class MARLConfig:
    """One MAPPO or IPPO run: algorithm, environment, PPO, normalisation and bookkeeping."""

    algo: str = "mappo"
    """mappo (centralised critic on the global state) or ippo (critic on the local observation)."""
    name: str | None = None
    """Run name, the policy name in evaluation reports (None = the algo)."""
    seed: int = 0
    """Seeds torch and the envs (world s, team b: seed + s * teams_per_scenario + b)."""
    total_timesteps: int = 1_500_000
    """Training budget in agent steps (one step of one follower), as training.train's."""
    teams_per_scenario: int = 1
    """Teams of each training world's batched env (teams = this * len(train_scenarios))."""
    env: Mapping[str, Any] = field(default_factory=lambda: {"base_controller": "paper"})
    """Keyword arguments of the env (nmr_env.formation_v0.parallel_env's) shared by every world."""
    train_scenarios: tuple[Mapping[str, Any], ...] = ({},)
    """Per-world overrides of env: one batched env each (a mixture of training worlds)."""
    ppo: MARLPPOConfig = field(default_factory=MARLPPOConfig)
    """PPO hyper-parameters."""
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    """Observation/state normalisation and reward scaling (SB3 VecNormalize's settings)."""
    checkpoint_freq: int = 500_000
    """Save a checkpoint every this many agent steps (0 = never; the final model is always saved)."""
    torch_threads: int = 1
    """torch intra-op threads (1 is fastest for these small MLPs)."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""

    def __post_init__(self):
        check(self.algo in ALGOS, "algo", self.algo, " or ".join(ALGOS))
        check(self.name is None or (bool(self.name) and "/" not in self.name), "name", self.name,
              "null or a non-empty name without '/'")
        check_run_fields(self)
        check(self.teams_per_scenario >= 1, "teams_per_scenario", self.teams_per_scenario, ">= 1")
        validate_env_kwargs(self.env, "env")
        counts = set()
        for i, over in enumerate(self.train_scenarios):
            kw = {**self.env, **over}
            validate_env_kwargs(kw, f"train_scenarios[{i}]")
            check(kw.get("render_mode") is None, f"train_scenarios[{i}].render_mode", kw.get("render_mode"),
                  "null (training does not render)")
            counts.add(_n_followers(kw))
        # one network serves every world, so every world must have the same followers
        check(len(counts) == 1, "train_scenarios", self.train_scenarios, "worlds with the same n_followers")
        n = counts.pop()
        check(self.ppo.batch_size % n == 0, "ppo.batch_size", self.ppo.batch_size,
              f"a multiple of n_followers = {n} (minibatches are whole team-steps)")

    @property
    def run_name(self) -> str:
        return self.name or self.algo

    @property
    def n_followers(self) -> int:
        return _n_followers(self.env)


def _n_followers(kw: Mapping[str, Any]) -> int:
    scen_kw, _ = split_kwargs(dict(kw))
    return ScenarioConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in scen_kw.items()}).spec.n_followers


def load_marl_config(path: str | Path, **overrides: Any) -> MARLConfig:
    """Load a YAML MARL config; keyword ``overrides`` replace top-level keys (``algo``, ``total_timesteps``)."""
    path = Path(path)
    try:
        data = read_yaml_mapping(path)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config: {e.strerror}") from None
    data = {**data, **{k: v for k, v in overrides.items() if v is not None}}
    try:
        return from_dict(MARLConfig, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
