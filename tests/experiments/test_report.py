"""Reports on synthetic sweeps whose answers are known by construction, and on a real one;
``asrl eval`` and its GIF."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from asrl.cli import main
from asrl.experiments.report import load_runs, summary_json, write_report

NAMES = ("original", "height", "speed", "position")


def _fake_run(root: Path, env: str, method: str, seed: int, returns: np.ndarray,
              share: float | None = None, steps_per_ep: int = 200,
              env_options: dict | None = None) -> None:  # fmt: skip
    d = root / env / method / f"seed{seed}"
    d.mkdir(parents=True)
    steps = steps_per_ep * (np.arange(returns.size) + 1)
    (d / "config.json").write_text(json.dumps({"env": env, "method": method, "seed": seed,
                                               "steps": int(steps[-1]),
                                               "env_options": env_options or {},
                                               "reward_names": list(NAMES)}))  # fmt: skip
    with open(d / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("step", "episode", "return", "length"))
        for i, (s, r) in enumerate(zip(steps, returns, strict=True)):
            w.writerow((int(s), i, float(r), steps_per_ep))
    with open(d / "updates.csv", "w", newline="") as f:
        w = csv.writer(f)
        keys = [f"weight/{n}" for n in NAMES]
        w.writerow(("step", *keys, "time/wall"))
        for u in range(50):
            if share is None:
                ws = [1.0, 0.0, 0.0, 0.0]
            else:  # the original reward's share `share` for the first 10 updates, then 0.25
                s0 = share if u < 10 else 0.25
                ws = [s0, (1 - s0) / 3, (1 - s0) / 3, (1 - s0) / 3]
            w.writerow(((u + 1) * 1024, *ws, 0.1 * u))
    (d / "done.json").write_text(json.dumps({"wall_time_s": 10.0 + seed}))


def _sweep(root: Path, asr_level: float, trpo_level: float, lsrh_level: float) -> None:
    rng = np.random.default_rng(0)
    ramp = np.linspace(0, 1, 1200)
    for seed in range(5):
        for method, level, share in (("asr-maxgrad", asr_level, 0.05), ("trpo", trpo_level, None),
                                     ("lsrh", lsrh_level, None)):  # fmt: skip
            noise = rng.normal(scale=3.0 if method != "lsrh" else 12.0, size=ramp.size)
            _fake_run(root, "MountainCar", method, seed,
                      np.clip(-200 + (level + 200) * ramp + noise, -200, 0), share)  # fmt: skip


def test_report_tables_and_claims_on_a_known_sweep(tmp_path) -> None:
    _sweep(tmp_path, asr_level=-100, trpo_level=-200, lsrh_level=-130)
    _fake_run(tmp_path, "MountainCar", "ppo", 9, np.full(10, -200.0))
    (tmp_path / "MountainCar/ppo/seed9/done.json").unlink()
    (tmp_path / "MountainCar/ppo/seed9/failed.json").write_text(json.dumps({"error": "boom"}))
    path = write_report(tmp_path)
    text = path.read_text()
    assert "16 runs: 15 finished, 0 unfinished, 1 failed" in text
    assert "MountainCar/ppo/seed9: boom" in text
    assert (tmp_path / "curves_MountainCar.png").stat().st_size > 10_000
    assert (tmp_path / "weights_MountainCar.png").stat().st_size > 10_000
    runs = {(r.method, r.seed): r for r in load_runs(tmp_path)}
    # final return = mean of each run's last 20 episodes, then mean over seeds: by hand
    finals = [runs[("asr-maxgrad", s)].returns[-20:].mean() for s in range(5)]
    s = summary_json(tmp_path)["MountainCar"]
    assert s["asr-maxgrad"]["final"] == pytest.approx(finals)
    row = next(line for line in text.splitlines() if line.startswith("| asr-maxgrad |"))
    assert f"| {np.mean(finals):.1f} ± " in row
    assert s["trpo"]["steps_to"] == [None] * 5  # never reaches -150
    claims = {cells[1].strip()[:3]: cells for line in text.splitlines()
              if line.startswith("| (") and (cells := line.split("|"))}  # fmt: skip
    for view in (2, 4):  # the paper's view and the all-seeds view agree here
        assert claims["(a)"][view].strip() == "**holds**"  # ASR and LSRH far above TRPO
        assert claims["(b)"][view].strip() == "**holds**"  # ASR above LSRH
        assert claims["(c)"][view].strip() == "**inconclusive (not run)**"
        assert claims["(d)"][view].strip() == "**holds**"
    assert "-0.200" in claims["(d)"][5]  # 0.05 - 1/4, over every ASR run
    assert "best 2" in claims["(a)"][3] and "AUC" in claims["(a)"][5]
    assert "sd over seeds" in claims["(b)"][5] and "sd over seeds" not in claims["(b)"][3]
    assert "(a) holds in both views" in text


def test_game_results_are_labelled_with_their_observations_and_budget(tmp_path) -> None:
    rng = np.random.default_rng(1)
    for seed in range(3):
        for method, level in (("asr-selection", 40.0), ("trpo", 0.0), ("lsrh", 10.0)):
            _fake_run(
                tmp_path,
                "Catcher",
                method,
                seed,
                level + rng.normal(size=500),
                steps_per_ep=2000,
                env_options={"obs": "state"},
            )  # 500 x 2000 = 1M
            _fake_run(tmp_path, "Freeway", method, seed, level + rng.normal(size=500),
                      steps_per_ep=2000, env_options={"obs": "ram"})  # fmt: skip
    text = write_report(tmp_path).read_text()
    assert "## Catcher (state observations, 1M steps)" in text
    assert "## Freeway (ram observations, 1M steps)" in text
    # the games' thresholds (250 and 20): ASR-selection's level 40 reaches both, TRPO's 0 neither
    assert "| steps to 250 (median; reached) |" in text
    assert "| steps to 20 (median; reached) |" in text
    catcher = text.split("## Catcher")[1].split("## Freeway")[0]
    freeway = text.split("## Freeway")[1].split("## The paper")[0]
    assert "| never (0/3) |" in next(x for x in catcher.splitlines() if x.startswith("| trpo |"))
    assert "(3/3) |" in next(x for x in freeway.splitlines() if x.startswith("| asr-selection |"))
    row = next(line for line in text.splitlines() if line.startswith("| (c)"))
    assert row.startswith(
        "| (c) ASR is best on Catcher and Freeway (Catcher: state observations, "
        "1M steps; Freeway: ram observations, 1M steps) | **holds** |"
    ), row


def test_an_env_without_a_threshold_has_no_steps_to_it(tmp_path) -> None:
    for seed in range(2):
        _fake_run(tmp_path, "Hopper", "trpo", seed, np.linspace(0, 3000, 100))
    text = write_report(tmp_path).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| trpo |"))
    assert "| steps to – (median; reached) |" in text
    assert "never" not in row and row.split("|")[7].strip() == "–", row


def test_report_says_when_a_claim_does_not_hold(tmp_path) -> None:
    _sweep(tmp_path, asr_level=-190, trpo_level=-100, lsrh_level=-100)
    text = write_report(tmp_path).read_text()
    claims = [line.split("|") for line in text.splitlines() if line.startswith("| (")]
    for view in (2, 4):
        assert claims[0][view].strip() == "**does not**" and claims[1][view].strip() == (
            "**does not**")  # fmt: skip
    assert "(a) holds in neither view" in text


def test_the_paper_view_ranks_seeds_over_the_whole_run(tmp_path) -> None:
    """Seed 0 is best over the first episodes but worst over the run; the paper ranks by the
    whole run, so its best 2 are seeds 1 and 2 (and its view differs from the all-seeds one)."""
    from asrl.experiments.report import load_runs, summarise_env

    early = np.r_[np.full(100, -100.0), np.full(900, -200.0)]
    late = np.r_[np.full(100, -190.0), np.full(900, -110.0)]
    _fake_run(tmp_path, "MountainCar", "trpo", 0, early)
    _fake_run(tmp_path, "MountainCar", "trpo", 1, late)
    _fake_run(tmp_path, "MountainCar", "trpo", 2, late + 5.0)
    n, stats = summarise_env(load_runs(tmp_path))
    s = stats["trpo"]
    assert n == 1000 and s.whole_mean.argmin() == 0
    np.testing.assert_allclose(s.best2(), [late.mean() + 5.0, late.mean()])  # seeds 2 and 1
    # ranking by the first episodes instead would have taken seed 0
    assert s.auc_episodes[0] < s.auc_episodes[1]


def test_report_errors_name_the_problem(tmp_path, capsys) -> None:
    with pytest.raises(FileNotFoundError, match="no sweep folder"):
        write_report(tmp_path / "nope")
    with pytest.raises(ValueError, match="holds no readable runs"):
        write_report(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["report", str(tmp_path / "nope")])
    assert e.value.code == 2
    assert "no sweep folder at" in capsys.readouterr().err


def test_sweep_report_and_eval_from_the_command_line(tmp_path, capsys) -> None:
    out = tmp_path / "q"
    code = main(["sweep", "--preset", "quick", "--methods", "trpo", "asr-shrinking",
                 "--seeds", "0", "--steps", "4096", "--out", str(out), "--workers", "1",
                 "--no-progress"])  # fmt: skip
    assert code == 0
    assert "2 runs finished, 0 already done, 0 failed" in capsys.readouterr().out
    assert main(["report", str(out)]) == 0
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out
    run = out / "MountainCar/asr-shrinking/seed0"
    gif = tmp_path / "ep.gif"
    assert main(["eval", str(run), "--episodes", "3", "--gif", str(gif)]) == 0
    text = capsys.readouterr().out
    assert "3 episodes (deterministic policy), original return -200.0 ± 0.0" in text
    from PIL import Image

    with Image.open(gif) as im:
        assert im.size == (600, 400) and im.n_frames > 10
    with pytest.raises(SystemExit) as e:
        main(["eval", str(tmp_path), "--episodes", "2"])
    assert e.value.code == 2
    assert "is not a run folder" in capsys.readouterr().err


def test_eval_plays_the_policy_and_the_gif_is_one_episode(tmp_path) -> None:
    from asrl.experiments.evaluate import evaluate, record_gif
    from asrl.experiments.runner import train_run

    run = tmp_path / "run"
    train_run("CartPole", "trpo", 0, 30_000, run, preset="tuned")
    res = evaluate(run, episodes=4, seed=7)
    assert res["episodes"] == 4 and res["mean"] == pytest.approx(np.mean(res["returns"]))
    assert res["mean"] > 30  # a trained policy, not a random one (~22)
    one = evaluate(run, episodes=1, seed=7)
    frames = record_gif(run, tmp_path / "a.gif", seed=7)
    assert frames == one["lengths"][0]  # one frame per step of the same seeded episode
