"""MAPPO and IPPO on TorchRL: residual policies shared by every follower, on top of the expert.

``python -m training.marl --algo mappo|ippo --config configs/marl/mappo.yaml [--total-timesteps N] [--out DIR]
[--resume CKPT] [--force] [--no-progress-bar]``

Pipeline: one :class:`nmr_env.torchrl_env.FormationTorchRLEnv` of ``teams_per_scenario`` teams per
training world (``train_scenarios``, as the SB3 run's env copies), each collected by a TorchRL
:class:`~torchrl.collectors.Collector` (the single-process synchronous collector, called
``SyncDataCollector`` before torchrl 0.12) -> observation (and, for MAPPO, state) normalisation ->
reward scaling -> :class:`~torchrl.objectives.value.GAE` -> :class:`~torchrl.objectives.ClipPPOLoss`.

The agent interface is the SB3 policy's (:mod:`training.sb3.policies`): the action is a residual the env
adds to the expert's command (``env.base_controller``, ``env.residual_limit``), the actor's output
layer starts at zero so the initial deterministic policy *is* the expert, and the Gaussian's
log-std is a state-independent parameter starting at ``ppo.log_std_init``.

Networks (``ppo.net_arch`` hidden layers, ``ppo.activation``), all :class:`~torchrl.modules.MultiAgentMLP`
with ``share_params=True`` (one network for every follower):

* actor: local observation ``(n, 16)`` -> mean ``(n, 2)`` (``(n, 4)`` with the env's ``trigger_action``); the std is
  :class:`~tensordict.nn.AddStateIndependentNormalScale` (``exp(log_std)``, as SB3), the
  distribution an unsquashed :class:`~torchrl.modules.IndependentNormal` (the env clips to [-1, 1]).
* MAPPO critic: the global ``"state"`` broadcast to every follower and concatenated with its own
  observation (the "agent-specific global state" of Yu et al. 2022: the critic is centralised, the
  observation tells it whose value it is) -> value ``(n, 1)``.
* IPPO critic: the local observation -> value ``(n, 1)`` (with shared parameters this is exactly
  SB3's shared PPO, written on TorchRL).

Normalisation is SB3 ``VecNormalize``'s, written here as modules (:class:`RunningNorm`,
:class:`ReturnScaler`) rather than TorchRL's ``VecNorm`` transform: statistics shared by all
followers (a ``VecNorm`` on ``(n, 16)`` would keep one per follower slot, which a shared policy
evaluated on stacked observations cannot use), clipped at ``normalize.clip_obs``, saved in the
checkpoint as plain tensors. They are frozen during a rollout and updated from it after the PPO
epochs, so the normalised observations stored with the log-probabilities are exactly those the
actor is re-evaluated on. Rewards are divided by the running std of the discounted return.

A run directory holds ``config.yaml``, ``model.pt`` (the final checkpoint), ``checkpoints/``
(``ckpt_<agent steps>.pt``), ``progress.csv`` (one row per update), ``logs/`` (TensorBoard) and
``train_info.json``. A checkpoint is a ``torch.save`` of tensors and plain values only, read with
``weights_only=True`` (nothing is unpickled): networks, optimiser, normalisation statistics, return
accumulators and the collected agent steps. ``--resume CKPT`` continues it with the same config
(only ``total_timesteps``, ``checkpoint_freq``, ``progress_bar`` and ``torch_threads`` may differ).

``python -m training.marl --describe`` prints every config field with its docstring.

The package: :mod:`~training.marl.config` (the run config, on the shared PPO fields),
:mod:`~training.marl.agent` (normalisers, actor, critic), :mod:`~training.marl.checkpoint`
(checkpoint files), :mod:`~training.marl.train` (the run: collect, update, log) and the command
line in ``__main__``. This file imports none of them: an evaluation loads a MARL agent
(``agent``, ``checkpoint``) without importing torchrl, which only training and loading need.
"""

import importlib
from typing import Any

_HOME = {"ALGOS": "config", "MARLConfig": "config", "MARLPPOConfig": "config", "load_marl_config": "config",
         "MARLAgent": "agent", "ReturnScaler": "agent", "RunningNorm": "agent", "marl_act": "agent",
         "CHECKPOINT_FORMAT": "checkpoint", "load_agent": "checkpoint"}
"""The names ``training.marl`` (one module before the package) exported, and where each lives now;
its ``train`` function is :func:`training.marl.train.train` (``training.marl.train`` is that module)."""

__all__ = sorted(_HOME)


def __getattr__(name: str) -> Any:
    # PEP 562: `from training.marl import MARLConfig` keeps working and imports only that submodule
    # (the module docstring's "imports none of them" holds until a name is asked for)
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
