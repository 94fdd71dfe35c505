"""The speed work, behind one switch, each trick tested equal to the reference path.

The reference algorithms (:mod:`markovrl.deep.dqn` and its peers) are written to be read:
a Python loop over env steps around jitted updates. This package holds the same
algorithms arranged for speed, where the environment allows it; today
:mod:`markovrl.deep.fast.minatar_scan`, DQN (Mnih et al. 2015) on the JAX-native MinAtar
Breakout (:mod:`markovrl.envs.minatar_jax`) with acting, env step, replay and update in
one compiled ``lax.scan``. Each is tested against the facts the reference path is tested
on (the env's own dynamics, the replay's contents, the DQN target).
"""

from __future__ import annotations
