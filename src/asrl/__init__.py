"""asrl: reinforcement learning with several auxiliary rewards at once (ASR, Fu et al. 2019)."""

from asrl.algos import (
    A2C,
    ACER,
    ASR,
    LSRH,
    METHODS,
    PPO,
    TRPO,
    A2CConfig,
    ACERConfig,
    ASRConfig,
    Ensemble,
    EnsembleConfig,
    PPOConfig,
    TRPOConfig,
)
from asrl.envs import make as make_env

__version__ = "0.1.0"
__all__ = [
    "A2C",
    "A2CConfig",
    "ACER",
    "ACERConfig",
    "Ensemble",
    "EnsembleConfig",
    "ASR",
    "ASRConfig",
    "LSRH",
    "PPO",
    "PPOConfig",
    "METHODS",
    "TRPO",
    "TRPOConfig",
    "__version__",
    "make_env",
]
