"""DQN on a 100x100 ``markovrl/Grid-v0`` seen through coordinates, checked against value iteration.

Text section 5: where a table would need 10^4 rows, a network on ``(row, col)`` in [0, 1]
must generalise across cells. The layout is generated (``layout_seed`` 1, 0.5% bombs, no
walls; start (0, 0), goal (99, 99)). Rewards are a cost per step: -1 a step or a bump,
-300 a bomb, 0 the goal, with gamma 0.999, so ``V*(s)`` is close to minus the shortest
distance to the goal, nearly linear in the coordinates, and the action gap is about 2
everywhere. (With the text's +1 a step and +1000 the goal at gamma 0.99, or with a sparse
+1 goal, the gap between the best and second-best action is about 2% of ``V*`` 200 steps
from the goal, and DQN's greedy policy reached the goal from 0.2% of start cells after
200k steps: see the module's history.) Training episodes begin in a uniformly random
non-terminal cell (a wrapper sets the env's state after ``reset``, drawing from the env's
own generator; the env itself is unchanged), so that the whole grid is visited. Checks,
with V* and its policy from :func:`markovrl.planning.value_iteration` on the env's exact model:

* the greedy policy reaches the goal from at least 95% of 1,000 random non-terminal start
  cells (each episode run through ``env.step`` after setting ``env.unwrapped.state``,
  within the env's time limit of 800 steps);
* its value at the start, the discounted return of the greedy episode from (0, 0), is
  within 5% of ``V*(start)`` (the network's own ``max_a Q(start, a)`` is reported too).

    .venv/bin/python -m benchmarks.dqn_grid_coords [--quick] [--steps N]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from benchmarks._common import machine, md_table, set_threads, write_results

THREADS = 1
ENV_KWARGS: dict[str, Any] = {
    "size": 100,
    "obs": "coords",
    "bomb_density": 0.005,
    "wall_density": 0.0,
    "layout_seed": 1,
    "step_reward": -1.0,
    "bump_reward": -1.0,
    "bomb_reward": -300.0,
    "goal_reward": 0.0,
    "gamma": 0.999,
}
DQN_SETTINGS: dict[str, Any] = {
    "learning_rate": 5e-4,
    "batch_size": 128,
    "buffer_size": 200_000,
    "learning_starts": 5_000,
    "gamma": 0.999,
    "train_freq": 4,
    "gradient_steps": 2,
    "target_update_interval": 1000,
    "n_step": 4,
    "double_q": True,
    "exploration_fraction": 0.3,
    "exploration_final_eps": 0.05,
    "net_arch": (256, 256),
    "log_interval": 10_000,
}


def random_start_env(env: Any) -> Any:
    """``env`` whose episodes start in a uniformly random non-terminal, non-wall cell."""
    import gymnasium
    import numpy as np

    from markovrl.envs.layout import WALL

    base = env.unwrapped
    ok = ~base.dynamics.terminal & (base.layout.cells.ravel() != WALL)
    starts = np.flatnonzero(ok)

    class RandomStart(gymnasium.Wrapper):  # type: ignore[type-arg]
        def reset(self, **kw: Any) -> Any:
            _, info = self.env.reset(**kw)
            s = int(starts[base.np_random.integers(len(starts))])
            base.state = s
            return base.observation(s), {**info, "state": s}

    return RandomStart(env)


def greedy_episode(env: Any, policy: Any, start: int, gamma: float) -> tuple[bool, float, int]:
    """Run the greedy table ``policy`` from ``start`` through ``env.step``: (reached, G, steps)."""
    base = env.unwrapped
    env.reset(seed=0)
    base.state = int(start)
    ret, disc, t = 0.0, 1.0, 0
    s = int(start)
    while True:
        _, r, term, trunc, info = env.step(int(policy[s]))
        ret += disc * float(r)
        disc *= gamma
        t += 1
        s = int(info["state"])
        if term or trunc:
            return bool(info["is_success"]), ret, t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a 20x20 grid, 30k steps (CI)")
    ap.add_argument("--steps", type=int, default=150_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    threads = set_threads(THREADS)

    import numpy as np

    from markovrl.deep.dqn import DQN, DQNConfig
    from markovrl.envs.make import make_env
    from markovrl.planning import value_iteration

    env_kwargs = dict(ENV_KWARGS)
    steps = args.steps
    if args.quick:
        env_kwargs["size"] = 20
        steps = min(steps, 30_000)
    env = make_env("markovrl/Grid-v0", **env_kwargs)
    base = env.unwrapped
    gamma = float(DQN_SETTINGS["gamma"])
    t = time.perf_counter()
    vi = value_iteration(base.model(gamma), tol=1e-6)
    vi_seconds = time.perf_counter() - t
    v_star = np.asarray(vi.V)
    start = int(base.layout.start)

    cfg = DQNConfig(seed=args.seed, **DQN_SETTINGS)
    agent = DQN(random_start_env(env), cfg)
    t = time.perf_counter()
    summary = agent.learn(steps)
    train_seconds = time.perf_counter() - t

    # the greedy policy over every cell, from one batched forward pass
    obs = base.observations()
    q = np.asarray(agent.q_values(obs))
    policy = q.argmax(axis=1)
    eval_env = make_env("markovrl/Grid-v0", **env_kwargs)
    ok = ~base.dynamics.terminal & (base.layout.cells.ravel() != 2)
    cand = np.flatnonzero(ok)
    rng = np.random.default_rng(12345)
    starts = rng.choice(cand, size=min(1000, len(cand)), replace=False)
    reached = [greedy_episode(eval_env, policy, int(s), gamma)[0] for s in starts]
    reach_rate = float(np.mean(reached))
    start_reached, g_start, start_len = greedy_episode(eval_env, policy, start, gamma)
    q_start = float(q[start].max())
    v_start = float(v_star[start])
    rel_return = abs(g_start - v_start) / abs(v_start)
    rel_q = abs(q_start - v_start) / abs(v_start)
    optimal_len = int(np.asarray(base.layout.shape).sum() - 2)
    agree = float(np.mean(vi.Q[cand, policy[cand]] >= vi.V[cand] - 1e-6))
    met = reach_rate >= 0.95 and rel_return <= 0.05

    rows = [
        [
            "greedy policy reaches the goal (1,000 random starts)",
            f"{100 * reach_rate:.1f}%",
            ">= 95%",
        ],
        [
            "greedy return from the start vs V*(start)",
            f"{g_start:.2f} vs {v_start:.2f} ({100 * rel_return:.2f}% off)",
            "within 5%",
        ],
        [
            "network max_a Q(start, a) vs V*(start)",
            f"{q_start:.2f} vs {v_start:.2f} ({100 * rel_q:.2f}% off)",
            "(reported)",
        ],
        [
            "greedy episode from the start",
            f"{'reached' if start_reached else 'did not reach'} in {start_len} steps "
            f"(shortest {optimal_len})",
            "",
        ],
        ["cells where the greedy action is DP-optimal", f"{100 * agree:.1f}%", "(reported)"],
        [
            "training",
            f"{steps} env steps, {summary['n_updates']} updates, {train_seconds:.0f} s",
            "",
        ],
    ]
    size = env_kwargs["size"]
    table = md_table(["check", "markovrl DQN", "target"], rows)
    table += (
        f"\n\n{size}x{size} markovrl/Grid-v0, obs='coords', {100 * env_kwargs['bomb_density']:.1f}% "
        f"bombs, no walls, layout_seed {env_kwargs['layout_seed']}; random-start training "
        f"episodes; DQN {DQN_SETTINGS['net_arch']} MLP, n_step {DQN_SETTINGS['n_step']}, "
        f"seed {args.seed}; V* by value iteration ({vi_seconds:.2f} s). "
        f"Target: {'met' if met else 'MISSED'}.\n"
    )
    data = {
        "benchmark": "dqn_grid_coords",
        "env_kwargs": env_kwargs,
        "dqn": {**DQN_SETTINGS, "net_arch": list(DQN_SETTINGS["net_arch"])},
        "steps": steps,
        "seed": args.seed,
        "reach_rate": reach_rate,
        "greedy_return_start": g_start,
        "q_start": q_start,
        "v_star_start": v_start,
        "rel_error_return": rel_return,
        "rel_error_q": rel_q,
        "start_episode_steps": start_len,
        "shortest_path": optimal_len,
        "dp_optimal_action_fraction": agree,
        "train_seconds": train_seconds,
        "n_updates": summary["n_updates"],
        "target_met": met,
        "thread_env": threads,
        "machine": machine(["jax", "flax", "optax", "gymnasium"]),
    }
    write_results("dqn_grid_coords" + ("_quick" if args.quick else ""), data, table)
    print(table)


if __name__ == "__main__":
    main()
