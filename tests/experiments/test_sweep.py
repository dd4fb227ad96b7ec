"""Run specs, resumable runs, sweeps (local and Ray) and their fault handling."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from processes import checkpoint_step  # tests/experiments/processes.py
from threadpoolctl import threadpool_limits

from asrl.envs.specs import names
from asrl.experiments.run_dir import RunDir
from asrl.experiments.runner import TrainingError, train_run
from asrl.experiments.spec import PAPER_METHODS, PRESETS, RunSpec, expand
from asrl.experiments.sweep import run_sweep
from asrl.logger import cut_csv

# the slow tier: `make test` runs it, `make test-fast` leaves it out
pytestmark = pytest.mark.slow


# --------------------------------------------------------------------------- specs
def test_presets_expand_to_the_paper_grid() -> None:
    specs = expand("paper-classic")
    assert len(specs) == 3 * 11 * 5 and len(PAPER_METHODS) == 11
    assert {s.steps for s in specs} == {1_000_000}
    assert specs[0].run_dir("runs/x") == Path("runs/x/CartPole/trpo/seed0")
    quick = expand("quick")
    assert {(s.env, s.method) for s in quick} == {
        ("MountainCar", m) for m in ("asr-shrinking", "lsrh", "trpo")
    }
    assert {s.seed for s in quick} == {0, 1} and quick[0].preset == "shaping"
    games = expand("games-small")
    assert len(games) == 2 * 11 * 5 and {s.steps for s in games} == {1_000_000}
    assert {(s.env, s.env_options["obs"]) for s in games} == {("Catcher", "state"),
                                                              ("Freeway", "ram")}  # fmt: skip
    assert {s.env_options["obs"] for s in expand("paper-games")} == {"pixels"}
    small = expand("paper-classic", envs=["Acrobot"], methods=["trpo"], seeds=[3], steps=5000)
    assert small == [RunSpec("Acrobot", "trpo", 3, 5000)]
    assert RunSpec.from_dict(small[0].to_dict()) == small[0]


def test_the_zoo_classic_grid_has_the_zoo_budgets_and_keeps_acer_on_baselines() -> None:
    specs = expand("zoo-classic")
    assert len(specs) == 3 * 11 * 5
    budgets = {("CartPole", 100_000), ("MountainCar", 150_000), ("Acrobot", 100_000)}
    assert {(s.env, s.steps) for s in specs} == budgets
    by = {(s.env, s.method): s for s in specs if s.seed == 0}
    assert by["MountainCar", "acer"].preset == "paper"  # ACER has no zoo entry
    assert {s.preset for s in specs if s.method != "acer"} == {"zoo"}
    assert dict(by["Acrobot", "asr-maxgrad"].overrides) == {"advantage_norm": "snr"}
    assert dict(by["Acrobot", "lsrh"].overrides) == {}
    assert {s.env_options["scale"] for s in specs if s.env == "CartPole"} == {0.5}
    # every spec builds its config (the zoo entry exists for every env and method but ACER)
    from asrl.experiments.runner import build_config

    for s in by.values():
        build_config(s.method, s.preset, s.overrides, s.env)
    # a user's --steps replaces the per-env budgets
    assert {s.steps for s in expand("zoo-classic", steps=5000)} == {5000}


def test_the_continuous_grid_gives_each_env_its_seeds_and_budget() -> None:
    specs = expand("zoo-continuous")
    per_env = {e: sorted({s.seed for s in specs if s.env == e}) for e in {s.env for s in specs}}
    assert per_env == {"MountainCarContinuous": [0, 1, 2, 3, 4], "Hopper": [0, 1, 2]}
    assert len(specs) == 5 * (5 + 3)
    assert {(s.env, s.steps) for s in specs} == {("MountainCarContinuous", 100_000),
                                                 ("Hopper", 1_000_000)}  # fmt: skip
    assert {s.preset for s in specs} == {"zoo"}
    # a user's --seeds replaces every env's
    assert {s.seed for s in expand("zoo-continuous", seeds=[7])} == {7}
    from asrl.experiments.runner import build_config

    for s in specs:
        if s.seed == 0:
            build_config(s.method, s.preset, s.overrides, s.env)


def test_the_hints_grid_runs_each_multi_reward_method_once_per_hint_set() -> None:
    from asrl.envs.hints import HINT_SETS
    from asrl.experiments.spec import HINTS_METHODS

    specs = expand("hints", envs=["MountainCar"])
    trpo = [s for s in specs if s.method == "trpo"]
    # TRPO learns from the original reward alone: one run a seed, no hint set, its own folder
    assert [(s.seed, s.variant, dict(s.env_options)) for s in trpo] == [
        (k, "", {"scale": 50.0}) for k in range(5)]  # fmt: skip
    assert trpo[0].run_dir("out") == Path("out/MountainCar/trpo/seed0")
    others = [s for s in specs if s.method != "trpo"]
    assert len(others) == (len(HINTS_METHODS) - 1) * len(HINT_SETS) * 5
    assert len(specs) == len(others) + 5
    for s in others:
        assert s.env_options == {"scale": 50.0, "hints": s.variant}, s
        assert s.run_dir("out") == Path(f"out/MountainCar/{s.method}/{s.variant}/seed{s.seed}")
        assert s.name == f"MountainCar/{s.method}/{s.variant}/seed{s.seed}"
        assert s.steps == 150_000 and s.preset == "zoo"
        assert s.overrides == ({"advantage_norm": "snr"} if s.method.startswith("asr-") else {})
    assert len({s.run_dir("out") for s in specs}) == len(specs)  # no two runs share a folder
    assert RunSpec.from_dict(others[0].to_dict()) == others[0]
    # the variants own the option they set: a --env-opt hints=... would make five equal runs
    with pytest.raises(ValueError, match=r"sets the env option\(s\) \['hints'\] itself"):
        expand("hints", envs=["MountainCar"], env_options={"hints": "bad"})


def test_a_run_does_not_depend_on_the_callers_torch_threads(tmp_path) -> None:
    """The model is built and trained on one thread whatever the caller set: with the caller's
    threads, the orthogonal initialisation (a QR decomposition) rounded differently on a
    2-thread machine and every update log of the golden runs moved in its last bits."""
    before = torch.get_num_threads()
    files = []
    try:
        for i, n in enumerate((1, 4)):
            torch.set_num_threads(n)
            out = tmp_path / f"run{i}"
            train_run("Acrobot", "asr-selection", seed=0, steps=4096, out=out,
                      checkpoint_every=1e9)  # fmt: skip
            assert torch.get_num_threads() == n  # restored after the run
            files.append([(out / f).read_bytes() for f in ("episodes.csv", "updates.csv")])
    finally:
        torch.set_num_threads(before)
    strip = [[b"\n".join(x.rsplit(b",", 1)[0] for x in f[1].splitlines())] for f in files]
    assert files[0][0] == files[1][0]
    assert strip[0] == strip[1]  # updates.csv without its last column, the wall time


def test_a_run_does_not_depend_on_the_callers_blas_threads(tmp_path) -> None:
    """numpy's OpenBLAS is pinned to one thread too (``asrl train`` and ``train_run`` from
    Python ran with the caller's ``OMP_NUM_THREADS``, the sweep's workers with one: the same
    spec gave other update logs). Unpinned (``threads=None``), two BLAS threads do move them."""

    def run(name: str, blas: int, threads: int | None) -> list[bytes]:
        out = tmp_path / name
        with threadpool_limits(blas, user_api="blas"):
            train_run("CartPole", "ppo", seed=0, steps=2048, out=out, checkpoint_every=1e9,
                      threads=threads, overrides={"num_envs": 4})  # fmt: skip
            assert threadpool_info_blas() == blas  # the caller's pool restored
        updates = (out / "updates.csv").read_bytes().splitlines()
        return [(out / "episodes.csv").read_bytes(),
                b"\n".join(x.rsplit(b",", 1)[0] for x in updates)]  # fmt: skip

    one = run("one", 1, None)
    assert run("two_unpinned", 2, None) != one
    assert run("two_pinned", 2, 1) == one


def threadpool_info_blas() -> int:
    """Threads of numpy's own BLAS (scipy, loaded by numba, has another)."""
    from threadpoolctl import threadpool_info

    (n,) = [i["num_threads"] for i in threadpool_info() if "numpy" in i["filepath"]]
    return int(n)


@pytest.mark.parametrize("preset", ["games-small", "paper-games"])
def test_the_games_run_asr_with_the_scaling_the_study_chose(preset: str) -> None:
    specs = expand(preset)
    by = {(s.env, s.method): s for s in specs if s.seed == 0}
    for env in names("games"):
        for m in ("asr-selection", "asr-shrinking", "asr-maxgrad"):
            assert dict(by[env, m].overrides) == {"advantage_norm": "snr"}
        assert dict(by[env, "lsrh"].overrides) == {}
        assert dict(by[env, "trpo"].overrides) == {}


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"preset": "quick", "methods": ["trpo", "dqn"]}, r"method\(s\) \['dqn'\] are not available"),
    ({"preset": "quick", "envs": ["Pong"]}, r"env\(s\) \['Pong'\]"),
    ({"preset": "nope"}, r"unknown sweep preset 'nope'; valid: paper-classic"),
    ({"preset": "quick", "steps": 0}, r"steps must be positive"),
    ({"preset": "quick", "seeds": [1, 1]}, r"repeated seeds"),
])  # fmt: skip
def test_missing_envs_and_methods_are_rejected_not_skipped(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        expand(**kwargs)


def test_every_preset_names_known_methods() -> None:
    from asrl.algos import METHODS

    for p in PRESETS.values():
        assert set(p.methods) <= set(METHODS)


# --------------------------------------------------------------------------- CSV repair
def test_cut_csv_drops_rows_after_the_checkpoint_and_a_torn_line(tmp_path) -> None:
    p = tmp_path / "e.csv"
    p.write_bytes(b"step,episode\r\n1,0\r\n2,1\r\n3,2\r\n4,")  # the last line torn by a crash
    assert cut_csv(p, 2) == 2
    assert p.read_bytes() == b"step,episode\r\n1,0\r\n2,1\r\n"
    with pytest.raises(ValueError, match="holds 2 whole rows but the checkpoint saw 3"):
        cut_csv(p, 3)


# --------------------------------------------------------------------------- resumable runs
def _rows(path: Path, drop: tuple[str, ...] = ("time/wall",)) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def test_a_failed_run_resumes_to_exactly_the_uninterrupted_run(tmp_path, break_update) -> None:
    from asrl.algos.asr import ASR

    kw = {"overrides": {"batch_size": 512, "num_envs": 8}, "checkpoint_updates": 3}
    train_run("MountainCar", "asr-maxgrad", 1, 8192, tmp_path / "ref", **kw)

    repair = break_update(ASR, 8, RuntimeError("simulated crash"))
    out = tmp_path / "run"
    with pytest.raises(TrainingError, match="stopped at step 4096: simulated crash.*step 3072"):
        train_run("MountainCar", "asr-maxgrad", 1, 8192, out, **kw)
    failed = json.loads((out / "failed.json").read_text())
    assert failed["checkpoint_step"] == 3072 and "simulated crash" in failed["error"]
    assert torch.load(out / "checkpoint.pt", weights_only=True)["num_timesteps"] == 3072
    assert len(_rows(out / "updates.csv")) == 7  # rows past the checkpoint, cut on resume
    repair()
    summary = train_run("MountainCar", "asr-maxgrad", 1, 8192, out, resume=True, **kw)
    assert summary["resumed_from_step"] == 3072 and not (out / "failed.json").exists()
    assert (out / "episodes.csv").read_bytes() == (tmp_path / "ref/episodes.csv").read_bytes()
    assert _rows(out / "updates.csv") == _rows(tmp_path / "ref/updates.csv")
    # a finished run is left alone
    before = (out / "done.json").stat().st_mtime_ns
    assert train_run("MountainCar", "asr-maxgrad", 1, 8192, out, resume=True, **kw) == summary
    assert (out / "done.json").stat().st_mtime_ns == before


def test_a_non_finite_loss_stops_the_run_keeping_the_last_good_checkpoint(
    tmp_path, break_update
) -> None:
    from asrl.algos.trpo import TRPO

    break_update(TRPO, 5, stats={"train/value_loss": float("nan")})
    out = tmp_path / "run"
    with pytest.raises(TrainingError, match=r"CartPole: non-finite train/value_loss at step 5120"):
        train_run("CartPole", "trpo", 0, 20_000, out, checkpoint_updates=2)
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["num_timesteps"] == 4096  # update 4's, not the poisoned one
    assert json.loads((out / "failed.json").read_text())["step"] == 5120


def test_resume_refuses_a_folder_of_another_run(tmp_path) -> None:
    from asrl.experiments.runner import RunExistsError

    out = tmp_path / "run"
    train_run("CartPole", "trpo", 0, 1024, out)
    (out / "done.json").unlink()
    with pytest.raises(
        RunExistsError, match=r"holds a run with other settings: seed 0 \(asked: 1\)"
    ):
        train_run("CartPole", "trpo", 1, 1024, out, resume=True)


# --------------------------------------------------------------------------- sweeps
def _specs(steps: int = 4096) -> list[RunSpec]:
    return [RunSpec("CartPole", "trpo", 0, steps), RunSpec("MountainCar", "lsrh", 1, steps)]


def test_local_sweep_records_a_failure_and_goes_on(tmp_path, monkeypatch) -> None:
    # a potential (of a module the workers import by name) that turns NaN once the cart moves
    (tmp_path / "nanpot.py").write_text(
        "import numpy as np\n\ndef late_nan(obs):\n"
        "    return np.where(np.abs(obs[:, 0]) > 0.05, np.nan, 0.0)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))  # the spawned workers inherit sys.path
    bad = RunSpec("CartPole", "trpo", 5, 2048, env_options={"potentials": {"n": "nanpot:late_nan"}})
    res = run_sweep([*_specs(2048), bad], tmp_path / "s", workers=2, progress=False)
    assert sorted(res.done) == ["CartPole/trpo/seed0", "MountainCar/lsrh/seed1"]
    assert list(res.failed) == ["CartPole/trpo/seed5"] and "non-finite" in res.failed[bad.name]
    failed = json.loads((bad.run_dir(tmp_path / "s") / "failed.json").read_text())
    assert "late_nan" in failed["error"] or "'n'" in failed["error"]
    again = run_sweep(_specs(2048), tmp_path / "s", workers=2, progress=False)
    assert sorted(again.skipped) == sorted(res.done) and not again.done


def test_bad_env_options_stop_the_sweep_before_it_starts(tmp_path) -> None:
    bad = RunSpec("CartPole", "trpo", 5, 2048, env_options={"scale": float("nan")})
    with pytest.raises(ValueError, match="CartPole/trpo/seed5: CartPole: scale must be finite"):
        run_sweep([*_specs(2048), bad], tmp_path, workers=2, progress=False)
    assert not (tmp_path / "CartPole").exists()


def test_a_config_that_cannot_be_built_stops_the_sweep_before_it_starts(tmp_path) -> None:
    bad = RunSpec("CartPole", "trpo", 5, 2048, overrides={"max_kl": -1.0})
    with pytest.raises(ValueError, match="CartPole/trpo/seed5: TRPOConfig.max_kl must be > 0"):
        run_sweep([*_specs(2048), bad], tmp_path / "s", workers=2, progress=False)
    assert not (tmp_path / "s").exists()


def test_ray_sweep_writes_the_same_files_as_the_local_one(tmp_path) -> None:
    import ray  # in the dev extras: this test must run, not skip

    local = run_sweep(_specs(), tmp_path / "local", workers=2, progress=False)
    assert len(local.done) == 2
    # one GPU declared (Ray takes the count on trust; the runs compute on the CPU): two runs
    # asking for half a GPU each share it
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False)  # fmt: skip
    try:
        remote = run_sweep(_specs(), tmp_path / "ray", backend="ray", progress=False,
                           gpus_per_run=0.5)  # fmt: skip
        with pytest.raises(ValueError, match="asks for 2 GPU but the Ray cluster has 1"):
            run_sweep(_specs(), tmp_path / "ray2", backend="ray", progress=False, gpus_per_run=2)
    finally:
        ray.shutdown()
    assert sorted(remote.done) == sorted(local.done)
    assert remote.resources == {s.name: {"CPU": 1.0, "GPU": 0.5} for s in _specs()}
    for s in _specs():
        a, b = s.run_dir(tmp_path / "local"), s.run_dir(tmp_path / "ray")
        assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()
        assert _rows(a / "updates.csv") == _rows(b / "updates.csv")
        assert (b / "done.json").exists() and (b / "checkpoint.pt").exists()


def test_a_sweep_resumed_on_another_device_is_the_same_sweep(tmp_path) -> None:
    import dataclasses

    first = run_sweep(_specs(), tmp_path, workers=1, progress=False)
    moved = [dataclasses.replace(s, overrides={**s.overrides, "device": "cpu"}) for s in _specs()]
    again = run_sweep(moved, tmp_path, workers=1, progress=False)
    assert sorted(again.skipped) == sorted(first.done) and not again.failed
    other = [dataclasses.replace(s, overrides={**s.overrides, "gamma": 0.9}) for s in _specs()]
    with pytest.raises(ValueError, match="holds a run with other settings"):
        run_sweep(other, tmp_path, workers=1, progress=False)


@pytest.mark.parametrize(("gpus", "backend", "message"), [
    (0.5, "local", "needs the ray backend"),
    (1.5, "ray", "a fraction below 1 or a whole number"),
    (-1, "ray", "a fraction below 1 or a whole number"),
    (float("nan"), "ray", "must be a number"),
])  # fmt: skip
def test_gpus_per_run_is_checked_before_anything_runs(tmp_path, gpus, backend, message) -> None:
    with pytest.raises(ValueError, match=message):
        run_sweep(_specs(), tmp_path, backend=backend, progress=False, gpus_per_run=gpus)
    assert not tmp_path.joinpath("sweep.json").exists()


def test_sigkill_mid_sweep_then_rerun_is_loss_free(tmp_path) -> None:
    # one worker: run A finishes, run B is killed after a few checkpoints, the rerun resumes B
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "asrl.cli", "sweep", "--preset", "quick", "--methods",
           "trpo", "asr-shrinking", "--seeds", "0", "--steps", "100000", "--workers", "1",
           "--checkpoint-every", "0.2", "--no-progress"]  # fmt: skip
    ref = subprocess.run([*cmd, "--out", str(tmp_path / "ref")], env=env, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(out)], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    first = out / "MountainCar/trpo/seed0"
    second = out / "MountainCar/asr-shrinking/seed0"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if (first / "done.json").exists() and checkpoint_step(second) >= 20_000:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the sweep did not reach the kill point")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (second / "done.json").exists()
    done_before = (first / "done.json").stat().st_mtime_ns
    rerun = subprocess.run([*cmd, "--out", str(out)], env=env, capture_output=True, text=True,
                           timeout=300)  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr
    assert "1 runs finished, 1 already done" in rerun.stdout
    assert (first / "done.json").stat().st_mtime_ns == done_before  # not recomputed
    assert json.loads((second / "done.json").read_text())["resumed_from_step"] >= 20_000
    for run in ("MountainCar/trpo/seed0", "MountainCar/asr-shrinking/seed0"):
        a, b = tmp_path / "ref" / run, out / run
        assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()
        assert _rows(a / "updates.csv") == _rows(b / "updates.csv")


def test_sweep_argument_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown backend 'slurm'"):
        run_sweep(_specs(), tmp_path, backend="slurm")
    with pytest.raises(ValueError, match="same env/method/seed twice"):
        run_sweep(_specs() * 2, tmp_path)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        run_sweep(_specs(), tmp_path, workers=0)


def test_a_killed_worker_is_retried_and_the_sweep_finishes(tmp_path) -> None:
    import multiprocessing
    import threading

    specs = [RunSpec("MountainCar", "trpo", 0, 150_000), RunSpec("CartPole", "trpo", 1, 8192)]
    box = {}
    th = threading.Thread(target=lambda: box.update(res=run_sweep(
        specs, tmp_path, workers=1, progress=False, checkpoint_every=0.1)))  # fmt: skip
    th.start()
    first = specs[0].run_dir(tmp_path)
    deadline = time.monotonic() + 120
    while checkpoint_step(first) < 20_000 and time.monotonic() < deadline:
        time.sleep(0.05)
    for child in multiprocessing.active_children():  # the pool's worker: as the OOM killer would
        os.kill(child.pid, signal.SIGKILL)
    th.join(timeout=240)
    res = box["res"]
    assert sorted(res.done) == sorted(s.name for s in specs) and not res.failed
    assert json.loads((first / "done.json").read_text())["resumed_from_step"] >= 20_000
    ref = tmp_path / "ref"
    run_sweep(specs[:1], ref, workers=1, progress=False)
    assert (first / "episodes.csv").read_bytes() == (
        specs[0].run_dir(ref) / "episodes.csv").read_bytes()  # fmt: skip


def test_a_folder_with_other_settings_is_an_error_not_a_skip(tmp_path) -> None:
    run_sweep(_specs(2048), tmp_path, workers=1, progress=False)
    before = {
        p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file() and p.name != ".lock"
    }
    msg = r"holds a run with other settings: steps 2048 \(asked: 4096\)"
    with pytest.raises(ValueError, match=msg):
        run_sweep(_specs(4096), tmp_path, workers=1, progress=False)
    after = {
        p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file() and p.name != ".lock"
    }
    assert before == after  # nothing touched


def test_a_run_stopped_before_its_first_update_resumes(tmp_path, break_update) -> None:
    from asrl.algos.trpo import TRPO

    repair = break_update(TRPO, 1, MemoryError("simulated"))
    out = tmp_path / "run"
    with pytest.raises(TrainingError, match="stopped at step 1024: simulated.*step 0"):
        train_run("CartPole", "trpo", 0, 2048, out)
    repair()
    summary = train_run("CartPole", "trpo", 0, 2048, out, resume=True)
    assert summary["resumed_from_step"] == 0 and summary["updates"] == 2
    ref = tmp_path / "ref"
    train_run("CartPole", "trpo", 0, 2048, ref)
    assert (out / "episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes()


def test_the_ray_sink_hands_each_start_the_drivers_last_checkpoint_and_counts_starts(
    tmp_path,
) -> None:  # fmt: skip
    """``RunSink`` without Ray: what a retried task starts from is what the last ``put`` wrote
    (``failed.json`` and ``done.json`` are not sent at checkpoints, nor handed back)."""
    from asrl.experiments.sweep_ray import RunSink

    spec = RunSpec("CartPole", "trpo", 0, 4096)
    sink = RunSink(str(tmp_path))
    files, attempt = sink.start(spec.to_dict())
    assert files == {} and attempt == 1
    first = {"config.json": b"{}", "episodes.csv": b"step\n1\n", "checkpoint.pt": b"one"}
    sink.put(spec.to_dict(), first)
    sink.put(spec.to_dict(), {**first, "checkpoint.pt": b"two", "episodes.csv": b"step\n2\n"})
    RunDir(spec.run_dir(tmp_path)).mark_failed("its worker died")
    files, attempt = sink.start(spec.to_dict())
    assert attempt == 2
    assert files == {"config.json": b"{}", "episodes.csv": b"step\n2\n", "checkpoint.pt": b"two"}
    assert sink.start(RunSpec("CartPole", "trpo", 1, 4096).to_dict())[1] == 1  # per run
    with pytest.raises(ValueError, match="'notes.txt' is not a run folder file"):
        sink.put(spec.to_dict(), {"notes.txt": b""})
