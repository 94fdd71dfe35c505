"""Grid layouts for the text's robot maze (section 4.3) and its 1000x1000 extension (section 5).

A :class:`GridLayout` is the map of a grid world: an ``(H, W)`` array of cell codes read
from (and written back to) an ASCII map such as the text's maze::

    S . . . .
    . B . B .
    . . . . .
    . B . . B
    . . B . G

``S`` is the start, ``.`` a free cell, ``B`` a bomb, ``G`` a goal and ``#`` a wall. States
are numbered row-major, ``state = W * row + col``, so the text's maze has states 0..24 with
the start 0 at (0, 0) and the goal 24 at (4, 4). Layouts can also be generated from a
seed, with bombs and walls at given densities and the goal always reachable from the
start. :func:`render_grid_text` draws a layout as text, optionally with a policy as arrows
and a value function, which is how the planning tools print ``V`` and the greedy policy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from markovrl.errors import ValidationError

__all__ = [
    "ARROWS",
    "BOMB",
    "FREE",
    "GOAL",
    "MAZE_TEXT",
    "MOVES_4",
    "MOVES_8",
    "START",
    "WALL",
    "GridLayout",
    "render_grid_text",
]

FREE, START, WALL, BOMB, GOAL = 0, 1, 2, 3, 4
_CHARS = {".": FREE, "S": START, "#": WALL, "B": BOMB, "G": GOAL}
_CODE_CHAR = {v: k for k, v in _CHARS.items()}

#: The text's 5x5 robot maze (section 4.3): start 0, bombs 6, 8, 16, 19, 22, goal 24.
MAZE_TEXT = """\
S . . . .
. B . B .
. . . . .
. B . . B
. . B . G
"""

#: Row and column change of each action, in action order. 4 moves: 0 up, 1 down,
#: 2 left, 3 right. 8 moves add 4 up-right, 5 down-right, 6 down-left, 7 up-left.
MOVES_4: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))
MOVES_8: tuple[tuple[int, int], ...] = (*MOVES_4, (-1, 1), (1, 1), (1, -1), (-1, -1))
#: The arrow drawn for each action, in the same order.
ARROWS: tuple[str, ...] = ("↑", "↓", "←", "→", "↗", "↘", "↙", "↖")


@dataclass(frozen=True, eq=False)
class GridLayout:
    """The map of a grid world: ``cells[row, col]`` holds FREE, START, WALL, BOMB or GOAL.

    Exactly one start and at least one goal; at least 2 rows and 2 columns.

    Example:
        >>> lay = GridLayout.from_ascii(MAZE_TEXT)
        >>> lay.shape, lay.start, lay.bombs.tolist(), lay.goals.tolist()
        ((5, 5), 0, [6, 8, 16, 19, 22], [24])
        >>> GridLayout.from_ascii(lay.to_ascii()) == lay
        True
    """

    cells: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.cells)
        if c.ndim != 2:
            raise ValidationError(f"layout must be a 2-D grid of cells; got shape {c.shape}")
        if c.shape[0] < 2 or c.shape[1] < 2:
            raise ValidationError(
                f"layout must have at least 2 rows and 2 columns; got {c.shape[0]}x{c.shape[1]}"
            )
        if c.size and (c.min() < FREE or c.max() > GOAL):
            raise ValidationError("layout cells must be FREE, START, WALL, BOMB or GOAL codes")
        n_start = int(np.count_nonzero(c == START))
        if n_start != 1:
            raise ValidationError(f"layout needs exactly one start cell 'S'; found {n_start}")
        if not np.any(c == GOAL):
            raise ValidationError("layout needs at least one goal cell 'G'; found none")
        object.__setattr__(self, "cells", np.ascontiguousarray(c, dtype=np.uint8))

    # ------------------------------------------------------------------ views
    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.cells.shape[0]), int(self.cells.shape[1]))

    @property
    def rows(self) -> int:
        return int(self.cells.shape[0])

    @property
    def cols(self) -> int:
        return int(self.cells.shape[1])

    @property
    def n_states(self) -> int:
        return int(self.cells.size)

    @property
    def start(self) -> int:
        """The start state (row-major index of the 'S' cell)."""
        return int(np.flatnonzero(self.cells.ravel() == START)[0])

    @property
    def goals(self) -> np.ndarray:
        return np.flatnonzero(self.cells.ravel() == GOAL)

    @property
    def bombs(self) -> np.ndarray:
        return np.flatnonzero(self.cells.ravel() == BOMB)

    @property
    def walls(self) -> np.ndarray:
        return np.flatnonzero(self.cells.ravel() == WALL)

    @property
    def terminal(self) -> np.ndarray:
        """Boolean mask of the terminal states: bombs and goals."""
        flat = self.cells.ravel()
        mask: np.ndarray = (flat == BOMB) | (flat == GOAL)
        return mask

    def state(self, row: int, col: int) -> int:
        """The state index of cell ``(row, col)``: ``W * row + col``."""
        return int(row) * self.cols + int(col)

    def coords(self, state: int) -> tuple[int, int]:
        """The cell ``(row, col)`` of a state index."""
        r, c = divmod(int(state), self.cols)
        return r, c

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GridLayout) and np.array_equal(self.cells, other.cells)

    def __hash__(self) -> int:
        return hash((self.shape, self.cells.tobytes()))

    def __repr__(self) -> str:
        return (
            f"GridLayout({self.rows}x{self.cols}, start={self.start}, "
            f"goals={self.goals.size}, bombs={self.bombs.size}, walls={self.walls.size})"
        )

    # ------------------------------------------------------------------ ASCII
    @classmethod
    def from_ascii(cls, text: str | Sequence[str]) -> GridLayout:
        """Read a map of ``S . B G #`` characters, one row per line (spaces optional).

        ``text`` is one string with a row per line, or a list of row strings.
        """
        lines = text.splitlines() if isinstance(text, str) else [str(x) for x in text]
        rows = ["".join(line.split()) for line in lines]
        rows = [r for r in rows if r]
        if not rows:
            raise ValidationError("layout map is empty; expected rows of 'S . B G #'")
        width = len(rows[0])
        for i, r in enumerate(rows):
            if len(r) != width:
                raise ValidationError(
                    f"layout map is ragged: row {i} has {len(r)} cells but row 0 has {width}; "
                    "every row must have the same number of cells"
                )
            bad = sorted(set(r) - set(_CHARS))
            if bad:
                raise ValidationError(
                    f"layout map row {i} has unknown cell {bad[0]!r}; allowed are "
                    "S (start), . (free), B (bomb), G (goal), # (wall)"
                )
        lut = np.zeros(128, dtype=np.uint8)
        for ch, code in _CHARS.items():
            lut[ord(ch)] = code
        raw = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8)
        return cls(lut[raw].reshape(len(rows), width))

    def to_ascii(self) -> str:
        """The map as text, cells separated by spaces, one row per line (ends with a newline)."""
        chars = np.array([_CODE_CHAR[i] for i in range(5)])
        grid = chars[self.cells]
        return "".join(" ".join(row) + "\n" for row in grid)

    # ------------------------------------------------------------------ generated
    @classmethod
    def generate(
        cls,
        size: int | Sequence[int],
        bomb_density: float = 0.1,
        wall_density: float = 0.1,
        seed: int = 0,
    ) -> GridLayout:
        """A random ``rows x cols`` layout: start (0, 0), goal at the opposite corner.

        A random monotone path (right and down steps) from the start to the goal is kept
        free, so the goal is reachable with 4 or 8 moves; every other cell is a wall with
        probability ``wall_density`` and a bomb with probability ``bomb_density``.
        Vectorised: a 1000x1000 layout takes milliseconds.
        """
        rows, cols = _check_size(size)
        bd = _check_density("bomb_density", bomb_density)
        wd = _check_density("wall_density", wall_density)
        if bd + wd > 1.0:
            raise ValidationError(f"bomb_density + wall_density must be at most 1; got {bd} + {wd}")
        rng = np.random.default_rng(seed)
        steps = np.zeros(rows + cols - 2, dtype=np.int64)
        steps[: rows - 1] = 1  # 1: a step down, 0: a step right
        steps = rng.permutation(steps)
        r = np.concatenate([[0], np.cumsum(steps)])
        c = np.concatenate([[0], np.cumsum(1 - steps)])
        u = rng.random((rows, cols))
        cells = np.full((rows, cols), FREE, dtype=np.uint8)
        cells[u < wd] = WALL
        cells[(u >= wd) & (u < wd + bd)] = BOMB
        cells[r, c] = FREE
        cells[0, 0] = START
        cells[rows - 1, cols - 1] = GOAL
        return cls(cells)


def _check_size(size: Any) -> tuple[int, int]:
    if isinstance(size, (int, np.integer)) and not isinstance(size, bool):
        rows = cols = int(size)
    elif (
        isinstance(size, (tuple, list))
        and len(size) == 2
        and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in size)
    ):
        rows, cols = int(size[0]), int(size[1])
    else:
        raise ValidationError(
            f"size must be an integer >= 2 or a pair (rows, cols) of them; got {size!r}"
        )
    if rows < 2 or cols < 2:
        raise ValidationError(f"size must be at least 2 (a 2x2 grid); got {size!r}")
    return rows, cols


def _check_density(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name} must be a number in [0, 1]; got {value!r}") from None
    if not np.isfinite(v) or v < 0.0 or v > 1.0:
        raise ValidationError(f"{name} must be in [0, 1]; got {value!r}")
    return v


def render_grid_text(
    layout: GridLayout | str | Sequence[str],
    actions: Any = None,
    values: Any = None,
    agent: int | None = None,
    value_format: str = ".1f",
) -> str:
    """Draw a layout as text, with an optional policy (arrows) and value function.

    Args:
        layout: a :class:`GridLayout` or an ASCII map.
        actions: the action of each state, shape ``(S,)`` (0 up, 1 down, 2 left, 3 right,
            4 up-right, 5 down-right, 6 down-left, 7 up-left), or a policy ``pi[s, a]`` of
            shape ``(S, A)`` or Q-values ``(S, A)``, drawn by its argmax. Free cells and the
            start show the arrow; bombs ``B``, goals ``G`` and walls ``#`` keep their letter.
        values: ``V(s)``, shape ``(S,)``, printed after the arrow (terminal cells too).
        agent: a state to mark with ``@``.
        value_format: format spec of each value.

    Example:
        >>> print(render_grid_text("S . G\\n. # B", actions=[3, 3, 0, 0, 0, 0]), end="")
        → → G
        ↑ # B
    """
    lay = layout if isinstance(layout, GridLayout) else GridLayout.from_ascii(layout)
    S = lay.n_states
    flat = lay.cells.ravel()
    acts: np.ndarray | None = None
    if actions is not None:
        a = np.asarray(actions)
        if a.ndim == 2 and a.shape[0] == S:
            acts = np.asarray(a.argmax(axis=1), dtype=np.int64)
        elif a.shape == (S,):
            acts = a.astype(np.int64)
        else:
            raise ValidationError(f"actions must have shape (S,) = ({S},) or (S, A); got {a.shape}")
        if acts.size and (acts.min() < 0 or acts.max() >= len(ARROWS)):
            raise ValidationError(f"actions must be in 0..{len(ARROWS) - 1}")
    vals: np.ndarray | None = None
    if values is not None:
        vals = np.asarray(values, dtype=np.float64).ravel()
        if vals.shape != (S,):
            raise ValidationError(f"values must have shape (S,) = ({S},); got {vals.shape}")
    tokens: list[str] = []
    for s in range(S):
        code = int(flat[s])
        if agent is not None and s == agent:
            tok = "@"
        elif code in (FREE, START) and acts is not None:
            tok = ARROWS[int(acts[s])]
        else:
            tok = _CODE_CHAR[code]
        if vals is not None and code != WALL:
            tok = f"{tok} {format(float(vals[s]), value_format)}"
        tokens.append(tok)
    width = max(len(t) for t in tokens)
    lines = []
    for r in range(lay.rows):
        row = tokens[r * lay.cols : (r + 1) * lay.cols]
        lines.append(" ".join(t.rjust(width) if vals is not None else t.ljust(width) for t in row))
    return "".join(line.rstrip() + "\n" for line in lines)
