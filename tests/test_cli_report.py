"""``markovrl report RUN...``: the per-seed table and the statistics of Agarwal et al. (2021),
checked against numbers worked out by hand on run folders holding fixed evaluations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from markovrl.cli import main
from markovrl.report import profiles, read_scores
from markovrl.runs import Run, atomic_write_json

FINAL = [10.0, 20.0, 30.0, 40.0, 500.0, 60.0, 70.0, 80.0]


def _run(
    path: Path, env: str, seed: int, final: float | None, best: float | None, algo: str = "dqn"
) -> Path:
    """A run folder as markovrl train leaves it: config.toml and summary.json."""
    run = Run.create(algo, env, out=path, tensorboard=False)
    run.write_config({"run": {"algo": algo, "env": env, "steps": 1000}, "agent": {"seed": seed}})
    ev = None if final is None else {"mean_return": final, "std_return": 0.0, "episodes": 10}
    rec = None if best is None else {"step": 500, "mean_return": best, "episodes": 10}
    run.write_summary({"steps_done": 1000, "interrupted": final is None, "eval": ev, "best": rec})
    return path


def _batch(root: Path, env: str, finals, bests) -> Path:
    """A batch of seeds as train --seeds leaves it: seeds.json and seed-<s>/ run folders."""
    atomic_write_json(
        root / "seeds.json", {"algo": "dqn", "env": env, "seeds": list(range(len(finals)))}
    )
    for s, (f, b) in enumerate(zip(finals, bests, strict=True)):
        _run(root / f"seed-{s}", env, s, f, b)
    return root


def _report(capsys, *argv) -> dict:
    assert main(["report", *map(str, argv), "--json", "--reps", "2000"]) == 0
    return json.loads(capsys.readouterr().out)


def test_iqm_mean_and_median_of_a_batch_are_the_hand_computed_ones(tmp_path, capsys):
    batch = _batch(tmp_path / "b", "CartPole-v1", FINAL, [500.0] * 8)
    rep = _report(capsys, batch)
    assert [r["seed"] for r in rep["runs"]] == list(range(8))
    assert [r["final"] for r in rep["runs"]] == FINAL
    # sorted 10 20 30 40 60 70 80 500: IQM drops 2 each end -> (30+40+60+70)/4 = 50
    assert rep["final"]["iqm"]["value"] == 50.0
    assert rep["final"]["mean"]["value"] == 810.0 / 8
    assert rep["final"]["median"]["value"] == (40.0 + 60.0) / 2
    for k in ("iqm", "mean", "median"):
        i = rep["final"][k]
        assert i["low"] <= i["value"] <= i["high"] and i["confidence"] == 0.95 and i["runs"] == 8
        assert rep["best"][k] == {**rep["best"][k], "value": 500.0, "low": 500.0, "high": 500.0}
    # the mean's interval reaches up only in resamples holding the outlier 500
    assert rep["final"]["mean"]["high"] > 150 and rep["final"]["mean"]["low"] < 60


def test_two_runs_give_the_whole_range_as_the_interval(tmp_path, capsys):
    # resampled means of {0, 1} are 0, 1/2, 1 with probabilities 1/4, 1/2, 1/4: the 2.5%
    # and 97.5% quantiles are 0 and 1
    a, b = (
        _run(tmp_path / "a", "CartPole-v1", 0, 0.0, None),
        _run(tmp_path / "b", "CartPole-v1", 1, 1.0, None),
    )
    rep = _report(capsys, a, b)
    for k in ("iqm", "mean", "median"):
        assert (rep["final"][k]["value"], rep["final"][k]["low"], rep["final"][k]["high"]) == (
            0.5,
            0.0,
            1.0,
        )
    assert rep["best"] is None  # no periodic evaluation: no best score to report


def test_the_bootstrap_is_stratified_by_environment(tmp_path, capsys):
    # task A scores 0, 0 and task B 10, 10: a stratified resample keeps two runs of each, so
    # every statistic is 5 in every resample (an unstratified one would range over 0..10)
    paths = [_run(tmp_path / f"{e}{s}", env, s, v, None)
             for e, env, v in (("a", "CartPole-v1", 0.0), ("b", "Acrobot-v1", 10.0)) for s in (0, 1)]  # fmt: skip
    rep = _report(capsys, *paths)
    for k in ("iqm", "mean", "median"):
        assert (rep["final"][k]["value"], rep["final"][k]["low"], rep["final"][k]["high"]) == (
            5.0,
            5.0,
            5.0,
        )
    assert main(["report", *map(str, paths[:3])]) == 2  # 2 runs of one task, 1 of the other
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "as many runs" in err[0] and "Acrobot-v1: 1" in err[0]


def test_the_table_and_the_performance_profile(tmp_path, capsys):
    batch = _batch(tmp_path / "b", "CartPole-v1", FINAL, [500.0] * 8)
    fig = tmp_path / "figs" / "profile.png"
    assert main(["report", str(batch), "--figure", str(fig), "--reps", "500"]) == 0
    out = capsys.readouterr().out
    assert f"{batch / 'seed-4'}       4       1000     500.0     500.0" in out
    assert "final (8 runs, 95% stratified bootstrap): iqm 50.0 [" in out
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    prof = profiles(read_scores([batch]))
    taus = prof["taus"]
    # above 45: 60, 70, 80, 500 -> 4 of 8; above 490: only 500 -> 1/8; best: all 500
    assert prof["final"][np.searchsorted(taus, 45.0)] == 0.5
    assert prof["final"][np.searchsorted(taus, 490.0)] == 1 / 8
    assert prof["best"][np.searchsorted(taus, 490.0)] == 1.0
    assert taus[0] < 10.0 and taus[-1] > 500.0


@pytest.mark.parametrize("make", ["missing", "plain", "unfinished"])
def test_a_folder_that_is_no_finished_run_is_one_error_line(make, tmp_path, capsys):
    p = tmp_path / "x"
    if make == "plain":
        p.mkdir()
    if make == "unfinished":
        Run.create("dqn", "CartPole-v1", out=p, tensorboard=False).write_config({"run": {}})
    assert main(["report", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(p) in err[0]


def test_two_algorithms_are_reported_apart_never_pooled(tmp_path, capsys):
    # dqn scores 0 and 10, ppo 100 and 300: each method's statistics are its own seeds'
    # (pooled, the mean would be 102.5, a number that describes neither)
    paths = [_run(tmp_path / f"{a}{s}", "CartPole-v1", s, v, None, algo=a)
             for a, vs in (("dqn", (0.0, 10.0)), ("ppo", (100.0, 300.0))) for s, v in enumerate(vs)]  # fmt: skip
    rep = _report(capsys, *paths)
    assert "final" not in rep  # no top-level statistics of a mixture
    assert rep["by_algo"]["dqn"]["final"]["mean"]["value"] == 5.0
    assert rep["by_algo"]["ppo"]["final"]["mean"]["value"] == 200.0
    assert main(["report", *map(str, paths), "--figure", str(tmp_path / "p.png")]) == 0
    out = capsys.readouterr().out
    assert "dqn: final (2 runs" in out and "ppo: final (2 runs" in out
    assert (tmp_path / "p.png").stat().st_size > 0


def test_runs_without_a_score_are_counted_in_words(tmp_path, capsys):
    # three runs, one without a best evaluation (no periodic evaluation): "1 of 3 runs has"
    paths = [_run(tmp_path / f"r{s}", "CartPole-v1", s, 100.0, b) for s, b in enumerate((None, 5.0, 6.0))]  # fmt: skip
    assert main(["report", *map(str, paths)]) == 0
    assert "best: 1 of 3 runs has no best evaluation" in capsys.readouterr().out
    assert main(["report", *map(str, paths[:1]), str(_run(tmp_path / "r9", "CartPole-v1", 9, 1.0, None))]) == 0  # fmt: skip
    assert "best: 2 of 2 runs have no best evaluation" in capsys.readouterr().out


def test_a_summary_whose_return_is_not_a_finite_number_has_no_score(tmp_path, capsys):
    # JSON's NaN (a summary altered, or from elsewhere) went into the bootstrap as a score
    paths = [_run(tmp_path / f"r{s}", "CartPole-v1", s, f, 1.0) for s, f in enumerate((100.0, float("nan"), 80.0))]  # fmt: skip
    (tmp_path / "r2" / "summary.json").write_text(
        (tmp_path / "r2" / "summary.json").read_text().replace("80.0", '"80"')
    )
    assert [r.final for r in read_scores(paths)] == [100.0, None, None]
    assert main(["report", *map(str, paths)]) == 0
    assert "final: 2 of 3 runs have no final evaluation" in capsys.readouterr().out


def test_a_run_named_twice_counts_once(tmp_path, capsys):
    """``report runs/b runs/b/seed-1`` (overlapping globs) used to count seed 1 twice and
    move the IQM; each run now counts once, with a warning."""
    batch = _batch(tmp_path / "b", "CartPole-v1", [0.0, 100.0, 0.0], [None] * 3)
    assert main(["report", str(batch), str(batch / "seed-1"), "--json", "--reps", "200"]) == 0
    out, err = capsys.readouterr()
    rep = json.loads(out)
    assert [r["seed"] for r in rep["runs"]] == [0, 1, 2]
    assert rep["final"]["mean"]["value"] == 100.0 / 3
    assert "1 of the runs named were named already; each run is counted once" in err


def test_the_figure_must_be_named_as_the_file_it_is(tmp_path, capsys):
    run = _run(tmp_path / "a", "CartPole-v1", 0, 1.0, 1.0)
    assert main(["report", str(run), "--figure", str(tmp_path / "profile.txt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a figure file ends in .png, .svg or .pdf" in err
    assert not (tmp_path / "profile.txt").exists()  # it used to hold PNG bytes
    for name in ("profile.svg", "profile.png", "profile.png"):  # a second report replaces it
        assert main(["report", str(run), "--figure", str(tmp_path / name)]) == 0
        assert (tmp_path / name).stat().st_size > 0
    capsys.readouterr()
    assert main(["report", str(run), "--figure", str(tmp_path / "profile.png" / "x.png")]) == 2
    assert "which is a file" in capsys.readouterr().err


def test_one_run_per_environment_says_its_intervals_are_points(tmp_path, capsys):
    run = _run(tmp_path / "a", "CartPole-v1", 0, 1.0, None)
    assert main(["report", str(run)]) == 0
    assert "one run per environment, so each interval is a point: add seeds" in (
        capsys.readouterr().out
    )
