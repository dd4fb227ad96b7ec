"""What a sweep's worker runs, in a local pool's process or a Ray task: one spec to its run
folder, every error a result (``("failed", message)``, recorded in ``failed.json``), on one
thread."""

from __future__ import annotations

import traceback
from typing import Any

from asrl.experiments.run_dir import RunDir
from asrl.experiments.runner import RunInterrupted, TrainingError, run_spec
from asrl.experiments.spec import RunSpec

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}  # fmt: skip


def execute(spec_dict: dict[str, Any], root: str, kwargs: dict[str, Any]) -> tuple[str, str | None]:
    """Run one spec (in a worker); errors become ``("failed", message)``, never exceptions."""
    spec = RunSpec.from_dict(spec_dict)
    try:
        run_spec(spec, root, **kwargs)
        return "done", None
    except RunInterrupted as e:  # checkpointed at its last update by the runner
        return "interrupted", str(e)
    except TrainingError as e:  # failed.json already written by the runner
        return "failed", str(e)
    except Exception as e:  # noqa: BLE001 - set-up errors (a damaged checkpoint, bad options)
        msg = f"{type(e).__name__}: {e}"
        RunDir(spec.run_dir(root)).mark_failed(msg, traceback=traceback.format_exc())
        return "failed", msg


def pin_threads() -> None:
    import torch

    torch.set_num_threads(1)
