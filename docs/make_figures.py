"""Regenerate every figure of docs/tutorial.md from real runs, and its numbers: ``make docs``.

Each figure comes from the command the tutorial prints (run here in-process through
``markovrl.cli.main``) or, where no command draws it, from a few lines of the library.
Budgets are small, so the whole script takes a few minutes on a two-core laptop; the
tutorial says which budgets give better-looking results. The run directories land in
``runs/docs/`` (ignored by git), the PNGs in ``docs/figures/``. A figure whose part of
markovrl is missing (an optional extra not installed, a command not in this build) is
skipped with a printed note, and the script ends with status 1 if any was skipped. The
last step, ``numbers``, reruns every command block of the tutorial that shows printed
output and writes the numbers the rerun printed into those blocks (docs/tutorial_numbers.py;
tests/test_docs_tutorial.py fails when they drift).

    .venv/bin/python docs/make_figures.py            # every figure
    .venv/bin/python docs/make_figures.py chain dqn  # only these steps
"""

from __future__ import annotations

import shlex
import shutil
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FIG = ROOT / "docs" / "figures"
RUNS = ROOT / "runs" / "docs"
MAZE = "markovrl/GridMaze-v0"


def rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def markovrl(*argv: str) -> None:
    """Run one ``markovrl`` command as the tutorial prints it; fail loudly if it fails."""
    from markovrl.cli import main

    print("$ markovrl " + " ".join(shlex.quote(a) for a in argv), flush=True)
    rc = main(list(argv))
    if rc != 0:
        raise RuntimeError(f"`markovrl {' '.join(argv)}` exited with status {rc}")


def fresh(name: str) -> Path:
    d = RUNS / name
    if d.exists():
        shutil.rmtree(d)
    return d


# --------------------------------------------------------------------------- the steps
def chain() -> None:
    """Section 1.2: the state diagram of the text's chain (third row corrected) and a walk."""
    markovrl(
        "chain",
        "examples/text_chain_corrected.csv",
        "--walk",
        "10",
        "--plot",
        rel(FIG / "chain.png"),
    )


def returns() -> None:
    """Section 1.3: rewards and discounted returns along two episodes of the maze."""
    from markovrl import plots
    from markovrl.envs.make import make_env
    from markovrl.planning import value_iteration
    from markovrl.policies import deterministic, uniform

    mdp = make_env(MAZE).unwrapped.model(0.9)
    rng = np.random.default_rng(4)
    walk = mdp.sample_trajectory(uniform(mdp.n_states, mdp.n_actions), rng, start=0)
    best = value_iteration(mdp, tol=1e-8)
    opt = mdp.sample_trajectory(deterministic(best.actions, mdp.n_actions), rng, start=0)
    plots.returns_along_trajectories(
        {
            "uniform random policy": (walk.rewards, walk.returns(0.9)),
            "optimal policy": (opt.rewards, opt.returns(0.9)),
        },
        gamma=0.9,
        out=FIG / "returns.png",
    )
    print(f"wrote {rel(FIG / 'returns.png')}")


def policy_evaluation() -> None:
    """Section 2.1-2.2: V of the uniform random policy, by solving the Bellman equation."""
    d = fresh("policy-evaluation")
    markovrl(
        "solve", MAZE, "--method", "evaluate-uniform", "--gamma", "0.9",
        "--out", rel(d), "--quiet",
    )  # fmt: skip
    markovrl("plot", rel(d), "--out", rel(FIG / "policy-evaluation"))


def value_iteration() -> None:
    """Section 2.3: value iteration's residual per sweep beside V* and the greedy policy."""
    d = fresh("value-iteration")
    markovrl("solve", MAZE, "--gamma", "0.9", "--out", rel(d), "--quiet")
    markovrl("plot", rel(d), "--out", rel(FIG / "value-iteration"))


def q_learning() -> None:
    """Section 4: Q-learning on the text's maze, three seeds; one seed's values and Q-table."""
    dirs = []
    for seed in (0, 1, 2):
        d = fresh(f"q-learning-seed{seed}")
        markovrl(
            "train", "q-learning", "--env", MAZE, "--preset", "gridmaze",
            "--episodes", "10000", "--seed", str(seed), "--out", rel(d), "--quiet",
        )  # fmt: skip
        dirs.append(rel(d))
    markovrl("plot", *dirs, "--out", rel(FIG / "q-learning"))
    for d in dirs:  # the per-run figures of the three; one seed's are drawn next
        shutil.rmtree(FIG / "q-learning" / Path(d).name, ignore_errors=True)
    markovrl("plot", dirs[0], "--out", rel(FIG / "q-learning" / "seed0"))


def dqn() -> None:
    """Section 5: DQN on CartPole, its learning curve and its diagnostics."""
    d = fresh("dqn")
    markovrl(
        "train", "dqn", "--env", "CartPole-v1", "--preset", "cartpole",
        "--steps", "12000", "--set", "eval_every=2000", "--out", rel(d), "--quiet",
    )  # fmt: skip
    markovrl("plot", rel(d), "--out", rel(FIG / "dqn"))


def ablation() -> None:
    """Section 5: with and without the target network and replay (Mnih et al. 2015)."""
    d = fresh("ablate-dqn")
    markovrl(
        "ablate", "dqn", "--env", MAZE, "--seeds", "2", "--steps", "12000",
        "--eval-every", "1000", "--out", rel(d), "--quiet",
    )  # fmt: skip
    for name in ("ablation.png", "ablation.md"):
        shutil.copy(d / name, FIG / name)
        print(f"wrote {rel(FIG / name)}")


def actor_critic() -> None:
    """A2C and PPO on CartPole: one figure with both learning curves."""
    runs = []
    for algo, steps in (("ppo", "30000"), ("a2c", "30000")):
        d = fresh(algo)
        markovrl(
            "train", algo, "--env", "CartPole-v1", "--preset", "cartpole",
            "--steps", steps, "--out", rel(d), "--quiet",
        )  # fmt: skip
        runs.append(rel(d))
    markovrl("plot", *runs, "--out", rel(FIG / "actor-critic"))


def numbers() -> None:
    """The tutorial's printed output: rerun each command block that shows some, refresh it."""
    import tempfile

    import tutorial_numbers as tn

    text = tn.TUTORIAL.read_text(encoding="utf-8")
    scratch = Path(tempfile.mkdtemp(prefix="markovrl-tutorial-"))  # the figures stay as drawn
    tn.prepare(scratch)
    edits: list[tuple[int, int, str]] = []
    for block in tn.blocks(text):
        if not (block.runnable and block.outputs):
            continue
        print(f"$ (tutorial.md line {block.line}) {block.script.strip().splitlines()[0]}")
        printed = tn.run_script(block.script, scratch)
        for start, end in block.outputs:
            new = tn.refreshed(text[start:end], printed)
            if new != text[start:end]:
                edits.append((start, end, new))
            for line in tn.mismatches(new, printed):
                print(f"   no longer printed (edit the tutorial by hand): {line}")
    for start, end, new in sorted(edits, reverse=True):
        text = text[:start] + new + text[end:]
    tn.TUTORIAL.write_text(text, encoding="utf-8")
    shutil.rmtree(scratch, ignore_errors=True)
    print(f"refreshed {len(edits)} output block(s) of {rel(tn.TUTORIAL)}")


STEPS: dict[str, Callable[[], None]] = {
    "chain": chain,
    "returns": returns,
    "policy-evaluation": policy_evaluation,
    "value-iteration": value_iteration,
    "q-learning": q_learning,
    "dqn": dqn,
    "ablation": ablation,
    "actor-critic": actor_critic,
    "numbers": numbers,
}


def main(argv: list[str]) -> int:
    import os

    os.chdir(ROOT)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    FIG.mkdir(parents=True, exist_ok=True)
    RUNS.mkdir(parents=True, exist_ok=True)
    wanted = argv or list(STEPS)
    unknown = [w for w in wanted if w not in STEPS]
    if unknown:
        print(f"unknown step(s) {', '.join(unknown)}; the steps are {', '.join(STEPS)}")
        return 2
    skipped: list[str] = []
    t_all = time.perf_counter()
    for name in wanted:
        print(f"\n== {name}: {(STEPS[name].__doc__ or '').strip()}", flush=True)
        t0 = time.perf_counter()
        try:
            STEPS[name]()
        except Exception as exc:  # a part of markovrl not in this build: say so, go on
            traceback.print_exc(limit=2)
            print(f"skipped {name}: {exc}")
            skipped.append(name)
            continue
        print(f"   ({time.perf_counter() - t0:.0f} s)")
    print(f"\nfigures in {rel(FIG)} ({time.perf_counter() - t_all:.0f} s)")
    if skipped:
        print(f"skipped: {', '.join(skipped)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
