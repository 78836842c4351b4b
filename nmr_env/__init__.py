"""nmr_env: wheel-level nonholonomic robots in leader-follower formation.

Physics (:mod:`~nmr_env.dynamics`), leader trajectories (:mod:`~nmr_env.leader`), formation
geometry and barriers (:mod:`~nmr_env.formation`), the event-triggered actuator channel
(:mod:`~nmr_env.trigger`), the controller protocol (:mod:`~nmr_env.controller`), names of
controllers and trigger rules (:mod:`~nmr_env.registry`), the compiled engine
(:mod:`~nmr_env.engine`: its declared layout :mod:`~nmr_env.layout` and the stages of a sample
:mod:`~nmr_env.stages`), the task layer (:mod:`~nmr_env.observation`, :mod:`~nmr_env.reward`)
and the PettingZoo env (:mod:`~nmr_env.env`, versioned as :mod:`~nmr_env.formation_v0`).
"""

from gymnasium.envs import registration as _gym_registration

from . import jit as _jit  # first: it places numba's cache before any kernel is decorated  # noqa: F401
from .controller import ComputedTorqueController, Controller, compile_kernel
from .dynamics import RobotParams
from .env import EnvConfig, FormationEnv
from .formation import FormationSpec
from .leader import (
    CallableLeader,
    CircleLeader,
    FigureEightLeader,
    PaperLeader,
    SampledLeader,
    StraightLeader,
)
from .registry import make_controller, make_trigger, register_controller, register_trigger
from .reward import RewardWeights
from .scenario import ScenarioConfig, simulate
from .trigger import TriggerConfig

__all__ = [
    "CallableLeader", "CircleLeader", "ComputedTorqueController", "Controller", "EnvConfig",
    "FigureEightLeader", "FormationEnv", "FormationSpec", "PaperLeader", "REGISTERED_IDS",
    "RewardWeights", "RobotParams", "SampledLeader", "ScenarioConfig", "StraightLeader",
    "TriggerConfig", "compile_kernel", "make_controller", "make_trigger", "register_controller",
    "register_trigger", "simulate",
]

# The one registration table: id -> keyword arguments of the centralised view.
_REGISTRY = {
    "nmr_env/Formation-v0": {},
    "nmr_env/FormationNoExpert-v0": {"base_controller": None, "residual_limit": (20.0, 20.0)},
    "nmr_env/FormationCircle-v0": {"leader": "circle"},
    "nmr_env/FormationFigureEight-v0": {"leader": "figure_eight"},
}
REGISTERED_IDS = tuple(_REGISTRY)

for _id, _kwargs in _REGISTRY.items():
    if _id not in _gym_registration.registry:
        _gym_registration.register(id=_id, entry_point="nmr_env.single_agent:CentralizedFormationEnv",
                                   kwargs=_kwargs, max_episode_steps=None)
