"""The job runner shared by collection and evaluation (tacbench.jobs): job order, per-worker
contexts, failures reported per job, worker restart, timeouts and thread pinning."""

from __future__ import annotations

import operator
import os
import time

import pytest

from tacbench.jobs import THREAD_VARS, JobError, open_pool, run_ordered


class _Context:
    def __init__(self, spec):
        self.spec, self.pid, self.built = spec, os.getpid(), time.monotonic_ns()


class _SlowContext(_Context):
    def __init__(self, spec):
        time.sleep(2.0)
        super().__init__(spec)


def _broken_context(spec):
    raise RuntimeError("no env for you")


def _square(ctx, job):
    time.sleep(0.05 * (job % 3))  # finish out of order
    return job * job


def _who(ctx, job):
    return ctx.pid, ctx.built, ctx.spec["tag"]


def _misbehave(ctx, job):
    if job == "raise":
        raise ValueError("injected failure")
    if job == "die":
        os._exit(7)
    if job == "hang":
        time.sleep(60)
    return os.getpid()


def _threads(ctx, job):
    return {k: os.environ.get(k) for k in THREAD_VARS}


def _drain(pool, n, timeout_s=30.0):
    out, t0 = [], time.monotonic()
    while len(out) < n:
        assert time.monotonic() - t0 < timeout_s, f"only {len(out)} of {n} jobs finished"
        out.extend(pool.wait(0.2))
    return out


def test_results_come_in_job_order_from_two_workers():
    with open_pool("process", 2, _square, {}) as pool:
        assert list(run_ordered(pool, range(9))) == [j * j for j in range(9)]


def test_the_context_is_built_once_per_worker():
    with open_pool("process", 2, _who, {"tag": "x"}, init=_Context) as pool:
        got = list(run_ordered(pool, range(8)))
    assert {tag for _, _, tag in got} == {"x"}
    per_pid = {}
    for pid, built, _ in got:
        per_pid.setdefault(pid, set()).add(built)
    assert 1 <= len(per_pid) <= 2 and all(len(b) == 1 for b in per_pid.values())


def test_a_raising_job_is_reported_and_the_worker_keeps_serving():
    with open_pool("process", 1, _misbehave, {}) as pool:
        pool.submit("a", "raise")
        (o,) = _drain(pool, 1)
        assert o.key == "a" and o.kind == "error" and "injected failure" in o.error
        pool.submit("b", "ok")
        (o2,) = _drain(pool, 1)
        assert o2.ok
    with open_pool("process", 1, _misbehave, {}) as pool, pytest.raises(JobError, match="injected failure"):
        list(run_ordered(pool, ["ok", "raise", "ok"]))


def test_a_dead_worker_is_replaced():
    with open_pool("process", 1, _misbehave, {}) as pool:
        pool.submit(0, "ok")
        (first,) = _drain(pool, 1)
        pool.submit(1, "die")
        (o,) = _drain(pool, 1)
        assert o.kind == "died" and "exit code 7" in o.error
        pool.submit(2, "ok")
        (after,) = _drain(pool, 1)
        assert after.ok and after.value != first.value  # a fresh process


def test_a_hung_job_times_out_and_its_worker_is_killed():
    with open_pool("process", 1, _misbehave, {}, timeout_s=1.0) as pool:
        t0 = time.monotonic()
        pool.submit(0, "hang")
        (o,) = _drain(pool, 1)
        assert o.kind == "timeout" and "timed out after 1 s" in o.error
        assert time.monotonic() - t0 < 20
        pool.submit(1, "ok")
        assert _drain(pool, 1)[0].ok


def test_building_the_context_is_not_charged_to_a_job():
    with open_pool("process", 1, _who, {"tag": "slow"}, init=_SlowContext, timeout_s=1.0) as pool:
        assert [tag for _, _, tag in run_ordered(pool, range(2))] == ["slow", "slow"]


def test_a_context_that_raises_fails_each_job_with_its_traceback():
    with open_pool("process", 1, _who, {}, init=_broken_context) as pool:
        pool.submit(0, 0)
        (o,) = _drain(pool, 1)
    assert o.kind == "error" and "building the worker's context raised" in o.error and "no env for you" in o.error


def test_workers_get_one_blas_thread_unless_the_user_chose(monkeypatch):
    for k in THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    with open_pool("process", 1, _threads, {}) as pool:
        (got,) = run_ordered(pool, [0])
    assert got == {k: "1" for k in THREAD_VARS}
    assert not any(k in os.environ for k in THREAD_VARS)  # the driver's environment is restored
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with open_pool("process", 1, _threads, {}) as pool:
        (got,) = run_ordered(pool, [0])
    assert got["OMP_NUM_THREADS"] == "3" and got["OPENBLAS_NUM_THREADS"] == "1"


@pytest.mark.parametrize("kwargs, match", [
    ({"backend": "threads"}, "backend must be one of"),
    ({"workers": 0}, "workers must be at least 1"),
    ({"timeout_s": 0.0}, "timeout_s must be positive"),
])
def test_bad_arguments_are_clear_errors(kwargs, match):
    args = {"backend": "process", "workers": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        open_pool(args.pop("backend"), args.pop("workers"), _square, {}, **args)


def test_ray_backend_gives_the_same_ordered_results(monkeypatch):
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    # Ray workers do not see the tests folder: a function they can import, with spec as context
    pool = open_pool("ray", 2, operator.mul, 3, ray_address="local")
    try:
        assert list(run_ordered(pool, range(6))) == [3 * j for j in range(6)]
    finally:
        pool.close()
    assert not ray.is_initialized()  # the private Ray was shut down
