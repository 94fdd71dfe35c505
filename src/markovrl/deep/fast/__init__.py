"""The speed work, behind one switch, each trick tested equal to the reference path.

The algorithm files (:mod:`markovrl.deep.dqn` and its peers) are written to be read in
the text's order. What makes them fast on XLA:CPU and a small host lives here, used
only when the agent's config has ``fast=True`` (the default): :mod:`.dqn` holds DQN's
greedy action computed on the host and its targets ``Q(s', . ; theta^-)`` computed for a
whole training phase at once. With ``fast=False`` the agent runs the plain path, and
each trick is tested against it on fixed inputs.
"""

from __future__ import annotations
