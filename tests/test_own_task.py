"""Your own task end to end, as a user meets it: an env class and potentials in a module of the
working directory, named on the command line (``MODULE:ATTR``), trained, interrupted, resumed,
evaluated, swept and reported; and the bad inputs of that path, each one line with exit 2."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from asrl.cli import main
from asrl.experiments.runner import train_run

# the slow tier: `make test` runs it, `make test-fast` leaves it out
pytestmark = pytest.mark.slow

USER_MODULE = '''
import gymnasium as gym
import numpy as np


class MyEnv(gym.Env):
    """Walk right along a line; reward 1 only at the far end (a sparse task)."""

    def __init__(self, length=8):
        self.length = length
        self.observation_space = gym.spaces.Box(0.0, float(length), (1,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.pos = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = int(self.np_random.integers(0, 3))
        return np.array([self.pos], np.float32), {}

    def step(self, action):
        self.pos = max(0, self.pos + (1 if action == 1 else -1))
        done = self.pos >= self.length
        return np.array([self.pos], np.float32), float(done), done, False, {}


def pa(obs):
    return obs[:, 0] / 8.0


def pb(obs):
    return -np.abs(obs[:, 0] - 8.0) / 8.0


def one_value(obs):
    return 0.5


def per_observation(obs):  # written for one observation: math.cos of an array fails
    import math

    return math.cos(obs[0])


NOT_A_FUNCTION = 3
'''
HINTS = ["--potential", "a=mymod:pa", "--potential", "b=mymod:pb", "--env-opt",
         "max_episode_steps=50", "--no-progress"]  # fmt: skip
ENV = ["--env", "mymod:MyEnv", *HINTS]
OPTIONS = {"potentials": {"a": "mymod:pa", "b": "mymod:pb"}, "max_episode_steps": 50}


@pytest.fixture
def user_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory holding the user's module (importable from there, as the CLI
    imports it)."""
    (tmp_path / "mymod.py").write_text(USER_MODULE)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _asrl() -> list[str]:
    """The console script (it puts the working directory on sys.path itself)."""
    script = Path(sys.executable).parent / "asrl"
    return [str(script)] if script.exists() else [sys.executable, "-m", "asrl.cli"]


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([*_asrl(), *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=240)  # fmt: skip


def _as_from_a_shell() -> None:
    """The child's SIGINT as a shell starts a command in the foreground (neither ignored nor
    blocked): a process started with SIGINT ignored keeps ignoring it by design (``run_stop``),
    and in the full suite the test runner's worker was such a process (the SIGINT cases failed
    there with the run finishing untouched, and pass alone)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([*_asrl(), *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_as_from_a_shell)  # fmt: skip


def _rows(path: Path) -> int:
    try:
        return max(len(path.read_text().splitlines()) - 1, 0)
    except OSError:
        return 0


def _interrupt_when_training(proc: subprocess.Popen[str], csv: Path, sig: int,
                             rng: random.Random) -> tuple[int, str]:  # fmt: skip
    """Send ``sig`` at a random moment once this process writes episodes; (exit code, stderr)."""
    deadline = time.monotonic() + 120
    before = _rows(csv)
    while _rows(csv) <= before and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(rng.uniform(0.0, 0.4))
    if proc.poll() is not None:  # nothing was left to interrupt: say so, not "not 130"
        _, err = proc.communicate()
        return proc.returncode, f"the run ended (exit {proc.returncode}) before the signal: {err}"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


# --------------------------------------------------------------------------- the whole path
def test_own_env_and_potentials_from_the_command_line_end_to_end(user_dir: Path) -> None:
    """train -> SIGINT -> --resume (equal to an uninterrupted run) -> eval -> sweep -> report."""
    steps = ["--steps", "61440", "--method", "asr-shrinking"]
    ref = user_dir / "ref"
    train_run("mymod:MyEnv", "asr-shrinking", 0, 61440, ref, preset=None, env_options=OPTIONS)
    config = json.loads((ref / "config.json").read_text())
    assert config["env"] == "mymod:MyEnv" and config["env_options"]["potentials"] == {
        "a": "mymod:pa",
        "b": "mymod:pb",
    }  # names, rebuilt by eval, resume and sweeps
    assert config["reward_names"] == ["original", "a", "b"]

    proc = _start(["train", *ENV, *steps, "--out", "run"], user_dir)
    code, err = _interrupt_when_training(proc, user_dir / "run" / "episodes.csv", signal.SIGINT,
                                         random.Random(0))  # fmt: skip
    assert code == 130, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("interrupted at step ") and "Traceback" not in err
    step = int(line.split()[3].rstrip(";"))
    assert 0 < step < 61440
    command = line.split("continue with: ", 1)[1].split()
    assert command[0] == "asrl" and command[-1] == "--resume"
    resumed = _run(command[1:], user_dir)
    assert resumed.returncode == 0, resumed.stderr
    assert (user_dir / "run/episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes()

    refused = _run(["eval", "run", "--episodes", "2"], user_dir)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "--allow-import" in refused.stderr and "'mymod'" in refused.stderr
    played = _run(["eval", "run", "--episodes", "2", "--allow-import"], user_dir)
    assert played.returncode == 0 and "original return" in played.stdout, played.stderr

    sweep = _run(["sweep", *HINTS, "--envs", "mymod:MyEnv", "--methods", "asr-shrinking", "trpo",
                  "--seeds", "0", "1", "--steps", "2048", "--out", "sw", "--workers", "2"],
                 user_dir)  # fmt: skip
    assert sweep.returncode == 0, sweep.stderr
    assert "4 runs finished" in sweep.stdout
    report = _run(["report", "sw"], user_dir)
    assert report.returncode == 0, report.stderr
    text = (user_dir / "sw/report.md").read_text()
    assert "## mymod:MyEnv" in text and "| asr-shrinking | 2 |" in text and "| trpo | 2 |" in text
    assert "Not judged: not the paper's comparison" in text


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_train_resumes_to_the_uninterrupted_run(user_dir: Path, sig: int) -> None:
    """Twice interrupted at a random moment, twice resumed: the finished run's CSVs equal an
    uninterrupted run's."""
    ref = user_dir / "ref"
    args = ["--method", "trpo", "--steps", "40960", "--preset", "paper"]
    train_run("mymod:MyEnv", "trpo", 0, 40960, ref, env_options=OPTIONS)
    rng = random.Random(int(sig))
    steps = []
    for _ in range(2):
        proc = _start(["train", *ENV, *args, "--out", "run", "--resume"], user_dir)
        code, err = _interrupt_when_training(proc, user_dir / "run/episodes.csv", sig, rng)
        if code == 0:  # finished before the signal came: nothing left to interrupt
            break
        assert code == 130 and "Traceback" not in err, err
        steps.append(int(err.strip().splitlines()[-1].split()[3].rstrip(";")))
    assert steps and steps == sorted(steps) and steps[0] > 0
    done = _run(["train", *ENV, *args, "--out", "run", "--resume"], user_dir)
    assert done.returncode == 0, done.stderr
    for name in ("episodes.csv", "updates.csv"):
        a, b = (user_dir / "run" / name).read_text(), (ref / name).read_text()
        if name == "updates.csv":  # wall times differ
            a, b = (_without_time(t) for t in (a, b))
        assert a == b, name


def _without_time(text: str) -> list[list[str]]:
    rows = [line.split(",") for line in text.splitlines()]
    keep = [i for i, k in enumerate(rows[0]) if not k.startswith("time/")]
    return [[r[i] for i in keep] for r in rows]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_sweep_checkpoints_its_runs_and_continues(user_dir: Path,
                                                                 sig: int) -> None:  # fmt: skip
    args = [
        "sweep",
        *HINTS,
        "--envs",
        "mymod:MyEnv",
        "--methods",
        "trpo",
        "--seeds",
        "0",
        "1",
        "2",
        "--steps",
        "60000",
        "--out",
        "sw",
        "--workers",
        "2",
    ]
    proc = _start(args, user_dir)
    csvs = [user_dir / f"sw/mymod-MyEnv/trpo/seed{k}/episodes.csv" for k in (0, 1)]
    deadline = time.monotonic() + 120
    while not all(_rows(c) > 0 for c in csvs) and time.monotonic() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    # (a run may have ended just before the signal: 1 done, 1 checkpointed, 1 not started)
    counts = re.search(r"interrupted: (\d) runs done, (\d) checkpointed, (\d) not started", err)
    assert counts, err
    done, checkpointed, not_started = map(int, counts.groups())
    assert checkpointed >= 1 and not_started == 1 and done + checkpointed == 2
    import torch

    for k in (0, 1):
        ckpt = torch.load(user_dir / f"sw/mymod-MyEnv/trpo/seed{k}/checkpoint.pt",
                          weights_only=True)  # fmt: skip
        assert ckpt["num_timesteps"] > 0  # checkpointed at the last update, not at step 0
    assert not (user_dir / "sw/mymod-MyEnv/trpo/seed2").exists()
    again = _run(args, user_dir)
    assert again.returncode == 0 and "3 runs finished" in again.stdout, again.stderr
    ref = user_dir / "ref"
    train_run("mymod:MyEnv", "trpo", 0, 60000, ref, preset=None, env_options=OPTIONS)
    got = user_dir / "sw/mymod-MyEnv/trpo/seed0/episodes.csv"
    assert got.read_bytes() == (ref / "episodes.csv").read_bytes()


# --------------------------------------------------------------------------- budgets
def test_a_finished_run_extended_equals_a_longer_run(tmp_path: Path) -> None:
    kw = {"preset": "paper", "checkpoint_every": 1e9}
    train_run("MountainCar", "asr-shrinking", 1, 2048, tmp_path / "a", **kw)
    summary = train_run("MountainCar", "asr-shrinking", 1, 4096, tmp_path / "a", resume=True,
                        **kw)  # fmt: skip
    train_run("MountainCar", "asr-shrinking", 1, 4096, tmp_path / "b", **kw)
    assert summary["steps"] == 4096 and summary["resumed_from_step"] == 2048
    for name in ("episodes.csv",):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert json.loads((tmp_path / "a/config.json").read_text())["steps"] == 4096
    from asrl.experiments.runner import RunExistsError

    with pytest.raises(RunExistsError, match="would shorten it"):
        train_run("MountainCar", "asr-shrinking", 1, 1024, tmp_path / "a", resume=True, **kw)
    train_run("CartPole", "ppo", 0, 512, tmp_path / "p", preset="zoo")
    with pytest.raises(RunExistsError, match="decays lr_decay and clip_decay"):
        train_run("CartPole", "ppo", 0, 1024, tmp_path / "p", preset="zoo", resume=True)


def test_the_defaults_learn_mountaincar(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``asrl train --env MountainCar --method asr-shrinking`` with nothing else: the zoo base,
    ``snr`` and the study's potential scale, the zoo's budget; seed 0 reaches -150 (measured
    -105.7 in 151,552 steps)."""
    out = tmp_path / "mc"
    assert main(["train", "--env", "MountainCar", "--method", "asr-shrinking", "--out", str(out),
                 "--no-progress"]) == 0  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    assert (config["preset"], config["steps"]) == ("zoo", 150_000)
    assert config["overrides"] == {"advantage_norm": "snr"}
    assert config["env_options"] == {"scale": 50.0}
    assert json.loads((out / "done.json").read_text())["last20_return"] >= -150


# --------------------------------------------------------------------------- bad input
BAD = [
    (["--env", "nomod:MyEnv", "--method", "trpo"], "module 'nomod' could not be imported"),
    (["--env", "mymod:Missing", "--method", "trpo"], "has no attribute of that name"),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=nomod:f"],
        "potential 'a' 'nomod:f': module 'nomod' could not be imported",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=mymod:nope"],
        "module 'mymod' has no attribute 'nope'",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=mymod:NOT_A_FUNCTION"],
        "is a int, not a function of a batch of observations",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=mymod:one_value"],
        "potential 'a' returned shape () for a batch of 2 observations",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=mymod:per_observation"],
        "failed on a batch of 2 observations of shape (2, 4) (TypeError: only 0-dimensional",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "mymod:pa"],
        "--potential must look like NAME=MODULE:FUNCTION",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--potential", "a=mymod:pa*x"],
        "the scale after '*' must be a number",
    ),
    (
        ["--env", "Pendulum-v1", "--method", "asr-shrinking"],
        "has one reward column (original): give it potentials (CLI: --potential",
    ),
    (["--env", "mymod:MyEnv", "--method", "lsrh"], "LSRH weighs several rewards"),
    (
        ["--env", "CartPole", "--method", "trpo", "--set", "hidden=[32,32]"],
        "needs a comma-separated list of integers, e.g. --set hidden=32,32 (no brackets)",
    ),
    (
        ["--env", "CartPole", "--method", "trpo", "--set", "normalize_obs=yes"],
        "needs a bool: true or false",
    ),
]


@pytest.mark.parametrize(("args", "fragment"), BAD, ids=[b[1][:40] for b in BAD])
def test_bad_input_of_your_own_task_is_one_line(user_dir: Path, args: list[str], fragment: str,
                                                capsys: pytest.CaptureFixture) -> None:  # fmt: skip
    with pytest.raises(SystemExit) as e:
        main(["train", *args, "--out", str(user_dir / "x"), "--steps", "256", "--no-progress"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert fragment in err, err
    assert not (user_dir / "x").exists()  # nothing written


def test_a_potential_that_cannot_be_named_is_refused_by_train_run(tmp_path: Path) -> None:
    def closure(obs: np.ndarray) -> np.ndarray:
        return obs[:, 0]

    for fn, why in ((lambda obs: obs[:, 0], "it is a lambda"),
                    (closure, "defined inside a function")):  # fmt: skip
        with pytest.raises(ValueError, match=f"cannot be recorded in config.json.*{why}"):
            train_run("CartPole", "trpo", 0, 256, tmp_path / "r",
                      env_options={"potentials": {"p": fn}})  # fmt: skip
    assert not (tmp_path / "r").exists()
    from asrl import TRPO

    # in memory it is fine: nothing needs rebuilding
    model = TRPO("CartPole", potentials={"p": lambda obs: obs[:, 0]})
    assert model.env.reward_names == ("original", "p")


def test_a_module_level_potential_is_recorded_by_name(user_dir: Path) -> None:
    import mymod  # type: ignore[import-not-found]

    train_run("CartPole", "lsrh", 0, 1024, user_dir / "r",
              env_options={"potentials": {"a": mymod.pa, "b": "mymod:pb*2.5"}})  # fmt: skip
    config = json.loads((user_dir / "r/config.json").read_text())
    assert config["env_options"]["potentials"] == {"a": "mymod:pa", "b": "mymod:pb*2.5"}
    summary = train_run(
        "CartPole",
        "lsrh",
        0,
        2048,
        user_dir / "r",
        resume=True,
        env_options={"potentials": {"a": "mymod:pa", "b": "mymod:pb*2.5"}},
    )
    assert summary["steps"] == 2048 and summary["resumed_from_step"] == 1024
