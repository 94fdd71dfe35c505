"""DQN on a 100x100 ``markovrl/Grid-v0`` seen through coordinates, checked against value iteration.

Text section 5: where a table would need 10^4 rows, a network on ``(row, col)`` in [0, 1]
must generalise across cells. The layout is generated (``layout_seed`` 1, no walls, no
bombs: see below; start (0, 0), goal (99, 99)). Rewards: -1 a step or a bump, +1000 the
goal (the text's goal reward), gamma 0.995. ``V*`` falls smoothly from 1000 beside the goal
to 247 at the start (about 2 a cell there, so the action gap is about 4), and a policy that
never arrives is worth at most -200. Training episodes begin in a uniformly random
non-terminal cell (a wrapper sets the env's state after ``reset``, drawing from the env's
own generator; the env itself is unchanged), so that the whole grid is visited. Checks,
with V* and its policy from :func:`markovrl.planning.value_iteration` on the env's exact
model:

* the greedy policy reaches the goal from at least 95% of 1,000 random non-terminal start
  cells (each episode run through ``env.step`` after setting ``env.unwrapped.state``,
  within the env's time limit of 800 steps);
* its value at the start, the discounted return of the greedy episode from (0, 0), is
  within 5% of ``V*(start)`` (the network's own ``max_a Q(start, a)`` is reported too).

Why these rewards. The goal is one cell in 10^4 and random-start episodes reach it in a
few hundredths of a percent of transitions at first. Away from the goal every target is
``-1 + gamma max Q(s')``, whose only fixed point without the goal is the value of never
arriving, ``-1 / (1 - gamma)``; the network, fitting all cells with one smooth function,
drifts there as a flat plateau, and the few goal transitions must pull it back. With a
goal worth 0 and gamma 0.999 (the module's earlier setting) the plateau sank to -385 at
every cell, the goal's neighbours included, below the bombs' -300, after 250k steps
(Huber or squared loss, prioritised replay, Polyak targets, n_step 1 or 4, dueling, or
100-step training episodes: all flat, at most 0.8% of starts reaching the goal at 200k).
With the goal worth 1000 its transitions carry errors of hundreds that the squared loss
(not the Huber loss, which caps every error's gradient at 1) weighs accordingly, and
gamma 0.995 bounds the plateau at -200. The values then rise from the goal outwards as a
wave; the greedy policy is wrong on the wave front (a ridge where it turns back) and right
behind it, so the reach rate stays near 0 for 200k-550k steps and then jumps to 90% or
more. The run is 1M steps; the reach rate of the whole greedy table is printed every 50k
(``progress`` in the JSON).

Why no bombs. With bombs (-300, terminal) the values converge but the network smooths the
one-cell dip of "step onto the bomb", so the cells just before a bomb point into it, and
every path that funnels through such a cell dies: with 0.5% bombs (47) 52.9% of starts
reached the goal after 1M steps (from 0.5% to 92.8% at 600k-900k) and the start's path ended on a
bomb; with 0.2% (13 bombs) 99.9% of cells took a DP-optimal action and 94.7-97.6% of cells
reached the goal between 600k and 950k steps (85.8% at 850k), 86.9% at 1M, the start's path again
ending on a bomb (results of those runs: ``NOTES`` below and the results file).

    .venv/bin/python -m benchmarks.dqn_grid_coords [--quick] [--steps N] [--seed K]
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
    "bomb_density": 0.0,
    "wall_density": 0.0,
    "layout_seed": 1,
    "step_reward": -1.0,
    "bump_reward": -1.0,
    "bomb_reward": -300.0,
    "goal_reward": 1000.0,
    "gamma": 0.995,
}
DQN_SETTINGS: dict[str, Any] = {
    "learning_rate": 5e-4,
    "batch_size": 128,
    "buffer_size": 200_000,
    "learning_starts": 5_000,
    "gamma": 0.995,
    "train_freq": 4,
    "gradient_steps": 2,
    "target_update_interval": 1000,
    "n_step": 4,
    "double_q": True,
    "exploration_fraction": 0.09,
    "exploration_final_eps": 0.05,
    "net_arch": (256, 256),
    "loss": "squared",
    "log_interval": 10_000,
}
NOTES = """
Earlier settings on the same 100x100 layout, seed 0, all missed (reach = share of 1,000 random
starts whose greedy episode reaches the goal):

| settings | steps | reach | greedy return from the start vs V* | max Q(start) |
|---|---|---|---|---|
| goal 0, gamma 0.999, 0.5% bombs, Huber, n_step 4, target every 1000 updates | 200k | 0.4% | -550.9 vs -178.9 | -326 |
| same, squared loss | 200k | 0.5% | -550.9 vs -178.9 | -311 |
| same, dueling head | 200k | 0.8% | -550.9 vs -178.9 | -324 |
| same, squared loss, Polyak tau 0.005 every update | 200k | 0.0% | -550.9 vs -178.9 | -410 |
| goal +1000, gamma 0.999, 0.5% bombs, squared loss | 200k | 41.6% | -550.9 vs 642.2 | -319 |
| goal +1000, gamma 0.995, 0.5% bombs, squared loss | 1M | 52.9% | -246.4 vs 247.0 (bomb) | 234 |
| goal +1000, gamma 0.995, 0.2% bombs, squared loss | 1M | 86.9% | -263.4 vs 247.0 (bomb) | 220 |

The last two are this module's settings with bombs; their greedy tables reached the goal
from 0.5-92.8% (0.5% bombs) and 85.8-97.6% (0.2% bombs) of cells between 600k and 950k steps.
"""
# --quick: 100k steps, epsilon decaying over 10k of them
QUICK_SETTINGS: dict[str, Any] = {"exploration_fraction": 0.1}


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


def table_rollout(base: Any, policy: Any, starts: Any, gamma: float, limit: int) -> tuple[Any, Any]:
    """Every start at once through the env's deterministic model: (reached goal, discounted return).

    A progress report only (the checks run episodes through ``env.step``); the grid is
    deterministic (``slippery=0``), so row ``s * A + a`` of its dynamics is the one next state.
    """
    import numpy as np

    dyn = base.dynamics
    nxt = np.asarray(dyn.indices).reshape(-1, dyn.n_actions)
    rew = np.asarray(dyn.rewards).reshape(-1, dyn.n_actions)
    term = np.asarray(dyn.terminal)
    s = np.asarray(starts).copy()
    ret = np.zeros(len(s))
    disc = 1.0
    done = term[s].copy()
    for _ in range(limit):
        a = policy[s]
        ret += np.where(done, 0.0, disc * rew[s, a])
        disc *= gamma
        s = np.where(done, s, nxt[s, a])
        done |= term[s]
    return np.asarray(base._goal)[s], ret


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
    ap.add_argument("--quick", action="store_true", help="a 20x20 grid, 100k steps (CI)")
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--progress-every", type=int, default=50_000, help="print the greedy table's reach rate"
    )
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
        steps = min(steps, 100_000)
    env = make_env("markovrl/Grid-v0", **env_kwargs)
    base = env.unwrapped
    settings = {**DQN_SETTINGS, **(QUICK_SETTINGS if args.quick else {})}
    gamma = float(settings["gamma"])
    t = time.perf_counter()
    vi = value_iteration(base.model(gamma), tol=1e-6)
    vi_seconds = time.perf_counter() - t
    v_star = np.asarray(vi.V)
    start = int(base.layout.start)

    cfg = DQNConfig(seed=args.seed, **settings)
    agent = DQN(random_start_env(env), cfg)
    obs = base.observations()
    ok = ~base.dynamics.terminal & (base.layout.cells.ravel() != 2)
    cand = np.flatnonzero(ok)
    limit = int(base.max_steps)
    progress: list[dict[str, float]] = []
    t = time.perf_counter()
    due = [args.progress_every]

    def report(now: int, metrics: dict[str, Any]) -> bool:
        if args.progress_every and now >= due[0]:
            due[0] += args.progress_every
            pol = np.asarray(agent.q_values(obs)).argmax(axis=1)
            hit, ret = table_rollout(base, pol, cand, gamma, limit)
            g0 = float(ret[np.searchsorted(cand, start)])
            row = {"step": now, "reach_all_cells": float(hit.mean()), "greedy_return_start": g0}
            progress.append(row)
            print(
                f"{now:>8} env steps  {time.perf_counter() - t:6.0f} s  greedy reaches the goal "
                f"from {100 * row['reach_all_cells']:.1f}% of cells, return from the start "
                f"{g0:.1f} (V* {v_star[start]:.1f})",
                flush=True,
            )
        return True

    summary = agent.learn(steps, callbacks=[report])
    train_seconds = time.perf_counter() - t

    # the greedy policy over every cell, from one batched forward pass
    q = np.asarray(agent.q_values(obs))
    policy = q.argmax(axis=1)
    eval_env = make_env("markovrl/Grid-v0", **env_kwargs)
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
        f"episodes; rewards {env_kwargs['step_reward']:g} a step, {env_kwargs['bomb_reward']:g} a "
        f"bomb, {env_kwargs['goal_reward']:g} the goal, gamma {gamma}; DQN {settings['net_arch']} "
        f"MLP, {settings['loss']} loss, n_step {settings['n_step']}, "
        f"seed {args.seed}; V* by value iteration ({vi_seconds:.2f} s). "
        f"Target: {'met' if met else 'MISSED'}.\n"
    )
    if progress:
        table += (
            "\nGreedy policy's reach rate over all cells during training: "
            + ", ".join(f"{p['step'] // 1000}k {100 * p['reach_all_cells']:.1f}%" for p in progress)
            + ".\n"
        )
    if not args.quick:
        table += NOTES
    data = {
        "benchmark": "dqn_grid_coords",
        "env_kwargs": env_kwargs,
        "dqn": {**settings, "net_arch": list(settings["net_arch"])},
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
        "progress": progress,
        "target_met": met,
        "thread_env": threads,
        "machine": machine(["jax", "flax", "optax", "gymnasium"]),
    }
    name = "dqn_grid_coords" + ("_quick" if args.quick else "")
    write_results(name + (f"_seed{args.seed}" if args.seed else ""), data, table)
    print(table)


if __name__ == "__main__":
    main()
