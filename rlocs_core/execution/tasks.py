"""Work in a form another process can rebuild: a ``Task`` over items, and the blueprints
of the plugins it holds (the Ray backend pickles tasks; docs/scale-out.md)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pydantic import BaseModel

from rlocs_core.interfaces import Plugin

Item = TypeVar("Item")
Result = TypeVar("Result")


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
