"""The errors markovrl raises for bad input.

Every user-facing mistake (a transition matrix whose row does not sum to 1, a gamma
outside [0, 1], an environment whose action space an algorithm cannot handle) raises one
of these. Each is a subclass of the built-in ``ValueError`` or ``TypeError`` so ordinary
``except ValueError`` code keeps working, and each message names the offending thing.
The command-line tool turns any :class:`MarkovRLError` into a single ``error: ...`` line
and exit status 2.
"""

from __future__ import annotations


class MarkovRLError(Exception):
    """Base class of every error markovrl raises on purpose for bad input."""


class ValidationError(MarkovRLError, ValueError):
    """A value is outside what the mathematics allows (a probability row, gamma, a shape)."""


class InvalidTransitionMatrix(ValidationError):
    """A transition matrix is not square, finite, non-negative, or row-stochastic."""


class ChainFileError(InvalidTransitionMatrix):
    """A chain file cannot be read: not a regular UTF-8 file, too large, or a cell, row or
    key that does not hold what a chain file holds."""


class InvalidMDP(ValidationError):
    """An MDP's P, R, gamma or terminal states do not fit together."""


class InvalidPolicy(ValidationError):
    """A policy array pi[s, a] has the wrong shape or rows that are not distributions."""


class ConfigError(ValidationError):
    """A configuration key, value, preset or file is wrong."""


class EnvironmentMismatch(MarkovRLError, TypeError):
    """An environment's spaces do not fit the algorithm (e.g. DQN on a Box action space)."""


class NoModelError(MarkovRLError, TypeError):
    """An environment has no exact model, but the operation (planning) needs one."""


class ConvergenceError(MarkovRLError, RuntimeError):
    """An iterative method cannot converge (for example gamma = 1 with a non-terminating policy)."""


class IllConditioned(ConvergenceError):
    """A numerical result failed its accuracy check (a residual) on an ill-conditioned problem."""


class CheckpointError(MarkovRLError, ValueError):
    """A checkpoint or run directory is missing, truncated, corrupted or of the wrong kind."""


class RunInUse(CheckpointError):
    """A run or sweep folder is held by another process that is training in it."""


class TrainingDiverged(MarkovRLError, RuntimeError):
    """A loss became NaN or infinite during training."""
