"""What a model is made of at a point of training, and its save / load (a part of ``Algorithm``).

``state_dict()`` is everything needed to continue exactly (Stable-Baselines3's
``_get_torch_save_params`` and more): the config and network shapes, the env's identity and (for
the built-in envs) its state, every counter and RNG, the normalisation statistics, and the state
dict of every network and optimiser the method declares (``_modules`` / ``_optimizers``, by
key). ``load_state_dict`` puts one back into a model built with the same config. The file that
holds it, and the fields retired since, are ``asrl.algos.checkpoint``'s.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import warnings
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch

from asrl.algos import checkpoint
from asrl.algos.config import AlgoConfig
from asrl.envs.core import MultiRewardVecEnv, space_to_dict
from asrl.logger import Logger
from asrl.nets import NetSpec
from asrl.normalize import ObsNormalizer, ReturnScaler

Self = TypeVar("Self", bound="Persistence")


class Persistence:
    """``state_dict`` / ``load_state_dict`` / ``save`` / ``load`` of ``Algorithm`` (which sets
    these attributes)."""

    method: ClassVar[str]
    config_cls: ClassVar[type[AlgoConfig]]
    config: AlgoConfig
    env: MultiRewardVecEnv
    net_spec: NetSpec
    seed: int
    logger: Logger
    num_timesteps: int
    num_updates: int
    wall_time: float
    action_rng: np.random.Generator
    shuffle_rng: np.random.Generator
    predict_rng: np.random.Generator
    obs_norm: ObsNormalizer | None
    reward_scaler: ReturnScaler | None
    _obs: np.ndarray | None

    if TYPE_CHECKING:  # Algorithm's constructor, which ``load`` calls

        def __init__(self, env: Any, config: Any = None, seed: int = 0,
                     logger: Logger | None = None) -> None: ...  # fmt: skip

    # -- what a method owns -------------------------------------------------------------------
    def _modules(self) -> dict[str, torch.nn.Module]:
        """The networks this method owns, by checkpoint key (``state_dict`` walks these)."""
        raise NotImplementedError

    def _optimizers(self) -> dict[str, Any]:
        """Its optimisers and trainers (each with ``state_dict`` / ``load_state_dict``), by
        checkpoint key."""
        raise NotImplementedError

    def _extra_state(self) -> dict[str, Any]:
        """Method-specific state besides modules and optimisers (ASR: its degenerate-update
        count; ACER: its replay buffer)."""
        return {}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        """Restore what ``_extra_state`` returned."""

    def optim_format(self) -> str:
        """``numpy`` when any optimiser keeps its state in the numpy kernels' layout, else
        ``torch`` (their states do not convert: a checkpoint moved between the two restarts its
        optimisers)."""
        formats = {getattr(o, "state_format", "torch") for o in self._optimizers().values()}
        return "numpy" if "numpy" in formats else "torch"

    # -- the state ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly, as tensors, numbers, strings, lists and dicts
        (so ``torch.load(weights_only=True)`` reads it back): a snapshot, sharing no storage
        with the model (unlike a torch module's ``state_dict``), so training on does not change
        it."""
        return copy.deepcopy(self._live_state())

    def _live_state(self) -> dict[str, Any]:
        """``state_dict()`` without the copy: its tensors may be the model's own (``save``
        serialises it at once, so a pixel run's replay buffer is not copied twice)."""
        get_env_state = getattr(self.env, "get_state", None)
        state = {k: m.state_dict() for k, m in self._modules().items()}
        state.update({k: o.state_dict() for k, o in self._optimizers().items()})
        env = self.env
        return {
            "format": checkpoint.FORMAT, "method": self.method,
            "config": dataclasses.asdict(self.config),
            "net_spec": dataclasses.asdict(self.net_spec),
            "reward_names": list(env.reward_names), "env_name": env.name,
            "env_options": getattr(env, "options", None), "num_envs": env.num_envs,
            "spaces": {"observation": space_to_dict(env.single_observation_space),
                       "action": space_to_dict(env.single_action_space)},
            "seed": self.seed, "num_timesteps": self.num_timesteps,
            "num_updates": self.num_updates, "num_episodes": self.logger.num_episodes,
            "wall_time": self.wall_time, "state": state, "optim_format": self.optim_format(),
            "rng": {"action": self.action_rng.bit_generator.state,
                    "shuffle": self.shuffle_rng.bit_generator.state,
                    "predict": self.predict_rng.bit_generator.state},
            "obs": None if self._obs is None else torch.from_numpy(np.array(self._obs)),
            "env_state": checkpoint.to_tensors(get_env_state())
            if get_env_state and self._obs is not None else None,
            "extra": self._extra_state(),
            "normalization": {
                "obs": None if self.obs_norm is None else self.obs_norm.state_dict(),
                "reward": None if self.reward_scaler is None else self.reward_scaler.state_dict(),
            },
        }  # fmt: skip

    def load_state_dict(self, data: dict[str, Any], restore_env: bool = True) -> None:
        """Put ``state_dict()``'s output (this model's method and config) back; with
        ``restore_env`` also the envs' state where they can take it."""
        state = dict(data["state"])
        for key, module in self._modules().items():
            try:
                module.load_state_dict(state[key])
            except RuntimeError as e:  # missing / unexpected keys, other shapes
                first = str(e).strip().splitlines()[-1].strip()
                raise ValueError(
                    f"the checkpoint's {key} network (saved on {data.get('env_name')!r}) does "
                    f"not fit the env {self.env.name!r} (other observations or actions): {first}"
                ) from None
        same_format = data.get("optim_format", self.optim_format()) == self.optim_format()
        for key, optim in self._optimizers().items():
            if key not in state:
                continue
            if same_format:
                optim.load_state_dict(state[key])
                continue
            # saved by the other kernels (another device, fast=False, or a version whose step
            # for this method was torch's): the optimiser's moments start afresh
            warnings.warn(f"{key} state saved by other kernels ({data.get('optim_format')} "
                          f"layout, this model's is {self.optim_format()}); restarting it",
                          stacklevel=3)  # fmt: skip
            if hasattr(optim, "pull"):
                optim.pull()
        self.num_timesteps = int(data["num_timesteps"])
        self.num_updates = int(data["num_updates"])
        self.wall_time = float(data.get("wall_time", 0.0))
        self.logger.resume(int(data.get("num_episodes", 0)))
        rng = data.get("rng") or {}
        for key in ("action", "shuffle", "predict"):
            if key in rng:
                getattr(self, f"{key}_rng").bit_generator.state = rng[key]
        set_env_state = getattr(self.env, "set_state", None)
        # an env that cannot be put back (envpool, Gymnasium ids) starts fresh episodes on resume
        env_restored = (restore_env and data.get("env_state") is not None
                        and set_env_state is not None)  # fmt: skip
        if env_restored and set_env_state is not None:
            set_env_state(checkpoint.to_numpy(data["env_state"]))
            self._obs = data["obs"].numpy()
        self._load_extra_state(data.get("extra") or {})
        norm = data.get("normalization") or {}
        for key, part in (("obs", self.obs_norm), ("reward", self.reward_scaler)):
            if part is None:
                continue
            if norm.get(key) is None:
                raise ValueError(f"the checkpoint has no {key} normalisation statistics, but "
                                 f"the config asks for them")  # fmt: skip
            if isinstance(part, ReturnScaler):  # the envs' running returns: only to go on
                part.load_state_dict(norm[key], returns=env_restored)
            else:
                part.load_state_dict(norm[key])

    # -- files --------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """``state_dict()`` to ``path`` (``.pt`` added when it has no suffix), atomically.
        Loadable with ``torch.load(weights_only=True)``."""
        checkpoint.write(self._live_state(), checkpoint.with_suffix(path))

    @classmethod
    def load(
        cls: type[Self],
        path: str | os.PathLike[str],
        env: MultiRewardVecEnv | str | None = None,
        device: str | None = None,
        logger: Logger | None = None,
        restore_env: bool = True,
    ) -> Self:
        """Rebuild from ``save`` and continue where it stopped.

        ``env`` defaults to the saved built-in env with its saved options (an env made with your
        own potentials must be passed again); ``device`` overrides the saved config's;
        ``restore_env=False`` keeps ``env`` as it is (to evaluate the policy on other envs).
        """
        path = checkpoint.existing(path)
        data = checkpoint.read(path)
        if data["method"] != cls.method:
            raise ValueError(
                f"{path}: checkpoint is of method {data['method']!r}, not {cls.method!r}"
            )
        config = checkpoint.config_from_dict(cls.config_cls, data["config"])
        if device is not None:
            config = dataclasses.replace(config, device=device)
        env = env if env is not None else checkpoint.saved_env(path, data, config)
        model = cls(env, config, seed=data["seed"], logger=logger)
        checkpoint.check_same_env(path, data, model.env)
        model.load_state_dict(data, restore_env)
        return model
