"""`rlocs evaluate localization`: estimated poses against the ground truth, and the
evaluation files that `rlocs run` and `rlocs demo` write too."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rlocs_core import __version__
from rlocs_core.cli.common import parse_thresholds
from rlocs_core.evaluation.recall import Evaluation, evaluate
from rlocs_core.evaluation.tables import ReportRow, format_table
from rlocs_core.execution.outputs import write_json, write_text
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization.session import SUMMARY, TRAJECTORIES, LocalizationRun


def write_evaluation(out: Path, evaluation: Evaluation, extra: dict[str, Any]) -> None:
    """OUT/evaluation.json (with ``extra`` facts) and OUT/evaluation.csv."""
    write_json(out / "evaluation.json", {**evaluation.to_json(), **extra})
    write_text(out / "evaluation.csv", evaluation.to_csv())


def evaluate_run(run: LocalizationRun, ground_truth: Path,
                 thresholds: list[tuple[float, float]]) -> Evaluation:
    """A finished localization run against the ground-truth trajectories."""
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
        names = {i.key: i.name for i in read_session(
            args.query, require_poses=False, allow_unknown_cameras=True).images}
    evaluation = evaluate(estimates, read_trajectories(args.ground_truth), names, thresholds)
    seconds = summary.get("seconds_per_query")
    print(format_table([ReportRow(results.name, evaluation, seconds)]))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        write_evaluation(args.out, evaluation, {
            "seconds_per_query": seconds,
            "estimates": str(trajectories.resolve()),
            "ground_truth": str(Path(args.ground_truth).resolve()),
            "versions": summary.get("versions", {"rlocs": __version__}),
        })
