"""The plugins a recipe names, built once, with the identities outputs record."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rlocs_core.interfaces import GlobalDescriptor, LocalFeature, Matcher, PoseSolver
from rlocs_core.recipe import COMPONENT_KINDS, Recipe, build_component
from rlocs_core.registry import Registry, default_registry


@dataclass
class Components:
    local_feature: LocalFeature
    matcher: Matcher
    global_descriptor: GlobalDescriptor
    pose_solver: PoseSolver
    identities: dict[str, dict[str, Any]]

    @classmethod
    def from_recipe(cls, recipe: Recipe, registry: Registry | None = None) -> Components:
        registry = registry or default_registry()
        identities = {
            stage: registry.get(COMPONENT_KINDS[stage], component.plugin).identity(
                component.params
            )
            for stage, component in recipe.components().items()
        }
        built = {stage: build_component(recipe, stage, registry) for stage in COMPONENT_KINDS}
        return cls(identities=identities, **built)
