"""One interface for independent units of work: serial, a thread pool, or a Ray cluster.

Work is given either as a plain function, which always runs in this process, or as a
``Task``, which the Ray backend can ship to other processes (docs/scale-out.md).
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeVar

from pydantic import BaseModel
from tqdm import tqdm

from rlocs_core.interfaces import Plugin

if TYPE_CHECKING:
    from rlocs_core.config.recipe import ExecutionSettings

Item = TypeVar("Item")
Result = TypeVar("Result")
Backend = Literal["serial", "threads", "ray"]


@dataclass(frozen=True)
class PluginBlueprint:
    """A plugin as its class and validated params: what a worker needs to build it again."""

    cls: type[Plugin]
    params: BaseModel

    @classmethod
    def of(cls, plugin: Plugin) -> PluginBlueprint:
        return cls(type(plugin), plugin.params)

    def build(self) -> Plugin:
        return self.cls(self.params)


class Task(ABC, Generic[Item, Result]):
    """One function over many items, in a form another process can rebuild.

    A task's attributes are plugins and small data. Pickled (for Ray), every plugin becomes
    its ``PluginBlueprint`` and is built again once per worker, when the task arrives, so no
    torch model travels with the items; attributes whose name starts with ``_`` are what
    ``prepare`` builds (a loaded map) and are left out.
    """

    def prepare(self) -> None:
        """Build what ``run`` needs beyond the plugins; called once per worker."""

    @abstractmethod
    def run(self, item: Item) -> Result:
        """The result of one item."""

    def local(self) -> Callable[[Item], Result]:
        """The function of one item in this process (prepared once)."""
        self.prepare()
        return self.run

    def __getstate__(self) -> dict[str, Any]:
        return {key: PluginBlueprint.of(value) if isinstance(value, Plugin) else value
                for key, value in self.__dict__.items() if not key.startswith("_")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update({key: value.build() if isinstance(value, PluginBlueprint) else value
                              for key, value in state.items()})


Work = Callable[[Item], Result] | Task[Item, Result]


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
        function = work.local() if isinstance(work, Task) else work
        # Plain functions stay in this process under Ray too: at most one thread per core.
        threads = self.workers if self.backend == "threads" else min(self.workers,
                                                                     os.cpu_count() or 1)
        if self.backend == "serial" or threads == 1 or len(items) <= 1:
            for index, item in enumerate(items):
                yield index, function(item)
            return
        yield from _threaded(function, items, threads)


def _threaded(function: Callable[[Item], Result], items: list[Item], threads: int
              ) -> Iterator[tuple[int, Result]]:
    with ThreadPoolExecutor(threads) as pool:
        futures: dict[Future[Result], int] = {pool.submit(function, item): index
                                              for index, item in enumerate(items)}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        finally:  # an error, or a caller that stopped reading: don't start the rest
            for future in futures:
                future.cancel()
