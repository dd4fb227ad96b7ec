"""Ray sweeps that survive their nodes, on asrl's own loopback-only instance: checkpoints reach
the driver's folder while the runs go, a run whose worker is killed (as a lost node would take
it) is resubmitted and resumes from its last checkpoint there, and a driver killed mid-sweep
continues from those checkpoints when the command is run again. Every run ends equal to a local
sweep's, and no Ray process outlives its driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from processes import alive, checkpoint_step, wait_for  # tests/experiments/processes.py

from asrl.experiments.spec import expand
from asrl.experiments.sweep import run_sweep

pytestmark = pytest.mark.slow

STEPS = 144_000  # long enough that no run ends before the other has checkpointed 6,000 steps
# (72k was not, once the policy step got faster: one run ended while the other, its Ray task
# started later, was still short of it)
SPECS = expand("quick", methods=["trpo"], seeds=[0, 1], steps=STEPS)
CLI = [sys.executable, "-m", "asrl.cli", "sweep", "--preset", "quick", "--methods", "trpo",
       "--seeds", "0", "1", "--steps", str(STEPS), "--workers", "2", "--backend", "ray",
       "--checkpoint-every", "0.3", "--no-progress"]  # fmt: skip
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The same runs by a local sweep, uninterrupted."""
    root = tmp_path_factory.mktemp("reference")
    res = run_sweep(SPECS, root, workers=2, progress=False)
    assert sorted(res.done) == sorted(s.name for s in SPECS)
    return root


def _tasks(driver: subprocess.Popen) -> list[psutil.Process]:
    out = []
    for p in psutil.Process(driver.pid).children(recursive=True):
        try:
            if "ray::_ray_task" in " ".join(p.cmdline()):
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


def _same_as(reference: Path, out: Path) -> None:
    for s in SPECS:
        a, b = s.run_dir(reference), s.run_dir(out)
        assert (b / "done.json").exists(), s.name
        assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes(), s.name


def _no_ray_left(pids: list[int]) -> None:
    wait_for(lambda: not any(alive(p) for p in pids), 30, "every process of the Ray sweep to exit")


def _sweep_losing_a_worker(cmd: list[str], out: Path) -> tuple[int, str, str, list[int]]:
    """Run the sweep ``cmd`` writing ``out``; once both runs' checkpoints (>= 6000 steps, no
    run finished yet) are in the driver's folder, SIGKILL one running task's worker, as the OOM
    killer or a lost node would. The exit status, stdout, stderr and every pid of the sweep."""
    driver = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)  # fmt: skip
    pids = [driver.pid]
    try:
        wait_for(lambda: min(checkpoint_step(s.run_dir(out)) for s in SPECS) >= 6_000, 180,
                 "both runs' checkpoints in the driver's folder")  # fmt: skip
        assert not any((s.run_dir(out) / "done.json").exists() for s in SPECS)
        tasks = wait_for(lambda: _tasks(driver), 10, "a running task")
        pids += [p.pid for p in psutil.Process(driver.pid).children(recursive=True)]
        tasks[0].send_signal(signal.SIGKILL)
        stdout, stderr = driver.communicate(timeout=240)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    return driver.returncode, stdout, stderr, pids


def test_a_killed_worker_is_resubmitted_and_resumes_from_the_drivers_checkpoint(
    tmp_path, reference
) -> None:  # fmt: skip
    out = tmp_path / "sweep"
    # the checkpoints reach the driver's folder while the runs go (deliverable 1), then a kill
    code, stdout, stderr, pids = _sweep_losing_a_worker([*CLI, "--out", str(out)], out)
    assert code == 0, stderr
    assert "2 runs finished, 0 already done, 0 failed" in stdout
    assert "1 runs resumed after their worker or node died" in stdout, stdout
    steps = {s.name: json.loads((s.run_dir(out) / "done.json").read_text())["resumed_from_step"]
             for s in SPECS}  # fmt: skip
    resumed = [name for name, step in steps.items() if step]
    assert len(resumed) == 1
    step = steps[resumed[0]]
    assert step >= 6_000 and f"resumed: {resumed[0]} from step {step}" in stdout
    _same_as(reference, out)
    _no_ray_left(pids)


def test_a_killed_driver_continues_from_its_checkpoints_when_run_again(tmp_path, reference) -> None:
    out = tmp_path / "sweep"
    driver = subprocess.Popen([*CLI, "--out", str(out)], env=ENV, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    try:
        wait_for(lambda: min(checkpoint_step(s.run_dir(out)) for s in SPECS) >= 6_000, 180,
              "both runs' checkpoints in the driver's folder")  # fmt: skip
        pids = [driver.pid, *(p.pid for p in psutil.Process(driver.pid).children(recursive=True))]
        kept = {s.name: checkpoint_step(s.run_dir(out)) for s in SPECS}
        driver.send_signal(signal.SIGKILL)  # the driver alone: its Ray instance goes with it
        driver.wait()
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    _no_ray_left(pids)
    assert not any((s.run_dir(out) / "done.json").exists() for s in SPECS)
    again = subprocess.run([*CLI, "--out", str(out)], env=ENV, capture_output=True, text=True,
                           timeout=240)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "2 runs finished, 0 already done, 0 failed" in again.stdout
    for s in SPECS:  # each from the checkpoint the driver's folder held, not from step 0
        done = json.loads((s.run_dir(out) / "done.json").read_text())
        assert done["resumed_from_step"] >= kept[s.name] >= 6_000, (s.name, done, kept)
    _same_as(reference, out)


def test_a_run_that_loses_its_worker_too_often_fails_keeping_its_checkpoint(tmp_path) -> None:
    out = tmp_path / "sweep"
    code, stdout, stderr, _ = _sweep_losing_a_worker([*CLI, "--max-failures", "0", "--out",
                                                      str(out)], out)  # fmt: skip
    assert code == 1, stderr
    assert "1 runs finished, 0 already done, 1 failed" in stdout, stdout
    failed = [s for s in SPECS if (s.run_dir(out) / "failed.json").exists()]
    assert len(failed) == 1 and not (failed[0].run_dir(out) / "done.json").exists()
    error = json.loads((failed[0].run_dir(out) / "failed.json").read_text())["error"]
    assert error.startswith("ray task failed (1 attempts): "), error
    assert f"failed: {failed[0].name}: ray task failed (1 attempts)" in stdout
    assert checkpoint_step(failed[0].run_dir(out)) >= 6_000  # kept: the next sweep resumes it
