"""What the patch convolution buys: one DQN update with ``fast=True`` against ``fast=False``.

``fast=True`` evaluates the MinAtar CNN's ``Q(s, . ; theta)`` by
:func:`markovrl.deep.networks.q_forward`, its convolution as one product of its 3x3 patches
(:func:`~markovrl.deep.networks.patch_conv`); ``fast=False`` goes through the flax module
(``nn.Conv``). With ``--preset minatar`` on ``markovrl/MinAtar-Breakout-v0``, the same
minibatch from the same filled replay memory goes through each agent's compiled training
phase (one update); milliseconds per update, alternating, one XLA thread. The two updates'
parameters are checked equal to float32 tolerance first. (The Nature CNN's strided
convolutions were measured the same way and gained nothing, so they stay ``nn.Conv``.)

    .venv/bin/python -m benchmarks.patch_conv [--rounds 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from typing import Any

import numpy as np

from benchmarks._common import machine, md_table, ratio_median, set_threads, summary, write_results

NAME = "patch_conv"
CALLS = 20


def _agents() -> tuple[Any, Any]:
    """A ``fast=True`` and a ``fast=False`` agent at ``--preset minatar``, replay filled."""
    from markovrl.deep.dqn import DQN
    from markovrl.envs.make import make_env
    from markovrl.training import resolve

    env_id = "markovrl/MinAtar-Breakout-v0"
    cfg = resolve("dqn", env_id, preset="minatar", steps=10_000).config
    cfg = dataclasses.replace(cfg, learning_starts=500, seed=0)
    fast, plain = (DQN(make_env(env_id), dataclasses.replace(cfg, fast=f)) for f in (True, False))
    for a in (fast, plain):
        a.learn(cfg.learning_starts + 1)  # the replay memory filled, nothing learned yet
    return fast, plain


def update_pair() -> tuple[Any, Any]:
    import jax
    import jax.numpy as jnp

    from markovrl.deep.dqn_update import train_phase

    fast, plain = _agents()
    batch = fast.buffer.sample(fast.rng, fast.config.batch_size, n_batches=1)
    state = (fast.params, fast.target_params, fast.opt_state, jnp.asarray(0, jnp.int32))
    calls = {"fast": train_phase(fast), "plain": train_phase(plain)}
    outs = {k: jax.block_until_ready(f(state, batch, None)) for k, f in calls.items()}
    for a, b in zip(jax.tree.leaves(outs["fast"][0][0]), jax.tree.leaves(outs["plain"][0][0]),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-3, atol=2e-5)

    def timed(fn: Any) -> float:
        t0 = time.perf_counter()
        for _ in range(CALLS):
            jax.block_until_ready(fn(state, batch, None))
        return (time.perf_counter() - t0) / CALLS * 1e3

    return (lambda: timed(calls["plain"])), (lambda: timed(calls["fast"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    set_threads(1)
    label = "MinAtar CNN (16x3x3/1, 128)"
    plain, fast = update_pair()
    xs, ys = [], []
    for _ in range(args.rounds):
        xs.append(plain())
        ys.append(fast())
    res = {"minatar": {"plain_ms": summary(xs), "fast_ms": summary(ys),
                       "fast_over_plain": ratio_median(ys, xs)}}  # fmt: skip
    rows = [[label, f"{summary(xs)['median']:.2f}", f"{summary(ys)['median']:.2f}",
             f"{ratio_median(ys, xs):.2f}"]]  # fmt: skip
    head = ["network", "nn.Conv (fast=False), ms", "patch_conv (fast=True), ms", "fast / plain"]
    text = md_table(head, rows) + (
        f"\n\nOne DQN update (batch 32: the loss on Q(s, a; theta) and the target network's "
        f"Q(s', .), the gradient, the optimiser's step) through each agent's compiled "
        f"training phase, the same minibatch, {CALLS} calls per round, median of "
        f"{args.rounds} alternating rounds, one XLA thread; the updated parameters checked "
        f"equal to float32 tolerance first.\n"
    )
    data = {"benchmark": NAME, "settings": {"rounds": args.rounds, "calls": CALLS, "threads": 1},
            "cases": res, "load_average": os.getloadavg(),
            "machine": machine(["jax", "flax", "optax"])}  # fmt: skip
    write_results(NAME, data, text)
    print(text)


if __name__ == "__main__":
    main()
