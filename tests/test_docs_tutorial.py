"""docs/tutorial.md's numbers: every command block is rerun and its printed output compared.

The blocks are read from the tutorial itself (docs/tutorial_numbers.py), run with the
seeds and budgets they show, in a scratch directory laid out like the repository; a
printed line that the rerun no longer prints fails the test (timings aside). Blocks
that train are in the slow suite. A few numbers the prose states are checked below
against the runs or the exact model they come from.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from docs.tutorial_numbers import TUTORIAL, blocks, mismatches, prepare, run_script

TEXT = TUTORIAL.read_text(encoding="utf-8")
BLOCKS = [b for b in blocks(TEXT) if b.runnable]


def _params() -> list[object]:
    out = []
    for b in BLOCKS:
        first = b.script.strip().splitlines()[0][:60]
        marks = [pytest.mark.slow] if b.slow else []
        out.append(pytest.param(b, id=f"line{b.line}: {first}", marks=marks))
    return out


def test_the_tutorial_has_commands_with_printed_output() -> None:
    with_output = [b for b in BLOCKS if b.outputs]
    assert len(with_output) >= 6
    assert any("markovrl solve" in b.script for b in with_output)


@pytest.mark.parametrize("block", _params())
def test_block_prints_what_the_tutorial_shows(block, tmp_path: Path) -> None:
    prepare(tmp_path)
    printed = run_script(block.script, tmp_path)
    assert "Traceback" not in printed, printed[-3000:]
    for start, end in block.outputs:
        missing = mismatches(TEXT[start:end], printed)
        assert missing == [], (
            f"docs/tutorial.md line {block.line}: the rerun no longer prints\n"
            + "\n".join(missing)
            + f"\n--- it printed:\n{printed[-4000:]}"
        )
    ablation = tmp_path / "runs" / "docs" / "ablate-dqn" / "ablation.md"
    if "markovrl ablate" in block.script:  # the prose's table of the final greedy returns
        assert _per_seed(ablation.read_text("utf-8")) == _prose_ablation()


def _prose(pattern: str) -> list[str]:
    found = re.findall(pattern, TEXT)
    assert found, f"the tutorial no longer says {pattern!r}"
    return found


def test_prose_numbers_of_the_returns_section() -> None:
    from markovrl.envs.make import make_env
    from markovrl.planning import value_iteration

    mdp = make_env("markovrl/GridMaze-v0").unwrapped.model(0.9)
    v_start = value_iteration(mdp, tol=1e-8).V[0]
    (g0,) = _prose(r"`G_0 = ([\d.]+)`")
    assert float(g0) == round(v_start, 1)
    (worth,) = _prose(r"`0\.9\^7 x 1000 = ([\d.]+)`")
    assert float(worth) == round(0.9**7 * 1000, 1)


def test_prose_numbers_of_q_learning_seed_0(tmp_path: Path) -> None:
    # the tutorial's own command for seed 0, in-process (the compiled path: about a second)
    from markovrl.training import resolve, train

    spec = resolve("q-learning", "markovrl/GridMaze-v0", preset="gridmaze", episodes=10_000, seed=0)
    summary = train(spec, out=tmp_path / "seed0", eval_episodes=1)
    import markovrl

    agent = markovrl.load(summary["run_dir"])
    truth = agent.ground_truth()
    (err,) = _prose(r"`\|\|Q - Q\*\|\| = (\d+)`")
    assert round(summary["q_error_inf"]) == int(err)
    q_up, q_star_up = (
        float(x) for x in _prose(r"`Q\(4, up\)`[^.]*?at (\d+) where `Q\*` is (\d+)")[0]
    )
    assert (round(agent.q[4, 0]), round(truth.q_star[4, 0])) == (q_up, q_star_up)
    (within,) = _prose(r"is within (\d+) of `V\*\(s\)` in every state")
    live = truth.q_star.max(axis=1) > 0  # the terminal cells are worth 0 to both
    gap = np.abs(agent.q.max(axis=1) - truth.q_star.max(axis=1))[live]
    assert gap.max() < int(within) and gap.max() > int(within) - 1


def _per_seed(table: str) -> dict[str, str]:
    """``variant -> per-seed returns`` from a markdown table whose last column is per seed."""
    rows = [ln.strip("|").split("|") for ln in table.splitlines() if ln.startswith("| ")]
    return {r[0].strip(): r[-1].strip() for r in rows if r[0].strip() != "variant"}


def _prose_ablation() -> dict[str, str]:
    return _per_seed(TEXT[TEXT.index("| variant | per seed |") :].split("\n\n")[0])


def test_ablation_table_of_the_prose_is_the_figures() -> None:
    # the tutorial's per-seed table is the one make docs wrote to docs/figures/ablation.md
    prose = _prose_ablation()
    written = _per_seed((TUTORIAL.parent / "figures" / "ablation.md").read_text("utf-8"))
    assert prose == written
    assert len(prose) == 4


def test_minatar_section_is_the_benchmarks_results() -> None:
    """The MinAtar Breakout table and the greedy figure of the prose are the 1M-frame
    benchmark's (benchmarks/results/minatar_breakout_1m.json), three seeds of it."""
    import json

    from docs.tutorial_numbers import MINATAR_RESULTS, minatar_greedy_words, minatar_rows

    data = json.loads(MINATAR_RESULTS.read_text())
    section = TEXT[TEXT.index("### Breakout, learned (MinAtar)") : TEXT.index("## 6.")]
    rows = [ln for ln in section.splitlines() if re.match(r"\| \d+ \| ", ln)]
    assert rows == minatar_rows(data)
    assert len(rows) >= 3
    words = " ".join(section.split())
    assert f"to {minatar_greedy_words(data)} bricks a game" in words
    assert data["settings"]["frames_per_seed"] == 1_000_000
    # "below it, by A to B at 500k frames and C to D at 1M": the paper's 8.0 and 9.5 less ours
    m = re.search(
        r"below it, by ([\d.]+) to ([\d.]+) at 500k frames and ([\d.]+) to ([\d.]+) at 1M", words
    )
    assert m is not None
    for (lo, hi), frames in zip(((1, 2), (3, 4)), (500_000, 1_000_000), strict=True):
        paper = data["paper"]["dqn_mean_return_100"][str(frames)]
        gaps = [
            paper - next(p["mean_return_100"] for p in r["curve"] if p["frames"] == frames)
            for r in data["runs"]
        ]
        assert (m.group(lo), m.group(hi)) == (f"{min(gaps):.1f}", f"{max(gaps):.1f}"), frames


def test_minatar_ablation_figures_of_the_prose_are_the_runs() -> None:
    import json

    data = json.loads(
        (TUTORIAL.parent.parent / "benchmarks/results/ablation_minatar.json").read_text()
    )
    (found,) = _prose(
        r"mean greedy returns of ([\d.]+) \(replay and target network\), ([\d.]+) \(replay "
        r"alone\), ([\d.]+)\s+\(target network alone\) and ([\d.]+) \(neither\)"
    )
    means = [f"{v['mean_final_return']:.1f}" for v in data["variants"]]
    assert list(found) == means
    assert data["steps"] == 250_000 and data["seeds"] == 2


def test_minatar_5m_sentence_is_the_benchmarks_results() -> None:
    """The sentences on the seeds carried on to the paper's 5M frames quote that run's JSON
    (benchmarks/results/minatar_breakout_5m.json)."""
    import json

    from docs.tutorial_numbers import MINATAR_5M_RESULTS, minatar_5m_words

    data = json.loads(MINATAR_5M_RESULTS.read_text())
    assert data["settings"]["frames_per_seed"] == 5_000_000
    assert all(r["curve"][-1]["frames"] == 5_000_000 for r in data["runs"])
    w = minatar_5m_words(data)
    words = " ".join(TEXT.split())
    assert w["sentence"] in words
    assert f"From 1M frames on, {w['wander']}" in words
    # "mostly one or two below the paper's plateau": each curve's mean from 1M frames on
    for run in data["runs"]:
        later = [p["mean_return_100"] for p in run["curve"] if p["frames"] >= 1_000_000]
        assert 1.0 <= 10.0 - sum(later) / len(later) <= 2.0, run["seed"]
    assert "mostly one or two below the paper's plateau" in words


def test_minatar_roofline_sentence_is_the_benchmarks_results() -> None:
    """Why a 5M-frame seed takes hours, quoted from benchmarks/results/minatar_roofline.json."""
    import json

    from docs.tutorial_numbers import MINATAR_ROOFLINE_RESULTS, minatar_roofline_words

    data = json.loads(MINATAR_ROOFLINE_RESULTS.read_text())
    assert minatar_roofline_words(data) in " ".join(TEXT.split())
    # the minutes are the frames times the measured seconds of an update and an action
    per_frame = data["update_seconds"] + data["action_seconds"]
    assert data["minutes_at_update_rate"] == data["frames"] * per_frame / 60
