"""Per-query confidence: the model's inputs and file, the confidence in
queries.json, and no pose for queries whose every candidate is a look-alike of another scene."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rlocs_core.cli.main import main
from rlocs_core.datasets.night import NIGHT_PRESETS, make_night_session
from rlocs_core.errors import InputError
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session
from rlocs_core.localization import Localizer
from rlocs_core.localization.confidence import (
    FEATURE_FUNCTIONS,
    SHIPPED_MODEL,
    TRACKED_MODEL,
    ConfidenceModel,
    confidence_features,
    load_tracked_model,
    pose_evidence,
)
from rlocs_core.localization.covariance import PoseCovariance
from rlocs_core.localization.records import Uncertainty
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe

from .conftest import DEFAULT_RECIPE, SHARED, strecha_scene


def spread(position_m: float, rotation_deg: float) -> Uncertainty:
    return Uncertainty(position_m, rotation_deg, 0.0, 24)


def evidence(inliers: int, correspondences: int, uncertainty: Uncertainty | None,
             position_std_m: float = 0.01, coverage: float = 0.5) -> dict:
    covariance = PoseCovariance(position_std_m, 0.05, 0.7, 1.0, 10.0, 3.0, coverage)
    return pose_evidence(inliers, correspondences, uncertainty, covariance)


def test_the_shipped_model_was_fitted_on_right_and_wrong_poses():
    model = ConfidenceModel.load()
    fitted = model.fitted_on
    assert fitted["recipe"] == "default" and 0 < fitted["right"] < fitted["poses"]
    assert len(model.weights) == len(model.features)
    assert set(model.features) <= set(FEATURE_FUNCTIONS)


def test_more_inliers_and_a_tighter_spread_give_more_confidence():
    model = ConfidenceModel.load()
    weak = model.of(evidence(14, 60, spread(0.2, 1.5), 0.2, 0.1))
    strong = model.of(evidence(400, 500, spread(0.002, 0.02), 0.002, 0.8))
    assert 0.0 < weak < strong < 1.0
    assert model.of(evidence(400, 500, spread(0.5, 5.0), 0.5)) < strong
    assert model.of(evidence(0, 10, spread(0.01, 0.1))) is None
    assert model.of(evidence(50, 60, None)) is None  # no Module IV, no spread


def test_an_infinite_spread_counts_as_a_very_large_one():
    names = tuple(FEATURE_FUNCTIONS)
    assert confidence_features(names, evidence(20, 40, spread(math.inf, math.inf))) == \
        confidence_features(names, evidence(20, 40, spread(1e6, 1e6)))


def test_a_feature_of_the_covariance_needs_one():
    without = pose_evidence(20, 40, spread(0.01, 0.1), None)
    assert confidence_features(("log_inliers", "log_position_spread_m"), without) is not None
    assert confidence_features(("log_inliers", "image_coverage"), without) is None


def test_relative_features_do_not_depend_on_the_scene_s_size():
    """The same pose in a scene ten times larger: spreads, deviations and depths scale,
    and the relative inputs stay."""
    small = evidence(50, 80, spread(0.01, 0.1), 0.02)
    large = pose_evidence(50, 80, spread(0.1, 0.1), PoseCovariance(
        0.2, 0.05, 0.7, 1.0, 100.0, 3.0, 0.5))
    relative = ("log_relative_position_spread", "log_relative_position_std")
    np.testing.assert_allclose(confidence_features(relative, small),
                               confidence_features(relative, large))


def test_a_bad_model_file_names_the_file_and_the_fix(tmp_path):
    bad = tmp_path / "model.json"
    bad.write_text(json.dumps({"features": ["log_flux"], "weights": [1.0], "bias": 0.0}))
    with pytest.raises(InputError, match=r"model\.json.*its features.*calibrate_confidence"):
        ConfidenceModel.load(bad)
    with pytest.raises(InputError, match=r"missing\.json"):
        ConfidenceModel.load(tmp_path / "missing.json")
    assert SHIPPED_MODEL.is_file()


def test_a_tracked_model_that_reads_a_spread_is_refused_naming_its_key(tmp_path):
    with pytest.raises(InputError, match=r"tracked_confidence_model .*missing\.json"):
        load_tracked_model(tmp_path / "missing.json")
    with pytest.raises(InputError, match=r"tracked_confidence_model .*no Monte-Carlo spread.*"
                                         r"log_rotation_spread_deg"):
        load_tracked_model(SHIPPED_MODEL)
    assert load_tracked_model().features == ConfidenceModel.load(TRACKED_MODEL).features


def test_queries_json_has_a_confidence_for_each_returned_pose(small_scene, small_map):
    localizer = Localizer(load_map(small_map), load_recipe(DEFAULT_RECIPE))
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    record = localizer.localize_file(image).to_json()
    assert record["localized"] and 0.5 < record["confidence"] <= 1.0
    static = np.random.default_rng(0).integers(0, 256, read_image(image.path).shape, np.uint8)
    failed = localizer.localize(image.name, static, image.camera).to_json()
    assert not failed["localized"] and failed["confidence"] is None


@pytest.mark.slow
# Through the learned step every look-alike query is localized twice (SIFT, then ALIKED): one
# scene keeps that run short, the SIFT-only run takes both.
@pytest.mark.parametrize(("map_fixture", "scenes"), [
    ("small_map", ("Herz-Jesus-P8", "entry-P10")), ("learned_small_map", ("Herz-Jesus-P8",))])
def test_queries_of_another_place_get_no_pose(map_fixture, scenes, request, tmp_path,
                                              monkeypatch):
    """Every candidate of a Strecha query in the synthetic street's map is a look-alike from
    another place (facades, windows): whatever the escalation tries (conditioning the night
    ones, every candidate, growing a weak pose, ALIKED on the map's learned part), a pose
    returned would be wrong, so none may be. (Not one Strecha scene in another's map: they
    share a courtyard.)"""
    small_map = request.getfixturevalue(map_fixture)
    if map_fixture == "learned_small_map":
        monkeypatch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))
    for name in scenes:
        clean = strecha_scene(name) / "query"
        night = make_night_session(clean, tmp_path / f"{name}-night", NIGHT_PRESETS["night-3"])
        for label, query in (("clean", clean), ("night-3", night)):
            out = tmp_path / f"{name}-{label}"
            assert main(["--quiet", "localize", "--map", str(small_map), "--query", str(query),
                         "--out", str(out)]) == 0
            records = json.loads((out / "queries.json").read_text())
            assert records and not any(r["localized"] for r in records), (name, label, [
                (r["name"], r["escalation"], r["num_inliers"]) for r in records])


def test_the_tracked_model_scores_a_pose_without_a_spread():
    """The shipped tracked model: the shipped model's samples fitted without the Monte-Carlo
    spread, so that a tracked frame need not solve its sub-poses."""
    shipped, tracked = ConfidenceModel.load(), ConfidenceModel.load(TRACKED_MODEL)
    assert set(tracked.features) == set(shipped.features) - {
        "log_relative_position_spread", "log_rotation_spread_deg"}
    assert tracked.fitted_on["poses"] == shipped.fitted_on["poses"]
    evidence = {"num_inliers": 80, "num_correspondences": 100, "uncertainty": None,
                "covariance": {"position_std_m": 0.01, "rotation_std_deg": 0.1,
                               "pixel_sigma_px": 0.8, "reprojection_rms_px": 1.0,
                               "median_depth_m": 10.0, "depth_ratio": 2.0,
                               "image_coverage": 0.5}}
    assert shipped.of(evidence) is None  # it needs the spread
    confident = tracked.of(evidence)
    assert 0.0 < confident < 1.0
    weak = tracked.of({**evidence, "num_inliers": 15, "num_correspondences": 60})
    assert weak < confident
