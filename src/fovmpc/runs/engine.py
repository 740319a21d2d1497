"""Where Monte Carlo work runs: a Dask distributed cluster, embedded or existing.

Embedded (the default): a :class:`distributed.LocalCluster` of worker *processes* on this machine, one
per core, one thread each, with BLAS single-threaded in every worker (the solver's 9×9 blocks are many
times slower on a multi-threaded BLAS). Existing: ``scheduler="tcp://HOST:PORT"`` (or the
``FOVMPC_SCHEDULER`` environment variable) connects to a cluster started with ``dask scheduler`` and
``dask worker`` — or any Dask deployment (SSH, Kubernetes, a batch queue) that gives a scheduler address.

Tasks are pure functions of their arguments (a chunk of runs and its seeds), so a task lost with a worker
is simply run again elsewhere, and the results never depend on the number of workers.

Example
-------
>>> with Engine(EngineConfig(workers=2)) as eng:      # doctest: +SKIP
...     squares = eng.map(pow2, range(10))
"""

from __future__ import annotations

import importlib.util
import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

from ..checks import positive_int
from ..lazy import optional_import
from ..threads import SINGLE_THREAD_ENV

__all__ = ["ENV_SCHEDULER", "EngineConfig", "EngineError", "Engine", "PhaseClock", "default_workers"]

#: Environment variable naming an existing scheduler (``tcp://HOST:PORT``) when no ``--scheduler`` is given.
ENV_SCHEDULER = "FOVMPC_SCHEDULER"

T = TypeVar("T")
R = TypeVar("R")


class EngineError(ValueError):
    """The engine cannot start: a one-line message naming the setting and its value."""


def default_workers() -> int:
    """Embedded workers by default: one per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class EngineConfig:
    """How to get a cluster.

    Parameters
    ----------
    scheduler : str or None
        Address of an existing Dask scheduler, ``PROTOCOL://HOST:PORT`` (e.g. ``tcp://10.0.0.5:8786``).
        None: the ``FOVMPC_SCHEDULER`` environment variable if set, else an embedded cluster.
    workers : int or None
        Worker processes of the embedded cluster (default: one per core). Not allowed with ``scheduler``:
        an existing cluster has its own workers.
    dashboard : bool
        Serve the Dask dashboard of the embedded cluster (needs ``bokeh``; without it there is none).
    connect_timeout_s : float
        How long to wait for an existing scheduler to answer and to have at least one worker, s.
    in_process : bool
        Run every task here, one after another, with no cluster (what one worker would compute, without
        the cluster's start-up and the workers' imports). :meth:`from_env` chooses it for ``workers=1``.
    """

    scheduler: str | None = None
    workers: int | None = None
    dashboard: bool = True
    connect_timeout_s: float = 10.0
    in_process: bool = False

    def __post_init__(self) -> None:
        if self.scheduler is not None:
            if not isinstance(self.scheduler, str) or "://" not in self.scheduler or self.scheduler.endswith("://"):
                raise EngineError(f"scheduler must be an address like tcp://HOST:PORT, got {self.scheduler!r}")
            if self.workers is not None:
                raise EngineError(
                    f"workers applies to the embedded cluster; with scheduler {self.scheduler!r} the cluster's own "
                    f"workers run the tasks, got workers={self.workers!r}"
                )
        if self.workers is not None:
            try:
                object.__setattr__(self, "workers", positive_int("workers", self.workers))
            except ValueError as exc:
                raise EngineError(str(exc)) from None
        if not isinstance(self.in_process, bool):
            raise EngineError(f"in_process must be true or false, got {self.in_process!r}")
        if self.in_process and (self.scheduler is not None or (self.workers or 1) != 1):
            raise EngineError(f"in_process runs one task at a time here, got scheduler={self.scheduler!r}, "
                              f"workers={self.workers!r}")
        if not isinstance(self.dashboard, bool):
            raise EngineError(f"dashboard must be true or false, got {self.dashboard!r}")
        if not (isinstance(self.connect_timeout_s, (int, float)) and self.connect_timeout_s > 0):
            raise EngineError(f"connect_timeout_s must be positive, got {self.connect_timeout_s!r}")

    @classmethod
    def from_env(cls, scheduler: str | None = None, workers: int | None = None, **kw: Any) -> EngineConfig:
        """``scheduler`` or else ``$FOVMPC_SCHEDULER`` (when ``workers`` is not given); ``workers=1`` runs
        in this process (a one-worker cluster would only add its start-up)."""
        if scheduler is None and workers is None:
            scheduler = os.environ.get(ENV_SCHEDULER) or None
        if scheduler is None and workers == 1:
            return cls(in_process=True, **kw)
        return cls(scheduler=scheduler, workers=workers, **kw)


class Engine:
    """A Dask client on an embedded or existing cluster; use as a context manager.

    Attributes
    ----------
    config : EngineConfig
    """

    def __init__(self, config: EngineConfig | None = None) -> None:
        self.config = config or EngineConfig()
        self._client: Any = None
        self._cluster: Any = None
        self._dashboard = False

    # ---- lifecycle
    def __enter__(self) -> Engine:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Start the embedded cluster or connect to the scheduler.

        Raises
        ------
        EngineError
            When the scheduler does not answer, or has no worker, within ``connect_timeout_s``.
        """
        if self._client is not None or self.config.in_process:
            return
        distributed = optional_import("distributed", "sweep", "the Dask engine")
        Client, LocalCluster = distributed.Client, distributed.LocalCluster
        cfg = self.config
        quiet = logging.CRITICAL
        if cfg.scheduler is None:
            self._dashboard = cfg.dashboard and importlib.util.find_spec("bokeh") is not None
            dash = "127.0.0.1:0" if self._dashboard else None
            self._cluster = LocalCluster(
                n_workers=cfg.workers or default_workers(),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=dash,
                silence_logs=quiet,
                env=dict(SINGLE_THREAD_ENV),
            )
            self._client = Client(self._cluster, set_as_default=False)
            return
        try:
            self._client = Client(cfg.scheduler, timeout=f"{cfg.connect_timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            self._client = None
            raise EngineError(
                f"scheduler {cfg.scheduler}: no Dask scheduler answered within {cfg.connect_timeout_s:g} s "
                f"({type(exc).__name__})"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=cfg.connect_timeout_s)
        except (OSError, TimeoutError):
            self.close()
            raise EngineError(
                f"scheduler {cfg.scheduler}: no worker joined within {cfg.connect_timeout_s:g} s (start `dask worker "
                f"{cfg.scheduler}` on the machines that should run the tasks)"
            ) from None

    def close(self) -> None:
        """Close the client and, for an embedded cluster, stop its workers."""
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    # ---- facts
    @property
    def client(self) -> Any:
        """The :class:`distributed.Client` (the engine must be started)."""
        if self._client is None:
            raise RuntimeError("the engine is not started: use `with Engine(...) as eng:`")
        return self._client

    @property
    def dashboard_link(self) -> str | None:
        """Address of the Dask dashboard, or None when there is none (embedded without ``bokeh``)."""
        if self.config.in_process or (self._cluster is not None and not self._dashboard):
            return None
        if "dashboard" not in self.client.scheduler_info(n_workers=0).get("services", {}):
            return None
        return str(self.client.dashboard_link)

    @property
    def n_workers(self) -> int:
        """Workers connected now."""
        if self.config.in_process:
            return 1
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def describe(self) -> str:
        """One line: where the tasks run and where the dashboard is."""
        if self.config.in_process:
            return "this process (one worker, no cluster)"
        where = f"scheduler {self.config.scheduler}" if self.config.scheduler else "embedded cluster"
        dash = self.dashboard_link
        dash_text = f"dashboard {dash}" if dash else "no dashboard (install bokeh for one)"
        return f"{where}, {self.n_workers} worker(s), {dash_text}"

    def cpu_seconds(self) -> float:
        """s, CPU time (user + system) used so far by this process and every worker connected now: the
        difference of two calls is what the work between them cost, whatever the load of the machine (a
        worker that joined or restarted in between makes it an underestimate; on a shared cluster it
        includes other clients' tasks)."""
        own = time.process_time()
        if self.config.in_process or self._client is None:
            return own
        return own + float(sum(self.client.run(time.process_time).values()))

    # ---- work
    def as_completed(
        self, fn: Callable[[T], R], items: Sequence[T], keys: Sequence[str] | None = None
    ) -> Iterator[tuple[int, R]]:
        """Submit ``fn(item)`` for every item; yield ``(index, result)`` as each task finishes.

        ``keys`` name the tasks on the cluster (unique; default: Dask's hash of function and argument).
        A task whose worker dies is run again on another worker; a task that raises re-raises here.
        """
        if keys is not None and len(keys) != len(items):
            raise ValueError(f"keys must have one entry per item ({len(items)}), got {len(keys)}")
        if self.config.in_process:
            for i, it in enumerate(items):
                yield i, fn(it)
            return
        as_completed = optional_import("distributed", "sweep", "the Dask engine").as_completed
        client = self.client
        futures = [
            client.submit(fn, it, pure=False, **({"key": keys[i]} if keys is not None else {}))
            for i, it in enumerate(items)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut, res in as_completed(futures, loop=client.loop, with_results=True):
                yield index[fut.key], res
        finally:
            client.cancel(futures)

    def map(self, fn: Callable[[T], R], items: Sequence[T], tick: Callable[[int], Any] | None = None) -> list[R]:
        """``[fn(x) for x in items]`` on the cluster, in input order; ``tick(1)`` after each task."""
        out: list[Any] = [None] * len(items)
        for i, res in self.as_completed(fn, items):
            out[i] = res
            if tick is not None:
                tick(1)
        return out


class PhaseClock:
    """Wall and CPU seconds per named phase of the work on an engine (``fovmpc repro``'s ``timings_s``).

    Create it before the engine starts, so that the total includes the cluster's start; CPU is
    :meth:`Engine.cpu_seconds` (this process and the workers: on a loaded machine the stable number, where
    the wall time grows with the load).

    Parameters
    ----------
    engine : Engine
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.run_cpu: dict[str, float] = {}
        self._w0 = time.perf_counter()
        self._c0 = engine.cpu_seconds()

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Add the wall and CPU seconds of the ``with`` block to phase ``name``."""
        w0, c0 = time.perf_counter(), self.engine.cpu_seconds()
        try:
            yield
        finally:
            self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - w0
            self.cpu[name] = self.cpu.get(name, 0.0) + max(self.engine.cpu_seconds() - c0, 0.0)

    def block(self) -> dict[str, Any]:
        """``{"wall": {phase: s, ..., "total": s}, "cpu": {...}, "run_cpu": {run: s}}``, rounded to 0.1 ms; the
        totals run from the clock's creation to now (phases do not overlap, so they sum to at most the total)."""
        wall = {k: round(v, 4) for k, v in self.wall.items()}
        cpu = {k: round(v, 4) for k, v in self.cpu.items()}
        wall["total"] = round(time.perf_counter() - self._w0, 4)
        cpu["total"] = round(max(self.engine.cpu_seconds() - self._c0, 0.0), 4)
        return {"wall": wall, "cpu": cpu, "run_cpu": {k: round(v, 4) for k, v in self.run_cpu.items()}}
