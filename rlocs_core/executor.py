"""One interface for independent units of work: serial now, a local pool, later a cluster."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from tqdm import tqdm

Item = TypeVar("Item")
Result = TypeVar("Result")


class Executor:
    """Maps a function over items, in order, showing progress on stderr."""

    def __init__(self, workers: int = 1, show_progress: bool = True) -> None:
        self.workers = workers
        self.show_progress = show_progress

    def map(
        self, function: Callable[[Item], Result], items: Iterable[Item], description: str
    ) -> Iterator[Result]:
        items = list(items)
        progress = tqdm(total=len(items), desc=description, unit="item", leave=False,
                        disable=not self.show_progress)
        try:
            if self.workers == 1:
                for item in items:
                    yield function(item)
                    progress.update()
            else:
                # Threads: OpenCV, torch and pycolmap release the GIL in their heavy loops.
                with ThreadPoolExecutor(self.workers) as pool:
                    for result in pool.map(function, items):
                        yield result
                        progress.update()
        finally:
            progress.close()
