"""Learning methods. ``METHODS`` maps CLI names to classes."""

from asrl.algos.base import OnPolicyAlgorithm, load_checkpoint
from asrl.algos.trpo import LSRH, TRPO, TRPOConfig

METHODS: dict[str, type[OnPolicyAlgorithm]] = {"trpo": TRPO, "lsrh": LSRH}

__all__ = ["LSRH", "METHODS", "OnPolicyAlgorithm", "TRPO", "TRPOConfig", "load_checkpoint"]
