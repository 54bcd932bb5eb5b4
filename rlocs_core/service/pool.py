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
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Generic, TypeVar

L = TypeVar("L")
T = TypeVar("T")
_STOP = object()
_SMOOTHING = 0.2  # weight of the newest job in the moving mean of job seconds


class LocalizerPool(Generic[L]):
    """Runs jobs ``job(localizer)`` on ``workers`` threads; admits ``workers + queue_limit``."""

    def __init__(self, make_localizer: Callable[[], L], workers: int, queue_limit: int) -> None:
        self.workers = workers
        self.capacity = workers + queue_limit
        # Built here, in the caller's thread, so that start-up fails before serving.
        self._localizers = [make_localizer() for _ in range(workers)]
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._admitted = 0
        self._busy = 0
        self._mean_seconds: float | None = None
        self._threads = [threading.Thread(target=self._work, args=(localizer,), daemon=True,
                                          name=f"rlocs-localizer-{index}")
                         for index, localizer in enumerate(self._localizers)]
        for thread in self._threads:
            thread.start()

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
        with self._lock:
            return {"workers": self.workers, "busy": self._busy, "admitted": self._admitted,
                    "capacity": self.capacity}

    def close(self, timeout_s: float = 10.0) -> None:
        """Let the running jobs finish, then stop the threads."""
        for _ in self._threads:
            self._jobs.put(_STOP)
        for thread in self._threads:
            thread.join(timeout_s)

    def _work(self, localizer: L) -> None:
        while (item := self._jobs.get()) is not _STOP:
            job, future = item
            if not future.set_running_or_notify_cancel():
                continue
            with self._lock:
                self._busy += 1
            start = time.perf_counter()
            try:
                future.set_result(job(localizer))
            except Exception as error:  # the worker must survive any job
                future.set_exception(error)
            finally:
                self._finished(time.perf_counter() - start)

    def _finished(self, seconds: float) -> None:
        with self._lock:
            self._busy -= 1
            self._mean_seconds = seconds if self._mean_seconds is None else (
                (1 - _SMOOTHING) * self._mean_seconds + _SMOOTHING * seconds)
