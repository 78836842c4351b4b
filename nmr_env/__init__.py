"""nmr_env: wheel-level nonholonomic robots in leader-follower formation.

Physics (:mod:`~nmr_env.dynamics`), leader trajectories (:mod:`~nmr_env.leader`), formation
geometry and barriers (:mod:`~nmr_env.formation`), the event-triggered actuator channel
(:mod:`~nmr_env.trigger`), the controller protocol (:mod:`~nmr_env.controller`), the
compiled engine (:mod:`~nmr_env.engine`) and the PettingZoo env (:mod:`~nmr_env.env`,
versioned as :mod:`~nmr_env.formation_v0`).
"""

from gymnasium.envs.registration import register, registry

from .controller import ComputedTorqueController, Controller, compile_kernel
from .dynamics import RobotParams
from .env import EnvConfig, FormationEnv, RewardWeights
from .formation import FormationSpec
from .leader import (
    CallableLeader,
    CircleLeader,
    FigureEightLeader,
    PaperLeader,
    SampledLeader,
    StraightLeader,
)
from .scenario import ScenarioConfig, simulate
from .trigger import TriggerConfig

__all__ = [
    "CallableLeader", "CircleLeader", "ComputedTorqueController", "Controller", "EnvConfig",
    "FigureEightLeader", "FormationEnv", "FormationSpec", "PaperLeader", "REGISTERED_IDS",
    "RewardWeights", "RobotParams", "SampledLeader", "ScenarioConfig", "StraightLeader",
    "TriggerConfig", "compile_kernel", "simulate",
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
    if _id not in registry:
        register(id=_id, entry_point="nmr_env.single_agent:CentralizedFormationEnv",
                 kwargs=_kwargs, max_episode_steps=None)
