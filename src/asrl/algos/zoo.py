"""The ``zoo`` presets: rl-baselines3-zoo's tuned hyperparameters, mapped onto our configs.

Sources: ``hyperparams/trpo.yml`` (sb3-contrib TRPO), ``hyperparams/ppo.yml`` and
``hyperparams/a2c.yml`` (Stable-Baselines3) of the rl-baselines3-zoo repository, for CartPole-v1,
MountainCar-v0 and Acrobot-v1, and for MountainCarContinuous-v0 (TRPO and PPO; tables below). A
field the zoo leaves out takes the library's default, and those defaults are mapped too (the third
column says which is which). LSRH, ASR and the ensembles take TRPO's entry. ``zoo: normalize:
true`` is VecNormalize with its defaults (``norm_obs`` and ``norm_reward``, gamma the learner's,
clip 10, epsilon 1e-8): here ``normalize_obs`` and ``normalize_reward`` (``asrl.normalize``).

TRPO (sb3-contrib ``TRPO``):

=====================================  ==========================  ==========  ==========  =======
zoo / sb3-contrib field                our ``TRPOConfig`` field    CartPole    MountainCar Acrobot
=====================================  ==========================  ==========  ==========  =======
normalize                              normalize_obs,              no          yes         yes
                                       normalize_reward
n_envs                                 num_envs                    2           2           2
n_steps (per env) x n_envs             batch_size                  512x2=1024  1024x2=2048 2048
batch_size (critic minibatch; 128)     vf_batch                    512         128         128
n_critic_updates (10)                  vf_iters                    20          20          10
learning_rate (1e-3, critic Adam)      vf_stepsize                 1e-3        1e-3        1e-3
Adam eps (SB3 policies: 1e-5)          vf_eps                      1e-5        1e-5        1e-5
gamma (0.99)                           gamma                       0.99        0.99        0.99
gae_lambda (0.95)                      lam                         0.98        0.95        0.95
target_kl (0.01): step size            max_kl                      0.01        0.01        0.01
target_kl: acceptance ``kl < target``  line_search_kl_factor       1.0         1.0         1.0
cg_damping (0.1)                       cg_damping                  1e-3        0.1         0.1
cg_max_steps (15)                      cg_iters                    15          15          15
sub_sampling_factor (1)                fvp_subsample               1           1           1
line_search_max_iter (10)              line_search_backtracks      10          10          10
line_search_shrinking_factor (0.8)     line_search_shrink          0.8         0.8         0.8
normalize_advantage (True)             normalize_advantages        yes         yes         yes
timeouts bootstrapped (SB3 buffers)    bootstrap_truncated         yes         yes         yes
net_arch pi/vf [64, 64], Tanh          hidden, activation          64x64 tanh  64x64 tanh  same
ortho_init (gains sqrt 2, 0.01, 1)     (always, ``asrl.nets``)     yes         yes         yes
=====================================  ==========================  ==========  ==========  =======

Not expressed: sb3-contrib takes KL(new || old) in its line search, we KL(old || new) (equal to
second order, and the step size uses the same Fisher); it accepts ``kl < target_kl`` and a strict
improvement, we ``<=`` and ``>= 0``.

PPO (SB3 ``PPO``):

=====================================  ==========================  ==========  ==========  =======
zoo / SB3 field                        our ``PPOConfig`` field     CartPole    MountainCar Acrobot
=====================================  ==========================  ==========  ==========  =======
normalize                              normalize_obs/_reward       no          yes         yes
n_envs                                 num_envs                    8           16          16
n_steps x n_envs                       batch_size                  32x8=256    16x16=256   256x16
batch_size (minibatch; 64)             minibatches = batch / mb    256: 1      64: 4       64: 64
n_epochs (10)                          epochs                      20          4           4
gamma (0.99)                           gamma                       0.98        0.99        0.99
gae_lambda (0.95)                      lam                         0.8         0.98        0.94
learning_rate (3e-4; ``lin_``: linear) lr, lr_decay                1e-3, yes   3e-4, no    3e-4, no
clip_range (0.2; ``lin_``: linear)     clip, clip_decay            0.2, yes    0.2, no     0.2, no
clip_range_vf (None)                   clip_value                  no          no          no
vf_coef (0.5) x mse                    vf_coef x 0.5 mse           1.0         1.0         1.0
ent_coef (0.0)                         ent_coef                    0.0         0.0         0.0
max_grad_norm (0.5)                    max_grad_norm               0.5         0.5         0.5
Adam eps (1e-5)                        adam_eps                    1e-5        1e-5        1e-5
=====================================  ==========================  ==========  ==========  =======

A2C (SB3 ``A2C``):

=====================================  ==========================  ==========  ==========  =======
zoo / SB3 field                        our ``A2CConfig`` field     CartPole    MountainCar Acrobot
=====================================  ==========================  ==========  ==========  =======
normalize                              normalize_obs/_reward       no          yes         yes
n_envs                                 num_envs                    8           16          16
n_steps (5)                            n_steps                     5           5           5
learning_rate (7e-4, constant)         lr, lr_decay                7e-4, no    7e-4, no    same
RMSprop alpha 0.99, rms_prop_eps 1e-5  alpha, eps                  0.99, 1e-5  same        same
gae_lambda (1.0)                       (always 1: n-step return)   1.0         1.0         1.0
vf_coef (0.5) x mse                    vf_coef x mse               0.5         0.5         0.5
ent_coef (0.0)                         ent_coef                    0.0         0.0         0.0
max_grad_norm (0.5)                    max_grad_norm               0.5         0.5         0.5
normalize_advantage (False)            (never)                     no          no          no
=====================================  ==========================  ==========  ==========  =======

Pendulum-v1 and LunarLander-v3 (Gymnasium ids: ``asrl train --env Pendulum-v1``; LunarLander
needs the ``box2d`` extra), the zoo's tuned entries (LunarLander's are for v2, the same task):

- TRPO: Pendulum 2 envs x 1024 steps (batch 2048), gamma 0.9, 15 critic epochs; LunarLander
  2 x 512 (batch 1024), CG damping 0.01, lambda 0.98, 15 critic epochs; sb3-contrib's
  defaults otherwise (as for the classic envs). Pendulum's entry explores with gSDE
  (``use_sde``, resampled every 4 steps): not expressed.
- PPO: Pendulum 4 envs x 1024 (batch 4096), minibatch 64 (64 minibatches), 10 epochs, gamma
  0.9, lambda 0.95, lr 1e-3, clip 0.2 (its gSDE: not expressed); LunarLander 16 x 1024 (batch
  16384), minibatch 64 (256), 4 epochs, gamma 0.999, lambda 0.98, entropy 0.01.
- A2C: Pendulum normalised, 8 envs x 8 steps, gamma 0.9, vf 0.4, lr 7e-4 decayed linearly,
  log std -2 (its gSDE, ``gae_lambda`` 0.9, ``normalize_advantage: False`` and
  ``ortho_init=False``: not expressed; asrl's A2C bootstraps n-step returns); LunarLander 8
  envs x 5 steps, gamma 0.995, lr 8.3e-4 decayed linearly, entropy 1e-5.

MountainCarContinuous-v0 (continuous actions; the zoo tunes TRPO and PPO, not A2C):

=====================================  ==========================  =============================
zoo / SB3 field                        our field                   TRPO            PPO
=====================================  ==========================  =============================
normalize                              normalize_obs/_reward       yes             yes
n_envs                                 num_envs                    2               1
n_steps x n_envs                       batch_size                  2048x2=4096     8x1=8
batch_size (minibatch)                 vf_batch / minibatches      128 (default)   256 > 8: 1
n_critic_updates / n_epochs            vf_iters / epochs           10 (default)    10
learning_rate                          vf_stepsize / lr            1e-3            7.77e-5
gamma, gae_lambda                      gamma, lam                  0.99, 0.95      0.9999, 0.9
clip_range                             clip                        -               0.1
ent_coef                               ent_coef                    0.0             0.00429
vf_coef x mse                          vf_coef x 0.5 mse           -               0.19: 0.38
max_grad_norm                          max_grad_norm               -               5
log_std_init                           log_std_init                0 (default)     -3.29
use_sde, sde_sample_freq               (not expressed)             True, 4         True
ortho_init                             (always orthogonal)         True            False
=====================================  ==========================  =============================

MuJoCo, Hopper / HalfCheetah / Walker2d (the zoo tuned them on v3/v4; we run v5):

- TRPO (``trpo.yml``, ``mujoco-defaults``): normalize, 2 envs x 1024 steps (batch 2048),
  critic minibatch 128, 20 critic epochs at 1e-3, gamma 0.99, lambda 0.95, CG 25 iterations,
  damping 0.1, Fisher products on every sample, max KL 0.01 (HalfCheetah: ``target_kl`` 0.04),
  the sb3-contrib defaults otherwise (64x64 tanh, log std 0) as for the classic envs.
- PPO (``ppo.yml``'s tuned v3 entries): normalize, 1 env x 512 steps; minibatch 32 (Hopper,
  Walker2d: 16 minibatches) or 64 (HalfCheetah: 8); Hopper gamma 0.999, lambda 0.99, lr
  9.80828e-5, ent 0.00229519, clip 0.2, 5 epochs, grad clip 0.7, vf 0.835671; HalfCheetah gamma
  0.98, lambda 0.92, lr 2.0633e-5, ent 0.000401762, clip 0.1, 20 epochs, grad clip 0.8, vf
  0.58096; Walker2d gamma 0.99, lambda 0.95, lr 5.05041e-5, ent 0.000585045, clip 0.1, 20
  epochs, grad clip 1, vf 0.871923 (``vf_coef`` here is twice SB3's, as in the PPO table).
  Hopper and HalfCheetah set ``policy_kwargs`` log_std_init -2, ReLU, 256x256 for actor and
  critic: ``log_std_init``, ``activation``, ``hidden``; their ``ortho_init=False`` is not
  expressed (asrl always initialises orthogonally).

Not expressed: the zoo's MountainCarContinuous entries explore with gSDE (state-dependent
noise, resampled every 4 steps for TRPO); asrl's Gaussian has a state-independent log std, so
these presets are the zoo's numbers without that part, and learning speed against the zoo's
own runs is not comparable there. SB3 evaluates linear schedules on the progress after the
rollout, we before it (Baselines' order); for PPO the difference is one rollout in the whole run.
"""

from __future__ import annotations

from typing import Any

from asrl.envs.specs import SPECS

# fmt: off
_NORMALIZE = {"normalize_obs": True, "normalize_reward": True}
_TRPO_COMMON = {"num_envs": 2, "vf_stepsize": 1e-3, "vf_eps": 1e-5, "gamma": 0.99, "lam": 0.95,
                "max_kl": 0.01, "line_search_kl_factor": 1.0, "cg_damping": 0.1, "cg_iters": 15,
                "fvp_subsample": 1, "line_search_backtracks": 10, "line_search_shrink": 0.8,
                "normalize_advantages": True, "bootstrap_truncated": True, "vf_batch": 128,
                "vf_iters": 10}
_PPO_COMMON = {"epochs": 10, "gamma": 0.99, "lam": 0.95, "lr": 3e-4, "lr_decay": False,
               "clip": 0.2, "clip_decay": False, "clip_value": False, "vf_coef": 1.0,
               "ent_coef": 0.0, "max_grad_norm": 0.5, "adam_eps": 1e-5}
_A2C_COMMON = {"n_steps": 5, "lr": 7e-4, "lr_decay": False, "alpha": 0.99, "eps": 1e-5,
               "vf_coef": 0.5, "ent_coef": 0.0, "max_grad_norm": 0.5, "gamma": 0.99}

# the zoo's MuJoCo TRPO entries (trpo.yml, ``mujoco-defaults`` = ``pybullet-defaults``, v4)
_TRPO_MUJOCO = {**_TRPO_COMMON, **_NORMALIZE, "batch_size": 2048, "vf_batch": 128,
                "cg_iters": 25, "cg_damping": 0.1, "vf_iters": 20, "lam": 0.95}
# ppo.yml's tuned MuJoCo entries (v3): one env of 512 steps; net and log std where they set them
_PPO_MUJOCO = {**_PPO_COMMON, **_NORMALIZE, "num_envs": 1, "batch_size": 512}
_PPO_MUJOCO_NET = {"hidden": (256, 256), "activation": "relu", "log_std_init": -2.0}

ZOO: dict[str, dict[str, dict[str, Any]]] = {
    "trpo": {
        "CartPole": {**_TRPO_COMMON, "batch_size": 1024, "vf_batch": 512, "cg_damping": 1e-3,
                     "lam": 0.98, "vf_iters": 20},
        "MountainCar": {**_TRPO_COMMON, **_NORMALIZE, "batch_size": 2048, "vf_iters": 20},
        "Acrobot": {**_TRPO_COMMON, **_NORMALIZE, "batch_size": 2048},
        "MountainCarContinuous": {**_TRPO_COMMON, **_NORMALIZE, "batch_size": 4096},
        "Hopper": _TRPO_MUJOCO,
        "Walker2d": _TRPO_MUJOCO,
        "HalfCheetah": {**_TRPO_MUJOCO, "max_kl": 0.04},
        "Pendulum": {**_TRPO_COMMON, "batch_size": 2048, "gamma": 0.9, "vf_iters": 15},
        "LunarLander": {**_TRPO_COMMON, "batch_size": 1024, "cg_damping": 0.01, "lam": 0.98,
                        "vf_iters": 15},
    },
    "ppo": {
        "CartPole": {**_PPO_COMMON, "num_envs": 8, "batch_size": 256, "minibatches": 1,
                     "epochs": 20, "gamma": 0.98, "lam": 0.8, "lr": 1e-3, "lr_decay": True,
                     "clip_decay": True},
        "MountainCar": {**_PPO_COMMON, **_NORMALIZE, "num_envs": 16, "batch_size": 256,
                        "minibatches": 4, "epochs": 4, "lam": 0.98},
        "Acrobot": {**_PPO_COMMON, **_NORMALIZE, "num_envs": 16, "batch_size": 4096,
                    "minibatches": 64, "epochs": 4, "lam": 0.94},
        "MountainCarContinuous": {**_PPO_COMMON, **_NORMALIZE, "num_envs": 1, "batch_size": 8,
                                  "minibatches": 1, "epochs": 10, "gamma": 0.9999, "lam": 0.9,
                                  "lr": 7.77e-5, "ent_coef": 0.00429, "clip": 0.1,
                                  "vf_coef": 0.38, "max_grad_norm": 5.0,
                                  "log_std_init": -3.29},
        "Hopper": {**_PPO_MUJOCO, "minibatches": 16, "gamma": 0.999, "lr": 9.80828e-05,
                   "ent_coef": 0.00229519, "clip": 0.2, "epochs": 5, "lam": 0.99,
                   "max_grad_norm": 0.7, "vf_coef": 2 * 0.835671, **_PPO_MUJOCO_NET},
        "HalfCheetah": {**_PPO_MUJOCO, "minibatches": 8, "gamma": 0.98, "lr": 2.0633e-05,
                        "ent_coef": 0.000401762, "clip": 0.1, "epochs": 20, "lam": 0.92,
                        "max_grad_norm": 0.8, "vf_coef": 2 * 0.58096, **_PPO_MUJOCO_NET},
        "Walker2d": {**_PPO_MUJOCO, "minibatches": 16, "gamma": 0.99, "lr": 5.05041e-05,
                     "ent_coef": 0.000585045, "clip": 0.1, "epochs": 20, "lam": 0.95,
                     "max_grad_norm": 1.0, "vf_coef": 2 * 0.871923},
        "Pendulum": {**_PPO_COMMON, "num_envs": 4, "batch_size": 4096, "minibatches": 64,
                     "epochs": 10, "gamma": 0.9, "lam": 0.95, "lr": 1e-3},
        "LunarLander": {**_PPO_COMMON, "num_envs": 16, "batch_size": 16384, "minibatches": 256,
                        "epochs": 4, "gamma": 0.999, "lam": 0.98, "ent_coef": 0.01},
    },
    "a2c": {
        "CartPole": {**_A2C_COMMON, "num_envs": 8},
        "MountainCar": {**_A2C_COMMON, **_NORMALIZE, "num_envs": 16},
        "Acrobot": {**_A2C_COMMON, **_NORMALIZE, "num_envs": 16},
        "Pendulum": {**_A2C_COMMON, **_NORMALIZE, "num_envs": 8, "n_steps": 8, "gamma": 0.9,
                     "vf_coef": 0.4, "lr_decay": True, "log_std_init": -2.0},
        "LunarLander": {**_A2C_COMMON, "num_envs": 8, "gamma": 0.995, "lr": 0.00083,
                        "lr_decay": True, "ent_coef": 1e-5},
    },
}
# fmt: on
# ZOO: algorithm -> our env name -> config fields.

GYMNASIUM_ZOO_IDS = {"Pendulum": "Pendulum-v1", "LunarLander": "LunarLander-v3"}
"""The zoo's entries for Gymnasium envs that are not built in (run as their Gymnasium ids) and
those ids (LunarLander: the zoo tuned v2, the same task before Gymnasium 1.0 renamed it v3)."""
GYM_IDS = {**{s.zoo_key: s.gym_id for s in SPECS.values() if s.zoo_key and s.gym_id},
           **GYMNASIUM_ZOO_IDS}  # fmt: skip
"""The keys of the zoo's entries and the Gymnasium ids they are for: the built-in envs' from
their env specs (``asrl.envs.specs``), then ``GYMNASIUM_ZOO_IDS``."""


ZOO_BUDGETS: dict[str, dict[str, int]] = {
    "trpo": {"CartPole": 100_000, "MountainCar": 150_000, "Acrobot": 100_000,
             "MountainCarContinuous": 50_000, "Hopper": 1_000_000, "HalfCheetah": 1_000_000,
             "Walker2d": 1_000_000, "Pendulum": 100_000, "LunarLander": 200_000},
    "ppo": {"CartPole": 100_000, "MountainCar": 1_000_000, "Acrobot": 1_000_000,
            "MountainCarContinuous": 20_000, "Hopper": 1_000_000, "HalfCheetah": 1_000_000,
            "Walker2d": 1_000_000, "Pendulum": 100_000, "LunarLander": 1_000_000},
    "a2c": {"CartPole": 500_000, "MountainCar": 1_000_000, "Acrobot": 500_000,
            "Pendulum": 1_000_000, "LunarLander": 200_000},
}  # fmt: skip
"""The zoo's ``n_timesteps`` per algorithm table and env: the default budget of a run (the
classic envs' TRPO budgets are those the zoo-classic study ran)."""


def zoo_env_name(env: object) -> object:
    """Our name for ``env`` where it is a Gymnasium id the zoo tuned (``CartPole-v1`` ->
    ``CartPole``), else ``env`` itself."""
    return next((n for n, gid in GYM_IDS.items() if env in (n, gid)), env)


def zoo_fields(algo: str | None, config_name: str, env: str | None) -> dict[str, Any]:
    """The zoo's fields for ``algo`` on ``env`` (our name or its Gymnasium id); errors name the
    envs that have an entry."""
    if algo is None or algo not in ZOO:
        raise ValueError(f"{config_name} has no zoo preset (rl-baselines3-zoo tunes TRPO, PPO "
                         "and A2C here); use paper")  # fmt: skip
    table = ZOO[algo]
    valid = ", ".join(f"{n} ({GYM_IDS[n]})" for n in table)
    if env is None:
        raise ValueError(f"the zoo preset depends on the env; it has entries for {valid}")
    name = zoo_env_name(env)
    if name not in table:
        raise ValueError(f"no zoo preset for env {env!r}; the zoo preset exists for {valid}")
    return dict(table[name])
