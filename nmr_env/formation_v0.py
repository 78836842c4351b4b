"""Versioned entry point (PettingZoo convention): a behaviour change bumps the version here."""

from pettingzoo.utils import parallel_to_aec, wrappers

from .env import FormationEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> FormationEnv:
    """The PettingZoo ``ParallelEnv`` (see :class:`nmr_env.env.FormationEnv` for arguments)."""
    return FormationEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC version of :func:`parallel_env`, without wrappers."""
    return parallel_to_aec(FormationEnv(**kwargs))


def env(**kwargs):
    """The AEC version with PettingZoo's standard order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
