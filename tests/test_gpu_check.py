"""``benchmarks/gpu_check.py`` run on the CPU against itself (no GPU is needed): it must pass
when the two builds agree, fail when they do not, and refuse a device that is not there."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.py"


@pytest.fixture(scope="module")
def gpu_check():
    spec = importlib.util.spec_from_file_location("gpu_check", PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gpu_check"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_cpu_against_cpu_passes_and_prints_both_speeds(gpu_check, capsys) -> None:
    code = gpu_check.main(["--device", "cpu", "--obs", "state", "--methods", "trpo", "acer",
                           "ensemble-linear", "--time-updates", "1"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.count(" pass ") == 3 and "all methods passed" in out
    assert "trpo" in out.split("steps/s")[1] and "asr-selection" in out.split("steps/s")[1]


def test_a_different_first_update_fails(gpu_check, monkeypatch) -> None:
    build = gpu_check.build

    def other_seed_on_device(method, device, obs, seed):  # the "device" build differs
        return build(method, device, obs, seed + (device != "cpu"))

    monkeypatch.setattr(gpu_check, "build", other_seed_on_device)
    rel, _, same_init = gpu_check.check_method("trpo", "cpu:0", "state", 0)
    assert not same_init and rel > 0.02


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_no_cuda_device_runs_nothing(gpu_check, capsys) -> None:
    assert gpu_check.main(["--device", "cuda", "--obs", "state"]) == 2
    assert "torch sees no CUDA device; nothing was run" in capsys.readouterr().out
