"""Fit the per-query confidence model, check that it is calibrated on scenes it was not
fitted on, and choose ``localization.min_confidence`` from its precision-recall curve.

The samples are the poses a recipe returns on conditions of several kinds:

* ``night``: ``benchmarks/night.py``'s sites (the pavilion at midday, sunset and night, the
  three Strecha scenes clean and at each ``night-N`` severity);
* ``lenses``: ``benchmarks/lenses.py``'s sites (the synthetic street through wide and
  fisheye lenses and at low resolution, the pavilion downscaled, harsher nights);
* look-alikes: queries localized against the map of another place, where every returned
  pose is wrong: each Strecha scene's clean and ``night-3`` queries against the pavilion's
  map, the pavilion's midday and night queries against fountain-P11's. (Not one Strecha
  scene against another: they were taken around one courtyard, fountain-P11's frames show
  entry-P10's facade, so a pose in another scene's map can be right in its frame.) The
  lens sites' day queries: the street's against the downscaled pavilion's map, the
  downscaled pavilion's against ``wide-120``'s.

A pose is right when within ``RIGHT_WITHIN`` (0.25 m, 2°) of the ground truth (never,
against another place). Right poses vastly outnumber wrong ones under the recipe's own
acceptance rules, so the queries are also localized with those rules relaxed (``RELAXED``: 6
inliers, candidates verified from 5, grown poses accepted with a 1 m / 10° spread): that
returns the weak and wrong poses the model must learn to doubt (without the learned step,
``NO_WEIGHTS``). The recipe where its weights are not installed returns the poses of those
that took no learned step, the last one; they are not localized twice.
The inputs are named ``rlocs_core.localization.confidence.FEATURE_FUNCTIONS``
(``--features``); the model is a logistic regression (scikit-learn) on standardised inputs,
written back as plain weights.

Calibration is checked scene out: each pose is scored by a model fitted without its scene
(``group``), then the poses are binned by confidence, with the share of right ones per bin
and the expected calibration error, overall and per scene. The recipe's own poses, scored
so, give the precision-recall curves; ``min_confidence`` is the lowest bar at which the first
feature's poses kept are right within (0.5 m, 5°) at least ``--precision`` of the time, and
``escalation.learned.min_confidence`` the same for the learned step's poses. Then the model
fitted on every sample is written. The samples are written first, to ``--samples``, and
``--from-samples`` fits from such files without localizing again. The sites, maps and runs
are kept in ``--workdir``: a collection cut short resumes where it stopped.

    .venv/bin/python benchmarks/calibrate_confidence.py [--recipe default]
        [--sites night lenses] [--quick] [--workdir out/confidence]
        [--model rlocs_core/localization/confidence_model.json]
        [--json benchmarks/results/confidence.json]
        [--samples benchmarks/results/confidence_samples.json] [--from-samples FILE ...]
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from bench_common import STRECHA_SCENES, QuerySet, build_scene_map, load_recipes, write_results
from local_features import use_shared_weights
from night import THRESHOLDS, Site, sites
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler

from rlocs_core.evaluation.recall import QueryError, evaluate
from rlocs_core.execution.outputs import write_json
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization.confidence import (
    RIGHT_WITHIN,
    SHIPPED_MODEL,
    confidence_features,
    pose_evidence,
)
from rlocs_core.localization.session import QUERY_RECORDS, TRAJECTORIES, localize_session

# Every pose is returned, whatever the recipe's bar: the bar is what this script chooses.
ALL_POSES = ["localization.min_confidence=null"]
RELAXED = ["localization.min_inliers=6", "localization.coarse.min_candidate_inliers=5",
           "localization.escalation.grow.max_position_m=1.0",
           "localization.escalation.grow.max_rotation_deg=10.0"]
# The relaxed variant runs without the learned step: the weak and wrong poses it is for are
# SIFT's, and ALIKED on every query it fails would double the collection's time. The recipe
# where the weights are not installed returns the recipe's poses that took no learned step
# (the step is the last; ``no_weights``).
NO_WEIGHTS = ["localization.escalation.learned.enabled=false"]
LOOK_ALIKE_SETS = ["clean", "night-3", "midday", "night"]
# The lens sites' look-alikes: the street's through the downscaled pavilion's map and the
# downscaled pavilion's through the street's; their day queries only (each query of another
# place takes every escalation step, the costliest path).
LENS_LOOK_ALIKE_MAPS = {"street": "pavilion-half", "pavilion": "wide-120"}
LENS_LOOK_ALIKE_SETS = ["day", "midday"]
GOOD_WITHIN = (0.5, 5.0)  # the precision the bar is chosen for
# Inputs that do not depend on the scene's size: lengths over the inliers' depth.
TRANSFERABLE = ("log_inliers", "inlier_ratio", "log_relative_position_spread",
                "log_rotation_spread_deg", "log_relative_position_std", "log_rotation_std_deg",
                "log_pixel_sigma_px", "image_coverage", "log_depth_ratio")
BINS = [0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0]


def samples_of(records: list[dict[str, Any]], errors: dict[str, QueryError] | None,
               group: str, map_name: str, variant: str) -> list[dict[str, Any]]:
    """One sample per returned pose: its evidence, its errors and whether it is right
    (``errors`` None: a look-alike set, where no pose is right)."""
    found = []
    for record in records:
        if not record["localized"] or record["uncertainty"] is None:
            continue
        error = None if errors is None else errors[record["name"]]
        found.append({"group": group, "map": map_name, "variant": variant,
                      "name": record["name"], "escalation": record["escalation"],
                      "evidence": pose_evidence_json(record),
                      "errors": None if error is None else [error.position_error_m,
                                                            error.rotation_error_deg],
                      "right": within(error, RIGHT_WITHIN),
                      "good": within(error, GOOD_WITHIN)})
    return found


def pose_evidence_json(record: dict[str, Any]) -> dict[str, Any]:
    """The evidence fields of a queries.json record (``pose_evidence``'s layout)."""
    evidence = pose_evidence(record["num_inliers"], record["num_correspondences"], None, None)
    return {**evidence, "uncertainty": record["uncertainty"],
            "covariance": record.get("covariance")}


def within(error: QueryError | None, threshold: tuple[float, float]) -> bool:
    return error is not None and (error.position_error_m <= threshold[0]
                                  and error.rotation_error_deg <= threshold[1])


def localize(recipe, map_dir: Path, query_set: QuerySet, out: Path,
             look_alike: bool) -> tuple[list[dict[str, Any]], dict[str, QueryError] | None]:
    """The query records of ``query_set`` localized into ``out`` (read back where a complete
    run is there; an interrupted one resumes from its journal), and their errors."""
    if not (out / QUERY_RECORDS).is_file():
        localize_session(recipe, map_dir, query_set.query_dir, out, show_progress=False)
    records = json.loads((out / QUERY_RECORDS).read_text())
    if look_alike:
        return records, None
    session = read_session(query_set.query_dir, require_poses=False)
    names = {image.key: image.name for image in session.images}
    evaluation = evaluate(read_trajectories(out / TRAJECTORIES), read_trajectories(
        query_set.ground_truth), names, THRESHOLDS)
    return records, {q.name: q for q in evaluation.per_query}


def collect(recipe_name: str, site_list: list[Site], workdir: Path
            ) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """Every returned pose of the recipe and of its relaxed variant, own sets and
    look-alikes; and the number of queries of each site's own sets (recall's base). Maps and
    runs already complete in ``workdir`` are reused, so an interrupted collection resumes."""
    variants = {"recipe": load_recipes([recipe_name], ALL_POSES)[0],
                "relaxed": load_recipes([recipe_name], ALL_POSES + RELAXED + NO_WEIGHTS)[0]}
    maps = {site.name: _map_once(variants["recipe"], site, workdir / "maps" / site.name)
            for site in site_list}
    samples, queries = [], {}
    for site in site_list:
        queries[site.name] = sum(len(read_trajectories(q.ground_truth))
                                 for q in site.query_sets)
        jobs = [(site.name, query_set, False) for query_set in site.query_sets]
        jobs += [(other, query_set, True) for other, query_set in _look_alikes(site, site_list)]
        for map_name, query_set, look_alike in jobs:
            for variant, recipe in variants.items():
                out = workdir / "runs" / variant / map_name / query_set.label
                records, errors = localize(recipe, maps[map_name], query_set, out, look_alike)
                samples += samples_of(records, errors, site.name, map_name, variant)
        print(f"done {site.name}", flush=True)
    return samples, queries


def _map_once(recipe, site: Site, out: Path) -> Path:
    """``site``'s map in ``out``, built unless a complete one is there (maps are written
    whole, ``atomic_directory``)."""
    return out if out.is_dir() else build_scene_map(recipe, site.mapping, out)


def _look_alikes(site: Site, site_list: list[Site]) -> list[tuple[str, QuerySet]]:
    """The (map of another place, query set) pairs of ``site``'s look-alike queries: a
    Strecha scene's against the pavilion's map, the pavilion's against the first Strecha
    scene's; the lens sites' day queries across the street and the downscaled pavilion."""
    names = [s.name for s in site_list]
    strecha = [name for name in names if name in STRECHA_SCENES]
    if site.name == "pavilion":
        other = strecha[0] if strecha else None
    elif site.name in STRECHA_SCENES:
        other = "pavilion"
    elif site.name.startswith("pavilion-"):
        other = LENS_LOOK_ALIKE_MAPS["pavilion"]
    else:
        other = LENS_LOOK_ALIKE_MAPS["street"]
    lens = not (site.name == "pavilion" or site.name in STRECHA_SCENES)
    conditions = LENS_LOOK_ALIKE_SETS if lens else LOOK_ALIKE_SETS
    if other not in names:
        return []
    return [(other, query_set) for query_set in site.query_sets
            if _condition(query_set) in conditions]


def _condition(query_set: QuerySet) -> str:
    return query_set.label.partition("/")[2] or "clean"


def chosen_sites(kinds: list[str], quick: bool, workdir: Path) -> list[Site]:
    found = sites(quick, workdir) if "night" in kinds else []
    if "lenses" in kinds:
        from lenses import lens_sites  # a sibling benchmark, heavy to import

        found += lens_sites(workdir / "lenses", quick)
    return found


def feature_matrix(samples: list[dict[str, Any]], names: tuple[str, ...]) -> np.ndarray:
    return np.array([confidence_features(names, s["evidence"]) for s in samples])


def usable(samples: list[dict[str, Any]], names: tuple[str, ...]) -> list[dict[str, Any]]:
    """The samples that have every input of ``names`` (a pose without a covariance has
    none of its terms)."""
    return [s for s in samples if confidence_features(names, s["evidence"]) is not None]


def fit(features: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, float]:
    """Weights and bias of a logistic regression fitted on standardised inputs, expressed
    on the raw ones (what ``ConfidenceModel`` applies)."""
    scaler = StandardScaler().fit(features)
    model = LogisticRegression(C=1.0, max_iter=2000).fit(scaler.transform(features), labels)
    weights = model.coef_[0] / scaler.scale_
    return weights, float(model.intercept_[0] - np.sum(weights * scaler.mean_))


def predict(weights: np.ndarray, bias: float, features: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(features @ weights + bias, -50, 50)))


def held_out_confidences(samples: list[dict[str, Any]], names: tuple[str, ...]) -> np.ndarray:
    """Each sample scored by a model fitted without its scene (``group``): what a scene
    nobody tuned for gets."""
    features = feature_matrix(samples, names)
    labels = np.array([s["right"] for s in samples])
    groups = np.array([s["group"] for s in samples])
    if labels.all() or not labels.any():
        raise SystemExit(f"{int((~labels).sum())} wrong and {int(labels.sum())} right poses: "
                         "too few of one kind to fit and check a model")
    scores = np.zeros(len(samples))
    for group in np.unique(groups):
        train = groups != group
        if labels[train].all() or not labels[train].any():
            raise SystemExit(f"without {group} the poses are all of one kind")
        scores[~train] = predict(*fit(features[train], labels[train]), features[~train])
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
    return {"poses": len(confidences), "wrong": int((~right).sum()), "bins": rows,
            "expected_calibration_error": gap / max(len(confidences), 1)}


def precision_recall(confidences: np.ndarray, good: np.ndarray, num_queries: int
                     ) -> list[dict[str, float]]:
    """For each bar (a confidence of a pose), the poses at least that confident: their
    share good and the share of all ``num_queries`` they get good."""
    order = np.argsort(-confidences, kind="stable")
    kept = np.arange(1, len(order) + 1)
    hits = np.cumsum(good[order])
    return [{"min_confidence": float(confidences[i]), "precision": float(h / k),
             "recall": float(h / num_queries)}
            for i, h, k in zip(order, hits, kept, strict=True)]


def choose_bar(curve: list[dict[str, float]], precision: float) -> float:
    """The lowest bar whose kept poses, and those of every higher bar, reach ``precision``
    (the curve from the most confident pose down)."""
    bar = 1.0
    for point in curve:
        if point["precision"] < precision:
            break
        bar = point["min_confidence"]
    return bar


def recipe_poses(samples: list[dict[str, Any]]) -> np.ndarray:
    """Which samples the recipe itself returned (not its relaxed variant), look-alikes
    included: a deployment meets queries of other places too, and every pose it returns for
    one is wrong. Without the weights it returns those of them that took no learned step."""
    return np.array([s["variant"] == "recipe" for s in samples])


def print_reliability(title: str, table: dict[str, Any]) -> None:
    print(f"\n{title}: {table['poses']} poses, {table['wrong']} wrong, expected calibration "
          f"error {table['expected_calibration_error']:.3f}")
    print(f"{'confidence':<14}{'poses':>7}{'mean conf':>11}{'right':>8}")
    for row in table["bins"]:
        low, high = row["bin"]
        print(f"[{low:.2f}, {high:.2f}{']' if high == 1.0 else ')':<3}{row['poses']:>6}"
              f"{row['mean_confidence']:>11.3f}{row['share_right']:>8.3f}")


def learned_poses(samples: list[dict[str, Any]]) -> np.ndarray:
    """Which samples are poses of the learned step (their own bar,
    ``localization.escalation.learned.min_confidence``)."""
    return np.array(["learned" in s["escalation"] for s in samples])


def choose_bars(samples: list[dict[str, Any]], held_out: np.ndarray, num_queries: int,
                precision: float) -> tuple[dict[str, float], dict[str, list]]:
    """The recipe's bars, each from the scene-out curve of its own poses: ``min_confidence``
    from the first feature's, ``learned`` from the learned step's; and the curves."""
    own, learned = recipe_poses(samples), learned_poses(samples)
    good = np.array([s["good"] for s in samples])
    curves = {name: precision_recall(held_out[own & part], good[own & part], num_queries)
              for name, part in (("min_confidence", ~learned), ("learned", learned))}
    return {name: choose_bar(curve, precision) for name, curve in curves.items()}, curves


def kept_at(samples: list[dict[str, Any]], held_out: np.ndarray,
            bars: dict[str, float]) -> np.ndarray:
    """The recipe's poses at its bars."""
    learned = learned_poses(samples)
    return recipe_poses(samples) & np.where(learned, held_out >= bars["learned"],
                                            held_out >= bars["min_confidence"])


def per_group(samples: list[dict[str, Any]], held_out: np.ndarray, queries: dict[str, int],
              kept_all: np.ndarray) -> list[dict[str, Any]]:
    """Per scene: its calibration scene out, and the recipe's poses at the bars (its own
    queries' and, against another place's map, its look-alikes')."""
    rows = []
    for group in sorted({s["group"] for s in samples}):
        mine = np.array([s["group"] == group for s in samples])
        own = mine & recipe_poses(samples)
        kept = own & kept_all
        good = np.array([s["good"] for s in samples])
        table = reliability(held_out[mine], np.array([s["right"] for s in samples])[mine])
        rows.append({"group": group, "poses": table["poses"], "wrong": table["wrong"],
                     "expected_calibration_error": table["expected_calibration_error"],
                     "queries": queries.get(group, 0), "returned": int(own.sum()),
                     "kept": int(kept.sum()), "kept_good": int((kept & good).sum()),
                     "max_wrong_confidence": float(max(held_out[own & ~good], default=0.0))})
    return rows


def print_groups(rows: list[dict[str, Any]], bars: dict[str, float]) -> None:
    print(f"\nper scene, scored scene out; the recipe's own poses at min_confidence "
          f"{bars['min_confidence']:.3f}, the learned step's at {bars['learned']:.3f}")
    print(f"{'scene':<28}{'poses':>6}{'wrong':>6}{'ECE':>7}{'queries':>8}{'returned':>9}"
          f"{'kept':>6}{'kept good':>10}{'max wrong conf':>15}")
    for r in rows:
        print(f"{r['group']:<28}{r['poses']:>6}{r['wrong']:>6}"
              f"{r['expected_calibration_error']:>7.3f}{r['queries']:>8}{r['returned']:>9}"
              f"{r['kept']:>6}{r['kept_good']:>10}{r['max_wrong_confidence']:>15.3f}")


def model_json(names: tuple[str, ...], weights: np.ndarray, bias: float,
               samples: list[dict[str, Any]], recipe: str) -> dict[str, Any]:
    return {"features": list(names), "weights": weights.tolist(), "bias": bias,
            "fitted_on": {"recipe": recipe, "relaxed": RELAXED,
                          "poses": len(samples), "right": sum(s["right"] for s in samples),
                          "groups": sorted({s["group"] for s in samples}),
                          "date": datetime.date.today().isoformat(),
                          "command": "benchmarks/calibrate_confidence.py"}}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--sites", nargs="+", choices=["night", "lenses"],
                        default=["night", "lenses"])
    parser.add_argument("--quick", action="store_true", help="the sites' quick sets")
    parser.add_argument("--features", nargs="+", default=list(TRANSFERABLE))
    parser.add_argument("--precision", type=float, default=0.99,
                        help="the precision within (0.5 m, 5°) min_confidence is chosen for")
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL,
                        help="where the fitted model is written")
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "confidence.json")
    parser.add_argument("--samples", type=Path,
                        default=Path(__file__).parent / "results" / "confidence_samples.json")
    parser.add_argument("--workdir", type=Path, default=Path("out") / "confidence",
                        help="where the sites, maps and runs are kept: a second call "
                        "resumes from them (delete it after changing the recipe's code)")
    parser.add_argument("--from-samples", type=Path, nargs="+", metavar="FILE",
                        help="fit from these samples files (written by --samples) instead "
                        "of localizing")
    return parser.parse_args()


def gather(args: argparse.Namespace) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """The samples: localized now (and written to ``--samples``), or read back."""
    if args.from_samples:
        saved = [json.loads(path.read_text()) for path in args.from_samples]
        return ([s for part in saved for s in part["samples"]],
                {site: n for part in saved for site, n in part["queries"].items()})
    use_shared_weights()
    workdir = args.workdir / ("quick" if args.quick else "full")
    samples, queries = collect(args.recipe, chosen_sites(args.sites, args.quick, workdir),
                               workdir)
    write_results(args.samples, {"command": sys.argv, "samples": samples, "queries": queries})
    return samples, queries


def main() -> None:
    args = parse_args()
    names = tuple(args.features)
    samples, queries = gather(args)
    samples = usable(samples, names)
    right = np.array([s["right"] for s in samples])
    held_out = held_out_confidences(samples, names)
    own = recipe_poses(samples)
    tables = {"all poses, scene out": reliability(held_out, right),
              f"{args.recipe}'s own poses, scene out": reliability(held_out[own], right[own])}
    for title, table in tables.items():
        print_reliability(title, table)
    good = np.array([s["good"] for s in samples])
    bars, curves = choose_bars(samples, held_out, sum(queries.values()), args.precision)
    kept = kept_at(samples, held_out, bars)
    groups = per_group(samples, held_out, queries, kept)
    print_groups(groups, bars)
    print(f"the recipe's poses at these bars: {int(kept.sum())} of {int(own.sum())} kept, "
          f"{100 * good[kept].mean():.2f}% within {GOOD_WITHIN} (all returned: "
          f"{100 * good[own].mean():.2f}%)")
    model = model_json(names, *fit(feature_matrix(samples, names), right), samples,
                       args.recipe)
    write_json(args.model, model)
    print(f"\nwritten {args.model}; for precision {args.precision}: min_confidence "
          f"{bars['min_confidence']:.3f}, escalation.learned.min_confidence "
          f"{bars['learned']:.3f}")
    write_results(args.json, {
        "command": sys.argv, "model": model, "reliability": tables, "groups": groups,
        "min_confidence": bars["min_confidence"], "learned_min_confidence": bars["learned"],
        "precision_recall": curves,
        "samples": [{**s, "held_out_confidence": float(c)}
                    for s, c in zip(samples, held_out, strict=True)]})


if __name__ == "__main__":
    main()
