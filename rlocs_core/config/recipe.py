"""A recipe: which plugin does each stage, with what parameters, and every stage's settings.

Read from YAML by ``config.files.read_recipe``; plugin parameters are validated by their
plugins in ``registry.recipes.load_recipe``.
"""

from __future__ import annotations

from typing import Any

import yaml
from pydantic import Field, model_validator

from rlocs_core.config.settings import (
    Component,
    EvaluationSettings,
    ExecutionSettings,
    LocalizationSettings,
    MappingSettings,
    SearchSettings,
)
from rlocs_core.params import StrictModel

# Stage name in a recipe -> plugin kind. The order is the order of the pipeline.
COMPONENT_KINDS = {
    "local_feature": "local_feature",
    "matcher": "matcher",
    "global_descriptor": "global_descriptor",
    "first_global_descriptor": "global_descriptor",
    "segmenter": "segmenter",
    "pose_solver": "pose_solver",
}
# Optional stages: a recipe may leave them out (``segmenter: null``).
OPTIONAL_STAGES = ("first_global_descriptor", "segmenter")
# The list of ObservationFilters of Module IV: recipe key and plugin kind.
FILTERS_KEY = "observation_filters"
FILTER_KIND = "observation_filter"
# The key under which a snapshot records plugin versions; ignored when a snapshot is loaded.
SNAPSHOT_VERSIONS_KEY = "versions"


class Recipe(StrictModel):
    """A whole pipeline. Components are validated against their plugins on load."""

    name: str
    description: str = ""
    local_feature: Component
    matcher: Component
    global_descriptor: Component
    # A cheaper retrieval tried first (docs/retrieval.md, "Two-tier retrieval"): where its
    # candidates give a confirmed pose, ``global_descriptor`` is never computed for the query.
    first_global_descriptor: Component | None = None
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

    @model_validator(mode="after")
    def _first_tier_needs_clusters(self) -> Recipe:
        if self.first_global_descriptor is not None and \
                self.localization.coarse.pose == "pooled":
            raise ValueError("first_global_descriptor: its pose stands where candidates agree, "
                             "and localization.coarse.pose: pooled makes no candidate poses; "
                             "set first_global_descriptor: null, or coarse.pose: per_candidate")
        return self

    def components(self) -> dict[str, Component]:
        """The single-plugin stages the recipe sets (optional ones left out when unset)."""
        stages = {stage: getattr(self, stage) for stage in COMPONENT_KINDS}
        return {stage: c for stage, c in stages.items() if c is not None}

    def filters(self) -> list[tuple[str, Component]]:
        """The observation filters in order, each with its key path for messages."""
        return [(f"{FILTERS_KEY}[{i}]", c) for i, c in enumerate(self.observation_filters)]

    def learned_step(self) -> Recipe | None:
        """The recipe of the map's learned part and of escalation's last step (docs/night.md),
        or None where the step is off: this recipe with the learned local feature and matcher,
        localizing from the candidates the earlier steps reached, its only escalation the
        grow step (conditioning is the first feature's, and the step does not recurse), no
        first tier (it is given the first attempt's global descriptor), and the step's own
        ``min_confidence``."""
        escalation = self.localization.escalation
        learned = escalation.learned
        if not (escalation.enabled and learned.enabled):
            return None
        more = escalation.more_candidates
        top_k = max(self.localization.retrieval_top_k, more.top_k if more.enabled else 0)
        localization = self.localization.model_copy(update={
            "retrieval_top_k": top_k, "min_confidence": learned.min_confidence,
            "escalation": escalation.model_copy(update={
                "conditioning": escalation.conditioning.model_copy(update={"enabled": False}),
                "more_candidates": more.model_copy(update={"enabled": False}),
                "learned": learned.model_copy(update={"enabled": False}),
            }),
        })
        return self.model_copy(update={
            "name": f"{self.name}+learned", "local_feature": learned.local_feature,
            "matcher": learned.matcher, "localization": localization,
            "first_global_descriptor": None})




def snapshot_to_yaml(snapshot: dict[str, Any]) -> str:
    """A recipe snapshot as YAML, keys in recipe order."""
    return yaml.safe_dump(snapshot, sort_keys=False)
