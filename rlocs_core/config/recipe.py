"""A recipe: which plugin does each stage, with what parameters, and every stage's settings.

Read from YAML by ``config.files.read_recipe``; plugin parameters are validated by their
plugins in ``registry.recipes.load_recipe``.
"""

from __future__ import annotations

from typing import Any

import yaml
from pydantic import BaseModel, Field, PrivateAttr, model_validator

from rlocs_core.config.settings import (
    EvaluationSettings,
    ExecutionSettings,
    LocalizationSettings,
    MappingSettings,
    SearchSettings,
    StrictModel,
)

# Stage name in a recipe -> plugin kind. The order is the order of the pipeline.
COMPONENT_KINDS = {
    "local_feature": "local_feature",
    "matcher": "matcher",
    "global_descriptor": "global_descriptor",
    "segmenter": "segmenter",
    "pose_solver": "pose_solver",
}
# Optional stages: a recipe may leave them out (``segmenter: null``).
OPTIONAL_STAGES = ("segmenter",)
# The list of ObservationFilters of Module IV: recipe key and plugin kind.
FILTERS_KEY = "observation_filters"
FILTER_KIND = "observation_filter"
# The key under which a snapshot records plugin versions; ignored when a snapshot is loaded.
SNAPSHOT_VERSIONS_KEY = "versions"


class Component(StrictModel):
    """One stage: the plugin's name and its parameters (validated by the plugin).

    ``params`` is the plain mapping a snapshot records; ``validated`` is the plugin's own
    ``Params`` model for it, set when the recipe is loaded and built from as it is.
    """

    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)
    _validated: BaseModel | None = PrivateAttr(default=None)

    @property
    def validated(self) -> BaseModel | None:
        """The plugin's ``Params`` for ``params``, or None before the recipe is resolved."""
        return self._validated

    def set_validated(self, params: BaseModel) -> None:
        """Keep the plugin's validated ``params``; the plain mapping gets its defaults."""
        self._validated = params
        self.params = params.model_dump(mode="json")


class Recipe(StrictModel):
    """A whole pipeline. Components are validated against their plugins on load."""

    name: str
    description: str = ""
    local_feature: Component
    matcher: Component
    global_descriptor: Component
    segmenter: Component | None = None
    pose_solver: Component
    observation_filters: list[Component] = Field(default_factory=list)
    mapping: MappingSettings = Field(default_factory=MappingSettings)
    localization: LocalizationSettings = Field(default_factory=LocalizationSettings)
    # Nearest-neighbour search of mapping pairs and query retrieval (retrieval/search.py).
    retrieval: SearchSettings = Field(default_factory=SearchSettings)
    evaluation: EvaluationSettings = Field(default_factory=EvaluationSettings)
    execution: ExecutionSettings = Field(default_factory=ExecutionSettings)

    @model_validator(mode="after")
    def _exclusion_needs_a_segmenter(self) -> Recipe:
        if self.mapping.exclude_labels and self.segmenter is None:
            raise ValueError("mapping.exclude_labels drops map points by their voted label, "
                             "but the recipe has no `segmenter:` to label them; add one, or "
                             "remove mapping.exclude_labels")
        return self

    def components(self) -> dict[str, Component]:
        """The single-plugin stages the recipe sets (optional ones left out when unset)."""
        stages = {stage: getattr(self, stage) for stage in COMPONENT_KINDS}
        return {stage: c for stage, c in stages.items() if c is not None}

    def filters(self) -> list[tuple[str, Component]]:
        """The observation filters in order, each with its key path for messages."""
        return [(f"{FILTERS_KEY}[{i}]", c) for i, c in enumerate(self.observation_filters)]




def snapshot_to_yaml(snapshot: dict[str, Any]) -> str:
    """A recipe snapshot as YAML, keys in recipe order."""
    return yaml.safe_dump(snapshot, sort_keys=False)
