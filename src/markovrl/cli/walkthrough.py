"""``markovrl walkthrough``: replay the text's Q-table example (section 4.3) step by step.

On the real GridMaze with the real :class:`markovrl.tabular.QLearning` update (alpha 0.5,
gamma 0.9, Q-table at zeros) it replays the text's two episodes: episode 1 moves right
(+1) from state 0 into state 1, then down into the bomb in state 6 (-100, terminal);
episode 2 acts greedily, and the greedy action in state 0 is right again. Each step
shows the state, the action (name and index), the reward, the TD target
``y = r + gamma max_a' Q(s', a')``, the Bellman error ``y - Q(s, a)`` and the changed
Q-table rows, giving the text's three numbers: Q(0, right) = 0.5, Q(1, down) = -50,
then Q(0, right) = 0.75.

Where the text slips: its first Q-table numbers the actions 1-4 (up 1, down 2, left 3,
right 4) and every later table 0-3; markovrl uses 0 up, 1 down, 2 left, 3 right, so
"right (3)" in step 1 is the 0-based index, while the first table would call it 4.
Episode 1's actions are the text's (it says they were random: with a zero Q-table every
action ties); episode 2's action is the learner's own greedy choice.
"""

from __future__ import annotations

import argparse
from typing import Any

from markovrl.cli._common import print_json
from markovrl.cli.helptext import plain_text

ACTION_NAMES = ("up", "down", "left", "right")
ARROWS = ("⬆️", "⬇️", "⬅️", "➡️")
TEXT_EPISODE_1 = (3, 1)  # right, then down (the text's first episode)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "walkthrough",
        help="replay the text's Q-learning example (section 4.3) step by step",
        description=plain_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--alpha", type=float, default=0.5, help="learning rate alpha (default: 0.5, the text's)"
    )
    p.add_argument(
        "--gamma", type=float, default=0.9, help="discount gamma (default: 0.9, the text's)"
    )
    p.add_argument("--json", action="store_true", help="print the steps as one JSON object")
    p.set_defaults(func=run)


def walkthrough(alpha: float = 0.5, gamma: float = 0.9) -> dict[str, Any]:
    """Replay the text's episodes; return every step as data (see the module docstring)."""
    from markovrl.envs.make import make_env
    from markovrl.tabular import QLearning, TabularConfig

    env = make_env("markovrl/GridMaze-v0")
    agent = QLearning(env, TabularConfig(alpha=alpha, gamma=gamma, epsilon=0.0, backend="generic"))
    steps: list[dict[str, Any]] = []

    def one_step(episode: int, t: int, s: int, a: int, chosen: str) -> tuple[int, bool]:
        before = {s: agent.q[s].tolist()}
        obs, r, term, trunc, _ = env.step(a)
        s2 = int(obs)
        lookup = agent.q[s2].tolist()
        upd = agent.update(s, a, float(r), s2, bool(term))
        steps.append(
            {
                "episode": episode,
                "step": t,
                "state": s,
                "action": a,
                "action_name": ACTION_NAMES[a],
                "chosen": chosen,
                "reward": float(r),
                "next_state": s2,
                "terminated": bool(term),
                "next_row": lookup,
                "max_next": 0.0 if term else max(lookup),
                "td_target": upd.target,
                "bellman_error": upd.error,
                "q_before": before[s][a],
                "q_after": upd.value,
                "changed_rows": {str(s): agent.q[s].tolist()},
            }
        )
        return s2, bool(term or trunc)

    obs, _ = env.reset(seed=0)
    s = int(obs)
    for t, a in enumerate(TEXT_EPISODE_1, start=1):
        s, done = one_step(1, t, s, a, "the text's action")
        if done:
            break
    obs, _ = env.reset()
    s = int(obs)
    a = agent.act(s)  # greedy: argmax_a Q(0, a) = right
    one_step(2, 1, s, a, "greedy")
    return {
        "env": "markovrl/GridMaze-v0",
        "alpha": alpha,
        "gamma": gamma,
        "actions": {str(i): n for i, n in enumerate(ACTION_NAMES)},
        "steps": steps,
        "q_table_rows": {str(r): agent.q[r].tolist() for r in (0, 1)},
        "text_numbers": [st["q_after"] for st in steps],
    }


def _fmt(x: float) -> str:
    return f"{x:g}"


def _row_table(rows: dict[str, list[float]]) -> str:
    head = "| state | " + " | ".join(f"{ARROWS[i]} ({i})" for i in range(4)) + " |"
    lines = [head, "|---|---|---|---|---|"]
    for s, vals in rows.items():
        lines.append(f"| {s} | " + " | ".join(_fmt(v) for v in vals) + " |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    data = walkthrough(args.alpha, args.gamma)
    if args.json:
        print_json(data)
        return 0
    g = data["gamma"]
    print(f"Q-learning on markovrl/GridMaze-v0, alpha = {_fmt(data['alpha'])}, gamma = {_fmt(g)}")
    print("actions: 0 up, 1 down, 2 left, 3 right (the text's first table numbers them 1-4)")
    for st in data["steps"]:
        a = st["action"]
        print()
        print(f"Episode {st['episode']}, step {st['step']} ({st['chosen']})")
        print(
            f"  state s = {st['state']}, action {ARROWS[a]} {st['action_name']} ({a}), "
            f"reward r = {_fmt(st['reward'])}, next state s' = {st['next_state']}"
            + (" (terminal)" if st["terminated"] else "")
        )
        print(
            f"  Q({st['next_state']}, .) = [{', '.join(_fmt(v) for v in st['next_row'])}]"
            + (
                "  (terminal: not bootstrapped)"
                if st["terminated"]
                else f", max_a' Q(s', a') = {_fmt(st['max_next'])}"
            )
        )
        print(
            f"  TD target y = r + gamma max_a' Q(s', a') = {_fmt(st['reward'])} + {_fmt(g)} x "
            f"{_fmt(st['max_next'])} = {_fmt(st['td_target'])}"
        )
        print(
            f"  Bellman error y - Q(s, a) = {_fmt(st['td_target'])} - {_fmt(st['q_before'])} = "
            f"{_fmt(st['bellman_error'])}"
        )
        print(
            f"  Q({st['state']}, {a}) <- {_fmt(st['q_before'])} + {_fmt(data['alpha'])} x "
            f"{_fmt(st['bellman_error'])} = {_fmt(st['q_after'])}"
        )
        print(_row_table(st["changed_rows"]))
    print()
    print("Q-table after both episodes (other rows 0):")
    print(_row_table(data["q_table_rows"]))
    print()
    numbers = ", ".join(_fmt(x) for x in data["text_numbers"])
    if (data["alpha"], data["gamma"]) == (0.5, 0.9):
        print(f"the text's numbers: {numbers}")
    else:  # the same three updates at other settings: not the numbers the text prints
        at = f"alpha {_fmt(data['alpha'])}, gamma {_fmt(data['gamma'])}"
        print(
            f"the text's three updates at {at}: {numbers} (the text's numbers, at alpha 0.5 "
            "and gamma 0.9, are 0.5, -50, 0.75)"
        )
    return 0
