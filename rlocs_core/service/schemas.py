"""Response models, so that ``/openapi.json`` documents every answer.

``LocalizeResponse`` is a ``queries.json`` record (``QueryResult.to_json``) field for field,
plus ``inlier_points3d`` (the map points its ``inliers`` see); ``tests/test_service_api.py``
checks that the two stay equal.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.localization.records import Failure

Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quaternion = Annotated[list[float], Field(min_length=4, max_length=4)]


class PoseFields(BaseModel):
    """A ``cam_from_world`` pose (x_cam = R x_world + t), or nulls where there is none."""

    qvec_wxyz: Quaternion | None = Field(
        description="world-to-camera rotation as a unit quaternion (w, x, y, z), w >= 0")
    tvec: Vector3 | None = Field(description="world-to-camera translation, metres")
    center: Vector3 | None = Field(description="camera centre in world coordinates, metres")


class CandidateRecord(PoseFields):
    """One retrieved map image and the pose FM-PnP found with it alone."""

    name: str
    rank: int
    similarity: float = Field(description="global descriptor similarity with the query")
    num_matches: int = Field(description="2D-3D matches through this image's tracks")
    num_semantic_rejected: int = Field(
        description="matches every pose-free filter rejected, not the semantic one's alone "
                    "(the key keeps its first name: docs/data-formats.md)")
    num_correspondences: int
    num_inliers: int
    verified: bool = Field(description="enough inliers to take part in clustering")
    cluster: int = Field(description="DBSCAN cluster id, -1 for none")


class UncertaintyRecord(BaseModel):
    """Median spread of sub-poses around a pose (Module IV's convergence measure)."""

    position_m: float | None
    rotation_deg: float | None
    score: float | None
    num_subposes: int


class CovarianceRecord(BaseModel):
    position_std_m: float = Field(description="the camera centre's standard deviation in "
                                  "its least well pinned direction, metres")
    rotation_std_deg: float = Field(description="the rotation's, degrees")
    pixel_sigma_px: float = Field(description="the inliers' pixel noise, from their median "
                                  "reprojection error")
    reprojection_rms_px: float = Field(description="the inliers' RMS reprojection error")
    median_depth_m: float = Field(description="the inliers' median depth in the camera")
    depth_ratio: float = Field(description="their 90th depth percentile over their 10th")
    image_coverage: float = Field(description="the share of an 8x8 grid over the image "
                                  "whose cells hold an inlier")


class IterationRecord(BaseModel):
    """One pass of Module IV's refinement."""

    index: int
    num_points_selected: int
    num_matches: int
    num_after_filters: int
    num_inliers: int
    uncertainty: UncertaintyRecord | None
    accepted: bool
    seconds: float


class InliersRecord(BaseModel):
    pixels: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        description="pixel positions (x, y) in the uploaded image, COLMAP convention (centre "
        "of the top-left pixel at 0.5, 0.5)")
    point_ids: list[int] = Field(description="the map point each one sees, same order")


class CameraRecord(BaseModel):
    model: str = Field(description="COLMAP camera model")
    width: int
    height: int
    params: list[float] = Field(description="the model's parameters in COLMAP order")


class ExifRecord(BaseModel):
    make: str | None
    model: str | None
    focal_length_mm: float | None
    focal_length_35mm: float | None
    orientation: int | None = Field(description="EXIF orientation (1-8); not applied: "
                                    "rlocs localizes the stored pixels")


class IntrinsicsRecord(BaseModel):
    """How the query's camera was had where it was not given as is (docs/intrinsics.md)."""

    source: str = Field(description="scaled (the given camera scaled to the image's size), "
                        "exif_35mm, exif_sensor_table or default_fov (the focal-length prior "
                        "of a query without intrinsics)")
    estimated: bool = Field(description="whether the focal length was estimated with the pose")
    prior: CameraRecord = Field(description="the camera before estimation (the scaled one "
                                "for `scaled`)")
    camera: CameraRecord | None = Field(description="the camera the pose is for (estimated, "
                                        "or scaled); null where none was estimated")
    scale: float | None = Field(description="the factor applied to the given camera")
    exif: ExifRecord | None = Field(description="the EXIF tags read for the prior")


class PriorRecord(BaseModel):
    source: Literal["caller", "gnss", "exif"] = Field(
        description="caller: prior_position; gnss: latitude and longitude; exif: the photo's "
        "GPS tags")
    position: Vector3 = Field(description="the prior's camera centre in the map's frame, "
                              "metres")
    sigma_m: float
    radius_m: float = Field(description="retrieval chose among the map images within this "
                            "distance of the position")
    used: bool = Field(description="false where no map image was within the radius: the "
                       "whole map was searched")
    images_within: int


class LocalizeResponse(PoseFields):
    """The answer for one uploaded photo: a ``queries.json`` record, plus the inliers' points.

    Fields a later rlocs adds to the record are passed through (``extra="allow"``).
    """

    model_config = ConfigDict(extra="allow")

    name: str = Field(description="the `name` form field")
    localized: bool
    failure: Failure | None = Field(description="why not localized; null when localized")
    retrieved: list[str] = Field(description="map images retrieved, best first (with "
                                 "coarse.early_stop, those processed before a cluster was "
                                 "confirmed)")
    reranked: list[str] = Field(description="the retrieved images after spatial re-ranking")
    matches_per_candidate: dict[str, int]
    candidates: list[CandidateRecord]
    winning_cluster: int | None
    num_correspondences: int
    num_inliers: int = Field(description="inliers of the returned pose")
    coarse: PoseFields = Field(description="the pose before refinement")
    refinement: list[IterationRecord]
    coarse_uncertainty: UncertaintyRecord | None
    uncertainty: UncertaintyRecord | None
    seconds: dict[str, float] = Field(
        description="per stage: read (decoding the upload), extraction, retrieval, matching, "
        "pose, refinement, total; queue: waiting for a worker (not part of total)")
    escalation: list[str] = Field(
        description="the escalation steps the query took, in order (conditioned, "
        "more_candidates, grown); empty on the plain path")
    sequence: str | None = Field(
        None, description="with a `session`: the path the frame took, tracked (from the "
        "device's poses before), full or lost (tracking failed, then localized in full)")
    rig: dict[str, Any] | None = Field(
        None, description="always null: an upload is one image, not a rig frame "
        "(docs/rigs.md)")
    prior: PriorRecord | None = Field(
        None, description="the upload's position prior and what it left to retrieval "
        "(docs/priors.md); null without one")
    confidence: float | None = Field(
        None, description="the calibrated probability that the returned pose is within "
        "(0.25 m, 2°) (docs/night.md); null when not localized or when Module IV is off")
    covariance: CovarianceRecord | None = Field(
        None, description="the pose's uncertainty from the geometry of its inliers "
        "(docs/data-formats.md); null when not localized")
    rejected_pose: PoseFields | None = Field(
        None, description="with failure low_confidence, the pose held back; else null")
    inliers: InliersRecord | None = Field(
        description="the returned pose's inliers; null when not localized")
    intrinsics: IntrinsicsRecord | None = Field(
        None, description="the camera used and estimated, where the camera fields were left "
        "out or were for another size of the image; null where they were used as given")
    inlier_points3d: list[Vector3] | None = Field(
        None, description="the map points (world coordinates, metres) seen by the inliers, "
        "in the same order; null when not localized")


class MapImageRecord(BaseModel):
    name: str
    center: Vector3 = Field(description="camera centre in world coordinates, metres")


class PluginRecord(BaseModel):
    package: str
    version: str


class MapResponse(BaseModel):
    """The map being served and the recipe it is queried with."""

    map: str = Field(description="the map directory's name")
    num_images: int
    num_points: int
    images: list[MapImageRecord]
    local_feature: str
    global_descriptor: str
    recipe: dict = Field(description="the resolved recipe used for localization")
    versions: dict[str, PluginRecord | str] = Field(
        description="rlocs's version and each plugin's package and version")
    camera_models: dict[str, int] = Field(
        description="accepted `model` values and how many `params` each takes")


class HealthResponse(BaseModel):
    status: str = Field(description="'ok' once the map and models are loaded")
    workers: int
    busy: int = Field(description="requests being localized now")
    admitted: int = Field(description="localize requests in the service (reading, waiting, "
                          "running)")
    capacity: int = Field(description="workers + queue limit: more concurrent requests get 503")
    stuck: int = Field(0, description="workers still running a job past --job-timeout (each "
                       "replaced while no more than `workers` are stuck)")
    uptime_s: float


class ErrorBody(BaseModel):
    """Every 4xx/5xx answer."""

    status: int
    error: str = Field(description="short code: missing_field, invalid_field, not_an_image, "
                       "damaged_image, too_large, unauthorized, untrusted_host, cross_origin, "
                       "busy, timeout, job_timeout, bad_request, not_found, internal")
    field: str | None = Field(description="the form field at fault (image, model, width, "
                              "height, params, name), or null")
    message: str = Field(description="what is wrong and how to fix it")
