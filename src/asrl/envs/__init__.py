"""Multi-reward vector environments: ``make(name, num_envs, seed, gamma, **options)``."""

from asrl.envs.core import MultiRewardVecEnv
from asrl.envs.registry import env_names, list_envs, make
from asrl.envs.shaping import Potential, shaped_rewards

__all__ = ["MultiRewardVecEnv", "Potential", "env_names", "list_envs", "make", "shaped_rewards"]
