"""The localization-recall cells: the column's queries localized with the row's recipe,
recall at the thresholds, or a submission file where the benchmark hides its poses."""

from __future__ import annotations

import fnmatch
import json
import shutil
from pathlib import Path
from typing import Any

from rlocs_core.ablation.data import QuerySource, query_source
from rlocs_core.ablation.evaluator import OK, SUBMITTED, CellEvaluator, CellFailure, Outcome
from rlocs_core.ablation.plan import Cell, Plan
from rlocs_core.ablation.workspace import Workspace
from rlocs_core.evaluation.recall import evaluate
from rlocs_core.geometry import Pose
from rlocs_core.io.sessions import RecordKey, read_session, read_trajectories
from rlocs_core.localization.session import LTVL_RESULTS, SUMMARY, TRAJECTORIES


class LocalizationRecall(CellEvaluator):
    """Localize the column's queries with the row's recipe; recall at the thresholds.

    A column over several dataset directories pools their queries (each against its own map).
    """

    kind = "localization_recall"

    def inputs(self, plan: Plan, cell: Cell, workspace: Workspace) -> dict[str, Any]:
        column = plan.column(cell)
        runs = []
        for dataset in plan.datasets(cell):
            recipe = plan.recipe(cell.row, dataset)
            source = self._source(plan, cell, dataset)
            map_key = workspace.map_key(recipe, source.mapping_dir)
            query = workspace.query_identity(source.query_dir, column.night)
            runs.append({"run": workspace.run_key(recipe, map_key, query),
                         "ground_truth": _file_state(source.ground_truth)})
        return {"runs": runs, "thresholds": plan.spec.thresholds(column),
                "subset": column.subset}

    def evaluate(self, plan: Plan, cell: Cell, workspace: Workspace, out: Path) -> Outcome:
        column = plan.column(cell)
        sources = [self._source(plan, cell, d) for d in plan.datasets(cell)]
        if len({s.hidden for s in sources}) > 1:
            raise CellFailure(f"--data {column.data}: some directories have ground truth and "
                              "some keep it hidden; bind them to different names")
        runs = [self._run(plan, cell, source, workspace) for source in sources]
        if sources[0].hidden:
            return self._submission(plan, cell, sources, runs, out)
        errors, seconds = _pooled(sources, runs, column.subset)
        evaluation = evaluate(*errors, plan.spec.thresholds(column))
        return Outcome(OK, {
            "recall": evaluation.recall,
            "median_position_error_m": evaluation.median_position_error_m,
            "median_rotation_error_deg": evaluation.median_rotation_error_deg,
            "seconds_per_query": seconds,
        }, details={"num_queries": evaluation.num_queries,
                    "num_localized": evaluation.num_localized,
                    "runs": [str(run) for run in runs],
                    "thresholds": evaluation.thresholds})

    def _source(self, plan: Plan, cell: Cell, dataset: Path) -> QuerySource:
        return query_source(dataset, plan.column(cell).query, f"columns[{cell.column}]")

    def _run(self, plan: Plan, cell: Cell, source: QuerySource, workspace: Workspace) -> Path:
        recipe = plan.recipe(cell.row, source.dataset)
        night = plan.column(cell).night
        map_dir = workspace.map_for(recipe, source.mapping_dir)
        query_dir = workspace.query_session(source.query_dir, night)
        key = workspace.run_key(recipe, workspace.map_key(recipe, source.mapping_dir),
                                workspace.query_identity(source.query_dir, night))
        return workspace.localize(recipe, map_dir, query_dir, key)

    def _submission(self, plan: Plan, cell: Cell, sources: list[QuerySource], runs: list[Path],
                    out: Path) -> Outcome:
        """The LTVL results of each directory, copied to OUT/submissions/<row>/."""
        column, row = plan.column(cell), plan.row(cell)
        written = []
        for index, (source, run) in enumerate(zip(sources, runs, strict=True)):
            suffix = "" if len(sources) == 1 else f"-{index}"
            night = f"-{column.night}" if column.night else ""
            target = (out / "submissions" / row.key
                      / f"{column.data}{suffix}-{column.query}{night}-{LTVL_RESULTS}")
            target.parent.mkdir(parents=True, exist_ok=True)
            _write_submission(run / LTVL_RESULTS, target, _name_rule(source.dataset))
            written.append(str(target))
        note = "the site splits the queries itself" if column.subset else ""
        return Outcome(SUBMITTED, reason=f"hidden poses: submit {', '.join(written)} to the "
                       f"benchmark site{'; ' + note if note else ''}",
                       details={"submissions": written})


def _file_state(path: Path | None) -> str | None:
    if path is None:
        return None
    stat = path.stat()
    return f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"


def _name_rule(dataset: Path) -> str:
    """How the benchmark names queries in a submission (an importer records it in
    rlocs_dataset.json, ``submission.name``): ``basename`` or as recorded (the default)."""
    metadata = dataset / "rlocs_dataset.json"
    if not metadata.is_file():
        return "as_recorded"
    submission = json.loads(metadata.read_text()).get("submission") or {}
    return "basename" if submission.get("name") == "basename" else "as_recorded"


def _write_submission(results: Path, target: Path, rule: str) -> None:
    if rule == "as_recorded":
        shutil.copyfile(results, target)
        return
    lines = [line.split(" ", 1) for line in results.read_text().splitlines() if line]
    target.write_text("".join(f"{Path(name).name} {rest}\n" for name, rest in lines))


Pooled = tuple[dict[RecordKey, Pose], dict[RecordKey, Pose], dict[RecordKey, str]]


def _pooled(sources: list[QuerySource], runs: list[Path], subset: list[str] | None
            ) -> tuple[Pooled, float | None]:
    """Estimates, truth and names of every directory's queries in the subset, keyed apart
    (``n/sensor``), and the seconds per query over them all."""
    estimates, truth, names = {}, {}, {}
    total_seconds, total_queries = 0.0, 0
    for index, (source, run) in enumerate(zip(sources, runs, strict=True)):
        session = read_session(source.query_dir, require_poses=False, check_images=False)
        wanted = {image.key: image.name for image in session.images
                  if subset is None or any(fnmatch.fnmatch(image.name, p) for p in subset)}
        if not wanted:
            raise CellFailure(f"no query of {source.query_dir} matches subset {subset}")
        found = read_trajectories(run / TRAJECTORIES)
        true_poses = read_trajectories(source.ground_truth)
        for key, name in wanted.items():
            tagged = (key[0], f"{index}/{key[1]}")
            names[tagged] = name
            if key in true_poses:
                truth[tagged] = true_poses[key]
                if key in found:
                    estimates[tagged] = found[key]
        summary = json.loads((run / SUMMARY).read_text())
        total_seconds += summary["seconds_per_query"] * summary["num_queries"]
        total_queries += summary["num_queries"]
    if not truth:
        raise CellFailure("the ground truth has no pose for the queries of this column")
    return (estimates, truth, names), (total_seconds / total_queries if total_queries else None)


