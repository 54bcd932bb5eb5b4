"""The Ray backend of ``Executor``: ``workers`` actors, each building a task's plugins once,
kept for the next task.

Ray is an optional extra (``pip install 'rlocs[ray]'``) and is imported only here, when a
recipe sets ``execution.backend: ray``. Every worker reads the same paths as this process
(map, images, feature cache): on a cluster they must be on a shared file system
(docs/scale-out.md).
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from types import ModuleType
from typing import Any

from rlocs_core.errors import RecipeError
from rlocs_core.execution.tasks import Item, Result, Task


def import_ray() -> ModuleType:
    """The ``ray`` module, or a ``RecipeError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise RecipeError(
            "execution.backend: ray needs Ray, which is not installed; install the extra "
            "(pip install 'rlocs[ray]') or set execution.backend: threads"
        ) from None
    return ray


def connect(address: str | None, workers: int) -> ModuleType:
    """Ray, connected: to the cluster at ``address`` (``auto``, ``ray://HOST:10001``), or to a
    local cluster of ``workers`` CPUs started here. A connection made earlier in this process
    is reused. Ray's own settings apply, e.g. ``RAY_AUTH_MODE`` (token authentication)."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": "warning"}
    try:
        if address is None:
            ray.init(num_cpus=workers, **options)
        else:
            ray.init(address=address, **options)
    except (ConnectionError, ValueError, RuntimeError) as error:
        where = "a local Ray cluster" if address is None else f"execution.address {address!r}"
        raise RecipeError(f"cannot start or join {where}: {error}; check the address "
                          "(`auto` for the cluster of `ray start` on this node)") from None
    return ray


class _TaskWorker:
    """A Ray actor running the items of one task at a time; its plugins are built when the
    task arrives, once. The actor outlives the task, so a map build's steps and the queries
    after it pay a worker's start-up (importing torch, OpenCV, pycolmap) once, not per step."""

    def __init__(self) -> None:
        self.task: Task | None = None

    def take(self, task: Task) -> None:
        self.task = task
        task.prepare()

    def release(self) -> None:
        """Drop the task and what it built (a localizer holds its map)."""
        self.task = None

    def run(self, indexed: tuple[int, Any]) -> tuple[int, Any]:
        # Ray hands numpy arrays over read-only, straight from its shared object store; a
        # copy gives the plugins the writable arrays they get in-process (torch.from_numpy
        # on a read-only array warns, and a write through it would corrupt the store).
        index, item = indexed
        return index, self.task.run(copy.deepcopy(item))


# The actors of this process's Ray connection (by job id: one made before a ray.shutdown is
# gone), reused from one ``ray_map`` to the next.
_ACTORS: dict[str, list[Any]] = {}


def _actors(ray: ModuleType, count: int) -> list[Any]:
    """``count`` idle actors of one CPU each, started where fewer are held."""
    job = ray.get_runtime_context().get_job_id()
    held = _ACTORS.setdefault(job, [])
    for stale in [key for key in _ACTORS if key != job]:
        del _ACTORS[stale]
    actor_class = ray.remote(num_cpus=1)(_TaskWorker)
    held += [actor_class.remote() for _ in range(count - len(held))]
    return held[:count]


def ray_map(task: Task[Item, Result], items: list[Item], workers: int,
            address: str | None) -> Iterator[tuple[int, Result]]:
    """(index, result) of every item as it finishes, on ``workers`` actors of one CPU each.
    Stopped early (an error, Ctrl-C), the actors held are killed: one may still be running
    an item."""
    ray = connect(address, workers)
    actors = _actors(ray, min(workers, len(items)))
    shipped = ray.put(task)  # pickled once, not once per actor
    finished = False
    try:
        ray.get([actor.take.remote(shipped) for actor in actors])
        pool = ray.util.ActorPool(actors)
        yield from _raised_as_themselves(ray, pool.map_unordered(
            lambda actor, indexed: actor.run.remote(indexed), list(enumerate(items))))
        finished = True
    finally:
        if finished:
            for actor in actors:
                actor.release.remote()
        else:
            for actor in _ACTORS.pop(ray.get_runtime_context().get_job_id(), []):
                ray.kill(actor)


def _raised_as_themselves(ray: ModuleType, results: Iterator[Any]) -> Iterator[Any]:
    """``results``; an error raised in a worker is raised here as itself, so an
    ``InputError`` about a query image still reads as one (and the CLI exits 2)."""
    while True:
        try:
            value = next(results)
        except StopIteration:
            return
        except (ray.exceptions.RayTaskError, ray.exceptions.RayActorError) as error:
            cause = getattr(error, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None
            raise
        yield value
