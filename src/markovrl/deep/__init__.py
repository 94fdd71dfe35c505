"""Function approximation (text section 5): DQN, A2C and PPO in JAX (needs the ``deep`` extra).

Nothing here is imported by the core; ``import markovrl.deep.dqn`` pulls in JAX, flax and
optax. The networks live in :mod:`markovrl.deep.networks`, the agents in their own modules.
"""
