"""Where a sweep's trials run: a local process pool by default, or a Ray cluster.

The reference text's algorithms (tabular Q-learning, DQN) are single learners; what scales
first is running many of them, one per seed and setting. :class:`LocalBackend` is a
``ProcessPoolExecutor`` over spawned processes (safe with JAX and numba, which must not be
forked once started), sized to the machine. :class:`RayBackend` sends each trial to a Ray
task: it joins an existing cluster (``address="auto"`` or ``"HOST:PORT"``) or starts a
local Ray instance. Ray is the optional ``distributed`` extra. An address that does not
answer, or answers but is no Ray GCS, is refused within seconds (an HTTP/2 check and one
gRPC call with short timeouts before ``ray.init``), never a hang. A pool worker ends
itself once its driver is gone, even after a ``kill -9``. Both backends hand back :class:`concurrent.futures.Future` objects, so
:func:`markovrl.sweep.execute` drives them alike. The next step, Ape-X style distributed
DQN actors feeding one learner through a replay actor, is sketched in ``docs/scaling.md``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from markovrl.errors import ConfigError
from markovrl.sweep import guarded_call

__all__ = [
    "INSTALL_HINT",
    "LocalBackend",
    "RayBackend",
    "check_address",
    "import_ray",
    "make_backend",
]

INSTALL_HINT = "pip install 'markovrl[distributed]'"
CONNECT_TIMEOUT_S = 2.0  # each of the two checks of a Ray address (HTTP/2, then the GCS)
STOP_GRACE_S = 30.0
"""How long a stopped sweep waits for its running trials to checkpoint and end (the stop
signal, SIGTERM on the local pool and SIGINT through Ray, reaches a trial's run engine,
which stops within about a second and saves its state)."""


def default_workers() -> int:
    """One worker per CPU this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_init(driver: int) -> None:
    # Ctrl-C goes to the whole process group; only the driver handles it (and saves state).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with, args=(driver,), daemon=True).start()


def _exit_with(driver: int, every: float = 0.5) -> None:
    """End this worker once the driver ``driver`` is gone (killed, even with SIGKILL)."""
    while os.getppid() == driver:
        time.sleep(every)
    os._exit(1)


class LocalBackend:
    """A pool of ``workers`` spawned processes on this machine."""

    name = "local"
    gather = False

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or default_workers())
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1; got {workers}")
        self._pool = self._new_pool()
        self._running: set[Future[Any]] = set()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )

    def submit(
        self, fn: Callable[[dict[str, Any]], dict[str, Any]], trial: dict[str, Any]
    ) -> Future[Any]:
        fut = self._pool.submit(guarded_call, fn, trial)
        self._running = {f for f in self._running if not f.done()} | {fut}
        return fut

    def restart(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()
        self._running = set()

    def _signal_workers(self) -> None:
        for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.terminate()

    def close(self, cancel: bool = False, grace: float = STOP_GRACE_S) -> None:
        """Shut the pool down; with ``cancel``, stop the running trials now: each worker
        gets SIGTERM, on which a trial's run engine checkpoints and ends (so a resumed sweep
        carries it on from there), and is given ``grace`` seconds to do so."""
        if cancel:
            self._signal_workers()
            wait([f for f in self._running if not f.done()], timeout=grace)
            self._signal_workers()  # idle now (or still busy after the grace): they end
        self._running = set()
        self._pool.shutdown(wait=not cancel, cancel_futures=cancel)

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(cancel=exc[0] is not None)


def import_ray() -> Any:
    """``import ray``, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            f"--backend ray needs Ray, the distributed extra: {INSTALL_HINT}"
        ) from None
    return ray


def _split_address(address: str) -> tuple[str, int]:
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(
            f"Ray address must be auto or HOST:PORT (e.g. 10.0.0.5:6379); got {address!r}"
        )
    return host.strip("[]"), int(port)


def _auto_address() -> str | None:
    """The address ``ray start --head`` on this machine recorded, if any (what ``auto`` finds)."""
    if os.environ.get("RAY_ADDRESS"):
        return os.environ["RAY_ADDRESS"]
    import tempfile

    for root in (
        Path(os.environ.get("RAY_TMPDIR", "")) if os.environ.get("RAY_TMPDIR") else None,
        Path("/tmp/ray"),
        Path(tempfile.gettempdir()) / "ray",
    ):
        if root is None:
            continue
        f = root / "ray_current_cluster"
        try:
            text = f.read_text().strip()
        except OSError:
            continue
        if text:
            return text
    return None


def check_address(address: str, timeout: float = CONNECT_TIMEOUT_S) -> str:
    """Refuse a Ray address whose port does not answer within ``timeout`` seconds."""
    if address == "auto":
        found = _auto_address()
        if found is None:
            raise ConfigError(
                "--address auto found no running Ray cluster on this machine; start one with "
                "`ray start --head` or give --address HOST:PORT"
            )
        shown = f"auto ({found})"
        address_to_check = found
    else:
        shown = address_to_check = address
    host, port = _split_address(address_to_check)
    try:
        _grpc_probe(host, port, timeout)
        if not address_to_check.startswith("ray://"):  # a Ray Client server is not a GCS
            _gcs_probe(host, port, timeout)
    except OSError as exc:
        if isinstance(exc, TimeoutError | socket.timeout):
            reason = f"no answer within {timeout:g} s"
        else:
            reason = exc.strerror or str(exc)
        raise ConfigError(
            f"Ray address {shown} does not answer ({reason}); is `ray start --head` running there, "
            "and is the port reachable?"
        ) from None
    return address


# The HTTP/2 client preface and an empty SETTINGS frame: any gRPC server (Ray's GCS and
# its client server are gRPC) answers with a SETTINGS frame of its own.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _grpc_probe(host: str, port: int, timeout: float) -> None:
    """Connect and check that the far end speaks HTTP/2 (gRPC) within ``timeout`` seconds.

    A TCP connect alone is not enough: a proxy or firewall may accept the connection and
    then say nothing, and ``ray.init`` would wait a minute for it.
    """
    with socket.create_connection((host, port), timeout=timeout) as sock:
        sock.settimeout(timeout)
        sock.sendall(_H2_PREFACE)
        head = b""
        while len(head) < 9:
            chunk = sock.recv(9 - len(head))
            if not chunk:
                raise ConnectionResetError(0, "connection closed without an HTTP/2 answer")
            head += chunk
        if head[3] != 4:  # frame type SETTINGS
            raise ConnectionError(0, "the port answers, but not as a Ray (gRPC) server")


def _gcs_probe(host: str, port: int, timeout: float) -> None:
    """Ask the address for Ray's cluster id, the first call ``ray.init`` makes of a GCS.

    A GCS answers it (or refuses it for want of credentials); any other gRPC server, or a
    proxy that speaks HTTP/2, says at once that it has no such method, where
    ``ray.init`` would retry it for about 20 seconds, logging every try.
    """
    import grpc

    target = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    with grpc.insecure_channel(target) as channel:
        call = channel.unary_unary("/ray.rpc.NodeInfoGcsService/GetClusterId")
        try:
            call(b"", timeout=timeout)
        except grpc.RpcError as exc:
            code = exc.code() if hasattr(exc, "code") else None
            if code == grpc.StatusCode.DEADLINE_EXCEEDED:
                raise TimeoutError from None
            if code == grpc.StatusCode.UNAVAILABLE:
                raise ConnectionError(0, "the port closed the gRPC connection") from None
            if code == grpc.StatusCode.UNIMPLEMENTED:  # a GCS knows the call (it may refuse it)
                raise ConnectionError(0, "the port speaks gRPC, but not as a Ray GCS") from None


class RayBackend:
    """Trials as Ray tasks (one CPU each), on a cluster or a local Ray instance."""

    name = "ray"

    def __init__(
        self,
        workers: int | None = None,
        address: str | None = None,
        gather: bool | None = None,
    ) -> None:
        ray = import_ray()
        self._ray = ray
        self._owns = False
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers must be >= 1; got {workers}")
        if address is not None:
            check_address(address)
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
            if address is None:
                kwargs.update(num_cpus=workers or default_workers(), include_dashboard=False)
            else:
                kwargs["address"] = address
            _init(ray, kwargs, address)
            self._owns = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = int(workers or max(1, cpus))
        # A cluster's workers may not share our disk: their run directories travel back.
        self.gather = bool(address is not None) if gather is None else gather
        self._remote = ray.remote(num_cpus=1, max_retries=0)(guarded_call)
        self._refs: dict[Future[Any], Any] = {}

    def submit(
        self, fn: Callable[[dict[str, Any]], dict[str, Any]], trial: dict[str, Any]
    ) -> Future[Any]:
        ref = self._remote.remote(fn, trial)
        fut: Future[Any] = ref.future()
        self._refs[fut] = ref
        fut.add_done_callback(lambda f: self._refs.pop(f, None))
        return fut

    def restart(self) -> None:  # Ray replaces dead workers itself
        pass

    def close(self, cancel: bool = False, grace: float = STOP_GRACE_S) -> None:
        """Leave Ray (shutting it down if this backend started it); with ``cancel``, stop
        the running trials first: ``ray.cancel`` without force reaches a running task as
        SIGINT, on which the trial's run engine checkpoints and ends (a resumed sweep
        carries it on), and any trial still running ``grace`` seconds later is killed."""
        if cancel:
            running = dict(self._refs)
            self._cancel(running.values(), force=False)
            wait([f for f in running if not f.done()], timeout=grace)
            self._cancel([ref for f, ref in running.items() if not f.done()], force=True)
        self._refs.clear()
        if self._owns:
            self._ray.shutdown()
            self._owns = False

    def _cancel(self, refs: Iterable[Any], force: bool) -> None:
        for ref in refs:
            with contextlib.suppress(Exception):  # finished meanwhile
                self._ray.cancel(ref, force=force)

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(cancel=exc[0] is not None)


def _init(ray: Any, kwargs: dict[str, Any], address: str | None) -> None:
    """``ray.init(**kwargs)`` in this (main) thread, its failures as a ConfigError."""
    where = f"Ray at {address}" if address else "a local Ray instance"
    try:
        ray.init(**kwargs)
    except Exception as exc:
        raise ConfigError(f"could not start or join {where}: {type(exc).__name__}: {exc}") from None


def make_backend(
    backend: str = "local", workers: int | None = None, address: str | None = None
) -> LocalBackend | RayBackend:
    """``local`` (a process pool) or ``ray``; ``address`` only makes sense with ``ray``."""
    if backend == "local":
        if address is not None:
            raise ConfigError("--address is for --backend ray (the local backend needs no address)")
        return LocalBackend(workers)
    if backend == "ray":
        return RayBackend(workers, address)
    raise ConfigError(f"unknown backend {backend!r}; use local or ray")
