"""``markovrl solve``: dynamic programming on an environment's exact model (text section 2.3).

Builds the environment's :class:`~markovrl.mdp.TabularMDP` (markovrl's grids export theirs;
Gymnasium's toy-text environments carry ``P``), solves it with value iteration, policy
iteration (or the Q-value and modified variants, or the linear program), or evaluates the
uniform random policy, and prints ``V`` as a grid with the greedy policy as arrows.
``--horizon T`` solves the finite-horizon problem by backward induction (the values and
arrows shown are those with ``T`` steps to go) and ``--criterion average`` the average-reward
problem by relative value iteration (the gain, and the bias in place of ``V``). ``--json`` prints one object;
``--out`` writes a run directory with the config, the residual history, a summary and
``V``/``Q`` as a safetensors checkpoint; ``--plot PNG`` draws the change per sweep (log scale,
with the stopping threshold) beside ``V`` as a heat map with the greedy arrows.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from markovrl import planning
from markovrl.cli._common import (
    add_output_arguments,
    check_figure_file,
    check_out_dir,
    env_from_args,
    print_json,
)
from markovrl.engine import check_new_out, new_run
from markovrl.errors import ValidationError
from markovrl.mdp import TabularMDP
from markovrl.planning import PlanningResult
from markovrl.policies import uniform
from markovrl.runs import progress

METHODS: tuple[str, ...] = ("auto", *planning.METHODS, "lp", "evaluate-uniform")
#: ``--method auto`` (the default) runs policy iteration on a model of at least this many
#: state-action pairs: it is exact (its policy is optimal, V its exact value) and the fastest
#: planner of benchmarks/planning.py on the large grids. On a smaller model it runs value
#: iteration, whose sweeps (and their plot) are the lesson and take no time.
AUTO_PI_MIN_PAIRS = 100_000
#: Short names of the command line.
ALIASES = {"lp": "linear-programming"}
CRITERIA: tuple[str, ...] = ("discounted", "average")
#: A grid wider or taller than this is summarised, not drawn.
MAX_DRAWN = 40

# Arrows of Gymnasium's toy-text grids, in their action order.
_FROZENLAKE_ARROWS = ("←", "↓", "→", "↑")  # 0 left, 1 down, 2 right, 3 up
_CLIFF_ARROWS = ("↑", "→", "↓", "←")  # 0 up, 1 right, 2 down, 3 left


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "solve",
        help="dynamic programming: optimal values and policy of an environment's exact model",
        description="Solve an environment with an exact model (markovrl/GridMaze-v0, "
        "markovrl/Grid-v0, FrozenLake-v1, CliffWalking-v1, Taxi-v4) by value or policy "
        "iteration or linear programming, or evaluate the uniform policy; or solve it over a "
        "finite horizon (--horizon T) or for the long-run average reward (--criterion "
        "average). The greedy policy of value iteration is tol-optimal: it stops when "
        "||V_k+1 - V_k|| < tol (1 - gamma) / (2 gamma). At --gamma 1 an episodic MDP is solved "
        "as a stochastic shortest path (refused only where V* is infinite or undefined).",
    )
    p.add_argument("env_id", metavar="ENV_ID", help="environment id, e.g. markovrl/GridMaze-v0")
    p.add_argument("--env-kwargs", default=None, metavar="JSON", help="env keyword arguments")
    p.add_argument(
        "--method",
        default="auto",
        choices=METHODS,
        help="planner (default %(default)s: policy-iteration, exact and the fastest in the "
        f"planning benchmark, on models of >= {AUTO_PI_MIN_PAIRS:,} state-action pairs, "
        "value-iteration below; lp = linear-programming, scipy's HiGHS, exact)",
    )
    p.add_argument(
        "--gamma",
        type=float,
        default=0.99,
        help="discount factor in [0, 1] (default %(default)s; 1 solves an episodic MDP as a "
        "stochastic shortest path)",
    )
    p.add_argument("--tol", type=float, default=1e-6, help="accuracy epsilon (default 1e-6)")
    p.add_argument(
        "--max-iter", type=int, default=None, help="cap on sweeps / steps (default: none)"
    )
    p.add_argument(
        "--backend",
        default="auto",
        choices=planning.BACKENDS,
        help="sweep engine (default %(default)s: numba)",
    )
    p.add_argument(
        "--horizon",
        type=int,
        default=None,
        metavar="T",
        help="solve the finite-horizon problem of T steps by backward induction (default: "
        "none, the infinite horizon); V and the arrows shown are those with T steps to go",
    )
    p.add_argument(
        "--criterion",
        default="discounted",
        choices=CRITERIA,
        help="discounted total reward, or the long-run average reward by relative value "
        "iteration (gain and bias; --gamma is then unused) (default %(default)s)",
    )
    p.add_argument(
        "--plot",
        default=None,
        metavar="FILE",
        help="write the change per sweep (log scale) beside V and the greedy arrows to FILE "
        "(.png, .svg or .pdf)",
    )
    add_output_arguments(p)
    p.set_defaults(func=run)


def _solve(mdp: TabularMDP, args: argparse.Namespace) -> PlanningResult:
    method = args.method
    total = float(args.max_iter) if args.max_iter else None
    with progress(total, method, enabled=not args.quiet) as bar:

        def callback(k: int, change: float) -> None:
            bar.advance(1, info=f"change {change:.3g}")

        if method == "evaluate-uniform":
            return planning.policy_evaluation(
                mdp, uniform(mdp.n_states, mdp.n_actions), method="exact", tol=args.tol
            )
        return planning.solve(
            mdp,
            method,
            tol=args.tol,
            max_iter=args.max_iter,
            backend=args.backend,
            callback=callback,
        )


def grid_text(env: Any, actions: np.ndarray | None, values: np.ndarray) -> str | None:
    """``V`` and the arrows of a grid environment as text, or None if it is not a grid."""
    u = getattr(env, "unwrapped", env)
    layout = getattr(u, "layout", None)
    if layout is not None and hasattr(layout, "cells"):
        rows, cols = layout.cells.shape
        if rows > MAX_DRAWN or cols > MAX_DRAWN:
            return None
        from markovrl.envs.layout import render_grid_text

        return render_grid_text(layout, actions=actions, values=values, value_format=".2f")
    desc = getattr(u, "desc", None)
    if desc is not None:  # FrozenLake: S start, F frozen, H hole, G goal
        cells = [[c.decode() if isinstance(c, bytes) else str(c) for c in row] for row in desc]
        return _draw(cells, actions, values, _FROZENLAKE_ARROWS, keep="HG")
    shape = getattr(u, "shape", None)
    if type(u).__name__ == "CliffWalkingEnv" and shape is not None:
        nr, nc = shape
        cells = [["." for _ in range(nc)] for _ in range(nr)]
        cells[nr - 1][0] = "S"
        for c in range(1, nc - 1):
            cells[nr - 1][c] = "C"
        cells[nr - 1][nc - 1] = "G"
        return _draw(cells, actions, values, _CLIFF_ARROWS, keep="CG")
    return None


def _draw(
    cells: list[list[str]],
    actions: np.ndarray | None,
    values: np.ndarray,
    arrows: tuple[str, ...],
    keep: str,
) -> str | None:
    nr, nc = len(cells), len(cells[0])
    if nr * nc != values.shape[0] or nr > MAX_DRAWN or nc > MAX_DRAWN:
        return None
    tokens = []
    for s in range(nr * nc):
        ch = cells[s // nc][s % nc]
        mark = ch if (ch in keep or actions is None) else arrows[int(actions[s])]
        tokens.append(f"{mark} {values[s]:.2f}")
    w = max(len(t) for t in tokens)
    lines = [" ".join(t.rjust(w) for t in tokens[r * nc : (r + 1) * nc]) for r in range(nr)]
    return "\n".join(lines) + "\n"


#: FrozenLake's actions (0 left, 1 down, 2 right, 3 up) in markovrl's order (0 up, 1 down,
#: 2 left, 3 right), which the heat map's arrows use.
_FROZENLAKE_TO_MARKOVRL = np.array([2, 1, 3, 0])


def solution_figure(env: Any, res: PlanningResult) -> Any:
    """The change per sweep (log scale) beside ``V`` as a heat map with the greedy arrows.

    The grid shape comes from markovrl's layouts (bombs ``B``, goals ``G``, walls ``#`` and the
    start marked) or FrozenLake's map (holes ``H``, the goal ``G``, the start ``S``); another
    environment's ``V`` is drawn as bars.
    """
    from markovrl import plots
    from markovrl.cli.plot import grid_labels, grid_shape
    from markovrl.planning.common import stop_threshold

    u = getattr(env, "unwrapped", env)
    shape = grid_shape(env)
    if shape is not None and shape[0] * shape[1] != res.V.size:
        shape = None
    actions: np.ndarray | None = None
    labels: dict[int, str] | None = None
    if getattr(u, "layout", None) is not None:
        actions = res.actions
        labels = grid_labels(env, res.actions)
    elif getattr(u, "desc", None) is not None:  # FrozenLake
        actions = _FROZENLAKE_TO_MARKOVRL[res.actions]
        cells = [c.decode() if isinstance(c, bytes) else str(c) for c in np.ravel(u.desc)]
        labels = {k: c for k, c in enumerate(cells) if c in "HG"}
        labels |= {
            k: "S" + plots.ARROWS_4[int(actions[k])] for k, c in enumerate(cells) if c == "S"
        }
    sweeping = res.method != "policy-iteration"
    fig = plots.residual_and_values(
        res.residuals.tolist(),
        res.V,
        shape,
        actions,
        None,
        threshold=stop_threshold(res.tol, res.gamma) if sweeping and res.gamma > 0 else None,
        labels=labels,
    )
    if not sweeping:
        fig.axes[0].set_xlabel("improvement step")
        fig.axes[0].set_title("change of V^pi per policy-iteration step")
    fig.suptitle(f"{res.method} (gamma {res.gamma:g}, tol {res.tol:g})", fontsize=10)
    return fig


def run(args: argparse.Namespace) -> int:
    check_out_dir(args.out)  # before any planning runs
    check_new_out(args.out, force=args.force, resumable=False)
    if not np.isfinite(args.gamma) or not 0.0 <= args.gamma <= 1.0:
        raise ValidationError(f"--gamma {args.gamma} is outside [0, 1]")
    check_figure_file("--plot", args.plot)
    if args.plot is not None and args.method == "evaluate-uniform":
        raise ValidationError(
            "--plot draws the change per sweep, but --method evaluate-uniform solves exactly "
            "(no sweeps); use value-iteration"
        )
    args.method = ALIASES.get(args.method, args.method)
    chosen = args.method != "auto"
    if args.horizon is not None or args.criterion == "average":
        what = f"--horizon {args.horizon}" if args.horizon is not None else "--criterion average"
        if args.horizon is not None and args.criterion == "average":
            raise ValidationError("--horizon and --criterion average are two different problems")
        if chosen or args.plot is not None or args.out is not None:
            raise ValidationError(
                f"{what} has one method of its own; drop --method, --plot and --out"
            )
        if args.horizon is not None and args.horizon < 1:
            raise ValidationError(f"--horizon {args.horizon} must be a positive number of steps")
        return _run_other(args)
    env = env_from_args(args.env_id, args.env_kwargs)
    try:
        mdp = TabularMDP.from_gymnasium(env, args.gamma)
        if not chosen:
            args.method = _auto_method(mdp, args)
        res = _solve(mdp, args)
    finally:
        env.close()
    greedy = args.method != "evaluate-uniform"
    actions = res.actions if greedy else None
    summary: dict[str, Any] = {
        "env_id": args.env_id,
        "n_states": mdp.n_states,
        "n_actions": mdp.n_actions,
        **res.summary(),
        "method": args.method,
    }
    if args.out is not None:
        _write_run(args, mdp, res, summary)
    if args.plot is not None:
        from markovrl.plots import save_figure

        path = save_figure(solution_figure(env, res), args.plot)
        summary["plot"] = str(path)
        if not args.json and not args.quiet:
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        out = {
            "V": res.V,
            "policy": res.actions if greedy else res.policy,
            **summary,
        }
        print_json(out)
        return 0
    _print_text(env, mdp, res, args, actions)
    return 0


def _auto_method(mdp: TabularMDP, args: argparse.Namespace) -> str:
    """What ``--method auto`` runs on ``mdp`` (see :data:`AUTO_PI_MIN_PAIRS`), said on stderr."""
    if mdp.n_state_actions >= AUTO_PI_MIN_PAIRS and args.plot is None:
        method = "policy-iteration"
        why = (
            f"{mdp.n_state_actions:,} state-action pairs: policy iteration is exact and the "
            "fastest planner here"
        )
    else:
        method = "value-iteration"
        why = f"{mdp.n_state_actions:,} state-action pairs: value iteration's sweeps are instant"
    if not args.json and not args.quiet:
        print(f"method: {method} (auto, {why}; choose one with --method)", file=sys.stderr)
    return method


def _run_other(args: argparse.Namespace) -> int:
    """``--horizon T`` (backward induction) or ``--criterion average`` (relative value iteration)."""
    env = env_from_args(args.env_id, args.env_kwargs)
    try:
        mdp = TabularMDP.from_gymnasium(env, args.gamma)
        if args.horizon is not None:
            fh = planning.backward_induction(mdp, args.horizon)
            values, actions = fh.V[0], fh.actions[0]
            head = (
                f"backward induction on {args.env_id}: {mdp.n_states} states, "
                f"{mdp.n_actions} actions, gamma={mdp.gamma}, horizon T={fh.horizon}"
            )
            line = f"exact after {fh.horizon} backups in {fh.seconds:.3f} s"
            title = f"optimal V with {fh.horizon} steps to go and the first step's policy:"
            summary: dict[str, Any] = {"env_id": args.env_id, **fh.summary()}
            out: dict[str, Any] = {"V": values, "policy": actions, "V_by_stage": fh.V}
        else:
            ar = planning.relative_value_iteration(mdp, tol=args.tol, max_iter=args.max_iter)
            values, actions = ar.bias, ar.actions
            lo, hi = ar.gain_bounds
            head = (
                f"relative value iteration on {args.env_id}: {mdp.n_states} states, "
                f"{mdp.n_actions} actions, average reward, tol={ar.tol:g}"
            )
            line = (
                f"gain {ar.gain:.6g} (within [{lo:.6g}, {hi:.6g}]) after {ar.iterations} sweeps "
                f"in {ar.seconds:.3f} s"
                + ("" if ar.converged else f" NOT converged: --max-iter {ar.iterations} reached")
            )
            title = f"bias h (h[{ar.reference_state}] = 0) and the gain-optimal policy:"
            summary = {"env_id": args.env_id, **ar.summary()}
            out = {"bias": values, "policy": actions}
    finally:
        env.close()
    summary |= {"n_states": mdp.n_states, "n_actions": mdp.n_actions}
    if args.json:
        print_json({**out, **summary})
        return 0
    print(head)
    print(line)
    print(title)
    text = grid_text(env, actions, values)
    if text is not None:
        sys.stdout.write(text)
    else:
        k = min(mdp.n_states, 10)
        print(f"values[:{k}] = {np.array2string(values[:k], precision=3)}")
        print(f"policy[:{k}] = {actions[:k].tolist()}")
    return 0


def _print_text(
    env: Any, mdp: TabularMDP, res: PlanningResult, args: argparse.Namespace, actions: Any
) -> None:
    if args.method == "evaluate-uniform":
        line = f"solved (I - gamma P^pi) V = r^pi exactly in {res.seconds:.3f} s"
    elif not res.converged:
        line = (
            f"NOT converged: --max-iter {res.iterations} reached (last change {res.residual:.3g})"
        )
    elif args.method == "policy-iteration":
        line = f"policy stable after {res.iterations} improvement steps in {res.seconds:.3f} s"
    elif args.method == "linear-programming":
        line = f"solved the linear program of V* exactly (scipy HiGHS) in {res.seconds:.3f} s"
    else:
        line = (
            f"converged after {res.iterations} sweeps in {res.seconds:.3f} s "
            f"(last change {res.residual:.3g}; the greedy policy is tol-optimal)"
        )
    print(
        f"{args.method} on {args.env_id}: {mdp.n_states} states, {mdp.n_actions} actions, "
        f"gamma={res.gamma}, tol={res.tol:g}"
    )
    print(line)
    if args.method == "evaluate-uniform":
        print("V of the uniform random policy:")
    else:
        print("optimal V and the greedy policy:")
    text = grid_text(env, actions, res.V)
    if text is not None:
        sys.stdout.write(text)
    else:
        k = min(mdp.n_states, 10)
        print(f"V[:{k}] = {np.array2string(res.V[:k], precision=3)}")
        if actions is not None:
            print(f"policy[:{k}] = {actions[:k].tolist()}")
        print(f"V ranges over [{res.V.min():.4g}, {res.V.max():.4g}]")
    start = int(np.argmax(mdp.initial))
    print(f"V(start state {start}) = {res.V[start]:.6g}")


def _write_run(
    args: argparse.Namespace, mdp: TabularMDP, res: PlanningResult, summary: dict[str, Any]
) -> None:
    from markovrl.checkpoint import save_checkpoint

    with new_run(
        args.method, args.env_id, out=args.out, force=args.force, tensorboard=False
    ) as run:
        run.write_config(
            {
                "command": "solve",
                "env_id": args.env_id,
                "env_kwargs": args.env_kwargs or "",
                "method": args.method,
                "gamma": args.gamma,
                "tol": args.tol,
                "max_iter": args.max_iter,
                "backend": args.backend,
            }
        )
        for k, change in enumerate(res.residuals, start=1):
            run.log(k, change=float(change))
        save_checkpoint(
            run.path / "checkpoint",
            {"V": res.V, "Q": res.Q, "policy": res.policy, "actions": res.actions},
            summary,
        )
        run.write_summary({**summary, "run_dir": str(run.path)})
    if not args.json and not args.quiet:
        print(f"wrote {run.path}", file=sys.stderr)
