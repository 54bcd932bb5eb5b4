"""Every stage's settings in a recipe, as plain pydantic models.

Algorithm modules import their settings from here: this module knows neither the registry
nor pluggy, so reading settings costs a pydantic import and nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    PrivateAttr,
    model_validator,
)

from rlocs_core.params import Seed, StrictModel

PAPER_THRESHOLDS: list[tuple[float, float]] = [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)]
# Labels are train ids in 8-bit label images (rlocs_core.segmentation.labels).
MAX_LABEL = 255


class Component(StrictModel):
    """One stage: the plugin's name and its parameters (validated by the plugin).

    ``params`` is the plain mapping a snapshot records; ``validated`` is the plugin's own
    ``Params`` model for it, set when the recipe is loaded and built from as it is.
    """

    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)
    _validated: BaseModel | None = PrivateAttr(default=None)

    @property
    def validated(self) -> BaseModel | None:
        """The plugin's ``Params`` for ``params``, or None before the recipe is resolved."""
        return self._validated

    def set_validated(self, params: BaseModel) -> None:
        """Keep the plugin's validated ``params``; the plain mapping gets its defaults."""
        self._validated = params
        self.params = params.model_dump(mode="json")


class PairSelection(StrictModel):
    """How mapping image pairs are chosen for matching and triangulation."""

    method: Literal["retrieval", "pose_proximity"] = "retrieval"
    top_k: PositiveInt = 5


class SfmSettings(StrictModel):
    """Structure from motion for a mapping session without poses (docs/sfm.md): the
    recipe's local feature and matcher, a two-view check, then a COLMAP mapper."""

    mapper: Literal["incremental", "global"] = Field(
        "incremental", description="pycolmap's incremental mapper, or its global one (GLOMAP)")
    exhaustive_max_images: int = Field(
        40, ge=2, le=2000, description="sessions of up to this many images match every pair; "
        "larger ones match retrieval and record-order neighbours")
    retrieval_top_k: int = Field(
        10, ge=1, le=500, description="above exhaustive_max_images: each image with its k "
        "most similar by the recipe's global descriptor")
    sequence_neighbours: int = Field(
        3, ge=0, le=100, description="above exhaustive_max_images: each image with this many "
        "next ones in record (timestamp) order, as a video or a walk is taken")
    max_two_view_error_px: float = Field(
        4.0, gt=0.0, le=100.0, description="RANSAC threshold of the two-view geometric check")
    min_inliers: int = Field(
        15, ge=5, le=10_000, description="a pair with fewer two-view inliers is not used")
    refine_min_images: int = Field(
        3, ge=1, le=100_000, description="a sensor's camera (focal length, distortion) is "
        "refined in bundle adjustment where this many images or more share it, and held as "
        "the session gives it otherwise (the global mapper: refined only where every sensor "
        "has this many); the refined cameras are written to the map")
    alignment_max_error_m: float = Field(
        3.0, gt=0.0, le=1000.0, description="RANSAC threshold, in metres, of the similarity "
        "that aligns the model to the given poses' or the GNSS positions; a given pose's "
        "image further than this once aligned refuses the model")
    alignment_max_error_deg: float = Field(
        5.0, gt=0.0, le=180.0, description="a given pose's image whose viewing direction is "
        "further than this once aligned refuses the model")
    num_threads: int = Field(
        1, ge=1, le=1024, description="COLMAP's mapper threads: with one, a seed gives the "
        "same model on every run; with more, faster on large sessions, but runs differ as its "
        "threads finish in varying order")
    seed: Seed = 0


class MappingSettings(StrictModel):
    pairs: PairSelection = Field(default_factory=PairSelection)
    sfm: SfmSettings = Field(default_factory=SfmSettings)
    max_epipolar_error_px: PositiveFloat = 4.0
    max_reprojection_error_px: PositiveFloat = 4.0
    min_triangulation_angle_deg: float = Field(1.5, ge=0.0, le=90.0)
    exclude_labels: list[Annotated[int, Field(ge=0, le=MAX_LABEL)]] = Field(
        default_factory=list,
        description="drop map points whose voted label is one of these, e.g. Cityscapes' "
                    "dynamic classes [11, ..., 18]; needs a segmenter")
    extraction_batch: PositiveInt = Field(
        1, description="mapping images per LocalFeature.extract_batch call: more helps a "
                       "network on a GPU; on a CPU it only costs memory")
    descriptor_dtype: Literal["float32", "float16"] = Field(
        "float32", description="how the map stores local descriptors: float16 halves the "
                               "map's disk and page-cache size (see docs/benchmarks.md for its "
                               "effect on accuracy); localization reads them as float32")


class ClusteringSettings(StrictModel):
    """DBSCAN over candidate poses (Module III). Distances mix metres and degrees:
    d = sqrt((Δposition / position_scale_m)² + (Δrotation / rotation_scale_deg)²)."""

    method: Literal["none", "dbscan"] = "dbscan"
    position_scale_m: PositiveFloat = 1.0
    rotation_scale_deg: PositiveFloat = 10.0
    eps: PositiveFloat = Field(1.0, description="DBSCAN radius, in units of the scales")
    min_samples: PositiveInt = Field(
        12, description="DBSCAN core weight: inliers a neighbourhood must hold"
    )


class EarlyStopSettings(StrictModel):
    """Candidates matched and solved in retrieval order, ``batch`` at a time; after each
    batch the candidates so far are clustered, and the rest are skipped once the winning
    cluster is confirmed: at least ``min_members`` verified candidates holding at least
    ``min_inliers`` PnP inliers in all, and a pose from the final PnP over them. A query
    never confirmed processes every candidate, as without early stop."""

    enabled: bool = False
    batch: PositiveInt = Field(5, description="candidates matched and solved between checks")
    min_members: PositiveInt = Field(
        2, description="verified candidates the winning cluster needs to be confirmed")
    min_inliers: NonNegativeInt = Field(
        0, description="PnP inliers the winning cluster's members need in all")


class CoarseSettings(StrictModel):
    """How the initial pose is found from the retrieved candidates (Modules II-III)."""

    pose: Literal["pooled", "per_candidate"] = "per_candidate"
    clustering: ClusteringSettings = Field(default_factory=ClusteringSettings)
    rerank: bool = True
    min_candidate_inliers: PositiveInt = Field(
        8, description="a candidate pose with fewer PnP inliers is not verified"
    )
    early_stop: EarlyStopSettings = Field(default_factory=EarlyStopSettings)

    @model_validator(mode="after")
    def _pooled_has_no_clusters(self) -> CoarseSettings:
        if self.pose == "pooled" and (self.clustering.method != "none" or self.rerank):
            raise ValueError(
                "pose: pooled solves one pose for all candidates, so there is nothing to "
                "cluster or re-rank; set clustering.method: none and rerank: false, or "
                "pose: per_candidate"
            )
        if self.pose == "pooled" and self.early_stop.enabled:
            raise ValueError(
                "early_stop waits for a confirmed cluster of candidate poses, and pose: pooled "
                "solves none; set early_stop.enabled: false, or pose: per_candidate"
            )
        return self


class CertainSettings(StrictModel):
    """A pose whose Monte-Carlo spread is within both bounds is certain already."""

    position_m: PositiveFloat
    rotation_deg: PositiveFloat
    screen_share: float | None = Field(
        None, gt=0.0, lt=1.0, description="solve this share of the coarse pose's sub-poses "
        "first, and keep the pose as certain on them alone where their spread is within "
        "screen_margin of both bounds; the rest are solved only where that does not settle "
        "it (null: always all of them)")
    screen_margin: float = Field(
        0.5, gt=0.0, le=1.0, description="the share of both bounds that the screened "
        "spread must be within")


class RefinementSettings(StrictModel):
    """Module IV: iterative optimisation with observation constraints."""

    enabled: bool = False
    max_iterations: PositiveInt = 4
    point_descriptors: Literal["medoid", "all"] = "medoid"
    search_radius_px: PositiveFloat | None = Field(
        16.0, description="match a keypoint only with points projecting this close under the "
        "current pose; null: against every selected point"
    )
    ratio_threshold: float = Field(0.8, gt=0.0, le=1.0)
    subset_fractions: list[Annotated[float, Field(gt=0.0, lt=1.0)]] = Field(
        default_factory=lambda: [0.3, 0.5, 0.7], min_length=1,
        description="Monte-Carlo uncertainty: PnP on these shares of the matches",
    )
    samples_per_fraction: PositiveInt = 8
    position_scale_m: PositiveFloat = 0.05
    rotation_scale_deg: PositiveFloat = 0.5
    seed: Seed = 0
    certain: CertainSettings | None = Field(
        None, description="keep a coarse pose whose Monte-Carlo spread is already within "
        "these bounds as it is, with no iteration (null: always iterate, as the paper)"
    )


class ConditioningSettings(StrictModel):
    """Escalation step 1: a dark or noisy query is extracted with night parameters."""

    enabled: bool = False
    max_luminance: float = Field(
        20.0, ge=0.0, le=255.0, description="condition a query whose median grey level (0-255) "
        "is at most this")
    min_noise: float = Field(
        4.5, gt=0.0, description="condition a query whose estimated noise (standard "
        "deviation, grey levels; rlocs_core.localization.conditioning) is at least this")
    params: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="per local feature plugin, the params laid over "
        "local_feature.params for a conditioned query: detection and pre-processing only (for "
        "sift: clahe, contrast_threshold, max_keypoints), never what changes descriptors; a "
        "recipe whose local feature has no entry here is never conditioned")


class MoreCandidatesSettings(StrictModel):
    """Escalation step 2: more retrieved candidates when the first give no verified pose."""

    enabled: bool = False
    top_k: PositiveInt = Field(
        10, description="candidates in all; the new ones are matched, then the coarse stage "
        "re-runs over every candidate")


class GrowSettings(StrictModel):
    """Escalation step 3: grow a weak candidate pose by Module IV's guided 2D-3D matching."""

    enabled: bool = False
    min_seed_inliers: PositiveInt = Field(
        6, description="the best candidate pose must have at least this many PnP inliers to "
        "be grown")
    max_iterations: PositiveInt = Field(
        3, description="guided matching passes from the latest pose")
    max_position_m: PositiveFloat = Field(
        0.05, description="accept a grown pose only if its Monte-Carlo position spread is at "
        "most this")
    max_rotation_deg: PositiveFloat = Field(
        0.5, description="and its Monte-Carlo rotation spread at most this")
    rival_seeds: NonNegativeInt = Field(
        2, description="the next seeds (by inliers) grown too: where one converges with "
        "min_inliers further from the first than the coarse clustering joins, the query is "
        "ambiguous and no pose is grown (0: the first seed alone)")
    rival_ratio: float = Field(
        0.8, gt=0.0, le=1.0, description="a rival counts only with at least this share of the "
        "first grown pose's inliers: a ratio test between the two poses, as between two "
        "nearest descriptors")


class LearnedStepSettings(StrictModel):
    """Escalation step 4: a second local feature, held by the map beside the first (its
    ``learned/`` part), tried on a query that the earlier steps could not localize."""

    enabled: bool = False
    local_feature: Component | None = Field(
        None, description="the learned local feature {plugin, params}; the map is built with "
        "it too where its weights are installed, and without its part (saying so) where not")
    matcher: Component | None = Field(
        None, description="the matcher of the learned feature {plugin, params}")
    min_confidence: float | None = Field(
        None, ge=0.0, le=1.0, description="the step's own localization.min_confidence: its "
        "poses' inliers and noise are the learned feature's, so the bar chosen on the first "
        "feature's poses does not fit them (docs/night.md); null: none is held back")

    @model_validator(mode="after")
    def _both_components(self) -> LearnedStepSettings:
        if self.enabled and (self.local_feature is None or self.matcher is None):
            raise ValueError("an enabled learned step needs both `local_feature` and `matcher`")
        return self


class EscalationSettings(StrictModel):
    """More work for a query that needs it, from cheap to dear (docs/night.md); a query
    that none of the triggers fires on takes the plain path."""

    enabled: bool = Field(
        True, description="false switches every step off whatever its own `enabled` (the "
        "paper's ablation rows measure the method without escalation)")
    conditioning: ConditioningSettings = Field(default_factory=ConditioningSettings)
    more_candidates: MoreCandidatesSettings = Field(default_factory=MoreCandidatesSettings)
    grow: GrowSettings = Field(default_factory=GrowSettings)
    learned: LearnedStepSettings = Field(default_factory=LearnedStepSettings)


class FirstTierSettings(StrictModel):
    """When the first tier of a two-tier retrieval (the recipe's ``first_global_descriptor``)
    answers alone: its candidates' poses must agree (docs/retrieval.md)."""

    min_agreeing_candidates: PositiveInt = Field(
        2, description="verified candidates in the winning cluster for the first tier's pose "
        "to stand; below it the query is retrieved again with global_descriptor")
    candidate_matching: Literal["per_candidate", "union", "auto"] = Field(
        "per_candidate", description="how the first tier's candidates are matched: "
        "per_candidate, with each candidate image; union: once, with the union of their 3D "
        "points; auto: union where the matcher allows it, resolved when the recipe is loaded")
    max_query_keypoints: PositiveInt | None = Field(
        None, description="the first tier matches only the query's strongest keypoints (by "
        "detector score), at most this many, and its pose is refined with them; a query it "
        "leaves is matched with all of them. null: all")


class SequenceSettings(StrictModel):
    """A query session localized as a sequence (docs/sequences.md): each camera's frames in
    timestamp order, a frame first tracked from the pose its predecessors predict (Module
    IV's guided matching from the prediction, no retrieval), else localized in full."""

    enabled: bool = False
    streams: Literal["sensor", "session"] = Field(
        "sensor", description="what one sequence is: each sensor's frames (a rig's cameras "
        "apart), or all of the session's frames in timestamp order (an export that gives "
        "every frame a sensor of its own)")
    full_every: int = Field(
        10, ge=1, le=100_000, description="a frame is localized in full at least every this "
        "many frames, however well tracking goes")
    max_gap: int = Field(
        2, ge=1, le=1000, description="no prediction from a localized frame more than this "
        "many frames back: the camera may have moved anywhere since")
    max_prediction_error_m: float = Field(
        1.0, gt=0.0, le=1e6, description="a tracked pose further than this from its "
        "prediction is lost, and the frame is localized in full")
    max_prediction_error_deg: float = Field(
        10.0, gt=0.0, le=180.0, description="likewise for the rotation")
    min_confidence: float = Field(
        0.9, ge=0.0, le=1.0, description="a tracked pose of lower confidence is lost, and the "
        "frame is localized in full: guided matching from a prediction a metre off can settle "
        "on a wrong pose near it (the synthetic walk: 36 of 38 matches, confidence 0.42)")
    min_inlier_share: float = Field(
        0.5, ge=0.0, le=1.0, description="a tracked pose with fewer inliers than this share "
        "of the last localized frame's is lost: tracking that has gone astray keeps a few "
        "consistent matches and a high confidence (docs/sequences.md)")
    search_radius_px: float = Field(
        32.0, gt=0.0, le=10_000.0, description="the guided search's radius around the "
        "projections from the prediction, in the tracking pass (the refinement passes after "
        "it use localization.refinement.search_radius_px)")
    refine_tracked: bool = Field(
        False, description="refine a tracked pose as any query's, Module IV's Monte-Carlo "
        "spread included; false: the tracking pass's pose, trusted by localization."
        "tracked_confidence_model, which needs no spread (the spread was two thirds of a "
        "tracked frame's time)")


class PriorSettings(StrictModel):
    """How a query's position prior (GNSS, EXIF GPS, the caller's odometry) narrows
    retrieval: to the map images whose camera centre lies within the prior's radius
    (docs/priors.md)."""

    enabled: bool = Field(True, description="use the priors a query has; false: ignore them")
    radius_sigmas: float = Field(
        3.0, gt=0.0, le=100.0, description="the radius is this many standard deviations of "
        "the prior's position (at least min_radius_m)")
    min_radius_m: float = Field(
        15.0, ge=0.0, le=1e7, description="the smallest radius: map images are taken some "
        "metres from the points they see, so a query is matched with images a few metres away")
    gnss_sigma_m: float = Field(
        10.0, gt=0.0, le=1e6, description="the standard deviation of a GNSS or EXIF position, "
        "which carries none (phones: 5-10 m in the open, more between buildings)")


class RigSettings(StrictModel):
    """How a query session's rig frames (kapture ``rigs.txt``) are localized (docs/rigs.md)."""

    enabled: bool = Field(True, description="localize a rig's cameras at one timestamp "
                          "jointly; false: each image alone")
    max_error_px: float = Field(4.0, gt=0.0, le=1000.0, description="the joint solve's "
                                "RANSAC threshold, in pixels")


class LocalizationSettings(StrictModel):
    retrieval_top_k: PositiveInt = 3
    min_inliers: PositiveInt = 12
    match_triangulated_only: bool = True
    coarse: CoarseSettings = Field(default_factory=CoarseSettings)
    refinement: RefinementSettings = Field(default_factory=RefinementSettings)
    escalation: EscalationSettings = Field(default_factory=EscalationSettings)
    first_tier: FirstTierSettings = Field(default_factory=FirstTierSettings)
    sequence: SequenceSettings = Field(default_factory=SequenceSettings)
    prior: PriorSettings = Field(default_factory=PriorSettings)
    rig: RigSettings = Field(default_factory=RigSettings)
    confidence_model: Path | None = Field(
        None, description="the per-query confidence model (JSON written by "
        "benchmarks/calibrate_confidence.py); null: the one shipped, fitted for default.yaml")
    tracked_confidence_model: Path | None = Field(
        None, description="the confidence model of a tracked pose not refined by Module IV "
        "(sequence.refine_tracked false; a rig camera tracked from the rig's pose), which has "
        "no Monte-Carlo spread; null: the shipped one, fitted without the spread")
    min_confidence: float | None = Field(
        None, ge=0.0, le=1.0, description="a pose whose confidence is below this is not "
        "returned: the query fails with low_confidence, and its record keeps the pose under "
        "rejected_pose; a pose without a confidence (Module IV off) is returned; null: none "
        "is held back")

    @model_validator(mode="after")
    def _union_matches_points(self) -> LocalizationSettings:
        if self.first_tier.candidate_matching == "union" and not self.match_triangulated_only:
            raise ValueError(
                "first_tier.candidate_matching: union matches the query with the candidates' "
                "3D points, so it needs match_triangulated_only: true; set it, or "
                "first_tier.candidate_matching: auto or per_candidate")
        return self


class EvaluationSettings(StrictModel):
    thresholds: list[tuple[PositiveFloat, PositiveFloat]] = Field(
        default_factory=lambda: list(PAPER_THRESHOLDS), min_length=1
    )


class ExecutionSettings(StrictModel):
    """Where independent units of work run (docs/scale-out.md); results never depend on it."""

    backend: Literal["serial", "threads", "ray"] = "threads"
    workers: PositiveInt = Field(1, description="threads, or Ray actors of one CPU each")
    address: str | None = Field(
        None, description="ray: the cluster to join (`auto`, `ray://HOST:10001`); null starts "
        "a local one with `workers` CPUs"
    )

    @model_validator(mode="after")
    def _backend_takes_its_settings(self) -> ExecutionSettings:
        if self.backend == "serial" and self.workers > 1:
            raise ValueError("backend: serial runs one item at a time; set workers: 1, or "
                             "backend: threads (or ray) for more workers")
        if self.address is not None and self.backend != "ray":
            raise ValueError("address: is the Ray cluster to join; set backend: ray, or remove "
                             "address")
        return self


class SearchSettings(StrictModel):
    """Which index to build: the recipe's ``retrieval:`` section (docs/recipes.md)."""

    index: Literal["auto", "exact", "ivf"] = Field(
        "auto", description="exact: IndexFlatIP; ivf: IndexIVFFlat; auto: IVF from "
        "ivf_min_size vectors on")
    ivf_min_size: PositiveInt = Field(20_000, description="auto switches to IVF at this size")
    nlist: PositiveInt | None = Field(
        None, description="IVF inverted lists; null: sqrt(N), at most N/39")
    nprobe: PositiveInt = Field(32, description="IVF lists searched per query")
    train_size: PositiveInt | None = Field(
        None, description="vectors (a seeded sample) the IVF quantizer is trained on; null: "
        "64 per list")
    seed: Seed = Field(0, description="seeds the training sample and faiss's k-means")

    def uses_ivf(self, size: int) -> bool:
        """Whether a database of ``size`` vectors gets an IVF index."""
        return self.index == "ivf" or (self.index == "auto" and size >= self.ivf_min_size)
