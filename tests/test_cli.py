"""The command line: results folder, identical reruns, one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from asrl.cli import main

TRAIN = ["train", "--env", "CartPole", "--method", "trpo", "--steps", "4096", "--seed", "0",
         "--preset", "tuned", "--no-progress"]  # fmt: skip


def test_train_writes_the_results_folder(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main([*TRAIN, "--out", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir() if p.name != ".lock")  # the writer's lock
    assert files == ["checkpoint.pt", "config.json", "done.json", "episodes.csv", "updates.csv"]
    config = json.loads((out / "config.json").read_text())
    assert config["env"] == "CartPole" and config["method"] == "trpo" and config["seed"] == 0
    assert config["config"]["max_kl"] == 0.01  # the tuned preset
    assert config["reward_names"] == ["original", "position", "angle"]
    done = json.loads((out / "done.json").read_text())
    assert done["steps"] == 4096
    lines = (out / "episodes.csv").read_text().splitlines()
    assert lines[0] == "step,episode,return,length" and len(lines) - 1 == done["episodes"]
    header = (out / "updates.csv").read_text().splitlines()[0].split(",")
    assert {"step", "train/kl", "train/gain", "train/entropy", "weight/original"} <= set(header)
    assert str(out) in capsys.readouterr().out


def test_same_seed_writes_identical_episodes_csv(tmp_path) -> None:
    for name in ("a", "b"):
        assert main([*TRAIN, "--out", str(tmp_path / name)]) == 0
    a = (tmp_path / "a" / "episodes.csv").read_bytes()
    assert a == (tmp_path / "b" / "episodes.csv").read_bytes()
    assert main([*TRAIN[:-3], "--seed", "1", "--preset", "tuned", "--no-progress",
                 "--out", str(tmp_path / "c")]) == 0  # fmt: skip
    assert a != (tmp_path / "c" / "episodes.csv").read_bytes()


def test_existing_results_are_not_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main([*TRAIN, "--out", str(out)]) == 0
    before = (out / "episodes.csv").read_bytes()
    with pytest.raises(SystemExit) as e:
        main([*TRAIN, "--out", str(out)])
    assert e.value.code == 2
    assert "already holds a finished run" in capsys.readouterr().err
    assert (out / "episodes.csv").read_bytes() == before


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--env", "Nope", "--method", "trpo"], "unknown env 'Nope'; valid envs: CartPole"),
        (["--env", "CartPole", "--method", "nope"],
         "unknown method 'nope'; valid methods: a2c, acer, asr-maxgrad, asr-sel"),
        (["--env", "CartPole", "--method", "trpo", "--set", "maxkl=1"],
         "unknown option 'maxkl'; valid: "),
        (["--env", "CartPole", "--method", "trpo", "--set", "max_kl=abc"],
         "option 'max_kl' needs a value of type float"),
        (["--env", "CartPole", "--method", "trpo", "--env-opt", "scael=3"],
         "unknown option(s) ['scael'] for env 'CartPole'; valid options"),
        (["--env", "CartPole", "--method", "trpo", "--steps", "0"], "--steps must be positive"),
        (["--env", "CartPole", "--method", "trpo", "--bogus"], "unrecognized arguments: --bogus"),
        (["--env", "CartPole", "--method", "trpo", "--device", "gpu"], "unknown device 'gpu'"),
        (["--env", "CartPole", "--method", "trpo", "--preset", "x"], "invalid choice: 'x'"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, args, expected) -> None:
    with pytest.raises(SystemExit) as e:
        main(["train", *args, "--out", str(tmp_path / "x"), "--no-progress"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert expected in err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_envs_lists_every_env_with_its_rewards(capsys) -> None:
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "MountainCar" in out and "height, speed, position" in out
    assert "Acrobot" in out and "CartPole" in out


def test_console_script_shows_a_progress_bar(tmp_path) -> None:
    cmd = [sys.executable, "-m", "asrl.cli", "train", "--env", "MountainCar", "--method", "lsrh",
           "--steps", "2048", "--out", str(tmp_path / "p")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "steps/s" in proc.stderr and "return" in proc.stderr
    assert "results in" in proc.stdout


@pytest.mark.parametrize("method", ["asr-selection", "asr-shrinking", "asr-maxgrad", "lsrh"])
def test_multi_reward_methods_log_weights_by_reward_name(tmp_path, method: str) -> None:
    out = tmp_path / method
    args = ["train", "--env", "MountainCar", "--method", method, "--steps", "2048",
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(args) == 0
    header = (out / "updates.csv").read_text().splitlines()[0].split(",")
    for name in ("original", "height", "speed", "position"):
        assert f"weight/{name}" in header
    config = json.loads((out / "config.json").read_text())
    if method.startswith("asr-"):
        assert config["config"]["strategy"] == method.removeprefix("asr-")
        assert "grad_norm/height" in header and "asr/degenerate_total" in header


def test_a_method_s_fixed_strategy_cannot_be_overridden(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["train", "--env", "MountainCar", "--method", "asr-selection", "--set",
              "strategy=maxgrad", "--out", str(tmp_path / "x"), "--no-progress"])  # fmt: skip
    assert e.value.code == 2
    assert "cannot take {'strategy': 'maxgrad'}" in capsys.readouterr().err


def test_tensorboard_sink_writes_events(tmp_path) -> None:
    out = tmp_path / "tb"
    args = ["train", "--env", "Acrobot", "--method", "asr-maxgrad", "--steps", "9216",
            "--out", str(out), "--no-progress", "--tensorboard"]  # fmt: skip
    assert main(args) == 0
    events = list((out / "tb").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"weight/original", "weight/height", "train/kl", "rollout/ep_return"} <= tags


def test_a_failure_during_training_keeps_what_was_written(tmp_path, monkeypatch, capsys) -> None:
    from asrl.algos.trpo import TRPO

    real = TRPO._update
    calls = []

    def failing(self, roll):  # noqa: ANN001, ANN202
        calls.append(1)
        if len(calls) == 3:
            raise FloatingPointError("non-finite loss")
        return real(self, roll)

    monkeypatch.setattr(TRPO, "_update", failing)
    out = tmp_path / "run"
    code = main([*TRAIN, "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "stopped at step 3072: non-finite loss" in err and str(out) in err
    assert (out / "checkpoint.pt").exists() and not (out / "done.json").exists()
    assert len((out / "updates.csv").read_text().splitlines()) == 3  # header + 2 updates


def test_sweep_help_lists_every_sweep_preset(capsys) -> None:
    from asrl.experiments.spec import PRESETS

    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")  # argparse wraps at "-"
    assert all(name in text for name in PRESETS), text


def test_sweep_gpus_per_run_without_ray_is_an_error_and_writes_nothing(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["sweep", "--preset", "quick", "--gpus-per-run", "0.25", "--out", str(tmp_path / "s"),
              "--no-progress"])  # fmt: skip
    assert e.value.code == 2
    assert "needs the ray backend" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
