"""Run independent, seeded jobs (episodes, trials) serially, in a local process pool, or on Ray.

Every job is a picklable `Job` (a function name in this package and its JSON-ready arguments); its
result depends only on its arguments (each episode seeds itself from its own seed), so the results
are the same whichever worker ran it and in whatever order. `run_jobs` yields ``(job, result)`` as
jobs finish:

- ``workers=1`` and no Ray: in this process, one after another (no start-up cost).
- ``workers=N``: a local process pool (spawned, each worker with 1 torch thread), at most N jobs in
  flight. A worker that dies (killed, out of memory) breaks the pool; the jobs that were running
  are run again, one at a time, each in a fresh single-worker pool, so only the job that kills its
  worker again is recorded as failed (retried once), with the error.
- ``ray="ADDRESS"`` (or ``"auto"``, a cluster already running on this machine, or ``$RAY_ADDRESS``):
  Ray tasks on that cluster; ``ray="local"`` starts a private Ray instance in this process (every
  core) instead. Ray is the optional extra ``skillpoint[ray]``; a task whose worker dies is retried
  once by Ray, then failed. A Ray already initialised in this process is used as it is.

A job that raises returns ``{"error": "..."}`` instead of a result, so one bad episode never stops
a bench. A caller that stops reading early (closes the generator) cancels the jobs not started; on a
local pool the jobs already running finish in the background and are dropped.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from skillpoint.errors import ConfigError, import_optional


@dataclass(frozen=True)
class Job:
    """One unit of work: ``module:function`` called with ``args`` (JSON-ready, so it pickles).

    Attributes:
        fn: ``"skillpoint.bench.execute:run_episode_job"`` style path of a top-level function.
        args: its keyword arguments.
        key: the job's identity in the caller's log (e.g. (row, seed)).
    """

    fn: str
    args: dict[str, Any] = field(default_factory=dict)
    key: tuple[Any, ...] = ()


def _call(job: Job) -> dict[str, Any]:
    """Run a job on one torch thread, wherever it runs; an exception becomes ``{"error": ...}``.

    One thread in this process too (``workers=1``), not only in the workers: a CPU convolution or
    matrix product sums in another order on another number of threads, and a policy's actions then
    differ in the last bits (measured: 1.4e-6 between 1 and 2 threads on the demo's pick policy),
    which a contact-rich rollout can turn into another outcome. So a job's result depends on its
    arguments only, not on the worker count or the machine's cores.
    """
    module, _, name = job.fn.partition(":")
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return dict(getattr(importlib.import_module(module), name)(**job.args))
    except Exception as exc:  # one failed job must not stop the others
        from skillpoint.vlm.secrets import scrub_env

        return {"error": scrub_env(f"{type(exc).__name__}: {exc}")}
    finally:
        torch.set_num_threads(threads)


def _init_worker() -> None:
    """A worker shares the cores with its siblings: one torch thread each."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
    )


_POKE_S = 2.0
"""How often a pool with no finished job is woken to look at its workers (`_poke`)."""


def _noop() -> None:
    return None


def _poke(pool: ProcessPoolExecutor) -> None:
    """Wake the pool's manager thread so that it sees a worker that has died.

    A spawn-context pool starts its workers on demand, and its manager thread waits on the sentinels of
    the workers that existed when it last woke. A worker started after that, which then dies, goes
    unnoticed until some other job finishes (CPython 3.11: a job killed beside a 20-s job was reported
    only after the 20 s). A submit wakes the thread, which reads the workers afresh; a pool already
    found broken refuses the submit, and its futures say so.
    """
    with contextlib.suppress(BrokenProcessPool, RuntimeError):
        pool.submit(_noop)


def _local(jobs: list[Job], workers: int) -> Iterator[tuple[Job, dict[str, Any]]]:
    todo = list(reversed(jobs))
    suspects: list[Job] = []
    pool = _pool(workers)
    running: dict[Future[dict[str, Any]], Job] = {}
    try:
        while todo or running:
            while todo and len(running) < workers:
                job = todo.pop()
                running[pool.submit(_call, job)] = job
            done, _ = wait(running, timeout=_POKE_S, return_when=FIRST_COMPLETED)
            if not done:
                _poke(pool)
                continue
            broken = False
            for future in done:
                job = running.pop(future)
                try:
                    yield job, future.result()
                except BrokenProcessPool:
                    suspects.append(job)
                    broken = True
            if broken:  # every job still in flight was on the broken pool
                suspects += list(running.values())
                running.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                for job in suspects:
                    yield job, _isolated(job)
                suspects.clear()
                pool = _pool(workers)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _isolated(job: Job) -> dict[str, Any]:
    """Run a job that was in flight when a worker died, alone in a fresh worker."""
    with _pool(1) as pool:
        try:
            return pool.submit(_call, job).result()
        except BrokenProcessPool:
            return {"error": "its worker process died twice (killed, or out of memory); recorded as failed"}


def ray_address(address: str | None) -> str | None:
    """The Ray cluster to use: ``address``, else ``$RAY_ADDRESS``, else None (no Ray)."""
    return address or os.environ.get("RAY_ADDRESS") or None


def _ray(jobs: list[Job], address: str) -> Iterator[tuple[Job, dict[str, Any]]]:
    ray = import_optional("ray", "ray")
    if not ray.is_initialized():
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise ConfigError(
                f"cannot connect to the Ray cluster at {address!r} ({exc}); start one with "
                "'ray start --head' (then --ray auto), or use --ray local for a private one"
            ) from None
    remote = ray.remote(num_cpus=1, max_retries=1)(_ray_call)
    pending = {remote.remote(job): job for job in jobs}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a worker that died twice: this job failed
                    result = {"error": f"Ray task failed after a retry: {type(exc).__name__}: {exc}"}
                yield job, result
    finally:  # the caller stopped early (or failed): the cluster need not finish the rest
        for ref in pending:
            ray.cancel(ref)


def _ray_call(job: Job) -> dict[str, Any]:
    _init_worker()
    return _call(job)


def run_jobs(
    jobs: Iterable[Job], workers: int = 1, ray: str | None = None
) -> Iterator[tuple[Job, dict[str, Any]]]:
    """Run ``jobs``; yields ``(job, result)`` as each finishes (see the module docstring).

    Args:
        jobs: the jobs.
        workers: local processes (1: in this process).
        ray: a Ray cluster address (``auto``: the one running on this machine; ``local``: start a
            private one here); overrides ``workers``.

    Raises:
        ConfigError: ``workers`` < 1, or the Ray cluster cannot be reached.
        MissingExtraError: Ray is asked for but not installed.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    jobs = list(jobs)
    address = ray_address(ray)
    if address is not None:
        yield from _ray(jobs, address)
    elif workers == 1 or len(jobs) <= 1:
        for job in jobs:
            yield job, _call(job)
    else:
        yield from _local(jobs, min(workers, len(jobs)))


Progress = Callable[[int, int], None]
"""(jobs finished, jobs in all) after each job."""
