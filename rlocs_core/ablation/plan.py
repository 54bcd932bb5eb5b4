"""What an ablation runs: the spec's rows resolved to recipes, its bound columns, its cells.

A row's recipe is resolved once per dataset directory (its ``set:`` overrides may name the
directory as ``{data}``). Two recipes share a map when their *mapping part* agrees: the
plugins and params of the stages that build the map (local feature, matcher, global
descriptor, segmenter), the ``mapping:`` settings, those plugins' versions and the digests of
their source files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlocs_core.ablation.spec import ColumnSpec, RowSpec, TableSpec
from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.config.recipe import COMPONENT_KINDS, FILTER_KIND, Recipe
from rlocs_core.errors import InputError, RecipeError
from rlocs_core.registry.digests import json_digest, source_digest
from rlocs_core.registry.discovery import Registry, default_registry
from rlocs_core.registry.recipes import load_recipe, recipe_snapshot

MAPPING_STAGES = ("local_feature", "matcher", "global_descriptor", "first_global_descriptor",
                  "segmenter")


@dataclass(frozen=True)
class Cell:
    """One (row, column) of the table."""

    row: int
    column: int
    id: str


@dataclass
class Plan:
    spec: TableSpec
    spec_path: Path
    bindings: dict[str, list[Path]]
    columns: list[int]
    skipped_columns: list[str]
    cells: list[Cell]
    registry: Registry
    row_errors: dict[int, str] = field(default_factory=dict)
    _recipes: dict[tuple[int, Path], Recipe] = field(default_factory=dict)

    def row(self, cell: Cell) -> RowSpec:
        return self.spec.rows[cell.row]

    def column(self, cell: Cell) -> ColumnSpec:
        return self.spec.columns[cell.column]

    def datasets(self, cell: Cell) -> list[Path]:
        return self.bindings[self.column(cell).data]

    def recipe(self, row: int, dataset: Path) -> Recipe:
        """Row ``row``'s recipe for ``dataset`` (resolved and validated at planning)."""
        return self._recipes[row, dataset]

    def snapshot(self, row: int, dataset: Path) -> dict[str, Any] | None:
        """The resolved recipe with plugin versions; None for a row whose recipe failed."""
        if row in self.row_errors:
            return None
        return recipe_snapshot(self.recipe(row, dataset), self.registry)


def make_plan(spec: TableSpec, spec_path: Path, bindings: dict[str, list[Path]],
              registry: Registry | None = None) -> Plan:
    """The cells of ``spec`` over the bound datasets. Every recipe is loaded here: a row whose
    recipe does not load (a typo, or a plugin not installed yet) keeps the error, and its
    cells fail with it while the other rows run."""
    registry = registry or default_registry()
    unknown = sorted(set(bindings) - {column.data for column in spec.columns})
    if unknown:
        raise InputError(f"--data {unknown[0]}=...: {spec_path} has no column on a dataset "
                         f"named {unknown[0]!r}; its datasets: "
                         f"{', '.join(sorted({c.data for c in spec.columns}))}")
    columns = [i for i, column in enumerate(spec.columns) if column.data in bindings]
    skipped = [f"{_column_title(spec.columns[i])} (no --data {spec.columns[i].data}=PATH)"
               for i in range(len(spec.columns)) if i not in columns]
    if not columns:
        needed = ", ".join(sorted({c.data for c in spec.columns}))
        raise InputError(f"{spec_path}: no column's dataset is bound; give --data NAME=PATH "
                         f"for at least one of: {needed}")
    plan = Plan(spec, spec_path, bindings, columns, skipped,
                [Cell(r, c, f"{row.key}--{spec.columns[c].key}")
                 for r, row in enumerate(spec.rows) for c in columns], registry)
    for r, row in enumerate(spec.rows):
        for dataset in {d for c in columns for d in bindings[spec.columns[c].data]}:
            try:
                plan._recipes[r, dataset] = _load_row_recipe(spec_path, r, row, dataset,
                                                             registry)
            except RecipeError as error:
                plan.row_errors[r] = str(error)
    return plan


def _column_title(column: ColumnSpec) -> str:
    return f"{column.group} {column.label}" if column.group else column.label


def _load_row_recipe(spec_path: Path, index: int, row: RowSpec, dataset: Path,
                     registry: Registry) -> Recipe:
    local = spec_path.parent / row.recipe
    path = local if local.is_file() else resolve_recipe_path(Path(row.recipe))
    overrides = [value.replace("{data}", str(dataset)) for value in row.set]
    try:
        return load_recipe(path, overrides, registry)
    except RecipeError as error:
        raise RecipeError(f"rows[{index}] ({row.display}) of {spec_path}: {error}") from None


def mapping_part(recipe: Recipe, registry: Registry) -> dict[str, Any]:
    """What of ``recipe`` decides the map it builds (see the module docstring)."""
    part: dict[str, Any] = {"mapping": recipe.mapping.model_dump(mode="json")}
    for stage in MAPPING_STAGES:
        component = getattr(recipe, stage)
        if component is None:
            part[stage] = None
            continue
        info = registry.get(COMPONENT_KINDS[stage], component.plugin)
        part[stage] = {**info.identity(component.params), "source": source_digest(info.cls)}
    return part


def localization_part(recipe: Recipe, registry: Registry) -> dict[str, Any]:
    """What of ``recipe`` decides its localization results on a given map: everything but
    its name, description, thresholds and worker count, plus every plugin's source digest."""
    snapshot = recipe_snapshot(recipe, registry)
    for key in ("name", "description", "evaluation", "execution"):
        snapshot.pop(key, None)
    sources = {stage: source_digest(registry.get(COMPONENT_KINDS[stage], c.plugin).cls)
               for stage, c in recipe.components().items()}
    sources.update({where: source_digest(registry.get(FILTER_KIND, c.plugin).cls)
                    for where, c in recipe.filters()})
    return {"recipe": snapshot, "sources": sources}


def mapping_key(recipe: Recipe, registry: Registry, mapping_identity: str) -> str:
    """The key of the map ``recipe`` builds from the mapping session of that identity."""
    return json_digest({"part": mapping_part(recipe, registry), "session": mapping_identity})
