"""Help text for a terminal: a module docstring's reST markup turned into plain text.

The subcommands use their module docstrings as ``--help`` descriptions; those are
written in reST for the API docs. :func:`plain_text` drops the double backticks and the
roles (``:class:`~markovrl.tabular.QLearning``` reads ``QLearning``, as Sphinx shows it).
"""

from __future__ import annotations

import re

__all__ = ["plain_text"]

_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(doc: str | None) -> str:
    """``doc`` without reST literals and roles.

    >>> plain_text("the :class:`~markovrl.tabular.QLearning` update ``y = r + gamma Q``")
    'the QLearning update y = r + gamma Q'
    """

    def role(m: re.Match[str]) -> str:
        target = m.group(2)
        return target.rsplit(".", 1)[-1] if m.group(1) else target

    return _LITERAL.sub(r"\1", _ROLE.sub(role, doc or ""))
