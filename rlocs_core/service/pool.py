"""A fixed set of worker threads, each with its own localizer, and admission control.

Why one localizer per worker: the plugin contract (docs/writing-a-plugin.md) does not ask
plugins to be thread-safe, and the built-in ones hold library objects (OpenCV's SIFT, torch
networks) whose concurrent use is not documented as safe. The map is loaded once and shared
read-only: the localizers only read it, and share its retrieval index. What each localizer
adds is its own index of the map's point descriptors, roughly their size.

Admission: at most ``workers + queue_limit`` localize requests are in the service at once,
counted from the moment their headers arrive (before the body is read) until the answer is
sent. The next one is refused with 503 and ``Retry-After``, so memory stays bounded by
that many uploads of at most ``max_image_bytes`` each.

Keeping the pool whole: a job that raises anything, ``BaseException`` included (a plugin
calling ``sys.exit``), fails its own future and the worker goes on. A job that runs past
``job_timeout_s`` fails its future with ``JobTimeout`` at once; a thread cannot be killed,
so its worker is retired and a new worker with a new localizer takes its place, while at
most ``workers`` are stuck (beyond that the pool shrinks rather than hold ever more
localizers; ``stats()["stuck"]`` says so). When a stuck job returns, its worker serves
again if the pool is short of ``workers``, and its thread ends otherwise.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

L = TypeVar("L")
T = TypeVar("T")
_STOP = object()
_SMOOTHING = 0.2  # weight of the newest job in the moving mean of job seconds
log = logging.getLogger("rlocs.service")


class JobTimeout(Exception):
    """The job ran longer than the pool's ``job_timeout_s``."""


class JobAborted(Exception):
    """The job raised a ``BaseException`` that is no ``Exception`` (``SystemExit``, ...);
    it is carried as this, so that it cannot stop the event loop that awaits the future."""


@dataclass(eq=False)
class _Worker(Generic[L]):
    localizer: L
    retired: bool = False
    job: tuple[Future, float] | None = field(default=None)  # its future and its deadline


class LocalizerPool(Generic[L]):
    """Runs jobs ``job(localizer)`` on ``workers`` threads; admits ``workers + queue_limit``;
    fails a job's future with ``JobTimeout`` past ``job_timeout_s`` (None: no limit)."""

    def __init__(self, make_localizer: Callable[[], L], workers: int, queue_limit: int,
                 job_timeout_s: float | None = None) -> None:
        self.workers = workers
        self.capacity = workers + queue_limit
        self.job_timeout_s = job_timeout_s
        self._make_localizer = make_localizer
        # Built here, in the caller's thread, so that start-up fails before serving.
        localizers = [make_localizer() for _ in range(workers)]
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._admitted = 0
        self._busy = 0
        self._stuck = 0
        self._mean_seconds: float | None = None
        self._pool: list[_Worker[L]] = []
        self._threads: list[threading.Thread] = []
        for localizer in localizers:
            self._start_worker(localizer)
        if job_timeout_s is not None:
            threading.Thread(target=self._watch, daemon=True, name="rlocs-watchdog").start()

    def try_admit(self) -> bool:
        """Take one of the ``capacity`` places, or say there is none."""
        with self._lock:
            if self._admitted >= self.capacity:
                return False
            self._admitted += 1
            return True

    def release(self) -> None:
        with self._lock:
            self._admitted -= 1

    def submit(self, job: Callable[[L], T]) -> Future[T]:
        """Queue ``job``; the future holds its value, or the exception it raised."""
        future: Future[T] = Future()
        self._jobs.put((job, future))
        return future

    def retry_after_s(self) -> int:
        """Whole seconds until a place is likely to be free: the admitted work divided
        among the workers, at the recent mean seconds per job (1 s before any job)."""
        with self._lock:
            mean = self._mean_seconds if self._mean_seconds is not None else 1.0
            return max(1, math.ceil(mean * self._admitted / self.workers))

    def stats(self) -> dict[str, int]:
        """Workers, busy ones, admitted requests, capacity, and workers stuck in a job past
        its timeout."""
        with self._lock:
            return {"workers": self.workers, "busy": self._busy, "admitted": self._admitted,
                    "capacity": self.capacity, "stuck": self._stuck}

    def close(self, timeout_s: float = 10.0) -> None:
        """Let the running jobs finish, then stop the threads (stuck ones are left)."""
        self._closed.set()
        with self._lock:
            live = sum(not worker.retired for worker in self._pool)
        for _ in range(live):
            self._jobs.put(_STOP)
        for thread in self._threads:
            thread.join(timeout_s)

    def _start_worker(self, localizer: L) -> None:
        worker = _Worker(localizer)
        thread = threading.Thread(target=self._work, args=(worker,), daemon=True,
                                  name=f"rlocs-localizer-{len(self._threads)}")
        with self._lock:
            self._pool.append(worker)
            self._threads.append(thread)
        thread.start()

    def _work(self, worker: _Worker[L]) -> None:
        while not worker.retired and (item := self._jobs.get()) is not _STOP:
            job, future = item
            if not future.set_running_or_notify_cancel():
                continue
            start = time.perf_counter()
            with self._lock:
                self._busy += 1
                worker.job = (future, time.monotonic() + (self.job_timeout_s or math.inf))
            value: Any = None
            error: BaseException | None = None
            try:
                value = job(worker.localizer)
            except Exception as raised:  # the worker must survive any job
                error = raised
            except BaseException as raised:  # SystemExit & co. from a plugin: carried
                error = JobAborted(f"the job raised {type(raised).__name__}: {raised}")
                error.__cause__ = raised
            self._settle(worker, future, value, error, time.perf_counter() - start)

    def _settle(self, worker: _Worker[L], future: Future, value: Any,
                error: BaseException | None, seconds: float) -> None:
        """Give the job's outcome to its future, unless the watchdog already failed it."""
        with self._lock:
            if worker.job is None:  # timed out: the watchdog answered and retired it
                self._stuck -= 1
                self._rejoin_if_short(worker)
                return
            worker.job = None
            self._finished(seconds)
        if error is None:
            future.set_result(value)
        else:
            future.set_exception(error)

    def _rejoin_if_short(self, worker: _Worker[L]) -> None:
        """With the lock held: a retired worker whose job returned serves again if the pool
        has fewer than ``workers`` (it was not replaced); otherwise its thread ends."""
        if sum(not other.retired for other in self._pool) < self.workers and (
                not self._closed.is_set()):
            worker.retired = False
            self._pool.append(worker)

    def _watch(self) -> None:
        """Every tenth of the timeout (at most 1 s): fail and replace overdue workers."""
        assert self.job_timeout_s is not None
        while not self._closed.wait(min(1.0, self.job_timeout_s / 10)):
            for future in self._retire_overdue():
                future.set_exception(JobTimeout(
                    f"localizing took longer than {self.job_timeout_s:g} s"))
                self._replace()

    def _retire_overdue(self) -> list[Future]:
        now, overdue = time.monotonic(), []
        with self._lock:
            for worker in self._pool:
                if worker.job is not None and worker.job[1] < now:
                    overdue.append(worker.job[0])
                    worker.job, worker.retired = None, True
                    self._stuck += 1
                    self._finished(self.job_timeout_s or 0.0)
            self._pool = [worker for worker in self._pool if not worker.retired]
        return overdue

    def _replace(self) -> None:
        """A new worker for a stuck one, while no more than ``workers`` are stuck."""
        with self._lock:
            if self._stuck > self.workers or self._closed.is_set():
                log.error("%d workers are stuck in jobs past their timeout: not replacing "
                          "another", self._stuck)
                return
        try:
            self._start_worker(self._make_localizer())
        except Exception:
            log.exception("building a localizer to replace a stuck worker failed")

    def _finished(self, seconds: float) -> None:
        """With the lock held: one job fewer running, and the mean job time updated."""
        self._busy -= 1
        self._mean_seconds = seconds if self._mean_seconds is None else (
            (1 - _SMOOTHING) * self._mean_seconds + _SMOOTHING * seconds)
