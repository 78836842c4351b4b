"""Run configuration: frozen dataclasses loadable from YAML, every field documented.

A YAML file maps onto :class:`TrainConfig`; nested sections map onto :class:`PPOConfig`,
:class:`NormalizeConfig` and :class:`EvalConfig`. Unknown keys, wrong types and bad values
raise :class:`ConfigError` naming the key (``ppo.learning_rate``), so a typo never silently
means "default". The ``env`` section is the keyword arguments of
:func:`nmr_env.formation_v0.parallel_env` (fields of ``ScenarioConfig`` and ``EnvConfig``:
``base_controller``, ``residual_limit``, ``decimation``, ``reward``, ``leader``, ...) and is
validated by building those two configs.

The ``world`` section switches training to procedural worlds (:mod:`nmr_env.worlds`): every
reset of every env copy draws a new world (leader, plants, disturbances, formation, start) from
the ranges it gives, from the training seeds only, so the evaluation's held-out worlds are never
seen::

    world:
      kind: procedural          # the generator (nmr_env.worlds.WORLD_KINDS)
      speed: [0.2, 1.5]         # any field of nmr_env.worlds.ProceduralWorldConfig; the others
      max_curvature: 0.3        # keep their defaults (python -m training.config lists them)
      param_spread: 0.25

With a world, ``env`` and ``train_scenarios`` may only set what a world leaves alone (the expert,
the reward, the agent interface, ``sensing``, ``channel``, ...), not a field the world draws
(:data:`nmr_env.worlds.WORLD_KEYS`).

A ``train_scenarios`` entry may give its copies their own world (:data:`WORLD_KEY`): a world
section, or ``null`` for the fixed world of ``env`` and the entry; an entry without the key keeps
the top-level ``world``. So one run mixes named fixed worlds, procedural chains and procedural
trees (a copy's followers are fixed for the run; copies may differ)::

    world: {kind: procedural}                 # the entries without a world key
    train_scenarios:
      - {}                                    # procedural, chain of four
      - {world: {kind: procedural, n_followers: 6, parents: [0, 1, 1, 2, 2, 3]}}
      - {world: null, leader: circle}         # the fixed circle world

``python -m training.config`` prints every field with its docstring.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from nmr_env.env import EnvConfig, split_kwargs
from nmr_env.registry import CONTROLLERS
from nmr_env.scenario import ScenarioConfig
from nmr_env.worlds import make_world_config

from .runs import write_atomic
from .shipped import CONFIGS_DIR
from .worlds import check_world_env

__all__ = [
    "CONFIGS_DIR",
    "DEFAULT_CONFIG",
    "MAX_SEED",
    "RESUMABLE_KEYS",
    "ConfigError",
    "EvalConfig",
    "NormalizeConfig",
    "ACTIVATION_NAMES",
    "PPOConfig",
    "PPOFields",
    "TrainConfig",
    "check",
    "check_resume_config",
    "check_run_fields",
    "env_kwargs",
    "field_docs",
    "from_dict",
    "load_config",
    "save_config",
    "to_dict",
    "world_of",
]


# numpy's seed limit (2**32 - 1).
MAX_SEED = 2**32 - 1
DEFAULT_CONFIG = CONFIGS_DIR / "ppo_residual.yaml"
"""The main job's training config, and the reward every evaluation scores with unless told."""
# torch devices a run may name; whether one is present is checked when training starts.
DEVICE = re.compile(r"cpu|cuda(:\d+)?|mps|auto")


class ConfigError(ValueError):
    """A configuration key is unknown, or its value has the wrong type or range."""


def check(ok: bool, key: str, value: Any, allowed: str) -> None:
    """Raise :class:`ConfigError` naming ``key``, its ``value`` and what is ``allowed`` unless ``ok``:
    the one check every config of every stack (SB3, Lagrangian, MARL) validates its fields with."""
    if not ok:
        raise ConfigError(f"{key} = {value!r} is invalid; allowed: {allowed}")


ACTIVATION_NAMES = ("tanh", "relu")
"""Hidden activations a config may name (each stack maps them onto its torch modules)."""


@dataclass(frozen=True)
class PPOFields:
    """The PPO hyper-parameters every stack shares (SB3's :class:`PPOConfig`, MARL's
    :class:`training.marl.config.MARLPPOConfig`): names, defaults and checks defined once."""

    learning_rate: float = 3e-4
    """Adam step size (initial value under a linear schedule)."""
    lr_schedule: str = "constant"
    """constant, or linear: decay to 0 over the budget (late updates shrink as the noise does)."""
    n_steps: int = 256
    """Agent steps collected per slot between updates (rollout = n_steps * slots)."""
    batch_size: int = 1024
    """Minibatch size of the PPO update."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gamma: float = 0.99
    """Discount per agent step (0.99 at 50 Hz: a 2 s horizon)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of both the policy and the value MLP (separate networks)."""
    activation: str = "tanh"
    """Hidden activation: tanh or relu."""
    log_std_init: float = -1.5
    """Initial log standard deviation of the Gaussian action noise (normalised action units)."""
    zero_init_residual: bool = True
    """Zero the action head so the initial policy mean is exactly 0 (= the expert; with trigger_action
    also trigger exponent 0, the expert's own thresholds)."""

    def __post_init__(self):
        check(self.learning_rate > 0, "ppo.learning_rate", self.learning_rate, "> 0")
        check(self.lr_schedule in ("constant", "linear"), "ppo.lr_schedule", self.lr_schedule,
              "constant or linear")
        check(self.n_steps >= 1, "ppo.n_steps", self.n_steps, ">= 1")
        check(self.batch_size >= 1, "ppo.batch_size", self.batch_size, ">= 1")
        check(self.n_epochs >= 1, "ppo.n_epochs", self.n_epochs, ">= 1")
        check(0 < self.gamma <= 1, "ppo.gamma", self.gamma, "in (0, 1]")
        check(0 <= self.gae_lambda <= 1, "ppo.gae_lambda", self.gae_lambda, "in [0, 1]")
        check(self.clip_range > 0, "ppo.clip_range", self.clip_range, "> 0")
        check(self.ent_coef >= 0, "ppo.ent_coef", self.ent_coef, ">= 0")
        check(self.vf_coef >= 0, "ppo.vf_coef", self.vf_coef, ">= 0")
        check(self.max_grad_norm > 0, "ppo.max_grad_norm", self.max_grad_norm, "> 0")
        check(len(self.net_arch) >= 1 and all(h >= 1 for h in self.net_arch), "ppo.net_arch",
              self.net_arch, "a non-empty list of positive sizes")
        check(self.activation in ACTIVATION_NAMES, "ppo.activation", self.activation, " or ".join(ACTIVATION_NAMES))
        check(math.isfinite(self.log_std_init), "ppo.log_std_init", self.log_std_init, "finite")


@dataclass(frozen=True)
class PPOConfig(PPOFields):
    """stable-baselines3 PPO hyper-parameters (one policy shared by every follower slot)."""

    target_kl: float | None = None
    """Early-stop an update when the approximate KL exceeds this (None = never)."""
    trigger_log_std_init: float | None = None
    """Initial log standard deviation of the two trigger exponents (env trigger_action; exponent units,
    1 = a decade of the threshold); null: log_std_init."""

    def __post_init__(self):
        super().__post_init__()
        check(self.batch_size >= 2, "ppo.batch_size", self.batch_size, ">= 2")
        check(self.target_kl is None or self.target_kl > 0, "ppo.target_kl", self.target_kl, "> 0 or null")
        check(self.trigger_log_std_init is None or math.isfinite(self.trigger_log_std_init),
              "ppo.trigger_log_std_init", self.trigger_log_std_init, "finite or null")


@dataclass(frozen=True)
class NormalizeConfig:
    """SB3 ``VecNormalize``: running observation (and return) normalisation, saved with the model."""

    obs: bool = True
    """Normalise observations by running mean/std (velocities and torques differ in scale)."""
    reward: bool = True
    """Scale rewards by the running std of the discounted return (helps the value function)."""
    clip_obs: float = 10.0
    """Clip normalised observations to +-clip_obs."""
    clip_reward: float = 10.0
    """Clip normalised rewards to +-clip_reward."""

    def __post_init__(self):
        check(self.clip_obs > 0, "normalize.clip_obs", self.clip_obs, "> 0")
        check(self.clip_reward > 0, "normalize.clip_reward", self.clip_reward, "> 0")


@dataclass(frozen=True)
class EvalConfig:
    """Periodic evaluation during training (deterministic policy, fixed seeds, paper scenario)."""

    freq: int = 50_000
    """Evaluate every this many agent steps (0 = never)."""
    n_seeds: int = 4
    """Episodes per evaluation, with seeds first_seed, first_seed + 1, ..."""
    first_seed: int = 1_000
    """First seed; kept apart from training seeds and from the final evaluation's."""
    scenario: Mapping[str, Any] = field(default_factory=dict)
    """Scenario overrides of the evaluation episodes (e.g. {param_spread: 0.2})."""
    validation: bool = False
    """Run the episodes on the first n_seeds validation worlds of the run's top-level world (one
    each, nmr_env.worlds.validation_worlds: never a training or held-out world), with env and
    eval.scenario (not train_scenarios[0]), so that best/ is chosen on them; false: the fixed world
    of env, train_scenarios[0] and eval.scenario. Only the top-level world is validated on: a
    train_scenarios entry's own world (a tree, say) and the fixed worlds are not."""
    video_every: int = 0
    """Log the first seed's episode to TensorBoard (eval/video, an animated GIF at the env's render_fps)
    every this many evaluations (0 = never); rendering costs about 50 ms per frame, 25 frames per
    episode second."""

    def __post_init__(self):
        check(self.freq >= 0, "eval.freq", self.freq, ">= 0")
        check(self.video_every >= 0, "eval.video_every", self.video_every, ">= 0")
        check(self.n_seeds >= 1, "eval.n_seeds", self.n_seeds, ">= 1")
        check(0 <= self.first_seed <= MAX_SEED + 1 - self.n_seeds, "eval.first_seed", self.first_seed,
              f"0 .. {MAX_SEED + 1} - eval.n_seeds")


@dataclass(frozen=True)
class TrainConfig:
    """One training run: environment, algorithm, normalisation, evaluation and bookkeeping."""

    name: str = "ppo_residual"
    """Run name, used as the policy name in evaluation reports."""
    seed: int = 0
    """Seeds torch, numpy, the action noise and env copy c (seed + c)."""
    total_timesteps: int = 400_000
    """Training budget in agent steps (one step of one follower)."""
    n_envs: int = 4
    """Env copies in the process; slots = the followers of every copy (n_envs * n_followers when
    every copy has the same)."""
    batched: bool = False
    """Simulate the copies as teams of batched vector envs (one per training scenario, on numba's
    threads from 16 teams) instead of one PettingZoo env each; same worlds, fewer Python calls."""
    env: Mapping[str, Any] = field(default_factory=lambda: {"base_controller": "paper"})
    """Keyword arguments of nmr_env.formation_v0.parallel_env shared by every copy."""
    train_scenarios: tuple[Mapping[str, Any], ...] = ({},)
    """Per-copy overrides of env, cycled over the copies (a mixture of training worlds); an entry's
    ``world`` key (a world section, or null) replaces the top-level ``world`` for its copies."""
    world: Mapping[str, Any] | None = None
    """Procedural training worlds, ``{kind: procedural, <fields of nmr_env.worlds.ProceduralWorldConfig>}``
    (a new world at every reset, training seeds only; module docstring); null: the fixed worlds of
    env and train_scenarios."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyper-parameters."""
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    """Observation/reward normalisation."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Periodic evaluation."""
    checkpoint_freq: int = 100_000
    """Save a checkpoint (model + normalisation) every this many agent steps (0 = never)."""
    torch_threads: int = 1
    """torch intra-op threads (1 is 3-10x faster than 2 for these small MLPs)."""
    device: str = "cpu"
    """torch device: cpu, cuda, cuda:N, mps or auto (training checks that it is available)."""
    progress_bar: bool = True
    """Show SB3's progress bar (tqdm + rich)."""

    def __post_init__(self):
        check(bool(self.name) and "/" not in self.name, "name", self.name, "a non-empty name without '/'")
        check_run_fields(self)
        check(self.n_envs >= 1, "n_envs", self.n_envs, ">= 1")
        check(DEVICE.fullmatch(self.device) is not None, "device", self.device, "cpu, cuda, cuda:N, mps or auto")
        validate_env_kwargs(self.env, "env")
        for i, over in enumerate(self.train_scenarios):
            validate_env_kwargs({**self.env, **_fixed(over)}, f"train_scenarios[{i}]")
        validate_env_kwargs({**self.env, **self.eval.scenario}, "eval.scenario")
        check(self.ppo.trigger_log_std_init is None or bool(self.env.get("trigger_action")),
              "ppo.trigger_log_std_init", self.ppo.trigger_log_std_init,
               "null unless env.trigger_action is true (without it the policy has no trigger entries)")
        worlds = [world_of(self, i) for i in range(len(self.train_scenarios))]
        if any(w is not None for w in worlds):
            check(not self.batched, "batched", self.batched,
                  "false with a world (a batched vector env's teams share one leader track and formation)")
        # each world with the env of its copies, once: a world check draws CHECKED_WORLDS worlds, and copies
        # of the top-level world without fields of their own are all the one check ("world" with "env")
        checked = set()
        for i, (over, world) in enumerate(zip(self.train_scenarios, worlds, strict=True)):
            key = f"train_scenarios[{i}].world" if WORLD_KEY in over else "world"
            where = "env" if not _fixed(over) else f"train_scenarios[{i}]"
            if world is not None and (key, where) not in checked:
                validate_world(world, self.env, _fixed(over), key, where)
                checked.add((key, where))
        check(not self.eval.validation or self.world is not None, "eval.validation", self.eval.validation,
              "false without a top-level world (the validation worlds are drawn from it)")
        if self.world is not None:
            check(self.eval.validation or any(WORLD_KEY not in over for over in self.train_scenarios), "world",
                  dict(self.world), "null when every train_scenarios entry gives its own world and eval.validation "
                  "is false (no copy and no evaluation would use it)")
            if ("world", "env") not in checked:
                validate_world(self.world, self.env, {}, "world", "env")
        if self.eval.validation and self.eval.scenario:
            # the validation episodes run the world's fields; an eval.scenario field the world sets would be lost
            validate_world(self.world, self.env, self.eval.scenario, "world", "eval.scenario")


def check_run_fields(cfg: Any) -> None:
    """The checks of the fields every run config (SB3's :class:`TrainConfig`, MARL's) has: ``seed``,
    ``total_timesteps``, ``train_scenarios``, ``checkpoint_freq`` and ``torch_threads``."""
    # Env copy c is seeded with seed + c and a resumed run with seed + timesteps (numpy: < 2**32).
    check(0 <= cfg.seed <= MAX_SEED // 2, "seed", cfg.seed, f"0 .. {MAX_SEED // 2}")
    check(cfg.total_timesteps >= 1, "total_timesteps", cfg.total_timesteps, ">= 1")
    check(len(cfg.train_scenarios) >= 1, "train_scenarios", cfg.train_scenarios,
          "a non-empty list (use [{}] for none)")
    check(cfg.checkpoint_freq >= 0, "checkpoint_freq", cfg.checkpoint_freq, ">= 0")
    check(cfg.torch_threads >= 1, "torch_threads", cfg.torch_threads, ">= 1")


WORLD_KEY = "world"
"""The key of a ``train_scenarios`` entry that gives its copies their own world (module docstring)."""


def world_of(cfg: Any, copy: int = 0) -> Mapping[str, Any] | None:
    """The world section of env copy ``copy`` (its ``train_scenarios`` entry's ``world``, else the
    top-level ``world``), or ``None``: the fixed world of ``env`` and the entry."""
    over = cfg.train_scenarios[copy % len(cfg.train_scenarios)]
    return over.get(WORLD_KEY, cfg.world)


def _fixed(over: Mapping[str, Any]) -> dict[str, Any]:
    """A ``train_scenarios`` entry without its ``world`` key: env keyword arguments only."""
    return {k: v for k, v in over.items() if k != WORLD_KEY}


def validate_world(world: Mapping[str, Any], env: Mapping[str, Any], over: Mapping[str, Any],
                   key: str = "world", where: str = "env") -> None:
    """Check the world section ``world`` (the YAML key ``key``) and that the env keyword arguments
    of its copies (``env`` and the entry ``over``, named ``where``) fit it (no field the world
    sets); an error names the key (``world.speed``, ``train_scenarios[1].world.n_followers``) and
    the value."""
    if not isinstance(world, Mapping):
        raise ConfigError(f"{key} = {world!r}; allowed: a world section {{kind: procedural, ...}} or null")
    try:
        config = make_world_config(_plain(dict(world)))
    except ValueError as e:
        raise ConfigError(f"{key}: {str(e).replace('ProceduralWorldConfig.', key + '.')}") from None
    try:
        check_world_env(config, {k: _plain(v) for k, v in {**env, **over}.items()})
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{key} with {where}: {e}") from None


def validate_env_kwargs(kwargs: Mapping[str, Any], where: str) -> None:
    """Check env keyword arguments by building ScenarioConfig/EnvConfig (no controller compile)."""
    try:
        scen_kw, env_kw = split_kwargs({k: _plain(v) for k, v in kwargs.items()})
        EnvConfig(**{k: v for k, v in env_kw.items() if k != "base_controller"})
        ScenarioConfig(**scen_kw)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None
    base = kwargs.get("base_controller", "paper")
    if base is not None and not isinstance(base, str):
        raise ConfigError(f"{where}.base_controller = {base!r}; allowed: a controller name or null")
    if base is not None:
        try:
            CONTROLLERS.factory(base)  # a registered or entry point name; a module path is refused unimported
        except (ValueError, TypeError) as e:
            raise ConfigError(f"{where}.base_controller = {base!r}: {e}") from None


def env_kwargs(cfg: TrainConfig, overrides: Mapping[str, Any] | None = None, copy: int | None = 0) -> dict[str, Any]:
    """Keyword arguments of env copy ``copy``: ``env``, its ``train_scenarios`` entry (without its
    world: :func:`world_of`; none for ``copy=None``), then ``overrides``."""
    entry = {} if copy is None else _fixed(cfg.train_scenarios[copy % len(cfg.train_scenarios)])
    kw = {**cfg.env, **entry}
    kw.update(overrides or {})
    return {k: _plain(v) for k, v in kw.items()}


def _plain(v: Any) -> Any:
    """YAML lists -> tuples, which the env's frozen configs expect (e.g. residual_limit)."""
    if isinstance(v, list):
        return tuple(_plain(x) for x in v)
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    return v


# ---------------------------------------------------------------------------
# dict <-> dataclass, with loud errors
# ---------------------------------------------------------------------------


def from_dict(cls: type, data: Mapping[str, Any] | None, where: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping; unknown keys and wrong types raise ConfigError."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or cls.__name__} must be a mapping, got {type(data).__name__}")
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"unknown key(s) {[prefix + k for k in unknown]}; valid keys: {names}")
    hints = typing.get_type_hints(cls)
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from None


def _coerce(value: Any, hint: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        return from_dict(hint, value, key)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0])
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        item = args[0]
        return tuple(_coerce(v, item, f"{key}[{i}]") for i, v in enumerate(value))
    if origin in (Mapping, dict) or hint in (Mapping, dict):
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise ConfigError(f"{key} must be a mapping with string keys, got {value!r}")
        return dict(value)
    raise ConfigError(f"{key}: unsupported field type {hint!r}")  # a bug in this module


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain YAML-safe dict of a config (tuples become lists)."""

    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, float) and math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return v

    return plain(cfg)


RESUMABLE_KEYS = ("total_timesteps", "checkpoint_freq", "progress_bar", "torch_threads")
"""The config fields a resumed run may change, in every stack (SB3, PPO-Lagrangian, MARL): how
long it runs, how often it saves and what it prints. Anything else (the reward, the env, the
expert, the evaluation seeds, gamma, ...) would make one run's logs and best model a mix of two."""


def differing_fields(mine: Mapping[str, Any], theirs: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted names of the fields of two config dicts (:func:`to_dict`) whose values differ."""
    out = []
    for key in sorted(set(mine) | set(theirs)):
        a, b, name = mine.get(key), theirs.get(key), f"{prefix}{key}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += differing_fields(a, b, f"{name}.")
        elif a != b:
            out.append(name)
    return out


def check_resume_config(mine: Mapping[str, Any], theirs: Mapping[str, Any], where: str) -> None:
    """Refuse to resume the run ``where`` (config dict ``theirs``) with the config dict ``mine``
    when they differ in more than :data:`RESUMABLE_KEYS`, naming every differing field with both
    values."""
    diff = [k for k in differing_fields(mine, theirs) if k.split(".")[0] not in RESUMABLE_KEYS]
    if diff:
        def value(d: Mapping[str, Any], dotted: str) -> Any:
            for part in dotted.split("."):
                d = d.get(part) if isinstance(d, Mapping) else None
            return d

        shown = "; ".join(f"{k}: {value(theirs, k)!r} -> {value(mine, k)!r}" for k in diff)
        raise ConfigError(f"--resume {where}: the config differs from the run's in {diff} ({shown}); only "
                          f"{list(RESUMABLE_KEYS)} may change on resume (start a new run with --out for the rest)")


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """The top-level mapping of a YAML config file, or a ConfigError naming the file."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return dict(data)


def load_config(path: str | Path, **overrides: Any) -> TrainConfig:
    """Load a YAML run config; keyword ``overrides`` replace top-level keys (e.g. total_timesteps)."""
    path = Path(path)
    data = {**read_yaml_mapping(path), **{k: v for k, v in overrides.items() if v is not None}}
    try:
        return from_dict(TrainConfig, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def save_config(cfg: TrainConfig, path: str | Path) -> None:
    """Write ``cfg`` as YAML (atomically: a killed run never leaves half a config)."""
    write_atomic(Path(path), yaml.safe_dump(to_dict(cfg), sort_keys=False).encode())


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstring (the string literal after each field) of a dataclass and of the
    dataclasses it extends (the class's own docstring of a field wins)."""
    docs: dict[str, str] = {}
    for klass in reversed([c for c in cls.__mro__ if dataclasses.is_dataclass(c)]):
        body = ast.parse(inspect.getsource(klass)).body[0].body
        for node, nxt in itertools.pairwise(body):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = nxt.value.value.strip()
    return docs


def describe(cls: type = TrainConfig, prefix: str = "") -> list[str]:
    """One line per field, ``key (type, default): doc``, nested sections expanded."""
    lines = []
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    defaults = cls()
    for f in fields(cls):
        value = getattr(defaults, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            lines.append(f"{prefix}{f.name}: {docs.get(f.name, '')}")
            lines += describe(hints[f.name], prefix + f.name + ".")
        else:
            lines.append(f"{prefix}{f.name} = {to_dict(value)!r}: {docs.get(f.name, '')}")
    return lines


if __name__ == "__main__":
    print("\n".join(describe()))
