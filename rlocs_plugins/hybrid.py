"""Hybrid local features (the paper's Module I: SuperPoint and R2D2 together).

``hybrid`` runs two or more local features on each image and keeps their keypoints side by
side in one ``Features``; the ``hybrid`` matcher matches each part with its own matcher and
only against the same part, so their 2D-2D matches, and through the map's tracks their
2D-3D correspondences, are pooled for PnP while every part keeps its own descriptors.

Descriptor layout of a hybrid keypoint of part k (of K), D = sum(dims) + 2K columns::

    [ block_0 | ... | block_k | ... | block_K-1 | one-hot(k) (K) | dims (K) ]

Its own descriptor sits in block k, zeros elsewhere. The one-hot columns say which part a
keypoint belongs to; the last K columns repeat the block widths in every row, so the layout
travels with the descriptors through the cache and the map (no extra file) and any stage
can split them. Both headers leave L2 distances between same-part descriptors unchanged
(the dims columns are equal in every row) and put descriptors of different parts
sqrt(|a|² + |b|² + 2) apart (2 for unit-norm ones), farther than any match, so a stage
that compares hybrid descriptors directly (the map points' guided matching) never pairs
keypoints of different parts.
"""

from __future__ import annotations

import json
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from rlocs_core.errors import PluginError
from rlocs_core.features import Features, Matches
from rlocs_core.interfaces import LocalFeature, Matcher
from rlocs_core.registry.digests import source_digest

HYBRID = "hybrid"


class Part(BaseModel):
    """One component of a hybrid, as a recipe names a stage: a plugin and its params."""

    model_config = ConfigDict(extra="forbid")

    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)


def _resolve_parts(kind: str, parts: list[Part]) -> list[Part]:
    """Each part's plugin looked up and its params validated and completed, so identities
    and cache keys hold every value; a nested hybrid is refused."""
    from rlocs_core.registry.discovery import default_registry

    registry = default_registry()
    resolved = []
    for index, part in enumerate(parts):
        if part.plugin == HYBRID:
            raise ValueError(f"part {index} is itself a hybrid; list its parts instead")
        try:
            info = registry.get(kind, part.plugin)
            params = info.cls.Params.model_validate(part.params).model_dump(mode="json")
        except (PluginError, ValidationError) as error:
            # As ValueError, so that pydantic reports it at this part's key path.
            problem = " ".join(str(error).split())
            raise ValueError(f"part {index} ({part.plugin}): {problem}") from None
        resolved.append(Part(plugin=part.plugin, params=params))
    return resolved


class HybridFeatureParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    features: list[Part] = Field(
        ..., min_length=2,
        description="the local features to combine, each {plugin, params}; their order is the "
                    "order of the hybrid matcher's `matchers`")

    @field_validator("features")
    @classmethod
    def _known_features(cls, parts: list[Part]) -> list[Part]:
        return _resolve_parts("local_feature", parts)


class HybridFeatureLayout:
    """Where each part's descriptors lie in a hybrid descriptor (see the module docstring)."""

    def __init__(self, dims: list[int]) -> None:
        self.dims = [int(d) for d in dims]
        self.starts = np.r_[0, np.cumsum(self.dims)].astype(int)
        self.header = int(self.starts[-1])
        self.width = self.header + 2 * len(self.dims)

    @classmethod
    def of(cls, features: Features, parts: int) -> HybridFeatureLayout:
        """The layout of hybrid ``features`` made of ``parts`` parts, checked."""
        if features.dimension < 2 * parts + parts:
            raise ValueError(f"descriptors of size {features.dimension} are not a hybrid of "
                             f"{parts} parts: were they made by local_feature `hybrid` with "
                             f"{parts} features?")
        if len(features) == 0:
            return cls([(features.dimension - 2 * parts) // parts] * parts)
        dims = features.descriptors[0, -parts:]
        layout = cls(np.rint(dims).astype(int).tolist())
        if layout.width != features.dimension or not np.all(dims == layout.dims):
            raise ValueError(f"descriptors of size {features.dimension} do not hold a layout "
                             f"of {parts} parts (header {dims.tolist()}): a hybrid of another "
                             "number of features?")
        return layout

    def part_of(self, features: Features) -> np.ndarray:
        """(N,) the part each keypoint belongs to."""
        return np.argmax(features.descriptors[:, self.header:self.header + len(self.dims)],
                         axis=1)

    def split(self, features: Features, part: int) -> tuple[np.ndarray, Features]:
        """The rows of part ``part`` and their own features (its descriptor block only)."""
        rows = np.flatnonzero(self.part_of(features) == part)
        block = slice(self.starts[part], self.starts[part + 1])
        return rows, Features(features.keypoints[rows], features.scores[rows],
                              np.ascontiguousarray(features.descriptors[rows, block]),
                              features.metric, features.image_size)

    def join(self, parts: list[Features]) -> Features:
        """One hybrid ``Features`` from the parts' own, in part order."""
        rows = []
        for index, features in enumerate(parts):
            block = np.zeros((len(features), self.width), np.float32)
            block[:, self.starts[index]:self.starts[index + 1]] = features.descriptors
            block[:, self.header + index] = 1.0
            block[:, self.header + len(self.dims):] = self.dims
            rows.append(block)
        return Features(
            np.concatenate([f.keypoints for f in parts]).astype(np.float32),
            np.concatenate([f.scores for f in parts]).astype(np.float32),
            np.concatenate(rows), parts[0].metric,
            next((f.image_size for f in parts if f.image_size is not None), None))


def _parts_identity(plugins: list[Any]) -> str:
    """The parts' plugins, versions, sources and weights, for the hybrid's cache key."""
    from rlocs_core.registry.discovery import default_registry

    registry = default_registry()
    return json.dumps([{
        "plugin": plugin.name,
        "version": registry.get(plugin.kind, plugin.name).version,
        "source": source_digest(type(plugin)),
        "weights": plugin.weights_identity(),
    } for plugin in plugins], sort_keys=True)


def _build_parts(kind: str, parts: list[Part], key: str) -> list[Any]:
    from rlocs_core.registry.discovery import default_registry

    registry = default_registry()
    return [registry.create(kind, part.plugin, part.params, f"{key}[{index}].params")
            for index, part in enumerate(parts)]


class HybridFeature(LocalFeature):
    """Several local features on one image, kept apart by part (see the module docstring)."""

    name = HYBRID
    Params = HybridFeatureParams

    def __init__(self, params: HybridFeatureParams | None = None) -> None:
        super().__init__(params)
        self.parts = _build_parts("local_feature", self.params.features,
                                  "local_feature.params.features")

    def weights_identity(self) -> str | None:
        return _parts_identity(self.parts)

    def extract(self, image: np.ndarray) -> Features:
        extracted = [plugin.extract(image) for plugin in self.parts]
        return HybridFeatureLayout([f.dimension for f in extracted]).join(extracted)

    @classmethod
    def contract_params(cls) -> dict[str, Any]:
        # Two SIFTs that differ (RootSIFT or not): cheap, and any two features will do.
        return {"features": [{"plugin": "sift", "params": {"max_keypoints": 512}},
                             {"plugin": "sift", "params": {"max_keypoints": 256,
                                                           "root_sift": False}}]}


class HybridMatcherParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    matchers: list[Part] = Field(
        ..., min_length=2,
        description="one matcher per feature of the hybrid local feature, in the same order")

    @field_validator("matchers")
    @classmethod
    def _known_matchers(cls, parts: list[Part]) -> list[Part]:
        return _resolve_parts("matcher", parts)


class HybridMatcher(Matcher):
    """Matches each part of hybrid features with its own matcher; the matches are pooled."""

    name = HYBRID
    Params = HybridMatcherParams
    accepts_features: ClassVar[tuple[str, ...] | None] = (HYBRID,)

    def __init__(self, params: HybridMatcherParams | None = None) -> None:
        super().__init__(params)
        self.parts = _build_parts("matcher", self.params.matchers, "matcher.params.matchers")

    def weights_identity(self) -> str | None:
        return _parts_identity(self.parts)

    @classmethod
    def recipe_mismatch(cls, feature_plugin: str, feature_params: dict[str, Any],
                        params: dict[str, Any]) -> str | None:
        """Why these matchers cannot match the hybrid's features, or None: one matcher per
        feature, each accepting its feature."""
        from rlocs_core.registry.discovery import default_registry

        mismatch = super().recipe_mismatch(feature_plugin, feature_params, params)
        if mismatch is not None:
            return mismatch
        features, matchers = feature_params["features"], params["matchers"]
        if len(features) != len(matchers):
            return (f"matcher.params.matchers lists {len(matchers)} matchers for the "
                    f"{len(features)} features of local_feature.params.features; give one "
                    "matcher per feature, in the same order")
        registry = default_registry()
        for index, (feature, matcher) in enumerate(zip(features, matchers, strict=True)):
            mismatch = registry.get("matcher", matcher["plugin"]).cls.recipe_mismatch(
                feature["plugin"], feature["params"], matcher["params"])
            if mismatch is not None:
                return f"matcher.params.matchers[{index}] (for feature {index}): {mismatch}"
        return None

    def match(self, a: Features, b: Features) -> Matches:
        layout_a = HybridFeatureLayout.of(a, len(self.parts))
        layout_b = HybridFeatureLayout.of(b, len(self.parts))
        pooled = []
        for index, matcher in enumerate(self.parts):
            rows_a, part_a = layout_a.split(a, index)
            rows_b, part_b = layout_b.split(b, index)
            matches = matcher.match(part_a, part_b)
            pooled.append(Matches(
                np.stack([rows_a[matches.indices[:, 0]], rows_b[matches.indices[:, 1]]], 1)
                .astype(np.int64).reshape(-1, 2), matches.scores.astype(np.float32)))
        return Matches(np.concatenate([m.indices for m in pooled]),
                       np.concatenate([m.scores for m in pooled]))

    @classmethod
    def contract_params(cls) -> dict[str, Any]:
        return {"matchers": [{"plugin": "mnn"}, {"plugin": "mnn"}]}
