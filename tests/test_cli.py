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
         "unknown method 'nope'; valid methods: a2c, acer, asr-heldout, asr-maxgrad, asr-sel"),
        (["--env", "CartPole", "--method", "trpo", "--set", "maxkl=1"],
         "unknown option 'maxkl'; valid: "),
        (["--env", "CartPole", "--method", "trpo", "--set", "max_kl=abc"],
         "option 'max_kl' needs a number, e.g. 0.01 or 1e-3, got 'abc'"),
        (["--env", "CartPole", "--method", "trpo", "--env-opt", "scael=3"],
         "unknown option(s) ['scael'] for env 'CartPole'; valid options"),
        (["--env", "CartPole", "--method", "trpo", "--steps", "0"], "--steps must be positive"),
        (["--env", "CartPole", "--method", "trpo", "--bogus"], "unrecognized arguments: --bogus"),
        (["--env", "CartPole", "--method", "trpo", "--device", "gpu"], "unknown device 'gpu'"),
        (["--env", "CartPole", "--method", "trpo", "--preset", "x"], "invalid choice: 'x'"),
        (["--env", "CartPole", "--method", "trpo", "--device", "mps"],
         "unsupported device 'mps'; valid: cpu, cuda, cuda:N, auto"),
        (["--env", "CartPole", "--method", "trpo", "--device", "meta"], "unsupported device"),
        (["--env", "CartPole", "--method", "trpo", "--device", "cpu:3"], "unsupported device"),
        (["--env", "CartPole", "--method", "trpo", "--set", "hidden=64.5"],
         "option 'hidden' needs a comma-separated list of integers, e.g. --set hidden=32,32"),
        (["--env", "CartPole", "--method", "trpo", "--env-opt", "scale=abc"],
         "CartPole: scale must be a number, got 'abc'"),
        (["--env", "Hopper", "--method", "trpo", "--env-opt", "scale=abc"],
         "Hopper-v5: scale must be a number, got 'abc'"),
        (["--env", "Hopper", "--method", "trpo", "--env-opt", "reward_terms=no"],
         "Hopper: reward_terms must be true or false, got 'no'"),
        (["--env", "CartPole", "--method", "trpo", "--seed", "-1"],
         "--seed must be a non-negative integer, got -1"),
        # refused by the model, after the folder was locked: the folder goes again
        (["--env", "CartPole", "--method", "trpo", "--num-envs", "7"],
         "batch_size 1024 is not a multiple of num_envs 7"),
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


@pytest.mark.slow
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


def test_a_failure_during_training_keeps_what_was_written(tmp_path, break_update, capsys) -> None:
    from asrl.algos.trpo import TRPO

    break_update(TRPO, 3, FloatingPointError("non-finite loss"))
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


def test_an_empty_out_is_refused(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main([*TRAIN, "--out", ""])
    assert e.value.code == 2 and "--out must name a folder" in capsys.readouterr().err


def test_steps_rounded_up_to_whole_rollouts_are_said(tmp_path, capsys) -> None:
    main(["train", "--env", "CartPole", "--method", "trpo", "--steps", "1500", "--no-progress",
          "--out", str(tmp_path / "r")])  # fmt: skip
    assert "(--steps 1500 rounded up to whole rollouts: 2048 steps)" in capsys.readouterr().out


@pytest.fixture(scope="module")
def mountaincar_runs(tmp_path_factory):  # noqa: ANN201
    """A finished discrete MountainCar run and a continuous MountainCarContinuous one."""
    root = tmp_path_factory.mktemp("runs")
    for env in ("MountainCar", "MountainCarContinuous"):
        main(["train", "--env", env, "--method", "trpo", "--steps", "1024", "--no-progress",
              "--preset", "paper", "--out", str(root / env)])  # fmt: skip
    return root


def _eval_error(capsys, *args: str) -> str:  # noqa: ANN001
    with pytest.raises(SystemExit) as e:
        main(["eval", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_eval_bad_input_is_one_line(mountaincar_runs, tmp_path, capsys) -> None:  # noqa: ANN001
    import shutil

    import torch

    run = tmp_path / "run"
    shutil.copytree(mountaincar_runs / "MountainCar", run)
    # a checkpoint of another env with the same reward names
    shutil.copy(mountaincar_runs / "MountainCarContinuous" / "checkpoint.pt", run)
    err = _eval_error(capsys, str(run), "--episodes", "1")
    assert "saved on 'MountainCarContinuous') does not fit the env 'MountainCar'" in err
    shutil.copy(mountaincar_runs / "MountainCar" / "checkpoint.pt", run)
    # a hand-damaged config.json
    good = json.loads((run / "config.json").read_text())
    for key, value, fragment in (
        ("env_options", "abc", "env_options must be a mapping"),
        ("config", [1], "config must be a mapping"),
        ("num_envs", "many", "num_envs must be a positive integer"),
    ):
        (run / "config.json").write_text(json.dumps({**good, key: value}))
        assert f"config.json: {fragment}" in _eval_error(capsys, str(run), "--episodes", "1")
    (run / "config.json").write_text(json.dumps(good))
    # GIF paths are checked before anything is played
    for gif, fragment in (
        (tmp_path, "a folder"),
        (tmp_path / "a.txt", "must end in .gif"),
        (tmp_path / "a.png", "must end in .gif"),
    ):
        assert fragment in _eval_error(capsys, str(run), "--gif", str(gif))
    assert not (tmp_path / "a.png").exists()
    assert "unsupported device" in _eval_error(capsys, str(run), "--device", "mps")
    # a run trained on a GPU plays on the CPU
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    ckpt["config"]["device"] = "cuda"
    torch.save(ckpt, run / "checkpoint.pt")
    assert main(["eval", str(run), "--episodes", "1"]) == 0


@pytest.mark.parametrize(("args", "fragment"), [
    (["--methods", "acer"], "MountainCar/acer/seed0: unknown preset 'shaping' for ACERConfig"),
    (["--methods", "trpo", "--device", "cuda"], "device 'cuda' was asked for but torch sees no"),
    (["--methods", "trpo", "--seeds", "-1"], "--seeds must be a non-negative integer, got -1"),
])  # fmt: skip
def test_a_sweep_that_cannot_run_is_refused_before_it_starts(tmp_path, capsys, args,
                                                             fragment) -> None:  # fmt: skip
    with pytest.raises(SystemExit) as e:
        main(["sweep", "--preset", "quick", "--envs", "MountainCar", "--steps", "1024",
              "--no-progress", "--out", str(tmp_path / "s"), *args])  # fmt: skip
    assert e.value.code == 2 and fragment in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_a_stochastic_evaluation_is_set_by_its_seed(tmp_path) -> None:
    """``--seed`` seeds the action noise too (it came from the checkpoint's stream, the same for
    every seed)."""
    from asrl.experiments.evaluate import evaluate

    main(["train", "--env", "CartPole", "--method", "trpo", "--steps", "1024", "--no-progress",
          "--out", str(tmp_path / "r")])  # fmt: skip

    def returns(seed: int) -> list[float]:
        return evaluate(tmp_path / "r", episodes=4, seed=seed, deterministic=False)["returns"]

    import numpy as np
    import torch

    before = returns(3)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    ckpt["rng"]["predict"] = np.random.default_rng(99).bit_generator.state
    torch.save(ckpt, tmp_path / "r" / "checkpoint.pt")
    assert returns(3) == before  # the checkpoint's acting stream plays no part


def test_the_static_tables_match_the_code() -> None:
    """`asrl envs` and `asrl methods` print tables that need no torch; they equal what the env
    specs and the classes say."""
    from asrl.algos import METHODS
    from asrl.envs import catalog, registry
    from asrl.envs.specs import SPECS
    from asrl.methods_info import METHOD_INFO

    assert catalog.list_envs() == registry.list_envs() == [s.listing() for s in SPECS.values()]
    assert [name for name, _, _ in catalog.ENVS] == list(catalog.NAMES) == list(SPECS)
    assert registry.env_names() == catalog.NAMES
    assert set(METHOD_INFO) == set(METHODS)
    for name, info in METHOD_INFO.items():
        cls = METHODS[name].cls
        assert info.multi_reward == cls.multi_reward, name
        discrete = bool(cls.discrete_only) or METHODS[name].fixed.get("vote") in (
            "majority", "rank")  # fmt: skip
        assert info.actions == ("discrete" if discrete else "discrete, continuous"), name


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["envs"], ["methods"],
                                  ["report", "--help"], ["train", "--help"]])  # fmt: skip
def test_the_cli_starts_without_torch(args: list[str]) -> None:
    """`asrl --help`, `envs`, `methods`, `report` start in a fraction of a second: nothing
    heavy (torch, Gymnasium, numba) is imported before the command needs it."""
    code = (f"import sys\nfrom asrl.cli import main\ntry:\n    main({args!r})\n"
            "except SystemExit:\n    pass\nheavy = [m for m in ('torch', 'gymnasium', 'numba') "
            "if m in sys.modules]\nprint('HEAVY', heavy, file=sys.stderr)")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert "HEAVY []" in proc.stderr, proc.stderr


def test_report_imports_no_torch(tmp_path) -> None:
    code = "import sys\nimport asrl.experiments.report\nprint('torch' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "False", proc.stderr


def test_a_closed_pipe_ends_quietly() -> None:
    script = [sys.executable, "-m", "asrl.cli", "envs"]
    proc = subprocess.Popen(script, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()  # the reader leaves before the first line, as `| head -0` would
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 141 and err == b"", err


def test_help_shows_the_defaults(capsys) -> None:
    for command in ("train", "sweep"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        out = capsys.readouterr().out
        assert "(default:" in out and "--potential" in out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("asrl 0.")
