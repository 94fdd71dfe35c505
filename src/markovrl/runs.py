"""Run directories, metrics, atomic files and progress bars: where every experiment lands.

One directory per run, ``runs/<algo>-<env>-<YYYYmmdd-HHMMSS>/`` unless ``out`` names
another, holding the resolved ``config.toml``, ``metrics.csv`` (and TensorBoard event
files, :mod:`markovrl.events`), checkpoints and a ``summary.json``. Nothing
outside it is written. Every file is written atomically (a temporary file in the same
folder, fsync, rename), so a killed run never leaves a half-written config or summary.
Signals, budgets and checkpoints are :mod:`markovrl.engine`'s. A run being trained is held
by its process (:meth:`Run.hold`, an advisory lock on the folder's ``.lock``), so a second
``--resume`` or a ``--force`` over it from another terminal is refused instead of
interleaving two runs' checkpoints; the operating system lets the lock go when the process
ends, however it ends.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import tomli_w

from markovrl.errors import CheckpointError, ConfigError, RunInUse
from markovrl.events import EventWriter

__all__ = [
    "LOCK_FILE",
    "TIMING_COLUMNS",
    "VOCABULARY",
    "MetricsLogger",
    "Progress",
    "Run",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "current_umask",
    "each_once",
    "folder_in_use",
    "hold_folder",
    "jsonable",
    "make_folder",
    "progress",
    "read_metrics",
]


# --------------------------------------------------------------------------- atomic files
def current_umask() -> int:
    """The process's umask: files written through a temporary name get the usual mode."""
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp makes it 0600
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON values: numpy scalars and arrays, tuples and paths converted, NaN/inf as None."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None  # type: ignore[assignment]
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if np is not None:
        if isinstance(obj, np.ndarray):
            return jsonable(obj.tolist())
        if isinstance(obj, np.generic):
            return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as JSON (numpy values converted, NaN/inf as null), atomically."""
    return atomic_write_text(path, json.dumps(jsonable(obj), indent=2, sort_keys=False) + "\n")


def to_toml(obj: Mapping[str, Any]) -> str:
    """TOML text for a config mapping (None values are dropped: TOML has no null)."""

    def clean(x: Any) -> Any:
        if isinstance(x, Mapping):
            return {str(k): clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return jsonable(x)

    return tomli_w.dumps(clean(obj))


# --------------------------------------------------------------------------- metrics
VOCABULARY: dict[str, str] = {
    "train/episodes": "episodes ended so far",
    "train/episode_return": "mean return of the episodes that ended since the last row",
    "train/episode_length": "mean length of the episodes that ended since the last row",
    "train/episode_return_100": "mean return of the last 100 episodes",
    "train/epsilon": "the behaviour policy's exploration rate",
    "train/learning_rate": "the optimiser's learning rate",
    "train/mean_q": "mean of max_a Q(s, a)",
    "train/n_updates": "gradient (or table) updates so far",
    "train/loss": "the loss minimised",
    "train/policy_loss": "the policy-gradient term of the loss",
    "train/value_loss": "the value (critic) term of the loss",
    "train/entropy": "the policy's mean entropy",
    "train/approx_kl": "PPO's estimate of KL(old || new)",
    "train/clip_fraction": "PPO's fraction of clipped ratios",
    "train/clip_range": "PPO's clip range epsilon of the ratio",
    "train/gradient_steps": "gradient steps the update took (PPO stops early on the KL)",
    "train/explained_variance": "1 - Var[returns - values] / Var[returns]",
    "eval/mean_return": "mean return of the periodic greedy evaluation",
    "eval/std_return": "standard deviation of that return",
    "truth/q_error_inf": "||Q - Q*||_inf over non-terminal states (exact model)",
    "truth/v_greedy_s0": "the greedy policy's exact value at the start state",
    "truth/v_star_s0": "V*(s0)",
    "truth/greedy_gap": "V*(s0) - V^greedy(s0)",
    "time/steps_per_second": "environment steps per second since the last row (timing)",
}
"""The one vocabulary of metric names, shared by every learner: ``metrics.csv`` columns and
TensorBoard tags alike, so that runs of any two algorithms plot together."""

TIMING_COLUMNS = ("time/steps_per_second",)
"""Columns that measure the machine, not the learning (two identical runs differ there)."""

#: the file in a run folder that the process training it holds (:meth:`Run.hold`)
LOCK_FILE = ".lock"


class MetricsLogger:
    """Append rows of scalars to ``metrics.csv``, and to TensorBoard when available.

    With ``columns`` (an engine run: names from :data:`VOCABULARY`) the header is fixed
    when the run starts and written at once, so even a run shorter than its log interval
    has its ``metrics.csv`` (and TensorBoard event file); a resumed run appends to the
    file under the same header and never rewrites it (a different header is refused).
    Without ``columns`` the header is the union of the keys seen so far, and a new key
    rewrites the file with the widened header. Every row is flushed, so a killed run
    keeps what it logged. ``upto`` (a resumed run: the step its checkpoint holds) drops
    the rows logged past it, by a session killed before its next checkpoint, which the
    resumed run logs again; TensorBoard is told the same (:class:`EventWriter`'s ``start``).
    """

    def __init__(
        self,
        directory: Path,
        tensorboard: bool = True,
        columns: Sequence[str] | None = None,
        upto: int | None = None,
    ) -> None:
        self.path = directory / "metrics.csv"
        self._fields: list[str] = []
        self._rows: list[dict[str, Any]] = []
        self._fh: Any = None
        self._writer: Any = None
        self._tb: Any = None
        self._fixed = columns is not None
        self.rows = 0  # data rows in the file (those of earlier sessions of the run too)
        if tensorboard:
            start = None if columns is None else 0 if upto is None else upto + 1
            self._tb = EventWriter(directory / "tensorboard", start=start)
        if columns is not None:
            self._open_fixed(["step", *columns], upto)

    def _open_fixed(self, fields: list[str], upto: int | None) -> None:
        unknown = [c for c in fields[1:] if c not in VOCABULARY]
        if unknown:
            raise ValueError(f"metric names outside the vocabulary: {', '.join(unknown)}")
        self._fields = fields
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="", encoding="utf-8") as fh:
                header = next(csv.reader(fh), [])
            if header != fields:
                raise CheckpointError(
                    f"{self.path} has the columns {', '.join(header)}; this run logs "
                    f"{', '.join(fields)}: it was written by another markovrl version or run"
                )
            text = self.path.read_text(encoding="utf-8")
            kept = _rows_upto(text, upto)
            if kept != text:  # a last row cut short, or rows past the checkpoint
                text = kept
                atomic_write_text(self.path, text)
            self.rows = max(0, text.count("\n") - 1)
            self._fh = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115
            self._writer = csv.DictWriter(self._fh, fieldnames=fields, restval="")
        else:
            self._fh = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
            self._writer = csv.DictWriter(self._fh, fieldnames=fields, restval="")
            self._writer.writeheader()
        self._fh.flush()
        if self._tb is not None:
            self._tb.flush()

    def log(self, step: int, **values: Any) -> None:
        row: dict[str, Any] = {"step": int(step)}
        for k, v in values.items():
            row[k] = jsonable(v)
        if self._fixed:
            extra = [k for k in row if k not in self._fields]
            if extra:
                raise ValueError(
                    f"metric {extra[0]!r} is not one of this run's columns ({', '.join(self._fields)})"
                )
            self._writer.writerow(row)
            self.rows += 1
        else:
            self._rows.append(row)
            self.rows = len(self._rows)
            new = [k for k in row if k not in self._fields]
            if new or self._fh is None:
                self._fields.extend(new)
                self._reopen()
            else:
                self._writer.writerow(row)
        self._fh.flush()
        if self._tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, int | float) and not isinstance(v, bool):
                    self._tb.add_scalar(k, v, global_step=int(step))
            self._tb.flush()

    def _reopen(self) -> None:
        if self._fh is not None:
            self._fh.close()
        self._fh = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.DictWriter(self._fh, fieldnames=self._fields, restval="")
        self._writer.writeheader()
        for r in self._rows:
            self._writer.writerow(r)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _rows_upto(text: str, upto: int | None) -> str:
    """``metrics.csv``'s text without a last row cut short by a killed writer and, with
    ``upto``, without the rows whose step is past it (the header and the rows kept are
    left byte for byte). A file of the header alone, cut before its newline, keeps it."""
    text = text[: text.rfind("\n") + 1] or text + "\n"
    if upto is None:
        return text
    lines = text.splitlines(keepends=True)
    keep = [lines[0]]
    for line in lines[1:]:
        head = line.split(",", 1)[0]
        if not (head.lstrip("-").isdigit() and int(head) > upto):
            keep.append(line)
    return "".join(keep)


def read_metrics(path: str | os.PathLike[str]) -> list[dict[str, float | str]]:
    """Read ``metrics.csv`` (or the run directory holding it); a half-written last line is dropped."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.csv"
    if not p.exists():
        raise CheckpointError(f"{p.parent} has no metrics.csv (is it a markovrl run directory?)")
    rows: list[dict[str, float | str]] = []
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CheckpointError(
            f"{p} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})"
        ) from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # a last line cut short by a killed writer
    import io

    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        fields = reader.fieldnames or []
        for raw in reader:
            if None in raw or any(raw.get(f) is None for f in fields):
                continue  # a row cut short by a killed writer
            row: dict[str, float | str] = {}
            for k, v in raw.items():
                try:
                    row[k] = float(v) if v not in ("", None) else math.nan
                except ValueError:
                    row[k] = v
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- run directory
def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "run"


def make_folder(path: Path, what: str = "run folder") -> None:
    """Create the folder ``path`` (and its parents) that a command writes to; where it
    cannot be made, one error naming ``what`` it is, the path and the reason. A folder
    that is, or lies inside, a checkpoint is refused: the checkpoint's next save would
    refuse to replace it (:func:`markovrl.checkpoint.checkpoint_holding`)."""
    from markovrl.checkpoint import check_outside_checkpoints

    check_outside_checkpoints(path, f"the {what} {path}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"cannot create the {what} {path}: a file is in the way") from None
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"cannot create the {what} {path}: {reason}") from None


class Run:
    """A run directory: config, metrics, checkpoints, figures and summary in one place."""

    def __init__(self, path: Path, tensorboard: bool = True) -> None:
        self.path = path
        make_folder(self.path)
        self._tensorboard = tensorboard
        self._metrics: MetricsLogger | None = None
        self._lock: IO[bytes] | None = None

    def hold(self) -> None:
        """Take the folder for this process until :meth:`close` (see the module's note).

        Raises:
            RunInUse: another process holds it.
        """
        if self._lock is None:
            self._lock = hold_folder(self.path)

    @classmethod
    def create(
        cls,
        algo: str,
        env_id: str,
        out: str | os.PathLike[str] | None = None,
        base: str | os.PathLike[str] = "runs",
        tensorboard: bool = True,
    ) -> Run:
        """Make ``out`` or a fresh ``<base>/<algo>-<env>-<YYYYmmdd-HHMMSS>`` directory."""
        if out is not None:
            return cls(Path(out), tensorboard=tensorboard)
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        root = Path(base) / f"{_slug(algo)}-{_slug(env_id)}-{stamp}"
        path, k = root, 1
        while path.exists():
            k += 1
            path = root.with_name(f"{root.name}-{k}")
        return cls(path, tensorboard=tensorboard)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Run:
        """Open an existing run directory (it must hold a config.toml)."""
        p = Path(path)
        if not (p / "config.toml").exists():
            raise CheckpointError(f"{p} is not a markovrl run directory (no config.toml)")
        run = cls(p)
        return run

    @property
    def metrics(self) -> MetricsLogger:
        if self._metrics is None:
            self._metrics = MetricsLogger(self.path, tensorboard=self._tensorboard)
        return self._metrics

    def start_metrics(self, columns: Sequence[str], upto: int | None = None) -> MetricsLogger:
        """Open ``metrics.csv`` with these fixed columns and TensorBoard: appending on
        resume, past the rows after ``upto`` (the step of the checkpoint resumed from)."""
        if self._metrics is not None:
            self._metrics.close()
        self._metrics = MetricsLogger(
            self.path, tensorboard=self._tensorboard, columns=columns, upto=upto
        )
        return self._metrics

    def log(self, step: int, **values: Any) -> None:
        self.metrics.log(step, **values)

    def write_config(self, config: Mapping[str, Any]) -> Path:
        return atomic_write_text(self.path / "config.toml", to_toml(config))

    def read_config(self) -> dict[str, Any]:
        import tomllib

        p = self.path / "config.toml"
        try:
            return tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise CheckpointError(f"{self.path} has no config.toml") from None
        except tomllib.TOMLDecodeError as exc:
            raise CheckpointError(f"{p} is not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:
            raise CheckpointError(
                f"{p} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})"
            ) from None

    def planning_method(self) -> str | None:
        """The method of a ``markovrl solve`` folder (``value-iteration``, ...), which holds a
        planner's exact answer, not a training run; None for any other folder, or one whose
        config cannot be read."""
        try:
            conf = self.read_config()
        except CheckpointError:
            return None
        if conf.get("command") != "solve":
            return None
        return str(conf.get("method", "planning"))

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        return atomic_write_json(self.path / "summary.json", summary)

    def read_summary(self) -> dict[str, Any]:
        p = self.path / "summary.json"
        if not p.exists():
            return {}
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise CheckpointError(f"{p} is not a JSON summary: {exc}") from None
        if not isinstance(data, dict):
            raise CheckpointError(f"{p} is not a JSON object")
        return data

    def close(self) -> None:
        if self._metrics is not None:
            self._metrics.close()
            self._metrics = None
        if self._lock is not None:
            self._lock.close()  # lets the folder go
            self._lock = None

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def each_once(paths: Sequence[Path]) -> list[Path]:
    """``paths`` with each run folder once, in order: one named twice (``runs/cp10
    runs/cp10/seed-3``, two globs that overlap) would weigh twice in every statistic and
    band, so the repeats are dropped, with a warning."""
    import warnings

    seen: dict[Path, Path] = {}
    for p in paths:
        seen.setdefault(p.resolve(), p)
    if len(seen) < len(paths):
        warnings.warn(
            f"{len(paths) - len(seen)} of the runs named were named already; each run is "
            "counted once",
            UserWarning,
            stacklevel=2,
        )
    return list(seen.values())


def hold_folder(path: Path) -> IO[bytes] | None:
    """Hold the folder ``path`` for this process until the returned file is closed: an
    advisory ``flock`` on ``path/.lock``, which holds this process's id (None where the
    platform has no ``flock``).

    Raises:
        RunInUse: another process holds it (the message names its pid).
    """
    held = _lock(path, write_pid=True)
    if isinstance(held, str):
        raise RunInUse(held)
    return held


def folder_in_use(path: str | os.PathLike[str]) -> str | None:
    """Why the folder ``path`` may not be touched now (another process holds it), or None."""
    held = _lock(Path(path), write_pid=False)
    if isinstance(held, str):
        return held
    if held is not None:
        held.close()
    return None


def _lock(path: Path, write_pid: bool) -> IO[bytes] | str | None:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        return None
    if not path.is_dir():
        return None
    lock = path / LOCK_FILE
    if lock.is_symlink():  # its pid would be written wherever the link points
        raise CheckpointError(
            f"{lock} is a symbolic link (to {os.readlink(lock)}); markovrl writes in a "
            "folder's own files only: remove the link"
        )
    try:  # (O_NOFOLLOW: a link made since the check is not followed either)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o666)
    except OSError:  # a folder this process may not write in: nothing to hold it with
        return None
    fh = os.fdopen(fd, "a+b")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        pid = fh.read(20).decode("ascii", "replace").strip()
        fh.close()
        who = f" (pid {pid})" if pid.isdigit() else ""
        return (
            f"{path} is in use by another markovrl process{who}; let it end or stop it "
            "(Ctrl-C) first"
        )
    if write_pid:
        fh.truncate(0)
        fh.write(str(os.getpid()).encode())
        fh.flush()
    return fh


# --------------------------------------------------------------------------- progress
class Progress:
    """A rich progress bar that is silent when disabled or when stdout is not a terminal."""

    def __init__(self, total: float | None, description: str, enabled: bool = True) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self._bar: Any = None
        self._task: Any = None
        self.total = total
        self.description = description
        self.completed: float = 0.0  # kept when disabled too; never past ``total``
        self.info = ""

    def __enter__(self) -> Progress:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                transient=False,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.description, total=self.total, info="")
        return self

    def advance(self, n: float = 1, info: str | None = None) -> None:
        self.update(self.completed + n, info)

    def update(self, completed: float, info: str | None = None) -> None:
        """Show ``completed`` (capped at ``total``: a rollout may end past the budget)."""
        if self.total is not None:
            completed = min(completed, self.total)
        self.completed = completed
        if info is not None:
            self.info = info
        if self._bar is not None:
            kw: dict[str, Any] = {"completed": completed}
            if info is not None:
                kw["info"] = info
            self._bar.update(self._task, **kw)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
            self._bar = None


@contextlib.contextmanager
def progress(total: float | None, description: str, enabled: bool = True) -> Iterator[Progress]:
    """``with progress(n, "episodes", enabled=not quiet) as bar: bar.advance()``."""
    bar = Progress(total, description, enabled)
    with bar:
        yield bar
