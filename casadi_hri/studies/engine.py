"""Where independent tasks run: local processes, or Ray (this machine by default, a cluster with an address).

One small interface serves the evaluation over scenes and the weight sweep: :meth:`Engine.submit` a keyed task,
:meth:`Engine.next_done` the first that finishes. A task that raises is returned as a :class:`Done` with its error
text, not raised: one failing task does not stop the others. Interrupts are never swallowed: Ctrl-C reaches the
parent within :data:`WAIT_SLICE`, and leaving the engine on an exception ends the workers at once (process workers
are terminated; Ray tasks are cancelled by force and the processes of a Ray it started are killed) instead of
waiting for their tasks. Process workers ignore SIGINT: a
terminal's Ctrl-C goes to the whole process group, and the parent, not each worker, decides what stops.

Ray is optional (the ``sweep`` extra); the processes engine needs only the standard library.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import signal
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from casadi_hri.exceptions import ConfigError

ENGINES: tuple[str, ...] = ("processes", "ray")
MAX_WORKERS = 1024  # bounded work: more workers than this is a typo
WAIT_SLICE = 0.25  # [s] longest single wait for a finished task (Ray sees an interrupt only between waits)
TERMINATE_GRACE = 0.5  # [s] how long a terminated (SIGTERM) process worker has before it is killed


@dataclass(frozen=True)
class Done:
    """A finished task.

    Attributes:
        key: The key it was submitted with.
        value: Its return value (None when it failed).
        error: "" on success, else ``"<ExceptionType>: <message>"`` (first line).
    """

    key: Any
    value: Any
    error: str


def _error_text(error: BaseException) -> str:
    cause = getattr(error, "cause", None) or error  # Ray wraps the task's exception in RayTaskError
    lines = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {lines[-1] if lines else ''}"


class Engine:
    """Runs submitted tasks on ``workers`` parallel workers.

    Args:
        kind: "processes" (a spawned process pool on this machine) or "ray".
        workers: Parallel workers (Ray: CPUs asked of a local Ray; one CPU per task).
        address: Ray only: the cluster address (``ray.init(address=...)``); None starts Ray on this machine,
            limited to ``workers`` CPUs.

    Raises:
        ConfigError: Unknown kind, workers outside 1..:data:`MAX_WORKERS`, an address without Ray, or Ray not
            installed (pip install .[sweep]).
    """

    def __init__(self, kind: str, workers: int, address: str | None = None) -> None:
        if kind not in ENGINES:
            raise ConfigError(f"engine {kind!r}; expected one of {ENGINES}")
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
            raise ConfigError(f"workers = {workers!r}; expected an integer in 1..{MAX_WORKERS}")
        if address is not None and kind != "ray":
            raise ConfigError(f"--address {address!r} needs the ray engine; got engine {kind!r}")
        if address is not None:
            check_address(address)
        self.kind, self.workers, self.address = kind, workers, address
        self._pending: dict[Any, Any] = {}  # handle -> key
        if kind == "processes":
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_interrupts)
        else:
            try:
                import ray
            except ImportError:
                raise ConfigError("the ray engine needs Ray: pip install '.[sweep]'") from None
            self._ray = ray
            self._remote: dict[Callable, Any] = {}
            if not ray.is_initialized():
                local = {"num_cpus": workers, "include_dashboard": False} if address is None else {}
                ray.init(
                    address=address,
                    log_to_driver=False,
                    configure_logging=False,
                    runtime_env=_runtime_env(address),
                    **local,
                )
                self._started = True
            else:
                self._started = False

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet returned by :meth:`next_done`."""
        return len(self._pending)

    def submit(self, key: Any, fn: Callable, *args: Any) -> None:
        """Start ``fn(*args)`` (a module-level function with picklable arguments) as the task ``key``."""
        if self.kind == "processes":
            handle: Any = self._pool.submit(fn, *args)
        else:
            if fn not in self._remote:
                self._remote[fn] = self._ray.remote(num_cpus=1, max_retries=0)(fn)
            handle = self._remote[fn].remote(*args)
        self._pending[handle] = key

    def next_done(self) -> Done:
        """Wait for the first pending task to finish and return it.

        Raises:
            ConfigError: If no task is pending.
        """
        if not self._pending:
            raise ConfigError("next_done() with no pending task; submit one first")
        ready: list = []
        while not ready:  # short waits, so that Ctrl-C is handled within WAIT_SLICE
            if self.kind == "processes":
                ready = list(wait(list(self._pending), timeout=WAIT_SLICE, return_when=FIRST_COMPLETED)[0])
            else:
                ready = self._ray.wait(list(self._pending), num_returns=1, timeout=WAIT_SLICE)[0]
        handle: Any = ready[0]
        key = self._pending.pop(handle)
        if isinstance(handle, Future):
            return self._outcome(key, handle.result)
        return self._outcome(key, lambda: self._ray.get(handle))

    @staticmethod
    def _outcome(key: Any, get: Callable[[], Any]) -> Done:
        try:
            return Done(key, get(), "")
        except Exception as error:  # a failing task is recorded, not fatal (KeyboardInterrupt is not caught)
            return Done(key, None, _error_text(error))

    def close(self, abort: bool = False) -> None:
        """Cancel what is still pending and release the workers (shuts down a Ray this engine started).

        Args:
            abort: end the running tasks at once (process workers terminated) instead of waiting for them.
        """
        if self.kind == "processes":
            if abort:
                _terminate(self._pool)
            self._pool.shutdown(wait=True, cancel_futures=True)
        else:
            for handle in self._pending:
                self._ray.cancel(handle, force=True)
            if self._started:
                if abort:
                    _kill_at_shutdown(self._ray)
                self._ray.shutdown()
        self._pending.clear()

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_: object) -> None:
        self.close(abort=exc_type is not None)


# What ray.init(address=...) takes: "auto", "local", or [ray://]host:port (a host name, IPv4, or [IPv6]).
_ADDRESS = re.compile(r"(?:ray://)?(?:[A-Za-z0-9](?:[A-Za-z0-9.-]{0,252})|\[[0-9A-Fa-f:.]{2,45}\]):([0-9]{1,5})")


def check_address(address: str) -> str:
    """``address`` when it is a Ray cluster address ("auto", "local" or ``[ray://]host:port``), else ConfigError:
    checked before Ray starts, whose own error is a traceback."""
    match = _ADDRESS.fullmatch(address)
    if address not in ("auto", "local") and not (match and 1 <= int(match.group(1)) <= 65535):
        raise ConfigError(
            f"--address {address[:100]!r} is not a Ray cluster address; expected auto, local or host:port "
            "(e.g. 10.0.0.5:6379 or ray://head:10001)"
        )
    return address


def _kill_at_shutdown(ray: Any) -> None:
    """Make ``ray.shutdown()`` end the processes this Ray started with SIGKILL, not SIGTERM and a wait for each
    (0.35 s against 1.4 s with two tasks running, Ray 2.61): what an abort needs to end within 2 s of Ctrl-C. A Ray
    without that internal keeps its own shutdown."""
    node = getattr(getattr(getattr(ray, "_private", None), "worker", None), "_global_node", None)
    kill = getattr(node, "kill_all_processes", None)
    if kill is not None:
        node.kill_all_processes = lambda **kw: kill(**{**kw, "allow_graceful": False})


def _ignore_interrupts() -> None:
    """The initializer of a process worker: SIGINT ignored (the parent ends its workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """End the worker processes of ``pool`` now: SIGTERM, then SIGKILL after :data:`TERMINATE_GRACE`.

    ProcessPoolExecutor has no public way to end running tasks before Python 3.14 (``terminate_workers``): its
    private ``_processes`` mapping (pid -> process) is the only handle on them.
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(TERMINATE_GRACE)
        if process.is_alive():
            process.kill()
            process.join()


def _runtime_env(address: str | None) -> dict:
    """Ray workers import this very casadi_hri (not another installed copy): on this machine through PYTHONPATH,
    on a cluster by shipping the package (``py_modules``)."""
    package = Path(__file__).resolve().parent
    if address is None:
        paths = [str(package.parent), *filter(None, [os.environ.get("PYTHONPATH")])]
        return {"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}}
    return {"py_modules": [str(package)]}
