"""What several commands read from their arguments: the recipe, the cache, thresholds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.config.recipe import Recipe
from rlocs_core.config.settings import PAPER_THRESHOLDS
from rlocs_core.errors import RecipeError
from rlocs_core.maps.feature_cache import default_cache_dir
from rlocs_core.registry.recipes import load_recipe


def recipe_from_args(args: Any) -> Recipe:
    """The recipe a command names (RECIPE or --recipe), with its --set overrides."""
    if args.recipe is None:
        raise RecipeError(f"rlocs {args.command}: give a recipe, as RECIPE or --recipe RECIPE "
                          "(e.g. `default`, the shipped recipes/default.yaml)")
    return load_recipe(resolve_recipe_path(args.recipe), args.overrides)


def cache_root(args: Any) -> Path | None:
    """The feature cache of --cache (default: $RLOCS_CACHE or ~/.cache/rlocs), or None."""
    if args.no_cache:
        return None
    return args.cache or default_cache_dir()


def parse_thresholds(text: str | None, recipe: Recipe | None) -> list[tuple[float, float]]:
    """--thresholds METRES,DEGREES;...; else the recipe's, else the paper's."""
    if text is None:
        return list(recipe.evaluation.thresholds) if recipe else list(PAPER_THRESHOLDS)
    thresholds = []
    for part in text.replace(" ", "").split(";"):
        try:
            metres, degrees = (float(v) for v in part.split(","))
        except ValueError:
            raise RecipeError(
                f"--thresholds: {part!r} is not METRES,DEGREES; write e.g. '0.25,2;0.5,5;5,10'"
            ) from None
        if metres <= 0 or degrees <= 0:
            raise RecipeError(f"--thresholds: {part!r}: both values must be positive")
        thresholds.append((metres, degrees))
    return thresholds
