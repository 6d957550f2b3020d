"""One job runner for collection and evaluation: independent jobs on local worker processes or
on Ray tasks, with per-job timeouts, worker restart and one BLAS thread per worker.

A pool runs ``fn(context, job)`` for each submitted job, where ``context = init(spec)`` is built
once per worker process (the env, the policy) and reused for the worker's later jobs (``init``
``None``: the context is ``spec`` itself). ``fn`` and ``init`` must be module-level functions
(they are pickled by reference).

* ``backend="process"``: ``workers`` spawned processes, one job at a time each, fed over pipes.
  Each worker builds its context when it starts, before its first job, so ``timeout_s`` bounds
  the job alone (a slow start-up under load does not time jobs out; a context that raises fails
  every job of that worker with its traceback). A job that raises reports its traceback; a
  worker that dies, or whose job runs past ``timeout_s``, is killed and replaced by a fresh one
  (the job is reported as failed). On
  Linux a worker dies with the driver (``PR_SET_PDEATHSIG``), so no orphan keeps working.
* ``backend="ray"``: one Ray task per job (``num_cpus=1``, no automatic retries) on the
  cluster at ``ray_address`` (``"local"``: a private Ray on 127.0.0.1, shut down by
  :meth:`Pool.close`); the context is built by a worker's first task, and a task past
  ``timeout_s`` (counted from its submission) is cancelled.

Thread pinning: each worker gets one BLAS/OpenMP thread (``THREAD_VARS``) unless the user set
those variables: ``workers`` processes already fill the cores, and the tactile renderer's small
matrix products slow down 2-3x when OpenBLAS threads oversubscribe them (benchmarks/RESULTS.md,
bench_touch). BLAS reads them when it is loaded, before any job code runs, so they are set in
the environment the worker is started with.

:meth:`Pool.wait` returns finished jobs in completion order (collection decides what to submit
next from them); :func:`run_ordered` runs a fixed list and yields the results in job order
(evaluation), stopping at the first failure with a :class:`JobError`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from tacbench._deps import require

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
LOOPBACK_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
BACKENDS = ("process", "ray")


@dataclass
class Outcome:
    """A finished job: ``kind`` is "ok" (``value`` holds fn's result), "error" (fn or init
    raised; ``error`` holds the traceback), "died" (the worker process ended) or "timeout"."""

    key: Any
    kind: str
    value: Any = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.kind == "ok"


class JobError(RuntimeError):
    """A job of :func:`run_ordered` failed; ``outcome`` says how."""

    def __init__(self, outcome: Outcome, message: str):
        super().__init__(message)
        self.outcome = outcome


def machine_info() -> dict[str, Any]:
    """The machine a figure came from: CPU model and family (Linux: ``/proc/cpuinfo``), cores
    this process may use, and the platform; results files record it, since timings and even
    trajectories differ between CPUs."""
    import platform

    model, family = platform.processor() or platform.machine(), None
    with contextlib.suppress(OSError):
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            key, _, value = line.partition(":")
            key, value = key.strip(), value.strip()
            if key == "model name":
                model = value
            elif key == "cpu family":
                family = int(value) if value.isdigit() else value
            if key == "" and family is not None:
                break
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": model, "cpu_family": family, "cores": cores, "platform": platform.platform()}


def thread_env() -> dict[str, str]:
    """The thread variables a worker runs with: the user's where set, else 1."""
    return {k: os.environ.get(k, "1") for k in THREAD_VARS}


@contextlib.contextmanager
def _pinned_threads():
    """Set the unset thread variables to 1 while a worker process is started (a spawned child
    copies the environment at start; multiprocessing has no per-process environment)."""
    added = [k for k in THREAD_VARS if k not in os.environ]
    os.environ.update({k: "1" for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _die_with_parent() -> None:
    """Linux: have the kernel kill this worker when the driver dies."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


_CONTEXT: dict[str, Any] = {}  # per worker process: the pool it serves and its context


def _context(token: str, init: Callable | None, spec: Any) -> Any:
    """This worker's context for the pool ``token``, built on first use (a Ray worker process
    may serve several pools in turn; the previous pool's context is closed)."""
    if _CONTEXT.get("token") != token:
        old = _CONTEXT.pop("context", None)
        _CONTEXT.clear()
        if hasattr(old, "close"):
            old.close()
        _CONTEXT.update(token=token, context=init(spec) if init is not None else spec)
    return _CONTEXT["context"]


def _call(token: str, fn: Callable, init: Callable | None, spec: Any, job: Any) -> Any:
    """Run one job in this worker."""
    return fn(_context(token, init, spec), job)


def _process_worker(conn, token: str, fn: Callable, init: Callable | None, spec: Any) -> None:
    _die_with_parent()
    failed = ""
    try:  # build the context before the first job, so that no job's time limit pays for it
        _context(token, init, spec)
    except Exception:  # noqa: BLE001  (every job of this worker reports it)
        failed = f"building the worker's context raised:\n{traceback.format_exc(limit=8)}"
    conn.send(("ready", None))  # a job's time limit runs from here
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        if failed:
            conn.send(("error", failed))
            continue
        try:
            conn.send(("ok", _call(token, fn, init, spec, msg)))
        except Exception:  # noqa: BLE001  (reported to the driver with its traceback)
            conn.send(("error", f"job raised:\n{traceback.format_exc(limit=8)}"))


class Pool:
    """The interface of both backends (see the module docstring)."""

    def free(self) -> int:
        """How many more jobs can be submitted now."""
        raise NotImplementedError

    def submit(self, key: Any, job: Any) -> None:
        raise NotImplementedError

    def wait(self, timeout: float) -> list[Outcome]:
        """Jobs finished (or failed) since the last call, waiting up to ``timeout`` s for one."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ProcessPool(Pool):
    """``workers`` spawned processes, each running one job at a time."""

    def __init__(self, workers: int, fn: Callable, spec: Any, init: Callable | None = None,
                 timeout_s: float | None = None):
        import multiprocessing as mp

        self._ctx = mp.get_context("spawn")
        self._args = (uuid.uuid4().hex, fn, init, spec)
        self._timeout = timeout_s
        self._slots: list[dict[str, Any]] = []
        try:
            for _ in range(workers):
                self._slots.append(self._start())
        except BaseException:
            self.close()
            raise

    def _start(self) -> dict[str, Any]:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_process_worker, args=(child, *self._args), daemon=True)
        with _pinned_threads():
            proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "key": None, "busy": False, "ready": False, "t0": 0.0}

    def free(self) -> int:
        return sum(not s["busy"] for s in self._slots)

    def submit(self, key: Any, job: Any) -> None:
        slot = next(s for s in self._slots if not s["busy"])
        slot["conn"].send(job)
        slot.update(key=key, busy=True, t0=time.monotonic())

    def _restart(self, i: int) -> None:
        s = self._slots[i]
        if s["proc"].is_alive():
            s["proc"].kill()
        s["proc"].join(5)
        s["conn"].close()
        self._slots[i] = self._start()

    def wait(self, timeout: float) -> list[Outcome]:
        from multiprocessing.connection import wait

        busy = [s for s in self._slots if s["busy"]]
        if not busy:
            return []
        wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy], timeout)
        out = []
        for i, s in enumerate(self._slots):
            if not s["busy"]:
                continue
            status = payload = None
            while status is None and s["conn"].poll():
                try:
                    status, payload = s["conn"].recv()
                except (EOFError, OSError):
                    break  # the worker is gone: reported below
                if status == "ready":  # a fresh worker: the job's clock starts now
                    s.update(ready=True, t0=max(s["t0"], time.monotonic()))
                    status = None
            if status in ("ok", "error"):
                out.append(Outcome(s["key"], status, value=payload if status == "ok" else None,
                                   error="" if status == "ok" else payload))
                s.update(key=None, busy=False)
                continue
            if not s["proc"].is_alive():
                out.append(Outcome(s["key"], "died", error=f"worker process died (exit code {s['proc'].exitcode})"))
                self._restart(i)
            elif self._timeout is not None and s["ready"] and time.monotonic() - s["t0"] > self._timeout:
                out.append(Outcome(s["key"], "timeout", error=f"timed out after {self._timeout:g} s; worker killed"))
                self._restart(i)
        return out

    def close(self) -> None:
        for s in self._slots:
            with contextlib.suppress(OSError):
                if not s["busy"] and s["proc"].is_alive():
                    s["conn"].send(None)
        for s in self._slots:
            s["proc"].join(2)
            if s["proc"].is_alive():
                s["proc"].kill()
                s["proc"].join(2)
            s["conn"].close()
        self._slots = []


def connect_ray(address: str, num_cpus: int, purpose: str):
    """Initialise Ray for ``purpose`` unless it already is; returns ``(ray, owns)``, ``owns``
    being whether this call started a private Ray (the caller then shuts it down).
    ``address="local"`` starts a private Ray bound to 127.0.0.1 only; any other address
    (``"auto"``: the running cluster) connects to an existing cluster."""
    if address == "local" and "ray" not in sys.modules:
        # Ray reads this once, at import: with it, a local Ray binds every port to 127.0.0.1
        # (by default it listens on all interfaces). Its child processes inherit it.
        os.environ.setdefault(LOOPBACK_VAR, "0")
    ray = require("ray", purpose)
    if ray.is_initialized():
        return ray, False
    if address == "local":
        if os.environ.get(LOOPBACK_VAR) != "0":
            raise RuntimeError(
                f"a private Ray must bind to 127.0.0.1 only: set {LOOPBACK_VAR}=0 before "
                "Ray is imported (or start a cluster yourself and pass its address)")
        ray.init(num_cpus=num_cpus, include_dashboard=False, configure_logging=False, log_to_driver=False)
        return ray, True
    try:
        ray.init(address=address, log_to_driver=False)
    except ConnectionError as err:
        raise RuntimeError(
            f"no Ray cluster at {address!r} ({err}); start one (`ray start --head "
            "--node-ip-address 127.0.0.1` with RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0) or use "
            "ray_address='local'") from None
    return ray, False


class RayPool(Pool):
    """One Ray task per job, at most ``workers`` in flight."""

    def __init__(self, workers: int, fn: Callable, spec: Any, init: Callable | None = None,
                 timeout_s: float | None = None, address: str = "auto", purpose: str = "the Ray backend"):
        self.ray, self._owns = connect_ray(address, workers, purpose)
        self._n, self._timeout = workers, timeout_s
        self._args = (uuid.uuid4().hex, fn, init, self.ray.put(spec))
        self._remote = self.ray.remote(num_cpus=1, max_retries=0,
                                       runtime_env={"env_vars": thread_env()})(_call)
        self._refs: dict[Any, tuple[Any, float]] = {}

    def free(self) -> int:
        return self._n - len(self._refs)

    def submit(self, key: Any, job: Any) -> None:
        self._refs[self._remote.remote(*self._args, job)] = (key, time.monotonic())

    def wait(self, timeout: float) -> list[Outcome]:
        if not self._refs:
            return []
        ready, _ = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        out = []
        for ref in ready:
            key, _t0 = self._refs.pop(ref)
            try:
                out.append(Outcome(key, "ok", value=self.ray.get(ref)))
            except Exception as err:  # noqa: BLE001  (RayTaskError, WorkerCrashedError, ...)
                out.append(Outcome(key, "error", error=f"Ray task failed: {type(err).__name__}: {err}"))
        if self._timeout is not None:
            now = time.monotonic()
            for ref, (key, t0) in list(self._refs.items()):
                if now - t0 > self._timeout:
                    self.ray.cancel(ref, force=True)
                    self._refs.pop(ref)
                    out.append(Outcome(key, "timeout",
                                       error=f"Ray task timed out after {self._timeout:g} s; cancelled"))
        return out

    def close(self) -> None:
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owns:
            self.ray.shutdown()
            self._owns = False


def open_pool(backend: str, workers: int, fn: Callable, spec: Any, init: Callable | None = None,
              timeout_s: float | None = None, ray_address: str = "auto", purpose: str = "the Ray backend") -> Pool:
    """A :class:`ProcessPool` or a :class:`RayPool` (see the module docstring)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if timeout_s is not None and not timeout_s > 0:
        raise ValueError(f"timeout_s must be positive or None, got {timeout_s}")
    if backend == "ray":
        return RayPool(workers, fn, spec, init, timeout_s, address=ray_address, purpose=purpose)
    return ProcessPool(workers, fn, spec, init, timeout_s)


def run_ordered(pool: Pool, jobs: Iterable[Any],
                describe: Callable[[int, Outcome], str] | None = None) -> Iterator[Any]:
    """Run ``jobs`` on ``pool`` and yield their results in job order; the first failure raises
    :class:`JobError` with ``describe(index, outcome)`` (default: the outcome's error)."""
    jobs = list(jobs)
    done: dict[int, Any] = {}
    nxt = emitted = 0
    while emitted < len(jobs):
        while nxt < len(jobs) and pool.free() > 0:
            pool.submit(nxt, jobs[nxt])
            nxt += 1
        for o in pool.wait(timeout=1.0):
            if not o.ok:
                raise JobError(o, describe(o.key, o) if describe else f"job {o.key}: {o.error}")
            done[o.key] = o.value
        while emitted in done:
            yield done.pop(emitted)
            emitted += 1
