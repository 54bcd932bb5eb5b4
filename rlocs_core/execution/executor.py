"""One interface for independent units of work: serial, a thread pool, or a Ray cluster.

Work is given either as a plain function, which always runs in this process, or as a
``Task``, which the Ray backend can ship to other processes (docs/scale-out.md).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from typing import TYPE_CHECKING, Literal

from tqdm import tqdm

from rlocs_core.execution.tasks import Item, Result, Task, Work

if TYPE_CHECKING:
    from rlocs_core.config.settings import ExecutionSettings

Backend = Literal["serial", "threads", "ray"]

class Executor:
    """Maps work over items, showing progress on stderr.

    ``backend``: ``serial`` (one item at a time), ``threads`` (``workers`` threads: OpenCV,
    torch and pycolmap release the GIL in their heavy loops; one worker is serial) or ``ray``
    (``workers`` Ray actors for ``Task`` work, on the cluster at ``address`` or a local one).
    """

    def __init__(self, workers: int = 1, show_progress: bool = True,
                 backend: Backend = "threads", address: str | None = None) -> None:
        self.workers = workers
        self.show_progress = show_progress
        self.backend = backend
        self.address = address

    @classmethod
    def from_settings(cls, settings: ExecutionSettings, show_progress: bool = True) -> Executor:
        """The executor a recipe's ``execution:`` section asks for."""
        return cls(settings.workers, show_progress, settings.backend, settings.address)

    def map(self, work: Work, items: Iterable[Item], description: str) -> Iterator[Result]:
        """Results in the order of ``items``."""
        waiting: dict[int, Result] = {}
        position = 0
        for index, result in self.map_unordered(work, items, description):
            waiting[index] = result
            while position in waiting:
                yield waiting.pop(position)
                position += 1

    def map_unordered(self, work: Work, items: Iterable[Item], description: str,
                      done: int = 0) -> Iterator[tuple[int, Result]]:
        """(index in ``items``, result) as each finishes; the progress bar starts at ``done``
        (units finished by an earlier run) of ``done + len(items)``."""
        items = list(items)
        progress = tqdm(total=done + len(items), initial=done, desc=description, unit="item",
                        leave=False, disable=not self.show_progress)
        try:
            for finished in self._completed(work, items):
                yield finished
                progress.update()
        finally:
            progress.close()

    def _completed(self, work: Work, items: list[Item]) -> Iterator[tuple[int, Result]]:
        if isinstance(work, Task) and self.backend == "ray" and items:
            from rlocs_core.execution.ray_backend import ray_map  # Ray is an optional extra

            yield from ray_map(work, items, self.workers, self.address)
            return
        # Plain functions stay in this process under Ray too: at most one thread per core.
        threads = self.workers if self.backend == "threads" else min(self.workers,
                                                                     os.cpu_count() or 1)
        if self.backend == "serial" or threads == 1 or len(items) <= 1:
            function = work.local() if isinstance(work, Task) else work
            for index, item in enumerate(items):
                yield index, function(item)
            return
        yield from _threaded(_per_thread(work), items, threads)


def _per_thread(work: Work) -> Callable[[Item], Result]:
    """The function of one item for a pool thread. A ``Task`` gets one instance per thread:
    the first thread runs ``work`` itself, every other its ``replica()``, built (and
    prepared) in that thread on its first item, so no two threads share a plugin. A plain
    function is shared as it is: what it closes over is its caller's affair."""
    if not isinstance(work, Task):
        return work
    own = threading.local()
    lock = threading.Lock()
    unclaimed = [work]

    def run(item: Item) -> Result:
        function = getattr(own, "function", None)
        if function is None:
            with lock:
                task = unclaimed.pop() if unclaimed else None
            function = own.function = (task or work.replica()).local()
        return function(item)

    return run


def _threaded(function: Callable[[Item], Result], items: list[Item], threads: int
              ) -> Iterator[tuple[int, Result]]:
    with ThreadPoolExecutor(threads) as pool:
        futures: dict[Future[Result], int] = {pool.submit(function, item): index
                                              for index, item in enumerate(items)}
        reported: set[Future[Result]] = set()
        try:
            for future in as_completed(futures):
                error = future.exception()
                if error is not None:
                    failures = {futures[future]: error}
                    yield from _finish_running(futures, reported | {future}, failures)
                    # Of the items that failed, the first in order: the same message
                    # whichever thread was faster (items start in order).
                    raise failures[min(failures)]
                reported.add(future)
                yield futures[future], future.result()
        finally:  # an error, or a caller that stopped reading: don't start the rest
            for future in futures:
                future.cancel()


def _finish_running(futures: dict[Future[Result], int], reported: set[Future[Result]],
                    failures: dict[int, BaseException]) -> Iterator[tuple[int, Result]]:
    """After an item failed: the rest is not started, and what other threads were already
    doing is finished and reported, so that a journal keeps it and a resumed run need not
    do it again; those that fail too are added to ``failures`` (by item index)."""
    for future in futures:
        future.cancel()
    running = [future for future in futures if future not in reported and not future.cancelled()]
    for future in as_completed(running):
        error = future.exception()
        if error is None:
            yield futures[future], future.result()
        else:
            failures[futures[future]] = error
