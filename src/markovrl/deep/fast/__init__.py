"""The speed work, behind one switch, each trick tested equal to the reference path.

The algorithm files (:mod:`markovrl.deep.dqn` and its peers) are written to be read in
the text's order: a Python loop over env steps around jitted updates. What makes them
fast on XLA:CPU and a small host lives here, used when the agent's config has
``fast=True`` (the default): :mod:`.dqn` (DQN's greedy action on the host, a training
phase's targets ``Q(s', . ; theta^-)`` at once), :mod:`.actor_critic` (separate torsos
as one block-diagonal MLP), :mod:`.host` (the networks' forward pass in numpy, for
acting) and :mod:`.evaluation` (a greedy evaluation's CartPole episodes played in lockstep).
With ``fast=False`` the agents run the plain path, and each trick is tested
against it on fixed inputs. :mod:`.minatar_scan` holds DQN (Mnih et al. 2015) on the
JAX-native MinAtar Breakout (:mod:`markovrl.envs.minatar_jax`) with acting, env step,
replay and update in one compiled ``lax.scan``, tested against the facts the reference
path is tested on (the env's own dynamics, the replay's contents, the DQN target).
"""

from __future__ import annotations
