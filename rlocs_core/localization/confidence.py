"""Per-query confidence: the probability that a returned pose is right.

A logistic model of what the localizer measured about its pose, fitted by
``benchmarks/calibrate_confidence.py`` on conditions of several kinds (night, relighting,
wide and fisheye lenses, low resolution, look-alikes of other places), where "right" is
within ``RIGHT_WITHIN`` (0.25 m, 2°). Calibrated means: of the poses returned with a
confidence near 0.9, about 9 in 10 are right (the script reports the reliability per bin,
scene left out). Its inputs are named (``FEATURE_FUNCTIONS``): the inliers and their share
of the correspondences, Module IV's Monte-Carlo spread, and the geometric covariance and
layout of the inliers (``covariance``), lengths taken relative to the inliers' depth so that
a model fitted on one scene's size transfers to another's. A model that names no spread
(``TRACKED_MODEL``) scores a pose that has none.

The model is data, ``confidence_model.json`` beside this module, written by that script with
the names of its inputs and what it was fitted on; a recipe may name another
(``localization.confidence_model``), e.g. one fitted for a learned local feature. A pose
without the inputs its model names gets no confidence: with Module IV off, the shipped
model's spread.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlocs_core.errors import InputError
from rlocs_core.localization.covariance import PoseCovariance
from rlocs_core.localization.records import Uncertainty

SHIPPED_MODEL = Path(__file__).with_name("confidence_model.json")
# The same samples fitted without the Monte-Carlo spread: the trust of a sequence's tracked
# frame, which skips the spread's 24 sub-poses (docs/sequences.md, "Tracked frames' trust").
TRACKED_MODEL = Path(__file__).with_name("confidence_model_tracked.json")
# What "right" means for the model: within (metres, degrees) of the truth.
RIGHT_WITHIN = (0.25, 2.0)
# What a pose's confidence is computed from: the fields of its queries.json record that
# ``pose_evidence`` fills (num_inliers, num_correspondences, uncertainty, covariance).
Evidence = Mapping[str, Any]
# Values are clipped before their logarithm: an infinite spread (no sub-pose) counts as
# very large, a zero one (exact synthetic data) as very small.
_SPREAD_RANGE_M = (1e-4, 10.0)
_SPREAD_RANGE_DEG = (1e-3, 30.0)
_RELATIVE_RANGE = (1e-6, 1.0)  # a length over the inliers' median depth
_PIXEL_RANGE = (1e-2, 100.0)


def pose_evidence(num_inliers: int, num_correspondences: int,
                  uncertainty: Uncertainty | None,
                  covariance: PoseCovariance | None) -> dict[str, Any]:
    """A pose's evidence as its queries.json record holds it."""
    return {"num_inliers": num_inliers, "num_correspondences": num_correspondences,
            "uncertainty": None if uncertainty is None else uncertainty.to_json(),
            "covariance": None if covariance is None else covariance.to_json()}


def _log(value: float | None, bounds: tuple[float, float]) -> float:
    """log of ``value`` clipped to ``bounds``; None (JSON's infinity) counts as large."""
    value = math.inf if value is None else value
    return math.log(bounds[0] if not value > bounds[0] else min(value, bounds[1]))


def _spread(evidence: Evidence, key: str) -> float | None:
    return evidence["uncertainty"][key]


def _covariance(evidence: Evidence, key: str) -> float:
    return evidence["covariance"][key]


def _relative(evidence: Evidence, length: float | None) -> float | None:
    return None if length is None else length / _covariance(evidence, "median_depth_m")


# Each input a model may name. The first four are those of the models fitted before poses
# had a covariance; the others do not depend on the scene's size or the image's resolution.
FEATURE_FUNCTIONS: dict[str, Callable[[Evidence], float]] = {
    "log_inliers": lambda e: math.log(e["num_inliers"]),
    "inlier_ratio": lambda e: e["num_inliers"] / e["num_correspondences"],
    "log_position_spread_m": lambda e: _log(_spread(e, "position_m"), _SPREAD_RANGE_M),
    "log_rotation_spread_deg": lambda e: _log(_spread(e, "rotation_deg"), _SPREAD_RANGE_DEG),
    "log_relative_position_spread": lambda e: _log(
        _relative(e, _spread(e, "position_m")), _RELATIVE_RANGE),
    "log_relative_position_std": lambda e: _log(
        _relative(e, _covariance(e, "position_std_m")), _RELATIVE_RANGE),
    "log_rotation_std_deg": lambda e: _log(_covariance(e, "rotation_std_deg"),
                                           _SPREAD_RANGE_DEG),
    "log_pixel_sigma_px": lambda e: _log(_covariance(e, "pixel_sigma_px"), _PIXEL_RANGE),
    "image_coverage": lambda e: _covariance(e, "image_coverage"),
    "log_depth_ratio": lambda e: math.log(max(_covariance(e, "depth_ratio"), 1.0)),
}
_NEEDS_COVARIANCE = {"log_relative_position_spread", "log_relative_position_std",
                     "log_rotation_std_deg", "log_pixel_sigma_px", "image_coverage",
                     "log_depth_ratio"}
_NEEDS_SPREAD = {"log_position_spread_m", "log_rotation_spread_deg",
                 "log_relative_position_spread"}


def confidence_features(names: tuple[str, ...], evidence: Evidence) -> list[float] | None:
    """The inputs ``names`` of a pose's ``evidence``, in that order; None without inliers,
    or without the spread or the covariance a name needs."""
    if evidence["num_inliers"] <= 0 or evidence["num_correspondences"] <= 0:
        return None
    if evidence["uncertainty"] is None and _NEEDS_SPREAD.intersection(names):
        return None
    if evidence.get("covariance") is None and _NEEDS_COVARIANCE.intersection(names):
        return None
    return [float(FEATURE_FUNCTIONS[name](evidence)) for name in names]


@dataclass(frozen=True)
class ConfidenceModel:
    """P(right) = 1 / (1 + exp(-(bias + weights . features))), ``features`` named from
    ``FEATURE_FUNCTIONS``."""

    features: tuple[str, ...]
    weights: tuple[float, ...]
    bias: float
    fitted_on: dict[str, Any]

    def probability(self, features: list[float]) -> float:
        logit = self.bias + sum(w * x for w, x in zip(self.weights, features, strict=True))
        return 1.0 / (1.0 + math.exp(-max(min(logit, 50.0), -50.0)))

    def of(self, evidence: Evidence) -> float | None:
        """The confidence of a returned pose, or None where the model has no inputs."""
        features = confidence_features(self.features, evidence)
        return None if features is None else self.probability(features)

    def to_json(self) -> dict[str, Any]:
        return {"features": list(self.features), "weights": list(self.weights),
                "bias": self.bias, "fitted_on": self.fitted_on}

    @classmethod
    def load(cls, path: Path | None = None,
             key: str = "localization.confidence_model") -> ConfidenceModel:
        """The model in ``path`` (None: the one shipped with rlocs), named by the recipe's
        ``key``."""
        path = Path(path) if path is not None else SHIPPED_MODEL
        try:
            data = json.loads(path.read_text())
            names = tuple(data["features"])
            unknown = [name for name in names if name not in FEATURE_FUNCTIONS]
            if unknown or len(data["weights"]) != len(names):
                raise ValueError(f"its features {list(names)} are not {len(data['weights'])} "
                                 f"of {list(FEATURE_FUNCTIONS)}")
            return cls(names, tuple(float(w) for w in data["weights"]), float(data["bias"]),
                       dict(data.get("fitted_on", {})))
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise InputError(f"{key} {path}: cannot read a confidence "
                             f"model ({error}); write one with benchmarks/calibrate_confidence.py "
                             "or remove the key to use the shipped model") from None


def load_tracked_model(path: Path | None = None) -> ConfidenceModel:
    """The model of tracked poses (``TRACKED_MODEL`` unless ``path``): a tracked pose has no
    Monte-Carlo spread, so a model that reads one would leave every tracked frame without a
    confidence, and so lost."""
    key = "localization.tracked_confidence_model"
    model = ConfidenceModel.load(path or TRACKED_MODEL, key)
    spread = sorted(_NEEDS_SPREAD.intersection(model.features))
    if spread:
        raise InputError(f"{key} {path}: a tracked pose has no Monte-Carlo spread, and this "
                         f"model reads {spread}; fit one without them (benchmarks/"
                         "calibrate_confidence.py --features) or remove the key")
    return model
