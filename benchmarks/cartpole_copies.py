"""What the CartPole copies buy: greedy evaluation in lockstep and the A2C/PPO rollout env.

Two speed tricks of ``fast=True`` (``markovrl.deep.fast.evaluation`` and
``markovrl.envs.cartpole_copies.CartPoleVector``), each timed against the plain path it
replaces, side by side in one process, alternating:

- *evaluation*: 10 greedy episodes (reset seeds 10000..10009) of a DQN at ``--preset
  cartpole`` and of a PPO at ``--preset cartpole``, each trained for a few thousand steps
  so that its episodes differ, through ``agent.evaluate`` (lockstep) against
  :func:`markovrl.agent.evaluate_policy_in_env` with ``agent.act`` in a Gymnasium
  ``CartPole-v1`` (the plain path); microseconds per env step.
- *rollouts*: A2C's and PPO's collector stepping ``CartPoleVector`` against Gymnasium's
  ``SyncVectorEnv`` of recorded CartPoles (``make_vector_env(..., fast=False)``), the same
  policy acting, 8 envs, 2,000 steps of each; microseconds per vector step.

Each pair's results are checked equal before anything is timed (the same ``EvalResult``;
the same rollout arrays), so the table compares two ways to one set of numbers.

    .venv/bin/python -m benchmarks.cartpole_copies [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

from benchmarks._common import alternate, machine, md_table, ratio_median, summary, write_results

NAME = "cartpole_copies"
EVAL_SEED, EPISODES, ROLLOUT_STEPS = 10_000, 10, 2_000


def _trained(algo: str, steps: int) -> Any:
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    spec = resolve(algo, "CartPole-v1", preset="cartpole", steps=steps, seed=1)
    cfg = spec.config
    agent = spec.agent_cls(make_env("CartPole-v1"), type(cfg)(**{**cfg.__dict__, "eval_every": 0}))
    agent.learn(steps)
    return agent


def evaluation_pair(agent: Any) -> tuple[Any, Any]:
    """(plain, lockstep) callables returning microseconds per env step; equal results checked."""
    import gymnasium

    from markovrl.agent import evaluate_policy_in_env

    env = gymnasium.make("CartPole-v1")
    plain = evaluate_policy_in_env(env, agent.act, EPISODES, seed=EVAL_SEED)
    fast = agent.evaluate(episodes=EPISODES, seed=EVAL_SEED)
    if fast != plain:
        raise SystemExit(f"lockstep evaluation differs: {fast} != {plain}")
    steps = plain.mean_length * EPISODES

    def run_plain() -> float:
        t0 = time.perf_counter()
        evaluate_policy_in_env(env, agent.act, EPISODES, seed=EVAL_SEED)
        return (time.perf_counter() - t0) / steps * 1e6

    def run_fast() -> float:
        t0 = time.perf_counter()
        agent.evaluate(episodes=EPISODES, seed=EVAL_SEED)
        return (time.perf_counter() - t0) / steps * 1e6

    return run_plain, run_fast


def rollout_pair(agent: Any) -> tuple[Any, Any]:
    """(plain, twin) callables: microseconds per vector step of the agent's collector."""
    from markovrl.deep.collector import RolloutCollector, make_vector_env

    def collector(fast: bool) -> RolloutCollector:
        host = agent._host_net()
        rng = np.random.default_rng(0)
        c = RolloutCollector(
            make_vector_env("CartPole-v1", 8, fast=fast),
            agent._encode,
            lambda o, k: (host.step(o, rng), k),
            host.value,
        )
        c.reset(7)
        return c

    a, b = collector(False), collector(True)
    ra, _ = a.collect(ROLLOUT_STEPS, None)
    rb, _ = b.collect(ROLLOUT_STEPS, None)
    for field in ("obs", "actions", "rewards", "terminated", "truncated", "next_values"):
        if not np.array_equal(getattr(ra, field), getattr(rb, field)):
            raise SystemExit(f"CartPoleVector's rollout differs in {field}")

    def timed_collect(c: RolloutCollector) -> float:
        t0 = time.perf_counter()
        c.collect(ROLLOUT_STEPS, None)
        return (time.perf_counter() - t0) / ROLLOUT_STEPS * 1e6

    return (lambda: timed_collect(a)), (lambda: timed_collect(b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    agents = {"dqn": _trained("dqn", 6_000), "ppo": _trained("ppo", 6_144)}
    a2c = _trained("a2c", 2_000)
    cases = {
        "evaluation, DQN (512)": (evaluation_pair(agents["dqn"]), "us per env step"),
        "evaluation, PPO (64x64 tanh)": (evaluation_pair(agents["ppo"]), "us per env step"),
        "rollout, A2C policy, 8 envs": (rollout_pair(a2c), "us per vector step"),
        "rollout, PPO policy, 8 envs": (rollout_pair(agents["ppo"]), "us per vector step"),
    }
    res: dict[str, Any] = {}
    rows = []
    for name, ((plain, fast), unit) in cases.items():
        plain(), fast()  # warm: compiled kernels loaded
        xs, ys = alternate(plain, fast, args.rounds)
        res[name] = {"unit": unit, "plain": summary(xs), "fast": summary(ys),
                     "fast_over_plain": ratio_median(ys, xs)}  # fmt: skip
        rows.append([name, unit, f"{summary(xs)['median']:.1f}", f"{summary(ys)['median']:.1f}",
                     f"{ratio_median(ys, xs):.2f}"])  # fmt: skip
        print(rows[-1], flush=True)
    text = md_table(["case", "unit", "plain (median)", "fast (median)", "fast / plain"], rows) + (
        f"\n\nEach row: the plain path and the fast path computing the same numbers (checked "
        f"equal first), alternating, median of {args.rounds}. Evaluation: {EPISODES} greedy "
        f"episodes from reset seeds {EVAL_SEED}.., Gymnasium's CartPole-v1 played one episode "
        f"after another (plain) against CartPoleCopies in lockstep (fast), the agents trained "
        f"a few thousand steps at --preset cartpole. Rollouts: the collector over Gymnasium's "
        f"SyncVectorEnv of EpisodeRecorder-wrapped CartPoles (plain) against CartPoleVector "
        f"(fast), {ROLLOUT_STEPS} steps of 8 envs, the policy acting on the host.\n"
    )
    data = {"benchmark": NAME, "settings": {"rounds": args.rounds, "episodes": EPISODES,
            "eval_seed": EVAL_SEED, "rollout_steps": ROLLOUT_STEPS}, "cases": res,
            "load_average": os.getloadavg(), "machine": machine(["jax", "gymnasium"])}  # fmt: skip
    write_results(NAME, data, text)
    print(text)


if __name__ == "__main__":
    main()
