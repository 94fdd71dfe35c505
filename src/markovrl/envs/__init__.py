"""markovrl's Gymnasium environments (placeholder until the environments land)."""

from __future__ import annotations


def register_envs() -> None:
    """Register markovrl's environments with Gymnasium (idempotent)."""
