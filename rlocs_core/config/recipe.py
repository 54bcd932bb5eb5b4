"""YAML recipes: which plugin does each stage, with what parameters.

A recipe may start with ``extends: other.yaml`` (relative to its own file; where there is
no such file, a shipped recipe of that name, e.g. ``extends: default``); its keys are
then merged over the parent's, mappings key by key, everything else replaced. A component
whose ``plugin`` changes takes only the params the child gives.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    field_validator,
    model_validator,
)

from rlocs_core import __version__
from rlocs_core.config.catalog import shipped_recipe
from rlocs_core.config.validation import format_validation_error
from rlocs_core.errors import PluginError, RecipeError
from rlocs_core.registry.discovery import Registry, default_registry
from rlocs_core.retrieval.search import SearchSettings

PAPER_THRESHOLDS: list[tuple[float, float]] = [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)]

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


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Component(_Strict):
    """One stage: the plugin's name and its parameters (validated by the plugin)."""

    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)


class PairSelection(_Strict):
    """How mapping image pairs are chosen for matching and triangulation."""

    method: Literal["retrieval", "pose_proximity"] = "retrieval"
    top_k: PositiveInt = 5


class MappingSettings(_Strict):
    pairs: PairSelection = Field(default_factory=PairSelection)
    max_epipolar_error_px: PositiveFloat = 4.0
    max_reprojection_error_px: PositiveFloat = 4.0
    min_triangulation_angle_deg: float = Field(1.5, ge=0.0, le=90.0)
    exclude_labels: list[int] = Field(
        default_factory=list,
        description="drop map points whose voted label is one of these, e.g. Cityscapes' "
                    "dynamic classes [11, ..., 18]; needs a segmenter")
    extraction_batch: PositiveInt = Field(
        1, description="mapping images per LocalFeature.extract_batch call: more helps a "
                       "network on a GPU; on a CPU it only costs memory")
    descriptor_dtype: Literal["float32", "float16"] = Field(
        "float32", description="how the map stores local descriptors: float16 halves the "
                               "map's disk and page-cache size (see docs/benchmarks.md for its "
                               "effect on accuracy); localization reads them as float32")


class ClusteringSettings(_Strict):
    """DBSCAN over candidate poses (Module III). Distances mix metres and degrees:
    d = sqrt((Δposition / position_scale_m)² + (Δrotation / rotation_scale_deg)²)."""

    method: Literal["none", "dbscan"] = "dbscan"
    position_scale_m: PositiveFloat = 1.0
    rotation_scale_deg: PositiveFloat = 10.0
    eps: PositiveFloat = Field(1.0, description="DBSCAN radius, in units of the scales")
    min_samples: PositiveInt = Field(
        12, description="DBSCAN core weight: inliers a neighbourhood must hold"
    )


class CoarseSettings(_Strict):
    """How the initial pose is found from the retrieved candidates (Modules II-III)."""

    pose: Literal["pooled", "per_candidate"] = "per_candidate"
    clustering: ClusteringSettings = Field(default_factory=ClusteringSettings)
    rerank: bool = True
    min_candidate_inliers: PositiveInt = Field(
        8, description="a candidate pose with fewer PnP inliers is not verified"
    )

    @model_validator(mode="after")
    def _pooled_has_no_clusters(self) -> CoarseSettings:
        if self.pose == "pooled" and (self.clustering.method != "none" or self.rerank):
            raise ValueError(
                "pose: pooled solves one pose for all candidates, so there is nothing to "
                "cluster or re-rank; set clustering.method: none and rerank: false, or "
                "pose: per_candidate"
            )
        return self


class RefinementSettings(_Strict):
    """Module IV: iterative optimisation with observation constraints."""

    enabled: bool = False
    max_iterations: PositiveInt = 4
    point_descriptors: Literal["medoid", "all"] = "medoid"
    search_radius_px: PositiveFloat | None = Field(
        16.0, description="match a keypoint only with points projecting this close under the "
        "current pose; null: against every selected point"
    )
    ratio_threshold: float = Field(0.8, gt=0.0, le=1.0)
    subset_fractions: list[float] = Field(
        default_factory=lambda: [0.3, 0.5, 0.7], min_length=1,
        description="Monte-Carlo uncertainty: PnP on these shares of the matches",
    )
    samples_per_fraction: PositiveInt = 8
    position_scale_m: PositiveFloat = 0.05
    rotation_scale_deg: PositiveFloat = 0.5
    seed: int = 0

    @field_validator("subset_fractions")
    @classmethod
    def _fractions_in_range(cls, fractions: list[float]) -> list[float]:
        if any(not 0.0 < f < 1.0 for f in fractions):
            raise ValueError("each share must lie strictly between 0 and 1")
        return fractions


class LocalizationSettings(_Strict):
    retrieval_top_k: PositiveInt = 3
    min_inliers: PositiveInt = 12
    match_triangulated_only: bool = True
    coarse: CoarseSettings = Field(default_factory=CoarseSettings)
    refinement: RefinementSettings = Field(default_factory=RefinementSettings)


class EvaluationSettings(_Strict):
    thresholds: list[tuple[PositiveFloat, PositiveFloat]] = Field(
        default_factory=lambda: list(PAPER_THRESHOLDS), min_length=1
    )


class ExecutionSettings(_Strict):
    """Where independent units of work run (docs/scale-out.md); results never depend on it."""

    backend: Literal["serial", "threads", "ray"] = "threads"
    workers: PositiveInt = Field(1, description="threads, or Ray actors of one CPU each")
    address: str | None = Field(
        None, description="ray: the cluster to join (`auto`, `ray://HOST:10001`); null starts "
        "a local one with `workers` CPUs"
    )

    @model_validator(mode="after")
    def _backend_takes_its_settings(self) -> ExecutionSettings:
        if self.backend == "serial" and self.workers > 1:
            raise ValueError("backend: serial runs one item at a time; set workers: 1, or "
                             "backend: threads (or ray) for more workers")
        if self.address is not None and self.backend != "ray":
            raise ValueError("address: is the Ray cluster to join; set backend: ray, or remove "
                             "address")
        return self


class Recipe(_Strict):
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


def load_recipe(
    path: Path | str, overrides: list[str] | tuple[str, ...] = (), registry: Registry | None = None
) -> Recipe:
    """Read, merge, validate a recipe; component params come back with defaults filled in.

    ``overrides`` are ``dotted.key=yaml_value`` strings applied last (the CLI's ``--set``).
    """
    path = Path(path)
    raw = _read_with_parents(path, chain=())
    for override in overrides:
        _apply_override(raw, override)
    blame = _blame(path, overrides)
    try:
        recipe = Recipe.model_validate(raw)
    except ValidationError as error:
        raise RecipeError(format_validation_error(error, blame, Recipe)) from None
    registry = registry or default_registry()
    for stage, component in recipe.components().items():
        _resolve_component(registry, COMPONENT_KINDS[stage], stage, component, blame)
    for where, component in recipe.filters():
        _resolve_component(registry, FILTER_KIND, where, component, blame)
    _check_matcher_accepts(registry, recipe, blame)
    return recipe


def _check_matcher_accepts(registry: Registry, recipe: Recipe, blame: Callable[[str], str]
                           ) -> None:
    """The matcher must suit the local feature (``Matcher.recipe_mismatch``): LightGlue's
    weights are trained for one descriptor, a hybrid needs one matcher per feature."""
    matcher = registry.get("matcher", recipe.matcher.plugin).cls
    mismatch = matcher.recipe_mismatch(recipe.local_feature.plugin, recipe.local_feature.params,
                                       recipe.matcher.params)
    if mismatch is not None:
        raise RecipeError(f"{blame('matcher.plugin')}: matcher.plugin: {mismatch}")


def _blame(path: Path, overrides: list[str] | tuple[str, ...]) -> Callable[[str], str]:
    """Who set the value at a dotted key path: the last ``--set`` on that path (or on a
    mapping around it, or inside it), else the recipe file."""
    keys = [(override, override.partition("=")[0].split(".")) for override in overrides]

    def source(location: str) -> str:
        parts = location.replace("[", ".").replace("]", "").split(".")
        for override, key in reversed(keys):
            common = min(len(key), len(parts))
            if key[:common] == parts[:common]:
                return f"--set {override}"
        return str(path)

    return source


def _resolve_component(
    registry: Registry, kind: str, where: str, component: Component,
    blame: Callable[[str], str],
) -> None:
    """Check the plugin exists and replace its params by the validated, complete ones."""
    try:
        info = registry.get(kind, component.plugin)
    except PluginError as error:
        raise RecipeError(f"{blame(f'{where}.plugin')}: {where}.plugin: {error}") from None
    try:
        params = info.cls.Params.model_validate(component.params)
    except ValidationError as error:
        # Validated here rather than by the registry, to name each key's own source.
        raise RecipeError(format_validation_error(
            error, lambda key: f"{blame(f'{where}.params.{key}')}: {where}.params",
            info.cls.Params,
        )) from None
    component.params = params.model_dump(mode="json")


def build_component(recipe: Recipe, stage: str, registry: Registry | None = None) -> Any:
    """Instantiate the plugin of one stage (None for an optional stage left unset)."""
    component = recipe.components().get(stage)
    if component is None:
        return None
    return (registry or default_registry()).create(
        COMPONENT_KINDS[stage], component.plugin, component.params, f"{stage}.params"
    )


def build_filters(recipe: Recipe, registry: Registry | None = None) -> list[Any]:
    """Instantiate the observation filters, in recipe order."""
    registry = registry or default_registry()
    return [registry.create(FILTER_KIND, c.plugin, c.params, f"{where}.params")
            for where, c in recipe.filters()]


def recipe_snapshot(recipe: Recipe, registry: Registry | None = None) -> dict[str, Any]:
    """The resolved recipe plus the package and version of every plugin and of rlocs."""
    registry = registry or default_registry()
    snapshot = recipe.model_dump(mode="json")
    snapshot[SNAPSHOT_VERSIONS_KEY] = versions = {"rlocs": __version__}
    for stage, component in recipe.components().items():
        info = registry.get(COMPONENT_KINDS[stage], component.plugin)
        versions[stage] = {"package": info.package, "version": info.version}
    for where, component in recipe.filters():
        info = registry.get(FILTER_KIND, component.plugin)
        versions[where] = {"package": info.package, "version": info.version}
    return snapshot


def snapshot_to_yaml(snapshot: dict[str, Any]) -> str:
    return yaml.safe_dump(snapshot, sort_keys=False)


def _read_with_parents(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    resolved = path.resolve()
    if resolved in chain:
        cycle = " -> ".join(str(p) for p in (*chain, resolved))
        raise RecipeError(f"{path}: extends: recipes extend each other in a cycle: {cycle}")
    if not path.is_file():
        raise RecipeError(f"recipe file {path} does not exist; give the path of a .yaml recipe "
                          "or the name of a shipped one (`rlocs recipe list`)")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise RecipeError(f"{path}: not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise RecipeError(f"{path}: a recipe must be a mapping of keys, got {type(data).__name__}")
    # A snapshot (a map's rlocs/recipe.yaml) records the plugin versions that made it: a
    # record, not a setting, so it is ignored and the snapshot loads as a recipe.
    if isinstance(data.get(SNAPSHOT_VERSIONS_KEY), dict):
        del data[SNAPSHOT_VERSIONS_KEY]
    parent_name = data.pop("extends", None)
    if parent_name is None:
        return data
    if not isinstance(parent_name, str):
        raise RecipeError(f"{path}: extends: must be the path of another recipe")
    parent_path = path.parent / parent_name
    if not parent_path.is_file():  # `extends: default` from anywhere: the shipped recipe
        parent_path = shipped_recipe(parent_name) or parent_path
    parent = _read_with_parents(parent_path, (*chain, resolved))
    return _merge(parent, data)


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in override.items():
        old = merged.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            if "plugin" in value and value["plugin"] != old.get("plugin"):
                merged[key] = value
            else:
                merged[key] = _merge(old, value)
        else:
            merged[key] = value
    return merged


def _override_child(target: Any, part: str, override: str) -> dict[str, Any]:
    """The mapping at ``part`` of ``target``: a key, or an index into a list (the parts of a
    hybrid: ``local_feature.params.features.0.params.max_size=768``)."""
    if isinstance(target, list):
        if not part.isdigit() or int(part) >= len(target):
            raise RecipeError(f"--set {override!r}: {part} is not an index of a list of "
                              f"{len(target)}")
        child = target[int(part)]
    else:
        if target.get(part) is None:  # absent, or an optional stage set to null
            target[part] = {}
        child = target[part]
    if not isinstance(child, dict | list):
        raise RecipeError(f"--set {override!r}: {part} is not a mapping")
    return child


def _apply_override(raw: dict[str, Any], override: str) -> None:
    key, sep, value = override.partition("=")
    if not sep or not key:
        raise RecipeError(f"--set {override!r}: write it as dotted.key=value")
    *parents, leaf = key.split(".")
    target: Any = raw
    for part in parents:
        target = _override_child(target, part, override)
    if isinstance(target, list):
        raise RecipeError(f"--set {override!r}: set the keys of a list item one by one "
                          f"({key}.KEY=VALUE)")
    try:
        update = {leaf: yaml.safe_load(value)}
    except yaml.YAMLError as error:
        problem = " ".join(str(error).split())
        raise RecipeError(f"--set {override!r}: the value is not valid YAML: {problem}") from None
    target.update(_merge(target, update))
