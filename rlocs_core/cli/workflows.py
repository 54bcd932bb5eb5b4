"""What each CLI command does, in terms of the stages; argument parsing lives in cli.py."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from rlocs_core import __version__
from rlocs_core.config.catalog import DEFAULT_RECIPE as DEFAULT_RECIPE  # re-exported (cli)
from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.config.recipe import Recipe, snapshot_to_yaml
from rlocs_core.config.settings import PAPER_THRESHOLDS
from rlocs_core.errors import InputError, RecipeError, RlocsError
from rlocs_core.evaluation.recall import Evaluation, evaluate
from rlocs_core.evaluation.tables import ReportRow, format_table
from rlocs_core.execution.outputs import (
    atomic_directory,
    check_output_directory,
    write_json,
    write_text,
)
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization.session import (
    SUMMARY,
    TRAJECTORIES,
    LocalizationRun,
    localization_recipe,
    localize_session,
)
from rlocs_core.mapping import build_map
from rlocs_core.mapping.cache import default_cache_dir
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe, recipe_snapshot

# `rlocs demo --small`: the scene of the tests' small street, for a quick check.
SMALL_DEMO = {"width": 320, "height": 240, "num_mapping": 8, "num_query_day": 3,
              "num_query_night": 3}


def _recipe(args: Any) -> Recipe:
    if args.recipe is None:
        raise RecipeError(f"rlocs {args.command}: give a recipe, as RECIPE or --recipe RECIPE "
                          "(e.g. `default`, the shipped recipes/default.yaml)")
    return load_recipe(resolve_recipe_path(args.recipe), args.overrides)


def _localize_recipe(args: Any) -> Recipe:
    return localization_recipe(Path(args.map), args.recipe, args.overrides)


def _cache_root(args: Any) -> Path | None:
    if args.no_cache:
        return None
    return args.cache or default_cache_dir()


def parse_thresholds(text: str | None, recipe: Recipe | None) -> list[tuple[float, float]]:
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
    recipe = _recipe(args)
    print(snapshot_to_yaml(recipe_snapshot(recipe)), end="")
    print(f"# {args.recipe}: valid", flush=True)


def command_map(args: Any) -> None:
    recipe = _recipe(args)
    _, report = build_map(recipe, args.mapping, args.out, _cache_root(args),
                          show_progress=not args.quiet)
    print(f"map {args.out}: {report.num_images} images, {report.num_pairs} pairs, "
          f"{report.num_points} points, mean track length {report.mean_track_length:.2f}")
    print("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in report.seconds.items()))


def command_localize(args: Any) -> None:
    recipe = _localize_recipe(args)
    run = localize_session(recipe, args.map, args.query, args.out, show_progress=not args.quiet)
    localized = sum(r.localized for r in run.results)
    source = "" if args.recipe else " (the map's own)"
    print(f"localized {localized} / {len(run.results)} queries into {args.out} with recipe "
          f"{recipe.name}{source}; {run.seconds_per_query:.3f} s per query (map loading "
          f"{run.map_load_seconds:.2f} s)")
    if run.num_resumed:
        print(f"{run.num_resumed} of them were taken from the journal of an interrupted run")


def _evaluation_files(out: Path, evaluation: Evaluation, extra: dict[str, Any]) -> None:
    write_json(out / "evaluation.json", {**evaluation.to_json(), **extra})
    write_text(out / "evaluation.csv", evaluation.to_csv())


def _evaluate_run(run: LocalizationRun, ground_truth: Path,
                  thresholds: list[tuple[float, float]]) -> Evaluation:
    names = {image.key: image.name for image in run.session.images}
    return evaluate(run.estimates, read_trajectories(ground_truth), names, thresholds)


def command_evaluate(args: Any) -> None:
    thresholds = parse_thresholds(args.thresholds, None)
    results = Path(args.results)
    summary: dict[str, Any] = {}
    trajectories = results / TRAJECTORIES if results.is_dir() else results
    if results.is_dir() and (results / SUMMARY).is_file():
        summary = json.loads((results / SUMMARY).read_text())
    estimates = read_trajectories(trajectories)
    names = {}
    if args.query is not None:
        names = {i.key: i.name for i in read_session(args.query, require_poses=False).images}
    evaluation = evaluate(estimates, read_trajectories(args.ground_truth), names, thresholds)
    seconds = summary.get("seconds_per_query")
    print(format_table([ReportRow(results.name, evaluation, seconds)]))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        _evaluation_files(args.out, evaluation, {
            "seconds_per_query": seconds,
            "estimates": str(trajectories.resolve()),
            "ground_truth": str(Path(args.ground_truth).resolve()),
            "versions": summary.get("versions", {"rlocs": __version__}),
        })


def run_pipeline(
    recipe: Recipe, mapping: Path, queries: list[tuple[str, Path, Path]], out: Path,
    cache_root: Path | None, thresholds: list[tuple[float, float]], show_progress: bool,
) -> list[ReportRow]:
    """Map once, then localize and evaluate each (label, query session, ground truth).

    With one query set, results go to OUT/localization and OUT/evaluation.json; with
    several, to OUT/<label>/. OUT is replaced when the map is complete: if localizing then
    fails, OUT holds the map (and recipe.yaml) without results, and the error says so.
    """
    inputs = [mapping, *(path for _, query_dir, truth in queries for path in (query_dir, truth))]
    check_output_directory(out, inputs)
    for _, query_dir, ground_truth in queries:  # fail before hours of mapping, not after
        read_session(query_dir, require_poses=False)
        read_trajectories(ground_truth)
    snapshot = recipe_snapshot(recipe)
    rows: list[ReportRow] = []
    failure: Exception | None = None
    with atomic_directory(out, inputs) as staging:
        start = time.perf_counter()
        _, report = build_map(recipe, mapping, staging / "map", cache_root,
                              show_progress=show_progress)
        facts = {"mapping_seconds": time.perf_counter() - start,
                 "mapping_seconds_per_stage": report.seconds,
                 "map_num_points": report.num_points, "versions": snapshot["versions"]}
        write_text(staging / "recipe.yaml", snapshot_to_yaml(snapshot))
        try:
            rows = [_localize_and_evaluate(recipe, staging, query, len(queries) == 1, facts,
                                           thresholds, show_progress)
                    for query in queries]
        except Exception as error:  # hours of mapping are worth keeping
            failure = error
    if failure is not None:
        raise _with_kept_map(failure, out, queries)
    return rows


def _localize_and_evaluate(
    recipe: Recipe, staging: Path, query: tuple[str, Path, Path], single: bool,
    facts: dict[str, Any], thresholds: list[tuple[float, float]], show_progress: bool,
) -> ReportRow:
    """Localize one query set against ``staging/map`` and write its evaluation files,
    with ``facts`` (mapping times and sizes, versions) added to evaluation.json."""
    label, query_dir, ground_truth = query
    target = staging if single else staging / label
    run = localize_session(recipe, staging / "map", query_dir, target / "localization",
                           show_progress=show_progress)
    evaluation = _evaluate_run(run, ground_truth, thresholds)
    _evaluation_files(target, evaluation, {
        "seconds_per_query": run.seconds_per_query,
        "seconds_per_stage": run.stage_seconds(),
        "map_load_seconds": run.map_load_seconds,
        "ground_truth": str(Path(ground_truth).resolve()),
        **facts,
    })
    return ReportRow(label, evaluation, run.seconds_per_query)


def _with_kept_map(failure: Exception, out: Path,
                   queries: list[tuple[str, Path, Path]]) -> Exception:
    """``failure``, telling where the complete map was kept and how to go on from it."""
    query, results = ((queries[0][1], out / "localization") if len(queries) == 1
                      else ("QUERY", out / "LABEL" / "localization"))
    hint = (f"the map is complete and was kept in {out / 'map'}; once the cause is fixed, "
            f"localize with `rlocs localize --map {out / 'map'} --query {query} --out "
            f"{results}` (the map's own recipe is the default)")
    if isinstance(failure, RlocsError):
        return type(failure)(f"{failure}\n{hint}")
    failure.add_note(hint)
    return failure


def _label(session: Path) -> str:
    """``scene/session`` for the table, e.g. ``fountain-P11/query``."""
    resolved = session.resolve()
    return f"{resolved.parent.name}/{resolved.name}"


def command_run(args: Any) -> None:
    recipe = _recipe(args)
    rows = run_pipeline(
        recipe, args.mapping, [(_label(args.query), args.query, args.ground_truth)], args.out,
        _cache_root(args), parse_thresholds(args.thresholds, recipe), not args.quiet,
    )
    print(format_table(rows))
    print(f"results in {args.out}/evaluation.json")


def command_demo(args: Any) -> None:
    from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

    recipe = _recipe(args)
    scene = args.out / "scene"
    config = SyntheticSceneConfig(seed=args.seed, **(SMALL_DEMO if args.small else {}))
    if not scene.is_dir():
        print(f"rendering the synthetic scene (seed {args.seed}) into {scene} ...", flush=True)
        generate_scene(scene, config)
    elif json.loads((scene / "scene.json").read_text()).get("config") != config.model_dump():
        raise InputError(f"{scene} holds a scene made with other settings; remove it or choose "
                         "another --out")
    queries = [
        (session, scene / session, scene / "ground_truth" / session / "trajectories.txt")
        for session in ("query_day", "query_night")
    ]
    rows = run_pipeline(recipe, scene / "mapping", queries, args.out / "results",
                        _cache_root(args), list(recipe.evaluation.thresholds), not args.quiet)
    print(f"recipe {recipe.name}, synthetic scene seed {args.seed}")
    print(format_table(rows))
    print(f"results in {args.out / 'results'}")
