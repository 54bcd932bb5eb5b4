"""`rlocs plugins`, `rlocs recipe check` and `rlocs recipe list`: what is installed and
what a recipe resolves to."""

from __future__ import annotations

from typing import Any

from rlocs_core.cli.common import recipe_from_args
from rlocs_core.config.catalog import SHIPPED_RECIPES_DIR, describe, shipped_recipes
from rlocs_core.config.recipe import snapshot_to_yaml
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import recipe_snapshot


def command_plugins(args: Any) -> None:
    plugins = default_registry().all()
    rows = [("kind", "name", "package", "version")] + [
        (p.kind, p.name, p.package, p.version) for p in plugins
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print("  ".join(value.ljust(width) for value, width in zip(row, widths, strict=True)))
    if args.verbose:
        for p in plugins:
            print(f"\n{p.kind} {p.name}:")
            for field, info in p.cls.Params.model_fields.items():
                default = ("(required)" if info.is_required()
                           else repr(info.get_default(call_default_factory=True)))
                print(f"  {field} = {default}  {info.description or ''}".rstrip())


def command_recipe_check(args: Any) -> None:
    recipe = recipe_from_args(args)
    print(snapshot_to_yaml(recipe_snapshot(recipe)), end="")
    print(f"# {args.recipe}: valid", flush=True)


def command_recipe_list(args: Any) -> None:
    """`rlocs recipe list`: name and description of each shipped recipe."""
    recipes = shipped_recipes()
    width = max((len(path.stem) for path in recipes), default=0)
    print(f"recipes shipped in {SHIPPED_RECIPES_DIR} (give a name, e.g. --recipe default):")
    for path in recipes:
        print(f"  {path.stem.ljust(width)}  {describe(path)}")
