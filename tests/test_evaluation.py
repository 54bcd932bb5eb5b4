import numpy as np
import pytest

from rlocs_core.errors import InputError
from rlocs_core.evaluation.recall import evaluate
from rlocs_core.geometry import Pose

THRESHOLDS = [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)]


def pose_at(x: float, yaw_deg: float = 0.0) -> Pose:
    half = np.radians(yaw_deg) / 2
    rotation = Pose.from_quaternion(np.array([np.cos(half), 0, np.sin(half), 0]), np.zeros(3))
    return Pose(rotation.rotation, -rotation.rotation @ np.array([x, 0.0, 0.0]))


def test_recall_medians_and_failures():
    truth = {(i, "cam"): pose_at(0.0) for i in range(4)}
    estimates = {
        (0, "cam"): pose_at(0.1, 1.0),   # within all thresholds
        (1, "cam"): pose_at(0.4, 3.0),   # within the 2nd and 3rd
        (2, "cam"): pose_at(3.0, 20.0),  # within none: rotation too large
    }                                    # (3, "cam") not localized
    names = {(i, "cam"): f"q{i}.jpg" for i in range(4)}
    result = evaluate(estimates, truth, names, THRESHOLDS)
    assert result.recall == [25.0, 50.0, 50.0]
    assert result.num_queries == 4 and result.num_localized == 3
    assert result.median_position_error_m == pytest.approx(0.4)
    assert result.median_rotation_error_deg == pytest.approx(3.0)
    assert result.row() == "25.0 / 50.0 / 50.0"
    failed = result.per_query[3]
    assert failed.name == "q3.jpg" and not failed.localized
    assert "q3.jpg,0,inf,inf" in result.to_csv()
    # JSON has no infinity: evaluation.json says null.
    assert result.to_json()["per_query"][3] == {"name": "q3.jpg", "localized": False,
                                                "position_error_m": None,
                                                "rotation_error_deg": None}
    assert result.to_json()["per_query"][0]["position_error_m"] == pytest.approx(0.1)


def test_estimates_without_ground_truth_are_refused():
    with pytest.raises(InputError, match="no ground truth"):
        evaluate({(9, "cam"): pose_at(0)}, {(0, "cam"): pose_at(0)}, {}, THRESHOLDS)


def test_nothing_localized_gives_no_medians():
    result = evaluate({}, {(0, "cam"): pose_at(0)}, {}, THRESHOLDS)
    assert result.recall == [0.0, 0.0, 0.0]
    assert result.median_position_error_m is None
