"""The ``rlocs`` command line: plugins, recipe check, map, localize, evaluate, run, demo."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from rlocs_core import __version__
from rlocs_core.errors import RlocsError
from rlocs_core.workflows import (
    DEFAULT_RECIPE,
    command_demo,
    command_evaluate,
    command_localize,
    command_map,
    command_plugins,
    command_recipe_check,
    command_run,
)


def _add_recipe_arguments(
    parser: argparse.ArgumentParser, recipe_default: Path | None = None,
    recipe_help: str = "the recipe YAML file, or the name of a shipped one (default)",
) -> None:
    """The recipe, as RECIPE or --recipe RECIPE, and --set overrides."""
    if recipe_default is None:
        # Positional for the invocations in use; optional, so that --recipe also works and
        # `localize` can default to the map's recipe.
        parser.add_argument("recipe", type=Path, nargs="?", default=None, metavar="RECIPE",
                            help=recipe_help)
        parser.add_argument("--recipe", dest="recipe_option", type=Path, default=None,
                            metavar="RECIPE", help="the same, as an option")
    else:
        parser.add_argument("--recipe", type=Path, default=recipe_default,
                            help=f"the recipe YAML file (default: {recipe_default})")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a recipe value, e.g. --set localization.retrieval_top_k=5")


def _add_cache_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cache", type=Path, default=None,
                        help="feature cache directory (default: $RLOCS_CACHE or ~/.cache/rlocs)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")


def _add_thresholds_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--thresholds", default=None, metavar="M,DEG[;M,DEG...]",
        help="evaluation thresholds, e.g. '0.25,2;0.5,5;5,10' (default: the recipe's)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rlocs",
        description="Visual re-localization: build a map from posed images, localize new "
                    "photos against it, evaluate against ground truth.",
    )
    parser.add_argument("--version", action="version", version=f"rlocs {__version__}")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    # --quiet is accepted after the command too; SUPPRESS keeps a sub-command from
    # resetting a --quiet given before it.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress bars")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_command = partial(commands.add_parser, parents=[common])

    _add_inspection_commands(add_command)
    _add_mapping_commands(add_command)
    _add_evaluation_commands(add_command)
    _add_run_command(add_command)
    _add_demo_command(add_command)
    return parser


def _add_inspection_commands(add_command: Callable[..., argparse.ArgumentParser]) -> None:
    """`plugins` and `recipe check`: what is installed, what a recipe resolves to."""
    plugins = add_command("plugins", help="list installed plugins",
                                  description="List every plugin found through entry points.")
    plugins.add_argument("--verbose", action="store_true", help="show each plugin's parameters")
    plugins.set_defaults(handler=command_plugins)

    recipe = add_command("recipe", help="recipe tools")
    recipe_commands = recipe.add_subparsers(dest="recipe_command", required=True)
    check = recipe_commands.add_parser(
        "check", help="validate a recipe and print it resolved",
        description="Validate a recipe against its plugins and print it with defaults filled "
                    "in, extends: merged and plugin versions.",
    )
    _add_recipe_arguments(check)
    check.set_defaults(handler=command_recipe_check)


def _add_mapping_commands(add_command: Callable[..., argparse.ArgumentParser]) -> None:
    """`map` and `localize`: the two halves of the pipeline."""
    mapping = add_command(
        "map", help="build a map from a mapping session with known poses",
        description="Extract features, pick pairs, match, verify with the known poses, "
                    "triangulate, and write the map directory.",
    )
    _add_recipe_arguments(mapping)
    mapping.add_argument("--mapping", type=Path, required=True, help="kapture mapping session")
    mapping.add_argument("--out", type=Path, required=True, help="map directory to write")
    _add_cache_arguments(mapping)
    mapping.set_defaults(handler=command_map)

    localize = add_command(
        "localize", help="localize a query session against a map",
        description="Write trajectories.txt (kapture), results_ltvl.txt, queries.json (one "
                    "record per query) and localization.json to --out.",
    )
    _add_recipe_arguments(localize, recipe_help="the recipe YAML file (default: the map's "
                          "own, MAP/rlocs/recipe.yaml)")
    localize.add_argument("--map", type=Path, required=True, help="map directory")
    localize.add_argument("--query", type=Path, required=True, help="kapture query session")
    localize.add_argument("--out", type=Path, required=True, help="results directory to write")
    localize.set_defaults(handler=command_localize)


EVALUATION_KINDS = ("localization",)
"""Sub-commands of `rlocs evaluate`; a bare `rlocs evaluate RESULTS` means `localization`."""


def _add_evaluation_commands(add_command: Callable[..., argparse.ArgumentParser]) -> None:
    """`evaluate KIND`: one sub-command per kind of output evaluated."""
    evaluate = add_command(
        "evaluate", help="evaluate localization results (or other outputs) against ground truth",
        description="`rlocs evaluate localization RESULTS ...` (the default: `rlocs evaluate "
                    "RESULTS ...` means the same).",
    )
    kinds = evaluate.add_subparsers(dest="evaluate_kind", required=True, metavar="KIND")
    _add_evaluate_localization(kinds)


def _add_evaluate_localization(kinds: Any) -> None:
    evaluate = kinds.add_parser(
        "localization", help="compare estimated poses with ground truth",
        description="Position and rotation errors per query, recall at thresholds, medians.",
    )
    evaluate.add_argument("results", type=Path,
                          help="a `rlocs localize` output directory or a kapture trajectories file")
    evaluate.add_argument("--ground-truth", type=Path, required=True,
                          help="kapture trajectories file with the true query poses")
    evaluate.add_argument("--query", type=Path, default=None,
                          help="the query session, to name queries in the report")
    evaluate.add_argument("--out", type=Path, default=None,
                          help="directory for evaluation.json and evaluation.csv")
    _add_thresholds_argument(evaluate)
    evaluate.set_defaults(handler=command_evaluate)


def _add_run_command(add_command: Callable[..., argparse.ArgumentParser]) -> None:
    """`run`: map + localize + evaluate."""
    run = add_command(
        "run", help="map + localize + evaluate in one go",
        description="Writes OUT/map, OUT/localization, OUT/evaluation.json and "
                    "OUT/evaluation.csv; OUT appears only when complete.",
    )
    _add_recipe_arguments(run)
    run.add_argument("--mapping", type=Path, required=True, help="kapture mapping session")
    run.add_argument("--query", type=Path, required=True, help="kapture query session")
    run.add_argument("--ground-truth", type=Path, required=True,
                     help="kapture trajectories file with the true query poses")
    run.add_argument("--out", type=Path, required=True, help="output directory")
    _add_cache_arguments(run)
    _add_thresholds_argument(run)
    run.set_defaults(handler=command_run)


def _add_demo_command(add_command: Callable[..., argparse.ArgumentParser]) -> None:
    """`demo`: the synthetic street end to end."""
    demo = add_command(
        "demo", help="generate a synthetic street and localize day and night queries",
        description="Render the default synthetic scene, build its map and print the "
                    "threshold table for day and night queries.",
    )
    _add_recipe_arguments(demo, recipe_default=DEFAULT_RECIPE)
    demo.add_argument("--out", type=Path, default=Path("demo_out"), help="output directory")
    demo.add_argument("--seed", type=int, default=0, help="seed of the synthetic scene")
    _add_cache_arguments(demo)
    demo.set_defaults(handler=command_demo)


def _merge_recipe_arguments(parser: argparse.ArgumentParser, args: Any) -> None:
    """RECIPE and --recipe RECIPE are one argument: keep whichever was given."""
    option = getattr(args, "recipe_option", None)
    if option is None:
        return
    if args.recipe is not None:
        parser.error(f"the recipe is given twice ({args.recipe} and --recipe {option}); "
                     "give it once")
    args.recipe = option


def _default_evaluation_kind(argv: list[str]) -> list[str]:
    """`rlocs evaluate RESULTS ...` (the form before sub-commands) means `evaluate localization`."""
    commands = [at for at, word in enumerate(argv) if not word.startswith("-")]
    if not commands or argv[commands[0]] != "evaluate":
        return argv
    at = commands[0] + 1
    if at < len(argv) and argv[at] not in EVALUATION_KINDS and argv[at] not in ("-h", "--help"):
        return [*argv[:at], "localization", *argv[at:]]
    return argv


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for an error the user can fix)."""
    parser = build_parser()
    args: Any = parser.parse_args(_default_evaluation_kind(
        list(sys.argv[1:] if argv is None else argv)))
    _merge_recipe_arguments(parser, args)
    try:
        args.handler(args)
    except RlocsError as error:
        print(f"rlocs: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rlocs: interrupted; no partial output was left", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
