"""The plugins a recipe names, built once, with the identities outputs record."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rlocs_core.config.recipe import (
    COMPONENT_KINDS,
    FILTER_KIND,
    Recipe,
    build_component,
    build_filters,
)
from rlocs_core.interfaces import (
    GlobalDescriptor,
    LocalFeature,
    Matcher,
    ObservationFilter,
    PoseSolver,
    Segmenter,
)
from rlocs_core.registry.discovery import Registry, default_registry


@dataclass
class Components:
    local_feature: LocalFeature
    matcher: Matcher
    global_descriptor: GlobalDescriptor
    pose_solver: PoseSolver
    identities: dict[str, dict[str, Any]]
    segmenter: Segmenter | None = None
    observation_filters: list[ObservationFilter] = field(default_factory=list)

    @classmethod
    def from_recipe(cls, recipe: Recipe, registry: Registry | None = None) -> Components:
        registry = registry or default_registry()
        identities = {
            stage: registry.get(COMPONENT_KINDS[stage], component.plugin).identity(
                component.params
            )
            for stage, component in recipe.components().items()
        }
        identities.update({
            where: registry.get(FILTER_KIND, component.plugin).identity(component.params)
            for where, component in recipe.filters()
        })
        built = {stage: build_component(recipe, stage, registry) for stage in COMPONENT_KINDS}
        return cls(identities=identities, observation_filters=build_filters(recipe, registry),
                   **built)
