"""Compile (or load) every kernel a first user touches, so that the next process starts warm.

    python -m nmr_env warmup

``make setup`` (and so ``make report`` and ``make test``) runs it after installing, and
``python -m nmr_env prebuild`` runs it to make the prebuilt kernels (:mod:`nmr_env.prebuilt`). It
builds and steps the single env with every controller of this distribution (``nmr_env``'s and
``baselines``', not a third party's: their code is not the package's to ship) and without one,
the vector env on one and on several threads, a logged :func:`nmr_env.simulate` episode and the
offline trigger rules; numba writes what it compiles to the cache directory of :mod:`nmr_env.jit`,
so afterwards the first step of a new process takes about a second (``docs/benchmarks/cold_start.md``).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["warm_up"]


def warm_up(verbose: bool = True) -> float:
    """Run the paths; returns the seconds it took."""
    from . import ScenarioConfig, TriggerConfig, simulate
    from .env import resolve_controller
    from .formation_v0 import parallel_env
    from .prebuilt import PACKAGES
    from .registry import CONTROLLERS
    from .trigger import apply_trigger
    from .vector_env import FormationVectorEnv

    t0 = time.perf_counter()
    ours = [name for name in CONTROLLERS.names() if CONTROLLERS.factory(name).__module__.split(".")[0] in PACKAGES]
    for expert in (*ours, None):
        env = parallel_env(base_controller=expert, episode_seconds=0.2)
        env.reset(seed=0)
        while env.agents:
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
    for teams, parallel in ((2, False), (16, True)):
        vec = FormationVectorEnv(teams, parallel=parallel, episode_seconds=0.2)
        vec.reset(seed=0)
        for _ in range(12):  # past an autoreset
            vec.step(np.zeros((teams, 4, 2), np.float32))
    controller, trigger = resolve_controller("paper")
    simulate(ScenarioConfig(episode_seconds=0.1), controller, trigger)
    for mode in ("relative", "dynamic", "absolute", "every_sample"):
        apply_trigger(np.zeros(3), TriggerConfig(mode))
    seconds = time.perf_counter() - t0
    if verbose:
        from .jit import CACHE_DIR

        print(f"nmr_env: kernels compiled or loaded in {seconds:.1f} s (cache: {CACHE_DIR})")
    return seconds
