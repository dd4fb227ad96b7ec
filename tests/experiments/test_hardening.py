"""One writer per folder, workers and Ray processes that die with their driver, a Ray instance
that listens on loopback only, and resumes that never lose results."""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest
from processes import alive, wait_for  # tests/experiments/processes.py

from asrl.experiments.lock import FolderBusyError, FolderLock
from asrl.experiments.runner import RunExistsError, train_run
from asrl.experiments.spec import RunSpec
from asrl.experiments.sweep import run_sweep

# the slow tier: `make test` runs it, `make test-fast` leaves it out

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "asrl.cli"]


def _lock_holder(folder: Path) -> int | None:
    try:
        text = (folder / ".lock").read_text().strip()
    except OSError:
        return None
    return int(text) if text else None


def _rows(csv: Path) -> int:
    """Data rows written so far (0 while the file is missing)."""
    try:
        return max(len(csv.read_text().strip().splitlines()) - 1, 0)
    except OSError:
        return 0


# --------------------------------------------------------------------------- locks
def test_folder_lock_refuses_a_second_holder_and_names_the_first(tmp_path) -> None:
    with FolderLock(tmp_path / "f", "run folder"):
        with pytest.raises(
            FolderBusyError, match=rf"in use by another asrl process \(pid {os.getpid()}\)"
        ):  # noqa: E501
            FolderLock(tmp_path / "f", "run folder").acquire()
    FolderLock(tmp_path / "f").acquire().release()  # released: free again
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="cannot hold a run folder there"):
        FolderLock(tmp_path / "file" / "sub", "run folder").acquire()


def test_two_writers_on_one_run_folder(tmp_path) -> None:
    out = tmp_path / "run"
    # 5M steps: the first writer must still hold the folder when the second process has
    # started (a few seconds); it is stopped, not waited for, once the second is refused
    args = ["train", "--env", "CartPole", "--method", "trpo", "--steps", "5000000",
            "--no-progress", "--preset", "paper"]  # fmt: skip
    first = subprocess.Popen([*CLI, *args, "--out", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        wait_for(lambda: _lock_holder(out) == first.pid, 60, "the first writer's lock")
        with pytest.raises(FolderBusyError, match=f"pid {first.pid}"):
            train_run("CartPole", "trpo", 0, 5_000_000, out, resume=True)
        second = subprocess.run([*CLI, *args, "--out", str(out), "--resume"],
                                capture_output=True, text=True)  # fmt: skip
        assert second.returncode == 2 and "Traceback" not in second.stderr
        assert f"in use by another asrl process (pid {first.pid})" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        assert first.poll() is None, "the first writer ended before the second was refused"
        wait_for(lambda: _rows(out / "updates.csv") > 0, 60, "the first run's updates")
    finally:
        first.send_signal(signal.SIGTERM)  # stopped as Ctrl-C stops it: the work kept
        _, err = first.communicate(timeout=240)
    # the first writer was unharmed by the second: it stops as an interrupted run does
    assert first.returncode == 130 and "Traceback" not in err, err
    assert (out / "checkpoint.pt").exists() and not (out / "done.json").exists()
    # and its files are those of a run nobody else touched, stopped at the same update
    last_update = (out / "updates.csv").read_text().strip().splitlines()[-1]
    reached = int(last_update.split(",")[0])
    solo = tmp_path / "solo"
    train_run("CartPole", "trpo", 0, reached, solo)
    assert (out / "episodes.csv").read_bytes() == (solo / "episodes.csv").read_bytes()
    config, solo_config = (json.loads((f / "config.json").read_text()) for f in (out, solo))
    assert config.pop("steps") == 5_000_000 and solo_config.pop("steps") == reached
    assert config == solo_config


def test_two_sweeps_on_one_folder(tmp_path) -> None:
    out = tmp_path / "sweep"
    # 5M steps: the first sweep must outlast the second's start-up; stopped once it is refused
    args = ["sweep", "--preset", "quick", "--methods", "trpo", "--seeds", "0", "--steps",
            "5000000", "--workers", "1", "--no-progress"]  # fmt: skip
    first = subprocess.Popen([*CLI, *args, "--out", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    run = Path("MountainCar/trpo/seed0")
    try:
        wait_for(lambda: _lock_holder(out) == first.pid, 60, "the first sweep's lock")
        second = subprocess.run([*CLI, *args, "--out", str(out)], capture_output=True,
                                text=True)  # fmt: skip
        assert second.returncode == 2 and "Traceback" not in second.stderr
        assert f"sweep folder is in use by another asrl process (pid {first.pid})" in second.stderr
        assert first.poll() is None, "the first sweep ended before the second was refused"
        wait_for(lambda: _rows(out / run / "updates.csv") > 0, 60, "the first run's updates")
    finally:
        first.send_signal(signal.SIGTERM)  # stopped as Ctrl-C stops it: the work kept
        _, err = first.communicate(timeout=240)
    assert first.returncode == 130 and "Traceback" not in err, err
    # its run's files are those of a run nobody else touched, stopped at the same update
    reached = int((out / run / "updates.csv").read_text().strip().splitlines()[-1].split(",")[0])
    solo = tmp_path / "solo"
    run_sweep([RunSpec("MountainCar", "trpo", 0, reached)], solo, workers=1, progress=False)
    assert (out / run / "episodes.csv").read_bytes() == (solo / run / "episodes.csv").read_bytes()


def test_local_sweep_workers_die_with_their_driver(tmp_path) -> None:
    out = tmp_path / "sweep"
    driver = subprocess.Popen(
        [*CLI, "sweep", "--preset", "quick", "--methods", "trpo", "--seeds", "0", "--steps",
         "5000000", "--workers", "1", "--no-progress", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    run_dir = out / "MountainCar/trpo/seed0"
    try:
        worker = wait_for(lambda: (p := _lock_holder(run_dir)) and p != driver.pid and p,
                           90, "a worker holding the run folder")  # fmt: skip
        assert alive(worker)
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    wait_for(lambda: not alive(worker), 10, "the worker to exit after its driver's SIGKILL")
    # its lock went with it: a rerun can take the folder
    FolderLock(run_dir).acquire().release()


# --------------------------------------------------------------------------- Ray
def _listening(pids: list[int]) -> list[tuple[int, str, str]]:
    out = []
    for pid in pids:
        try:
            proc = psutil.Process(pid)
            for c in proc.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.append((pid, proc.name(), c.laddr.ip))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


def _is_loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return bool(addr.is_loopback or (mapped is not None and mapped.is_loopback))


def test_local_ray_listens_on_loopback_only_and_dies_with_its_driver(tmp_path) -> None:
    # the sweep's own temporary folder (short: Ray's sockets live under it), so that folders
    # other tests make meanwhile in the system's (the other worker's sweeps) are not counted
    tmp = Path(tempfile.mkdtemp(prefix="t"))
    before = set(tmp.glob("asrl-*"))
    driver = subprocess.Popen(
        [*CLI, "sweep", "--preset", "quick", "--methods", "trpo", "--seeds", "0", "--steps",
         "5000000", "--workers", "1", "--backend", "ray", "--no-progress",
         "--out", str(tmp_path / "sweep")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(tmp)},
    )  # fmt: skip
    try:

        def ray_up() -> list[psutil.Process] | None:
            kids = psutil.Process(driver.pid).children(recursive=True)
            names = " ".join(" ".join(k.cmdline()) for k in kids if alive(k.pid))
            return kids if "raylet" in names and "ray::" in names else None

        kids = wait_for(ray_up, 120, "Ray's raylet and a worker")
        time.sleep(2.0)  # let every server open its ports
        kids = psutil.Process(driver.pid).children(recursive=True)
        pids = [driver.pid, *(k.pid for k in kids)]
        socks = _listening(pids)
        assert len(socks) >= 4, socks  # driver, GCS, raylet, worker at least
        exposed = [s for s in socks if not _is_loopback(s[2])]
        assert not exposed, f"listening beyond loopback: {exposed}"
        ours = set(tmp.glob("asrl-*")) - before
        assert len(ours) == 1 and next(iter(ours)).name.startswith("asrl-ray-")  # no other
        # the task trains in a scratch folder inside the instance's own
        wait_for(lambda: list(next(iter(ours)).glob("asrl-*/MountainCar")), 180,
                  "the task's scratch folder")  # fmt: skip
        assert set(tmp.glob("asrl-*")) - before == ours
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    wait_for(lambda: not any(alive(p) for p in pids[1:]), 20,
              "every process the Ray sweep started to exit")  # fmt: skip
    wait_for(lambda: not any(p.exists() for p in ours), 10, "Ray's scratch folder to go")
    shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------- resume
def _unfinished_run(tmp_path: Path, **kw) -> Path:  # noqa: ANN003
    out = tmp_path / "run"
    train_run("CartPole", "trpo", 0, 2048, out, **kw)
    (out / "done.json").unlink()
    return out


def test_resume_without_a_checkpoint_keeps_the_results(tmp_path) -> None:
    out = _unfinished_run(tmp_path)
    (out / "checkpoint.pt").unlink()
    with open(out / "episodes.csv", "a") as f:
        f.write("999999,999,1.0,1\n")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"}
    with pytest.raises(RunExistsError, match=r"holds results \(episodes.csv, updates.csv\) but "
                                             "no checkpoint.*--force"):  # fmt: skip
        train_run("CartPole", "trpo", 0, 2048, out, resume=True)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"} == before
    train_run("CartPole", "trpo", 0, 2048, out, resume=True, force=True)  # --force: afresh
    assert "999999" not in (out / "episodes.csv").read_text()


def test_resume_refuses_a_checkpoint_of_other_settings(tmp_path) -> None:
    out = _unfinished_run(tmp_path, overrides={"max_kl": 0.01})
    cfg = json.loads((out / "config.json").read_text())
    cfg["overrides"] = {"max_kl": 0.02}  # edited by hand, to match the new --set
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(RunExistsError, match=r"checkpoint.pt was saved with config field max_kl "
                                             r"0.01, but this run asks for 0.02"):  # fmt: skip
        train_run("CartPole", "trpo", 0, 2048, out, resume=True, overrides={"max_kl": 0.02})
    cfg["overrides"], cfg["seed"] = {"max_kl": 0.01}, 3
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(RunExistsError, match="saved with seed 0, but this run asks for 3"):
        train_run("CartPole", "trpo", 3, 2048, out, resume=True, overrides={"max_kl": 0.01})


def test_a_checkpoint_from_before_new_config_fields_still_resumes(tmp_path) -> None:
    """Fields added later (the normalisation ones, say) take their defaults, as load() does."""
    import torch

    out = _unfinished_run(tmp_path)
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    for key in ("normalize_obs", "normalize_reward", "norm_eps", "vf_eps", "line_search_shrink"):
        del ckpt["config"][key]
    torch.save(ckpt, out / "checkpoint.pt")
    summary = train_run("CartPole", "trpo", 0, 2048, out, resume=True)
    assert summary["steps"] == 2048 and summary["resumed_from_step"] == 2048


def test_a_run_saved_on_a_gpu_resumes_on_the_device_asked_for(tmp_path) -> None:
    """The resume's device, not the checkpoint's: a run begun on a GPU node goes on on a CPU
    one (the saved device 'cuda' was used, and failed, on this CPU-only machine)."""
    import torch

    out = _unfinished_run(tmp_path)
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    ckpt["config"]["device"] = "cuda"
    torch.save(ckpt, out / "checkpoint.pt")
    summary = train_run("CartPole", "trpo", 0, 2048, out, resume=True,
                        overrides={"device": "cpu"})  # fmt: skip
    assert summary["resumed_from_step"] == 2048
