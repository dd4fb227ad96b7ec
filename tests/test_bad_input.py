"""Bad input, through the CLI and the Python API: one line that names the problem, the right exit
status, no traceback, and nothing already written is changed."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from asrl import TRPO, A2CConfig, ACERConfig, EnsembleConfig, PPOConfig, TRPOConfig
from asrl.cli import main
from asrl.experiments.runner import train_run


class DictObsEnv(gym.Env):
    """A Gymnasium env with a Dict observation space (not supported: a clear error)."""

    observation_space = gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (2,))})
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        super().reset(seed=seed)
        return {"a": np.zeros(2, np.float32)}, {}

    def step(self, action):  # noqa: ANN001, ANN201
        return {"a": np.zeros(2, np.float32)}, 0.0, True, False, {}


gym.register("AsrlTestDictObs-v0", entry_point=DictObsEnv)


@pytest.fixture(scope="module")
def done_run(tmp_path_factory) -> Path:
    """A small finished run, copied by the cases that need one."""
    out = tmp_path_factory.mktemp("runs") / "done"
    train_run("CartPole", "trpo", 0, 1024, out)
    return out


def _snapshot(folder: Path) -> dict[str, bytes]:
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(folder.rglob("*")) if p.name != ".lock"}  # fmt: skip


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for p in src.iterdir():
        if p.is_file() and p.name != ".lock":
            (dst / p.name).write_bytes(p.read_bytes())
    return dst


TRAIN = ["train", "--env", "CartPole", "--method", "trpo", "--steps", "1024", "--no-progress",
         "--preset", "paper"]  # fmt: skip
PPO = ["train", "--env", "CartPole", "--method", "ppo", "--steps", "2048", "--no-progress",
       "--preset", "paper"]  # fmt: skip
A2C = ["train", "--env", "CartPole", "--method", "a2c", "--steps", "2048", "--no-progress",
       "--preset", "paper"]  # fmt: skip
ACER = ["train", "--env", "CartPole", "--method", "acer", "--steps", "2048", "--no-progress",
        "--preset", "paper"]  # fmt: skip
ASR = ["train", "--env", "CartPole", "--method", "asr-shrinking", "--steps", "1024",
       "--no-progress", "--preset", "paper"]  # fmt: skip
SWEEP = ["sweep", "--preset", "quick", "--methods", "trpo", "--seeds", "0", "--steps", "1024",
         "--no-progress"]  # fmt: skip


def _prep_resume_edited(run: Path) -> None:
    (run / "done.json").unlink()
    cfg = json.loads((run / "config.json").read_text())
    cfg["overrides"] = {"max_kl": 0.02}
    (run / "config.json").write_text(json.dumps(cfg))


def _prep_no_checkpoint(run: Path) -> None:
    (run / "done.json").unlink()
    (run / "checkpoint.pt").unlink()


def _prep_ckpt_folder(run: Path) -> None:
    (run / "done.json").unlink()
    (run / "checkpoint.pt").unlink()
    (run / "checkpoint.pt").mkdir()


def _prep_ckpt_garbage(run: Path) -> None:
    (run / "done.json").unlink()
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint at all")


def _prep_module_env(run: Path) -> None:
    cfg = json.loads((run / "config.json").read_text())
    cfg["env"] = "os:system"
    (run / "config.json").write_text(json.dumps(cfg))


# (id, argv with {out} / {run} / {tmp}, a preparation of the existing run or None, exit status,
# a fragment the one-line message must contain)
CLI_CASES = [
    ("unknown-env", ["train", "--env", "Nope", "--method", "trpo", "--out", "{out}"], None, 2,
     "unknown env 'Nope'"),
    ("unknown-method", ["train", "--env", "CartPole", "--method", "nope", "--out", "{out}"], None,
     2, "unknown method 'nope'"),
    ("steps-zero", [*TRAIN, "--steps", "0", "--out", "{out}"], None, 2, "--steps must be positive"),
    ("hidden-negative", [*TRAIN, "--set", "hidden=-4,8", "--out", "{out}"], None, 2,
     "hidden must be one or more positive layer sizes"),
    ("hidden-zero", [*TRAIN, "--set", "hidden=0", "--out", "{out}"], None, 2, "hidden must be"),
    ("hidden-empty", [*TRAIN, "--set", "hidden=,", "--out", "{out}"], None, 2, "hidden"),
    ("max-kl-inf", [*TRAIN, "--set", "max_kl=inf", "--out", "{out}"], None, 2,
     "max_kl must be a finite number"),
    ("lam-nan", [*TRAIN, "--set", "lam=nan", "--out", "{out}"], None, 2, "lam must be a finite"),
    ("max-kl-negative", [*TRAIN, "--set", "max_kl=-1", "--out", "{out}"], None, 2, "max_kl"),
    ("kl-factor-zero", [*TRAIN, "--set", "line_search_kl_factor=0", "--out", "{out}"], None, 2,
     "TRPOConfig.line_search_kl_factor must be > 0, got 0.0"),
    ("kl-factor-negative", [*TRAIN, "--set", "line_search_kl_factor=-1.5", "--out", "{out}"],
     None, 2, "line_search_kl_factor must be > 0, got -1.5"),
    ("kl-factor-inf", [*TRAIN, "--set", "line_search_kl_factor=inf", "--out", "{out}"], None, 2,
     "line_search_kl_factor must be a finite number, got inf"),
    ("asr-kl-factor-zero", [*ASR, "--set", "line_search_kl_factor=0", "--out", "{out}"], None, 2,
     "ASRConfig.line_search_kl_factor must be > 0, got 0.0"),
    ("trpo-ent-coef-negative", [*TRAIN, "--set", "ent_coef=-0.01", "--out", "{out}"], None, 2,
     "TRPOConfig.ent_coef must be >= 0, got -0.01"),
    ("cg-damping-negative", [*TRAIN, "--set", "cg_damping=-1", "--out", "{out}"], None, 2,
     "TRPOConfig.cg_damping must be >= 0, got -1.0"),
    ("lam-above-one", [*TRAIN, "--set", "lam=1.5", "--out", "{out}"], None, 2,
     "TRPOConfig.lam must be in [0, 1], got 1.5"),
    ("reward-weights-nan", [*TRAIN, "--set", "reward_weights=-1,nan,0", "--out", "{out}"], None,
     2, "TRPOConfig.reward_weights must hold finite numbers only, got (-1.0, nan, 0.0)"),
    ("reward-weights-inf", [*TRAIN, "--set", "reward_weights=1,inf,0", "--out", "{out}"], None,
     2, "reward_weights must hold finite numbers only"),
    ("reward-weights-negative", [*TRAIN, "--set", "reward_weights=1,-1,0", "--out", "{out}"],
     None, 2, "reward_weights must be one finite weight >= 0 per reward column, not all 0"),
    ("reward-weights-zero", [*TRAIN, "--set", "reward_weights=0,0,0", "--out", "{out}"], None, 2,
     "reward_weights must be one finite weight >= 0 per reward column, not all 0"),
    ("activation-unknown", [*TRAIN, "--set", "activation=gelu", "--out", "{out}"], None, 2,
     "TRPOConfig.activation must be one of relu, tanh, got 'gelu'"),
    ("ppo-lam-above-one", [*PPO, "--set", "lam=1.5", "--out", "{out}"], None, 2,
     "PPOConfig.lam must be in [0, 1], got 1.5"),
    ("ppo-lam-negative", [*PPO, "--set", "lam=-0.1", "--out", "{out}"], None, 2,
     "PPOConfig.lam must be in [0, 1], got -0.1"),
    ("ppo-max-grad-norm-negative", [*PPO, "--set", "max_grad_norm=-0.5", "--out", "{out}"], None,
     2, "PPOConfig.max_grad_norm must be > 0, got -0.5"),
    ("ppo-max-grad-norm-zero", [*PPO, "--set", "max_grad_norm=0", "--out", "{out}"], None, 2,
     "PPOConfig.max_grad_norm must be > 0, got 0.0"),
    ("ppo-adam-eps-zero", [*PPO, "--set", "adam_eps=0", "--out", "{out}"], None, 2,
     "PPOConfig.adam_eps must be > 0, got 0.0"),
    ("ppo-adam-eps-negative", [*PPO, "--set", "adam_eps=-1e-5", "--out", "{out}"], None, 2,
     "PPOConfig.adam_eps must be > 0, got -1e-05"),
    ("ppo-vf-coef-negative", [*PPO, "--set", "vf_coef=-0.5", "--out", "{out}"], None, 2,
     "PPOConfig.vf_coef must be >= 0, got -0.5"),
    ("ppo-ent-coef-negative", [*PPO, "--set", "ent_coef=-0.01", "--out", "{out}"], None, 2,
     "PPOConfig.ent_coef must be >= 0, got -0.01"),
    ("a2c-alpha-above-one", [*A2C, "--set", "alpha=1.5", "--out", "{out}"], None, 2,
     "A2CConfig.alpha must be in (0, 1), got 1.5"),
    ("a2c-alpha-one", [*A2C, "--set", "alpha=1", "--out", "{out}"], None, 2,
     "A2CConfig.alpha must be in (0, 1), got 1.0"),
    ("a2c-max-grad-norm-negative", [*A2C, "--set", "max_grad_norm=-0.5", "--out", "{out}"], None,
     2, "A2CConfig.max_grad_norm must be > 0, got -0.5"),
    ("a2c-max-grad-norm-zero", [*A2C, "--set", "max_grad_norm=0", "--out", "{out}"], None, 2,
     "A2CConfig.max_grad_norm must be > 0, got 0.0"),
    ("a2c-vf-coef-negative", [*A2C, "--set", "vf_coef=-0.5", "--out", "{out}"], None, 2,
     "A2CConfig.vf_coef must be >= 0, got -0.5"),
    ("a2c-ent-coef-negative", [*A2C, "--set", "ent_coef=-0.01", "--out", "{out}"], None, 2,
     "A2CConfig.ent_coef must be >= 0, got -0.01"),
    ("acer-alpha-above-one", [*ACER, "--set", "alpha=1.5", "--out", "{out}"], None, 2,
     "ACERConfig.alpha must be in (0, 1), got 1.5"),
    ("acer-q-coef-negative", [*ACER, "--set", "q_coef=-0.5", "--out", "{out}"], None, 2,
     "ACERConfig.q_coef must be >= 0, got -0.5"),
    ("acer-ent-coef-negative", [*ACER, "--set", "ent_coef=-0.01", "--out", "{out}"], None, 2,
     "ACERConfig.ent_coef must be >= 0, got -0.01"),
    ("acer-replay-ratio-negative", [*ACER, "--set", "replay_ratio=-1", "--out", "{out}"], None, 2,
     "ACERConfig.replay_ratio must be >= 0, got -1.0"),
    ("unknown-field", [*TRAIN, "--set", "nosuch=1", "--out", "{out}"], None, 2,
     "unknown option 'nosuch'"),
    ("set-no-value", [*TRAIN, "--set", "max_kl", "--out", "{out}"], None, 2,
     "must look like key=value"),
    ("set-wrong-type", [*TRAIN, "--set", "max_kl=abc", "--out", "{out}"], None, 2,
     "needs a number, e.g. 0.01 or 1e-3"),
    ("num-envs-zero", [*TRAIN, "--num-envs", "0", "--out", "{out}"], None, 2, "num_envs"),
    ("time-limit-fraction", [*TRAIN, "--env-opt", "max_episode_steps=1.5", "--out", "{out}"],
     None, 2, "max_episode_steps must be an integer >= 1"),
    ("time-limit-zero", [*TRAIN, "--env-opt", "max_episode_steps=0", "--out", "{out}"], None, 2,
     "max_episode_steps must be an integer >= 1"),
    ("potentials-string", [*TRAIN, "--env-opt", "potentials=abc", "--out", "{out}"], None, 2,
     "potentials must be a mapping"),
    ("unknown-env-option", [*TRAIN, "--env-opt", "nosuch=1", "--out", "{out}"], None, 2,
     "unknown option(s) ['nosuch']"),
    ("missing-box2d", ["train", "--env", "LunarLander-v3", "--method", "trpo", "--out", "{out}"],
     None, 2, "LunarLander-v3 needs a package that is not installed"),
    ("dict-observations", ["train", "--env", "AsrlTestDictObs-v0", "--method", "trpo", "--out",
                           "{out}"], None, 2, "observation space Dict is not supported"),
    ("out-is-a-file", [*TRAIN, "--out", "{tmp}/afile"], None, 2, "cannot hold a run folder"),
    ("out-under-a-file", [*TRAIN, "--out", "{tmp}/afile/run"], None, 2, "cannot hold a run folder"),
    ("checkpoint-every-nan", [*TRAIN, "--checkpoint-every", "nan", "--out", "{out}"], None, 2,
     "checkpoint_every must be a finite number"),
    ("checkpoint-every-zero", [*TRAIN, "--checkpoint-every", "0", "--out", "{out}"], None, 2,
     "checkpoint_every"),
    ("checkpoint-every-negative", [*TRAIN, "--checkpoint-every", "-1", "--out", "{out}"], None, 2,
     "checkpoint_every"),
    ("no-cuda", [*TRAIN, "--device", "cuda", "--out", "{out}"], None, 2, "torch sees no CUDA")
    if not torch.cuda.is_available() else
    ("bad-device", [*TRAIN, "--device", "tpu", "--out", "{out}"], None, 2, "unknown device"),
    ("bad-device-name", [*TRAIN, "--device", "tpu", "--out", "{out}"], None, 2, "unknown device"),
    ("zoo-elsewhere", ["train", "--env", "Catcher", "--method", "trpo", "--preset", "zoo",
                       "--out", "{out}"], None, 2, "no zoo preset for env 'Catcher'"),
    ("unknown-preset", [*TRAIN, "--preset", "fast", "--out", "{out}"], None, 2, "invalid choice"),
    ("finished-run-no-force", [*TRAIN, "--out", "{run}"], lambda r: None, 2,
     "already holds a finished run"),
    ("resume-other-run", [*TRAIN, "--seed", "5", "--resume", "--out", "{run}"],
     lambda r: (r / "done.json").unlink(), 2, "holds a run with other settings: seed 0"),
    ("resume-edited-config", [*TRAIN, "--set", "max_kl=0.02", "--resume", "--out", "{run}"],
     _prep_resume_edited, 2, "saved with config field max_kl 0.001"),
    ("resume-no-checkpoint", [*TRAIN, "--resume", "--out", "{run}"], _prep_no_checkpoint, 2,
     "no checkpoint to resume from"),
    ("checkpoint-is-a-folder", [*TRAIN, "--resume", "--out", "{run}"], _prep_ckpt_folder, 2,
     "not a checkpoint file"),
    ("checkpoint-garbage", [*TRAIN, "--resume", "--out", "{run}"], _prep_ckpt_garbage, 2,
     "not a readable asrl checkpoint"),
    ("sweep-unknown-preset", ["sweep", "--preset", "nope", "--out", "{out}"], None, 2,
     "unknown sweep preset 'nope'"),
    ("sweep-workers-zero", [*SWEEP, "--workers", "0", "--out", "{out}"], None, 2,
     "workers must be an integer >= 1"),
    ("sweep-checkpoint-every-nan", [*SWEEP, "--checkpoint-every", "nan", "--out", "{out}"], None,
     2, "checkpoint_every"),
    ("sweep-unreachable-ray", [*SWEEP, "--backend", "ray", "--ray-address", "127.0.0.1:9",
                               "--out", "{out}"], None, 2, "cannot reach a Ray cluster"),
    ("sweep-dashboard-no-aiohttp", [*SWEEP, "--backend", "ray", "--dashboard", "--out", "{out}"],
     None, 2, "--dashboard needs Ray's dashboard"),
    ("report-no-folder", ["report", "{tmp}/nothing"], None, 2, "no sweep folder"),
    ("report-empty-folder", ["report", "{tmp}"], None, 2, "holds no readable runs"),
    ("eval-not-a-run", ["eval", "{tmp}"], None, 2, "is not a run folder"),
    ("eval-zero-episodes", ["eval", "{run}", "--episodes", "0"], lambda r: None, 2,
     "episodes must be >= 1"),
    ("eval-module-env", ["eval", "{run}"], _prep_module_env, 2, "pass --allow-import"),
    ("eval-gif-exists", ["eval", "{run}", "--episodes", "1", "--gif", "{tmp}/afile"],
     lambda r: None, 2, "already exists; choose another --gif path or pass --force"),
    ("eval-gif-under-a-file", ["eval", "{run}", "--episodes", "1", "--gif", "{tmp}/afile/x.gif"],
     lambda r: None, 2, "afile"),
]  # fmt: skip


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(case, tmp_path, done_run, capsys) -> None:  # noqa: ANN001
    _, argv, prep, status, fragment = case
    (tmp_path / "afile").write_text("a file, not a folder\n")
    run = tmp_path / "run"
    if prep is not None:
        _copy_run(done_run, run)
        prep(run)
    before = _snapshot(run)
    args = [a.format(out=tmp_path / "out", run=run, tmp=tmp_path) for a in argv]
    try:
        code = main(args)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == status, err
    assert len(lines) == 1 and fragment in lines[0], err
    assert "Traceback" not in err
    assert _snapshot(run) == before  # nothing already written changed
    assert (tmp_path / "afile").read_text() == "a file, not a folder\n"
    assert not list(tmp_path.rglob("*.tmp"))


@pytest.mark.parametrize(("env", "fragment"), [
    ("Hopper", "Hopper needs MuJoCo: pip install 'asrl[mujoco]'"),
    ("HalfCheetah-v5", "HalfCheetah-v5 needs a package that is not installed"),
])  # fmt: skip
def test_cli_names_a_missing_mujoco(env, fragment, tmp_path, monkeypatch, capsys) -> None:  # noqa: ANN001
    """MuJoCo is in the dev extras; its absence is simulated (an import of it fails)."""
    monkeypatch.setitem(sys.modules, "mujoco", None)
    for mod in [m for m in sys.modules if m.startswith("gymnasium.envs.mujoco")]:
        monkeypatch.delitem(sys.modules, mod)
    try:
        code = main(["train", "--env", env, "--method", "trpo", "--out", str(tmp_path / "o")])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and fragment in lines[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_cli_bad_input_in_a_real_process(tmp_path) -> None:
    """The same one line, and no traceback, from the installed entry point."""
    argv = [sys.executable, "-m", "asrl.cli", *TRAIN, "--set", "hidden=0", "--out", str(tmp_path)]
    proc = subprocess.run(argv, capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "asrl: error: TRPOConfig.hidden must be one or more positive layer sizes, e.g. (64, 64), "
        "got (0,)"
    ]


def test_report_skips_a_damaged_run_and_names_it(tmp_path, done_run, capsys) -> None:
    for seed in (0, 1):
        _copy_run(done_run, tmp_path / f"CartPole/trpo/seed{seed}")
    cfg = json.loads((tmp_path / "CartPole/trpo/seed1/config.json").read_text())
    cfg["seed"] = 1
    (tmp_path / "CartPole/trpo/seed1/config.json").write_text(json.dumps(cfg))
    (tmp_path / "CartPole/trpo/seed1/done.json").write_text("[1, 2]")
    assert main(["report", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "skipped a damaged run" in err and "seed1/done.json" in err
    assert "expected a JSON object, found a list" in err
    report = (tmp_path / "report.md").read_text()
    assert "1 damaged run(s) skipped: `CartPole/trpo/seed1/done.json`" in report
    assert report.count("1 runs: 1 finished") == 1


# --------------------------------------------------------------------------- Python API
# (id, config class, fields, the message's fragment): values the CLI's --set cannot give
CONFIG_CASES = [
    ("epochs-fraction", PPOConfig, {"epochs": 2.5}, "PPOConfig.epochs must be an integer, got 2.5"),
    ("batch-size-float", TRPOConfig, {"batch_size": 1024.0},
     "TRPOConfig.batch_size must be an integer, got 1024.0"),
    ("n-steps-bool", A2CConfig, {"n_steps": True},
     "A2CConfig.n_steps must be an integer, got True"),
    ("lr-string", PPOConfig, {"lr": "3e-4"}, "PPOConfig.lr must be a number, got '3e-4'"),
    ("lr-none", A2CConfig, {"lr": None}, "A2CConfig.lr must be a number, got None"),
    ("max-grad-norm-none", PPOConfig, {"max_grad_norm": None},
     "PPOConfig.max_grad_norm must be a number, got None"),
    ("kl-factor-nan", TRPOConfig, {"line_search_kl_factor": float("nan")},
     "line_search_kl_factor must be a finite number, got nan"),
    ("ensemble-kl-factor-zero", EnsembleConfig, {"line_search_kl_factor": 0.0},
     "EnsembleConfig.line_search_kl_factor must be > 0, got 0.0"),
    ("reward-weights-list-nan", TRPOConfig, {"reward_weights": [1.0, float("nan")]},
     "reward_weights must hold finite numbers only, got [1.0, nan]"),
    ("reward-weights-empty", TRPOConfig, {"reward_weights": ()},
     "reward_weights must be one finite weight >= 0 per reward column, not all 0, e.g. (1.0, "
     "0.0), got ()"),
    ("reward-weights-bools", TRPOConfig, {"reward_weights": (True, False)},
     "reward_weights must be one finite weight >= 0"),
    ("reward-weights-strings", TRPOConfig, {"reward_weights": ("1", "0")},
     "reward_weights must be one finite weight >= 0"),
    ("acer-alpha-one", ACERConfig, {"alpha": 1.0}, "ACERConfig.alpha must be in (0, 1), got 1.0"),
    ("acer-replay-start-negative", ACERConfig, {"replay_start": -1},
     "ACERConfig.replay_start must be >= 0, got -1"),
    ("ppo-minibatch-of-one", PPOConfig, {"batch_size": 4, "minibatches": 4},
     "at least 2 samples (advantages are standardised per minibatch), got batch_size 4 / "
     "minibatches 4"),
]  # fmt: skip


@pytest.mark.parametrize("case", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_config_bad_values(case) -> None:  # noqa: ANN001
    _, cls, fields, fragment = case
    with pytest.raises(ValueError, match=re.escape(fragment)):
        cls(**fields)


def test_api_bad_input(tmp_path) -> None:
    model = TRPO("CartPole", TRPOConfig(batch_size=64, num_envs=2), seed=0)
    with pytest.raises(ValueError, match=r"predict: an observation of shape \(3,\); this model "
                                         r"takes \(4,\) or a batch"):  # fmt: skip
        model.act(np.zeros(3))
    with pytest.raises(ValueError, match=r"predict: an observation of shape \(2, 5\)"):
        model.act(np.zeros((2, 5)))
    assert model.act(np.zeros((3, 4))).shape == (3,)
    (tmp_path / "folder").mkdir()
    with pytest.raises(ValueError, match="is a folder; save"):
        model.save(tmp_path / "folder")
    assert not (tmp_path / "folder.tmp").exists()
    (tmp_path / "garbage.pt").write_bytes(b"\x00" * 10)
    with pytest.raises(ValueError, match="not a readable asrl checkpoint"):
        TRPO.load(tmp_path / "garbage.pt")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        TRPO.load(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="hidden must be"):
        TRPOConfig(hidden=(64, 0))
    with pytest.raises(ValueError, match="unknown env"):
        TRPO("Nope")
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        train_run("CartPole", "trpo", 0, 1.5, tmp_path / "r")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="checkpoint_updates must be an integer"):
        train_run("CartPole", "trpo", 0, 1024, tmp_path / "r", checkpoint_updates=0)


def test_freeway_threads_are_checked_before_envpool_sees_them() -> None:
    from asrl.envs import make

    with pytest.raises(ValueError, match="num_threads must be an integer >= 0"):
        make("Freeway", num_envs=1, obs="ram", num_threads=-1)


def test_a_potential_that_writes_into_its_input_changes_nothing() -> None:
    from asrl.envs import make

    def vandal(obs: np.ndarray) -> np.ndarray:
        obs[:] = 99.0
        return np.zeros(len(obs))

    ref, _ = make("CartPole", num_envs=3, seed=1).reset(seed=1)
    obs, _ = make("CartPole", num_envs=3, seed=1, potentials={"v": vandal}).reset(seed=1)
    np.testing.assert_array_equal(obs, ref)
    gym_ref, _ = make("CartPole-v1", num_envs=2, seed=1).reset(seed=1)
    gym_obs, _ = make("CartPole-v1", num_envs=2, seed=1, potentials={"v": vandal}).reset(seed=1)
    np.testing.assert_array_equal(gym_obs, gym_ref)


def test_stochastic_predict_does_not_change_training() -> None:
    cfg = TRPOConfig(batch_size=256, num_envs=4)
    a = TRPO("CartPole", cfg, seed=3).learn(512)
    b = TRPO("CartPole", cfg, seed=3).learn(256)
    b.predict(np.zeros((50, 4), np.float32), deterministic=False)
    b.learn(256, reset_num_timesteps=False)
    assert a.logger.episode_rows == b.logger.episode_rows


def test_a_full_disk_at_the_final_save_keeps_the_last_checkpoint(tmp_path, monkeypatch,
                                                                 capsys) -> None:  # fmt: skip
    import errno

    import asrl.algos.checkpoint as checkpoint_module

    real_save, calls = torch.save, []

    def save_until_full(obj, f):  # noqa: ANN001, ANN202
        calls.append(1)
        if len(calls) == 1:  # the step-0 checkpoint fits; the final one fills the disk
            return real_save(obj, f)
        f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", save_until_full)
    out = tmp_path / "run"
    code = main([*TRAIN, "--checkpoint-every", "1e9", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "could not be written" in err and "No space left on device" in err
    assert not list(tmp_path.rglob("*.tmp")) and not (out / "done.json").exists()
    assert json.loads((out / "failed.json").read_text())["checkpoint_step"] == 0
    monkeypatch.undo()
    assert torch.load(out / "checkpoint.pt", weights_only=True)["num_timesteps"] == 0
    summary = train_run("CartPole", "trpo", 0, 1024, out, resume=True)  # and it resumes
    assert summary["steps"] == 1024 and summary["resumed_from_step"] == 0
