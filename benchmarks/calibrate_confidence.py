"""Fit the per-query confidence model (issue 18.3) and check that it is calibrated.

The samples are the poses a recipe returns on the night benchmarks (``benchmarks/night.py``'s
sites: the pavilion at midday, sunset and night, the three Strecha scenes clean and at each
``night-N`` severity) and on look-alikes, queries localized against the map of another
place, where every returned pose is wrong: each Strecha scene's clean and ``night-3`` queries
against the pavilion's map, the pavilion's midday and night queries against fountain-P11's.
(Not one Strecha scene against another: they were taken around one courtyard, fountain-P11's
frames show entry-P10's facade, so a pose in another scene's map can be right in its frame.)
A pose is right when within (0.25 m, 2°) of the ground truth (never, against another place).

Right poses vastly outnumber wrong ones under the recipe's own acceptance rules, so the
queries are also localized with those rules relaxed (``RELAXED``: 6 inliers, candidates
verified from 5, grown poses accepted with a 1 m / 10° spread): that returns the weak and
wrong poses the model must learn to doubt. The features are those of
``rlocs_core.localization.confidence``; the model is a logistic regression (scikit-learn).

Calibration is checked out of sample: each pose is scored by a model fitted without it
(stratified 5-fold cross-validation), then the poses are binned by confidence, with the share
of right ones per bin and the expected calibration error. Then the model fitted on every
sample is written. The samples are written first, to ``--samples``, and ``--from-samples``
fits from such a file without localizing again.

    .venv/bin/python benchmarks/calibrate_confidence.py [--recipe default]
        [--model rlocs_core/localization/confidence_model.json]
        [--json benchmarks/results/confidence.json]
        [--samples benchmarks/results/confidence_samples.json] [--from-samples]
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from bench_common import STRECHA_SCENES, QuerySet, build_scene_map, load_recipes, write_results
from local_features import use_shared_weights
from night import THRESHOLDS, Site, sites
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold

from rlocs_core.evaluation.recall import QueryError, evaluate
from rlocs_core.execution.outputs import write_json
from rlocs_core.io.sessions import read_trajectories
from rlocs_core.localization.confidence import FEATURES, SHIPPED_MODEL, confidence_features
from rlocs_core.localization.records import Uncertainty
from rlocs_core.localization.session import QUERY_RECORDS, localize_session

RELAXED = ["localization.min_inliers=6", "localization.coarse.min_candidate_inliers=5",
           "localization.escalation.grow.max_position_m=1.0",
           "localization.escalation.grow.max_rotation_deg=10.0"]
LOOK_ALIKE_SETS = ["clean", "night-3", "midday", "night"]
COARSE = (0.25, 2.0)
BINS = [0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0]
FOLDS = 5


def samples_of(records: list[dict[str, Any]], errors: dict[str, QueryError] | None,
               group: str, map_name: str, variant: str) -> list[dict[str, Any]]:
    """One sample per returned pose: its features and whether it is right (``errors`` None:
    a look-alike set, nothing returned is right)."""
    found = []
    for record in records:
        uncertainty = record["uncertainty"]
        features = confidence_features(
            record["num_inliers"], record["num_correspondences"],
            None if uncertainty is None else Uncertainty(
                _spread(uncertainty["position_m"]), _spread(uncertainty["rotation_deg"]),
                0.0, uncertainty["num_subposes"]))
        if not record["localized"] or features is None:
            continue
        error = None if errors is None else errors[record["name"]]
        right = error is not None and (error.position_error_m <= COARSE[0]
                                       and error.rotation_error_deg <= COARSE[1])
        found.append({"group": group, "map": map_name, "variant": variant,
                      "name": record["name"], "escalation": record["escalation"],
                      "features": features, "right": bool(right)})
    return found


def _spread(value: float | None) -> float:
    return float("inf") if value is None else value  # queries.json writes inf as null


def localize(recipe, map_dir: Path, query_set: QuerySet, out: Path,
             look_alike: bool) -> tuple[list[dict[str, Any]], dict[str, QueryError] | None]:
    run = localize_session(recipe, map_dir, query_set.query_dir, out, show_progress=False)
    records = json.loads((out / QUERY_RECORDS).read_text())
    if look_alike:
        return records, None
    names = {image.key: image.name for image in run.session.images}
    evaluation = evaluate(run.estimates, read_trajectories(query_set.ground_truth), names,
                          THRESHOLDS)
    return records, {q.name: q for q in evaluation.per_query}


def collect(recipe_name: str, site_list: list[Site], workdir: Path) -> list[dict[str, Any]]:
    """Every returned pose of the recipe and of its relaxed variant, own sets and look-alikes."""
    variants = {"recipe": load_recipes([recipe_name])[0],
                "relaxed": load_recipes([recipe_name], RELAXED)[0]}
    maps = {site.name: build_scene_map(variants["recipe"], site.mapping,
                                       workdir / "maps" / site.name) for site in site_list}
    samples = []
    for site in site_list:
        jobs = [(site.name, query_set, False) for query_set in site.query_sets]
        jobs += [(other, query_set, True) for other in [_other_place(site, site_list)]
                 if other is not None for query_set in site.query_sets
                 if _condition(query_set) in LOOK_ALIKE_SETS]
        for map_name, query_set, look_alike in jobs:
            for variant, recipe in variants.items():
                out = workdir / "runs" / variant / map_name / query_set.label
                records, errors = localize(recipe, maps[map_name], query_set, out, look_alike)
                samples += samples_of(records, errors, site.name, map_name, variant)
        print(f"done {site.name}", flush=True)
    return samples


def _other_place(site: Site, site_list: list[Site]) -> str | None:
    """The map a site's look-alike queries are localized against: the pavilion's for a
    Strecha scene, the first Strecha scene's for the pavilion (None where it is absent)."""
    strecha = [s.name for s in site_list if s.name in STRECHA_SCENES]
    others = strecha[:1] if site.name not in STRECHA_SCENES else [
        s.name for s in site_list if s.name not in STRECHA_SCENES]
    return others[0] if others else None


def _condition(query_set: QuerySet) -> str:
    return query_set.label.partition("/")[2] or "clean"


def fit(features: np.ndarray, labels: np.ndarray) -> LogisticRegression:
    return LogisticRegression(C=1.0, max_iter=1000).fit(features, labels)


def held_out_confidences(samples: list[dict[str, Any]]) -> np.ndarray:
    """Each sample scored by a model fitted without it: stratified 5-fold cross-validation,
    seeded. (Not leave one site out: the wrong poses are so few that a site can hold all.)"""
    features = np.array([s["features"] for s in samples])
    labels = np.array([s["right"] for s in samples])
    folds = min(FOLDS, int(np.bincount(labels.astype(int), minlength=2).min()))
    if folds < 2:
        raise SystemExit(f"{int((~labels).sum())} wrong and {int(labels.sum())} right poses: "
                         "too few of one kind to fit and check a model")
    scores = np.zeros(len(samples))
    for train, test in StratifiedKFold(folds, shuffle=True, random_state=0).split(
            features, labels):
        model = fit(features[train], labels[train])
        scores[test] = model.predict_proba(features[test])[:, 1]
    return scores


def reliability(confidences: np.ndarray, right: np.ndarray) -> dict[str, Any]:
    """Per confidence bin: poses, mean confidence, share right; and the expected calibration
    error (the bins' |mean confidence - share right|, weighted by their poses)."""
    rows, gap = [], 0.0
    for low, high in itertools.pairwise(BINS):
        inside = (confidences >= low) & ((confidences < high) | (high == 1.0))
        if not inside.any():
            continue
        mean, share = float(confidences[inside].mean()), float(right[inside].mean())
        rows.append({"bin": [low, high], "poses": int(inside.sum()), "mean_confidence": mean,
                     "share_right": share})
        gap += inside.sum() * abs(mean - share)
    return {"bins": rows, "expected_calibration_error": gap / max(len(confidences), 1)}


def print_reliability(title: str, table: dict[str, Any]) -> None:
    print(f"\n{title}: expected calibration error "
          f"{table['expected_calibration_error']:.3f}")
    print(f"{'confidence':<14}{'poses':>7}{'mean conf':>11}{'right':>8}")
    for row in table["bins"]:
        low, high = row["bin"]
        print(f"[{low:.2f}, {high:.2f}{']' if high == 1.0 else ')':<3}{row['poses']:>6}"
              f"{row['mean_confidence']:>11.3f}{row['share_right']:>8.3f}")


def model_json(model: LogisticRegression, samples: list[dict[str, Any]],
               recipe: str) -> dict[str, Any]:
    return {"features": list(FEATURES), "weights": model.coef_[0].tolist(),
            "bias": float(model.intercept_[0]),
            "fitted_on": {"recipe": recipe, "relaxed": RELAXED,
                          "poses": len(samples), "right": sum(s["right"] for s in samples),
                          "groups": sorted({s["group"] for s in samples}),
                          "date": datetime.date.today().isoformat(),
                          "command": "benchmarks/calibrate_confidence.py"}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL,
                        help="where the fitted model is written")
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "confidence.json")
    parser.add_argument("--samples", type=Path,
                        default=Path(__file__).parent / "results" / "confidence_samples.json")
    parser.add_argument("--from-samples", action="store_true",
                        help="fit from --samples instead of localizing")
    args = parser.parse_args()
    if args.from_samples:
        samples = json.loads(args.samples.read_text())["samples"]
    else:
        use_shared_weights()
        with tempfile.TemporaryDirectory(prefix="rlocs-confidence-") as tmp:
            samples = collect(args.recipe, sites(False, Path(tmp)), Path(tmp))
        write_results(args.samples, {"command": sys.argv, "samples": samples})
    right = np.array([s["right"] for s in samples])
    held_out = held_out_confidences(samples)
    variants = np.array([s["variant"] for s in samples])
    tables = {"all poses, held out": reliability(held_out, right),
              f"{args.recipe}'s own poses, held out": reliability(
                  held_out[variants == "recipe"], right[variants == "recipe"])}
    for title, table in tables.items():
        print_reliability(title, table)
    model = model_json(fit(np.array([s["features"] for s in samples]), right), samples,
                       args.recipe)
    write_json(args.model, model)
    print(f"\nwritten {args.model}")
    write_results(args.json, {
        "command": sys.argv, "model": model, "reliability": tables,
        "samples": [{**s, "held_out_confidence": float(c)}
                    for s, c in zip(samples, held_out, strict=True)]})


if __name__ == "__main__":
    main()
