"""Reports on synthetic sweeps whose answers are known by construction, and on a real one;
``asrl eval`` and its GIF."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from asrl.cli import main
from asrl.experiments.report import load_runs, load_runs_checked, summary_json, write_report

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
    for seed in range(5):  # the claims are judged from 5 seeds a method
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
    assert "| steps to 250 (median where reached; reached) |" in text
    assert "| steps to 20 (median where reached; reached) |" in text
    catcher = text.split("## Catcher")[1].split("## Freeway")[0]
    freeway = text.split("## Freeway")[1].split("## The paper")[0]
    assert "| never (0/5) |" in next(x for x in catcher.splitlines() if x.startswith("| trpo |"))
    assert "(5/5) |" in next(x for x in freeway.splitlines() if x.startswith("| asr-selection |"))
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
    assert "| steps to – (median where reached; reached) |" in text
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


def _two_by_two(root: Path) -> None:
    """MountainCar, trpo and lsrh, seeds 0 and 1: 4 finished runs of 60 episodes."""
    for method in ("trpo", "lsrh"):
        for seed in (0, 1):
            _fake_run(root, "MountainCar", method, seed, np.linspace(-200, -120, 60) + seed)


def _episodes(root: Path, run: str) -> Path:
    return root / "MountainCar" / run / "episodes.csv"


def _report_quietly(root: Path) -> str:
    """The report's text; any Python warning (numpy's included) fails the test."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return write_report(root).read_text()


HEADER = "step,episode,return,length\n"
DAMAGE = {  # what is written over lsrh/seed1/episodes.csv, and what the warning says of it
    "a wrong header": ("garbage,,,\n", "its header 'garbage,,,' has no step or return column"),
    "an empty file": ("", "empty, not even a header line"),
    "a missing file": (None, "missing"),
    "a short row": (HEADER + "200,0,-200.0,200\n400,1\n", "line 3 has 2 fields, its header 4"),
    "a long row": (HEADER + "200,0,-200.0,200,7\n", "line 2 has 5 fields, its header 4"),
    "a return that is no number": (HEADER + "200,0,-200.0,200\n400,1,x,200\n",
                                   "line 3: return 'x' is not a number"),
    "a step that is no integer": (HEADER + "200.5,0,-200.0,200\n",
                                  "line 2: step '200.5' is not an integer"),
    "a nan return": (HEADER + "200,0,-200.0,200\n400,1,nan,200\n",
                     "line 3: return 'nan' is not finite"),
    "an inf return": (HEADER + "200,0,inf,200\n", "line 2: return 'inf' is not finite"),
    "steps that go backwards": (HEADER + "400,0,1e300,200\n200,1,-200.0,200\n",
                                "line 3: step 200 goes back from 400"),
    "a negative step": (HEADER + "-200,0,-200.0,200\n", "line 2: step -200 is below 0"),
}  # fmt: skip


@pytest.mark.parametrize("damage", list(DAMAGE))
@pytest.mark.slow
def test_a_run_the_report_cannot_read_is_named_counted_and_left_out(
    damage: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _two_by_two(tmp_path)
    content, why = DAMAGE[damage]
    path = _episodes(tmp_path, "lsrh/seed1")
    if content is None:
        path.unlink()
    else:
        path.write_text(content)
    text = _report_quietly(tmp_path)
    err = capsys.readouterr().err
    assert f"skipped a damaged run: {path}: {why}\n" in err, err
    assert "3 runs: 3 finished, 0 unfinished, 0 failed, and 1 damaged run that could not be " \
        "read (left out; named below)." in text  # fmt: skip
    assert f"1 damaged run(s) skipped: `MountainCar/lsrh/seed1/episodes.csv` ({why})" in text
    assert text.count("| lsrh | 1 |") == 1 and text.count("| trpo | 2 |") == 1
    with pytest.warns(UserWarning, match=f"skipped a damaged run: .*seed1/episodes.csv: {why}"):
        assert [r.seed for r in load_runs(tmp_path) if r.method == "lsrh"] == [0]


def test_damaged_updates_and_done_files_are_named_too(tmp_path, capsys) -> None:
    _two_by_two(tmp_path)
    (tmp_path / "MountainCar/lsrh/seed1/updates.csv").write_text("x,y\n1,2\n")
    (tmp_path / "MountainCar/trpo/seed1/done.json").write_text('{"wall_time_s": [1]}')
    text = _report_quietly(tmp_path)
    err = capsys.readouterr().err
    assert "seed1/updates.csv: its header 'x,y' has no step column" in err
    assert "seed1/done.json: wall_time_s is [1], not a number" in err
    assert "2 runs: 2 finished, 0 unfinished, 0 failed, and 2 damaged runs that could not" in text


def test_an_unfinished_runs_last_line_cut_short_is_dropped_but_a_finished_runs_is_damage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A crash mid-write cuts the last line of a run that is still going (no line end); in a
    finished run's file, which was closed whole, the same line is damage."""
    _two_by_two(tmp_path)
    for run in ("lsrh/seed1", "trpo/seed1"):
        with open(_episodes(tmp_path, run), "a") as f:
            f.write("12200,60,-1")
    (tmp_path / "MountainCar/lsrh/seed1/done.json").unlink()
    (_episodes(tmp_path, "lsrh/seed0")).unlink()  # still going, no episodes.csv yet: no damage
    (tmp_path / "MountainCar/lsrh/seed0/done.json").unlink()
    runs = {(r.method, r.seed): r for r in load_runs_checked(tmp_path)[0]}
    assert runs[("lsrh", 1)].status == "unfinished" and runs[("lsrh", 1)].returns.size == 60
    assert runs[("lsrh", 0)].status == "unfinished" and runs[("lsrh", 0)].returns.size == 0
    text = _report_quietly(tmp_path)
    assert "trpo/seed1/episodes.csv: line 62 has 3 fields, its header 4" in capsys.readouterr().err
    assert "3 runs: 1 finished, 2 unfinished, 0 failed, and 1 damaged run" in text


def test_a_finished_run_in_which_no_episode_ended_is_not_reported_as_not_run(tmp_path) -> None:
    """The budget ran out before the first episode ended: a header-only ``episodes.csv`` (and,
    before the first update, an empty ``updates.csv``) beside a ``done.json``."""
    _two_by_two(tmp_path)
    for seed in (0, 1):
        _episodes(tmp_path, f"lsrh/seed{seed}").write_text(HEADER)
    (tmp_path / "MountainCar/lsrh/seed0/updates.csv").write_text("")
    text = _report_quietly(tmp_path)
    assert "4 runs: 4 finished (2 of them with no episode ended within the budget), 0 " in text
    assert "| trpo | 2 |" in text and "| lsrh |" not in text
    note = "finished, but no episode ended within the budget: MountainCar/lsrh seeds 0, 1"
    assert f"F{note[1:]} (left out of the table and figures)." in text
    # two seeds of TRPO and no ASR: no verdict on the paper's claims
    assert "Not judged: not the paper's comparison: there are no ASR runs on its envs." in text
    assert not [line for line in text.splitlines() if line.startswith("| (")]
    # no run of the env has an episode: the env says why it has no table
    for seed in (0, 1):
        _episodes(tmp_path, f"trpo/seed{seed}").write_text(HEADER)
    text = _report_quietly(tmp_path)
    assert "No finished runs." not in text
    assert ("Finished, but no episode ended within the budget: MountainCar/lsrh seeds 0, 1; "
            "MountainCar/trpo seeds 0, 1 (left out") in text  # fmt: skip


def test_huge_numbers_are_printed_in_a_bounded_format(tmp_path) -> None:
    from asrl.experiments.report.claims import fmt

    assert fmt(-123456.78) == "-123456.8" and fmt(1e300) == "1e+300" and fmt(-3.2e7) == "-3.2e+07"
    assert fmt(float("nan")) == "–" and fmt(None) == "–" and fmt(float("inf")) == "inf"
    _two_by_two(tmp_path)
    path = _episodes(tmp_path, "lsrh/seed1")
    lines = path.read_text().splitlines(keepends=True)
    step, episode, _, length = lines[1].split(",")
    lines[1] = f"{step},{episode},1e300,{length}"  # finite, in order: a run, if an odd one
    path.write_text("".join(lines))
    text = _report_quietly(tmp_path)
    row = next(line for line in text.splitlines() if line.startswith("| lsrh |"))
    assert "e+29" in row and max(len(cell) for cell in row.split("|")) < 40, row
    assert max(len(line) for line in text.splitlines()) < 1000


def test_a_wall_time_missing_from_every_run_is_a_dash(tmp_path) -> None:
    _two_by_two(tmp_path)
    for seed in (0, 1):
        (tmp_path / f"MountainCar/lsrh/seed{seed}/done.json").write_text("{}")
    row = next(x for x in _report_quietly(tmp_path).splitlines() if x.startswith("| lsrh |"))
    assert row.endswith("| – |"), row


@pytest.mark.slow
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


@pytest.mark.slow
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


def test_claim_d_resamples_within_each_env_and_method(tmp_path) -> None:
    """Three maxgrad runs 0.2 below the average share and three selection runs 0.2 above: every
    replicate that keeps each method's three runs has mean excess 0, so the interval is a point;
    resampled as one pool of six it would be wide (about +-0.13)."""
    import re

    from asrl.experiments.report.claims import claims, summarise_env

    ramp = np.linspace(-200, -100, 300)
    for seed in range(3):
        _fake_run(tmp_path, "MountainCar", "asr-maxgrad", seed, ramp, share=0.05)
        _fake_run(tmp_path, "MountainCar", "asr-selection", seed, ramp, share=0.45)
    runs = load_runs(tmp_path)
    per_env = {"MountainCar": summarise_env(runs)[1]}
    d = claims(per_env, runs, "all")[-1]
    assert d.name.startswith("(d)")
    point, lo, hi = map(float, re.search(r"(\S+) \[(\S+), (\S+)\]$", d.evidence).groups())
    assert abs(point) < 1e-3 and hi - lo < 1e-3


def test_claims_need_five_seeds_a_method(tmp_path) -> None:
    """Two seeds a side: the tables as usual, but no verdict on the paper's claims."""
    _sweep(tmp_path, asr_level=-100, trpo_level=-190, lsrh_level=-150)
    for method in ("asr-maxgrad", "trpo", "lsrh"):
        for seed in (2, 3, 4):
            shutil.rmtree(tmp_path / "MountainCar" / method / f"seed{seed}")
    text = write_report(tmp_path).read_text()
    assert "| asr-maxgrad | 2 |" in text
    assert (
        "Not judged: too few seeds: the claims are judged from at least 5 finished seeds of "
        "every method compared; here MountainCar/asr-maxgrad 2, MountainCar/lsrh 2, "
        "MountainCar/trpo 2."
    ) in text
    assert "**holds**" not in text and not [x for x in text.splitlines() if x.startswith("| (")]


def test_a_report_of_train_outputs_side_by_side(tmp_path) -> None:
    """Any folder of run folders (here two `asrl train` outputs and one of other settings,
    nested one level): grouped by env and method from config.json, the settings told apart,
    written to --out, curves over steps or episodes."""
    rng = np.random.default_rng(0)
    for name, seed in (("a", 0), ("b", 1)):
        _fake_run(tmp_path / "mine" / name, "MountainCar", "lsrh", seed,
                  -200 + 50 * rng.random(60))  # fmt: skip
    _fake_run(tmp_path / "mine" / "long", "MountainCar", "lsrh", 0, -200 + 50 * rng.random(90))
    for d in (tmp_path / "mine").rglob("config.json"):  # as asrl train writes them: flat
        run = d.parent
        target = tmp_path / "flat" / run.parents[2].name
        shutil.copytree(run, target)
    out = tmp_path / "rep"
    path = write_report(tmp_path / "flat", out=out, x="episodes")
    text = path.read_text()
    assert path.parent == out and (out / "curves_MountainCar.png").is_file()
    assert "| lsrh [steps=12000] | 2 |" in text and "| lsrh [steps=18000] | 1 |" in text
    assert "over the first 60 episodes" in text
    write_report(tmp_path / "flat", out=out, x="steps")
    assert "over the budget in env steps" in (out / "report.md").read_text()
    with pytest.raises(ValueError, match="unknown --x 'time'"):
        write_report(tmp_path / "flat", x="time")


def test_the_hints_table_against_hand_worked_steps(tmp_path) -> None:
    """MountainCar (threshold -150), episodes of 200 steps, returns -200 until episode e and -100
    from it on: the last-20 mean first reaches -150 at episode e + 9, step 200 (e + 10)."""

    def returns(e: int | None) -> np.ndarray:
        r = np.full(300, -200.0)  # 300 episodes: a budget of 60k steps
        if e is not None:
            r[e:] = -100.0
        return r

    for seed in range(3):
        _fake_run(tmp_path / "base", "MountainCar", "trpo", seed, returns(100))  # 22k
        for hints, e in (("good", 50), ("noise", 150), ("bad", None)):  # 12k, 32k, never
            _fake_run(tmp_path / hints, "MountainCar", "lsrh", seed, returns(e),
                      env_options={"hints": hints})  # fmt: skip
        # the seeds part: 12k, 32k, never (median 32k: a miss counts, as the slowest); and
        # 12k, never, never (median never, though one seed reached it)
        for hints, e in (("good+noise", (50, 150, None)[seed]), ("good+bad", (50, None)[seed > 0])):
            _fake_run(tmp_path / hints, "MountainCar", "lsrh", seed, returns(e),
                      env_options={"hints": hints})  # fmt: skip
    text = _report_quietly(tmp_path)
    table = text.split("### MountainCar: hint sets")[1].split("Learning curves")[0]
    header, _, row = (line for line in table.splitlines() if line.startswith("|"))
    # asrl.envs.hints' order
    assert header == "| method | good | good+noise | good+bad | bad | noise | worst / TRPO |"
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[0] == "lsrh"
    assert [c.split(";")[0] for c in cells[1:6]] == [
        "12k (3/3)", "32k (2/3)", "never (1/3)", "never (0/3)", "32k (3/3)"]  # fmt: skip
    assert cells[6] == f"{60_000 / 22_000:.2f}x"  # never: the budget, over TRPO's 22k
    assert "trpo (no hints, every set's baseline): 22k (3/3)" in table
    assert "Not judged: not the paper's comparison: the runs of MountainCar vary the hint sets" in (
        text)  # fmt: skip
