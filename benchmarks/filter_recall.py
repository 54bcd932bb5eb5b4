"""How many true 2D-3D inliers each observation filter keeps at the true query pose.

For every query with a ground-truth pose: KNN-match its descriptors against the medoid
descriptors of the map points in view (ratio 0.8); the matches whose point reprojects within
4 px of the keypoint under the true pose are the true inliers. Each filter setting is then
run at the true pose: a good one keeps nearly all true inliers and drops many points.
Night-like variants of the Strecha queries are included (rlocs_core.datasets.night).

    .venv/bin/python benchmarks/filter_recall.py [--scenes synthetic fountain-P11 ...]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from bench_common import STRECHA, STRECHA_SCENES, QuerySet, load_recipes, truth_by_name

from rlocs_core.datasets.night import NightSettings, make_night_session
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session
from rlocs_core.localization.filtering import in_view, select_points
from rlocs_core.localization.knn import knn_match
from rlocs_core.localization.query import Query
from rlocs_core.mapping import build_map
from rlocs_core.maps.scene_map import SceneMap
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.components import Components
from rlocs_core.registry.discovery import default_registry
from rlocs_core.segmentation.labels import sample_labels
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

TRUE_INLIER_PX = 4.0
CONE_SETTINGS = [  # (distance_slack, angle_slack, min_half_angle_deg)
    (1.0, 1.0, 0.0), (1.5, 1.5, 0.0), (1.0, 1.0, 15.0), (1.5, 1.5, 15.0), (1.5, 1.5, 30.0),
    (2.0, 2.0, 30.0), (1.5, 1.5, 45.0),
]


def true_inliers(scene_map: SceneMap, query: Query, truth, descriptors, point_of):
    visible = in_view(query, truth, scene_map.points3d)
    rows = np.flatnonzero(visible[point_of])
    matches = knn_match(query.features.descriptors, descriptors[rows], point_of[rows], 0.8)
    pixels = query.camera.project(truth.transform(scene_map.points3d[matches.points]))
    error = np.linalg.norm(pixels - query.features.keypoints[matches.keypoints], axis=1)
    return matches.subset(error <= TRUE_INLIER_PX), np.flatnonzero(visible)


def filter_shares(scene_map: SceneMap, components: Components, query_set: QuerySet):
    """Per filter setting: (share of true inliers kept, share of in-view points kept)."""
    registry = default_registry()
    cones = {s: registry.create("observation_filter", "visibility_cone", dict(zip(
        ("distance_slack", "angle_slack", "min_half_angle_deg"), s, strict=True)))
        for s in CONE_SETTINGS}
    semantic = registry.create("observation_filter", "semantic_consistency", {})
    descriptors, point_of = scene_map.point_descriptors("medoid")
    truth = truth_by_name(query_set)
    kept = {s: [0, 0, 0, 0] for s in [*CONE_SETTINGS, "semantic"]}
    for image in read_session(query_set.query_dir, require_poses=False).images:
        pixels = read_image(image.path)
        features = components.local_feature.extract(pixels)
        labels = None
        if components.segmenter is not None:
            labels = sample_labels(components.segmenter.segment_named(image.name, pixels),
                               features.keypoints)
        query = Query(image.name, features, image.camera, labels)
        inliers, visible = true_inliers(scene_map, query, truth[image.name], descriptors,
                                        point_of)
        for setting, cone in cones.items():
            selected = select_points([cone], query, visible, scene_map, truth[image.name])
            _count(kept[setting], np.isin(inliers.points, selected), len(selected), len(visible))
        if labels is not None and "semantic_label" in scene_map.point_attributes:
            from rlocs_core.localization.filtering import filter_matches
            survived = filter_matches([semantic], query, inliers, scene_map, None)
            _count(kept["semantic"], np.ones(len(survived), bool), 0, 0, len(inliers))
    return kept


def _count(tally, inlier_kept, points_kept, points, inliers=None):
    tally[0] += int(np.count_nonzero(inlier_kept))
    tally[1] += len(inlier_kept) if inliers is None else inliers
    tally[2] += points_kept
    tally[3] += points


def scenes(names: list[str], workdir: Path):
    """(label, mapping dir, query sets, recipe overrides) per scene."""
    for name in names:
        if name == "synthetic":
            root = generate_scene(workdir / "synthetic", SyntheticSceneConfig(seed=0))
            sets = [QuerySet(f"synthetic/{s}", root / s,
                             root / "ground_truth" / s / "trajectories.txt")
                    for s in ("query_day", "query_night")]
            roots = [str(root / "annotations" / s) for s in ("mapping", "query_day",
                                                            "query_night")]
            yield name, root / "mapping", sets, [f"segmenter.params.roots={roots}"]
            continue
        root = STRECHA / name
        if not root.is_dir():
            print(f"skipping {name}: {root} is absent")
            continue
        truth = root / "ground_truth" / "trajectories.txt"
        night = make_night_session(root / "query", workdir / name / "night", NightSettings())
        yield name, root / "mapping", [QuerySet(name, root / "query", truth),
                                       QuerySet(f"{name}/night", night, truth)], []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["synthetic", *STRECHA_SCENES])
    args = parser.parse_args()
    print(f"{'query set':<24}{'filter':<34}{'true inliers kept':>18}{'points kept':>13}")
    with tempfile.TemporaryDirectory(prefix="rlocs-filters-") as tmp:
        for label, mapping, sets, overrides in scenes(args.scenes, Path(tmp)):
            recipe = load_recipes(["oc-semantic" if overrides else "oc-geometric"], overrides)[0]
            build_map(recipe, mapping, Path(tmp) / label / "map", None, show_progress=False)
            scene_map = load_map(Path(tmp) / label / "map")
            components = Components.from_recipe(recipe)
            for query_set in sets:
                for setting, (k, n, pk, pn) in filter_shares(scene_map, components,
                                                             query_set).items():
                    if n == 0:
                        continue
                    name = ("semantic_consistency" if setting == "semantic" else
                            "cone L×{} θ×{} floor {}°".format(*setting))
                    points = f"{100 * pk / pn:12.1f}%" if pn else f"{'-':>13}"
                    print(f"{query_set.label:<24}{name:<34}{100 * k / n:17.1f}%{points}"
                          f"   ({n} true inliers)")


if __name__ == "__main__":
    main()
