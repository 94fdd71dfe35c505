"""Why DQN needs its target network and its replay buffer (text section 5, Mnih et al. 2015).

The text quotes Mnih et al. (2015), whose Extended Data Table 3 trains DQN with and
without the target network and with and without experience replay. :func:`ablate_dqn`
repeats that experiment on any environment: four variants, ``seeds`` runs each, the same
budget and evaluation schedule. "No target network" computes the target
``r + gamma max_a' Q(s', a'; theta)`` with the online parameters themselves; "no replay"
keeps only the most recent ``batch_size`` transitions, so every update learns from the
latest, correlated experience. The result holds, per variant, the final greedy return of
each seed, their mean with a 95% t-interval, and the greedy learning curves.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from markovrl.deep.dqn import DQN, DQNConfig

__all__ = [
    "VARIANTS",
    "ablate_dqn",
    "ablation_table",
    "compiled_trainer",
    "train_one",
    "variant_config",
]

#: The four variants: (name, keeps the target network, keeps the replay buffer).
VARIANTS: tuple[tuple[str, bool, bool], ...] = (
    ("replay + target network", True, True),
    ("replay, no target network", False, True),
    ("target network, no replay", True, False),
    ("neither", False, False),
)


def variant_config(base: DQNConfig, target: bool, replay: bool) -> DQNConfig:
    """``base`` with the target network and/or the replay buffer taken away."""
    changes: dict[str, Any] = {}
    if not target:
        changes["target_network"] = False
    if not replay:
        changes["buffer_size"] = base.batch_size
        changes["prioritized"] = False
    return dataclasses.replace(base, **changes)


def t_interval(xs: list[float]) -> tuple[float, float, float]:
    """Mean and the two ends of its 95% t-interval (a single run gives a zero-width one)."""
    arr = np.asarray(xs, dtype=float)
    mean = float(arr.mean())
    if arr.size < 2:
        return mean, mean, mean
    from scipy.stats import t

    half = float(t.ppf(0.975, arr.size - 1)) * float(arr.std(ddof=1)) / math.sqrt(arr.size)
    return mean, mean - half, mean + half


def ablate_dqn(
    make_env: Callable[[], Any],
    base: DQNConfig,
    steps: int,
    seeds: int,
    eval_every: int | None = None,
    eval_episodes: int = 10,
    on_run: Callable[[str, int, dict[str, Any]], None] | None = None,
    trainer: Callable[[DQNConfig, int], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Train every variant for ``seeds`` seeds (``base.seed``, ``base.seed + 1``, ...).

    ``trainer(cfg, steps)`` trains one run and returns its ``final_return``, ``seconds``
    and ``curve`` (``[step, greedy return]`` pairs); the default is the
    :class:`~markovrl.deep.dqn.DQN` agent (:func:`train_one`); :func:`compiled_trainer`
    runs the compiled MinAtar loop instead.
    """
    every = eval_every if eval_every is not None else max(steps // 10, 1)
    train = trainer if trainer is not None else lambda cfg, n: train_one(make_env, cfg, n)
    results: list[dict[str, Any]] = []
    for name, target, replay in VARIANTS:
        cfg0 = variant_config(base, target, replay)
        runs = []
        for k in range(seeds):
            cfg = dataclasses.replace(
                cfg0, seed=base.seed + k, eval_every=every, periodic_eval_episodes=eval_episodes
            )
            run: dict[str, Any] = {"seed": cfg.seed, **train(cfg, steps)}
            runs.append(run)
            if on_run is not None:
                on_run(name, cfg.seed, run)
        finals = [float(r["final_return"]) for r in runs]
        mean, lo, hi = t_interval(finals)
        results.append(
            {
                "variant": name,
                "target_network": target,
                "replay": replay,
                "buffer_size": cfg0.buffer_size,
                "mean_final_return": mean,
                "ci95": [lo, hi],
                "final_returns": finals,
                "runs": runs,
            }
        )
    return {
        "steps": steps,
        "seeds": seeds,
        "eval_every": every,
        "eval_episodes": eval_episodes,
        "base_config": dataclasses.asdict(base),
        "variants": results,
    }


def train_one(make_env: Callable[[], Any], cfg: DQNConfig, steps: int) -> dict[str, Any]:
    """One run of the DQN agent: its greedy evaluations and the final one (seeds 10,000+)."""
    agent = DQN(make_env(), cfg)
    t0 = time.perf_counter()
    agent.learn(steps)
    seconds = time.perf_counter() - t0
    final = agent.evaluate(episodes=cfg.periodic_eval_episodes, seed=10_000).mean_return
    return {
        "final_return": final,
        "seconds": seconds,
        "curve": [[s, r] for s, r in agent.eval_history],
    }


def compiled_trainer(cfg: DQNConfig, steps: int) -> dict[str, Any]:
    """One run of the compiled MinAtar Breakout loop, evaluated as :func:`train_one` does.

    The greedy evaluations come after every ``cfg.eval_every`` steps (which must divide
    ``steps``) and the final one is the last of them, seeded from 10,000.
    """
    from markovrl.deep.fast.minatar_scan import train_with_evals

    out = train_with_evals(
        cfg, steps, cfg.eval_every, eval_episodes=cfg.periodic_eval_episodes, eval_seed=10_000
    )
    curve = [[p["frames"], p["greedy_return"]] for p in out["curve"]]
    return {"final_return": curve[-1][1], "seconds": out["seconds"], "curve": curve}


def ablation_table(result: dict[str, Any], env_id: str) -> str:
    """A markdown table of the final greedy returns, one row per variant."""
    lines = [
        f"DQN ablation on {env_id}: {result['seeds']} seeds x {result['steps']} steps; "
        f"final greedy return over {result['eval_episodes']} episodes (mean, 95% t-interval).",
        "",
        "| variant | target network | replay | mean final return | 95% interval | per seed |",
        "|---|---|---|---|---|---|",
    ]
    for v in result["variants"]:
        lo, hi = v["ci95"]
        seeds = ", ".join(f"{x:.1f}" for x in v["final_returns"])
        lines.append(
            f"| {v['variant']} | {'yes' if v['target_network'] else 'no'} | "
            f"{'yes' if v['replay'] else 'no (last ' + str(v['buffer_size']) + ')'} | "
            f"{v['mean_final_return']:.1f} | [{lo:.1f}, {hi:.1f}] | {seeds} |"
        )
    return "\n".join(lines) + "\n"


def ablation_plot(result: dict[str, Any], out: Any, env_id: str) -> Any:
    """Greedy learning curves of the four variants (mean and 95% band over seeds)."""
    from markovrl.plots import learning_curves

    groups = {
        v["variant"]: [
            (
                np.asarray([c[0] for c in r["curve"]], float),
                np.asarray([c[1] for c in r["curve"]], float),
            )
            for r in v["runs"]
            if r["curve"]
        ]
        for v in result["variants"]
    }
    return learning_curves(
        groups,
        out=out,
        ylabel="greedy return",
        title=f"DQN on {env_id}: target network and replay ablated",
    )
