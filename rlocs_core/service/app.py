"""The FastAPI application: ``POST /v1/localize``, ``GET /v1/health``, ``GET /v1/map``,
``/openapi.json`` and the page at ``/``."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from functools import partial
from typing import Annotated, Any

import numpy as np
from fastapi import Depends, FastAPI, File, Form, UploadFile
from fastapi.security import HTTPBearer

from rlocs_core import __version__
from rlocs_core.errors import RlocsError
from rlocs_core.geometry import Camera
from rlocs_core.io.intrinsics import QueryIntrinsics, UnknownCamera
from rlocs_core.localization import Localizer, QueryResult
from rlocs_core.localization.prior import PositionPrior
from rlocs_core.localization.sequence import FrameOutOfOrder
from rlocs_core.service.camera_fields import CameraFields
from rlocs_core.service.decoder import DecoderPool
from rlocs_core.service.errors import RequestError, install_error_handlers
from rlocs_core.service.guard import LOCALIZE_PATH, RequestGuard
from rlocs_core.service.loading import Service, load_service
from rlocs_core.service.page import mount_page
from rlocs_core.service.pool import JobTimeout
from rlocs_core.service.prior_fields import PriorFields
from rlocs_core.service.redact import public_text
from rlocs_core.service.schemas import (
    ErrorBody,
    HealthResponse,
    LocalizeResponse,
    MapResponse,
)
from rlocs_core.service.sessions import SequenceSessions
from rlocs_core.service.upload import (
    ImageHeader,
    decode,
    read_header,
    read_upload,
    upload_intrinsics,
)

__all__ = ["create_app", "load_service"]
log = logging.getLogger("rlocs.service")
MAX_NAME_LENGTH = 256
# Documents the header in the OpenAPI schema; the check itself is in guard.RequestGuard,
# which runs before the body is read.
_bearer = HTTPBearer(auto_error=False, description="needed only when the server runs with "
                     "--token-file: `Authorization: Bearer <token>`")


def _errors(*statuses: int) -> dict[int | str, dict]:
    return {status: {"model": ErrorBody} for status in statuses}


def create_app(service: Service) -> FastAPI:
    """The application serving ``service``; the pool and the decoders stop when the app
    shuts down."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        service.pool.close()
        service.decoders.close()

    # No /docs or /redoc: their pages load scripts from a CDN.
    app = FastAPI(title="rlocs", version=__version__, lifespan=lifespan, docs_url=None,
                  redoc_url=None, description="Visual re-localization against one map: "
                  "upload a photo with its camera, get its pose. See docs/service.md.")
    install_error_handlers(app)
    app.add_middleware(RequestGuard, settings=service.settings, pool=service.pool)
    _add_info_routes(app, service)
    _add_localize_route(app, service)
    mount_page(app)
    return app


def _add_info_routes(app: FastAPI, service: Service) -> None:
    @app.get("/v1/health", response_model=HealthResponse)
    async def health() -> HealthResponse:  # async: answered at once, even when busy
        """Whether the service is up, and how busy."""
        return HealthResponse(status="ok", uptime_s=time.monotonic() - service.started,
                              **service.pool.stats())

    @app.get("/v1/map", response_model=MapResponse, dependencies=[Depends(_bearer)],
             responses=_errors(401))
    async def map_info() -> MapResponse:
        """The map's images and points, the recipe and the plugin versions."""
        return service.map_info


def _add_localize_route(app: FastAPI, service: Service) -> None:
    @app.post(LOCALIZE_PATH, response_model=LocalizeResponse, dependencies=[Depends(_bearer)],
              responses=_errors(400, 401, 403, 408, 413, 415, 422, 500, 503, 504))
    async def localize(
        image: Annotated[UploadFile, File(description="the photo, JPEG or PNG")],
        model: Annotated[str | None, Form(description="camera model, COLMAP's names: "
                                          "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, "
                                          "OPENCV, FULL_OPENCV, SIMPLE_RADIAL_FISHEYE, "
                                          "RADIAL_FISHEYE, OPENCV_FISHEYE or "
                                          "THIN_PRISM_FISHEYE; leave it and params out when "
                                          "unknown")] = None,
        width: Annotated[int | None, Form(description="image width in pixels (the stored "
                                          "pixels); by default the image's")] = None,
        height: Annotated[int | None, Form(description="image height in pixels; by default "
                                           "the image's")] = None,
        params: Annotated[str | None, Form(description="the model's parameters in COLMAP "
                                           "order, as a JSON list or comma-separated, e.g. "
                                           "[fx, fy, cx, cy] for PINHOLE; leave it and "
                                           "model out to have the focal length estimated")
                          ] = None,
        name: Annotated[str, Form(max_length=MAX_NAME_LENGTH,
                                  description="a name for the query, echoed")] = "query",
        session: Annotated[str | None, Form(
            max_length=64, pattern=r"^[A-Za-z0-9_.-]+$",
            description="a device's id: its consecutive uploads are localized as a sequence "
            "(tracked from the poses before where that holds; docs/sequences.md)")] = None,
        timestamp: Annotated[int | None, Form(
            ge=0, description="the frame's time in the session (increasing); by default "
            "one after the session's last")] = None,
        prior_position: Annotated[str | None, Form(
            max_length=200, description="where the photo was taken, in the map's frame: x, y, "
            "z in metres (e.g. from the device's odometry); narrows retrieval to the map "
            "images near it (docs/priors.md)")] = None,
        latitude: Annotated[float | None, Form(
            description="the photo's WGS84 latitude, for a map aligned to GNSS; by default "
            "its EXIF GPS position")] = None,
        longitude: Annotated[float | None, Form(description="its WGS84 longitude")] = None,
        altitude: Annotated[float | None, Form(description="its altitude in metres")] = None,
        prior_sigma_m: Annotated[float | None, Form(
            description="the prior's standard deviation in metres; by default "
            "localization.prior.gnss_sigma_m")] = None,
    ) -> LocalizeResponse:
        """Localize one photo against the map: taken with the given camera, or, with no
        camera fields, with its focal length estimated (a prior from its EXIF); with a
        ``session``, as the next frame of the device's sequence."""
        fields = CameraFields(model, width, height, params)
        fields.check()
        prior = PriorFields(prior_position, latitude, longitude, altitude, prior_sigma_m)
        prior.check()
        data = await read_upload(image, service.settings.max_image_bytes)
        # On a thread: the walk of a 20 MB JPEG takes milliseconds the event loop must not
        # wait for (numpy releases the GIL while it counts the scans).
        header = await asyncio.to_thread(read_header, data, service.settings.max_image_pixels)
        camera = fields.camera(header.width, header.height)
        frame = None if session is None else Frame(service.sessions, session, timestamp)
        job = partial(localize_upload, data=data, header=header, camera=camera, name=name,
                      submitted=time.perf_counter(), decoders=service.decoders,
                      job_timeout_s=service.settings.job_timeout_s, frame=frame,
                      prior_fields=prior)
        return LocalizeResponse.model_validate(await _run(service, job))


async def _run(service: Service, job) -> dict[str, Any]:
    """The job's answer from a worker; its failures as JSON errors, never a crash."""
    try:
        return await asyncio.wrap_future(service.pool.submit(job))
    except RequestError:
        raise
    except RlocsError as error:  # e.g. a plugin that refuses this input
        log.warning("a plugin refused an upload: %s", error)  # the full paths, for the operator
        raise RequestError(422, "invalid_input", None, public_text(str(error))) from None
    except JobTimeout as error:
        raise RequestError(504, "job_timeout", None, f"{error} (--job-timeout); the upload "
                           "may be one the plugins cannot handle") from None
    except Exception:
        log.exception("localizing an upload failed")
        raise RequestError(500, "internal", None, "localization failed inside the server; "
                           "its log has the traceback") from None


@dataclass(frozen=True)
class Frame:
    """An upload that is the next frame of a device's sequence."""

    sessions: SequenceSessions
    session: str
    timestamp: int | None

    def localize(self, localizer: Localizer, name: str, pixels: np.ndarray,
                 intrinsics: QueryIntrinsics, prior: PositionPrior | None) -> QueryResult:
        with self.sessions.held(self.session) as sequence:
            timestamp = sequence.next_timestamp if self.timestamp is None else self.timestamp
            try:
                return sequence.localize(localizer, name, pixels, intrinsics, timestamp,
                                         prior=prior)
            except FrameOutOfOrder as error:
                raise RequestError(422, "invalid_input", "timestamp", str(error)) from None


def localize_upload(localizer: Localizer, data: bytes, header: ImageHeader,
                    camera: Camera | UnknownCamera, name: str, submitted: float,
                    decoders: DecoderPool, job_timeout_s: float,
                    frame: Frame | None = None,
                    prior_fields: PriorFields | None = None) -> dict[str, Any]:
    """Decode (in a child process, killed past ``job_timeout_s``) and localize on a worker:
    the ``queries.json`` record plus the map points of the inliers. ``seconds`` as
    ``Localizer.localize_file`` reports them (``read`` is the decoding here), plus the wait
    for the worker (``queue``)."""
    start = time.perf_counter()
    pixels = decode(data, header, decoders, time.monotonic() + job_timeout_s)
    intrinsics = upload_intrinsics(pixels, camera, data)
    prior = (prior_fields or PriorFields()).prior(localizer.map, localizer.settings.prior, data)
    read_seconds = time.perf_counter() - start
    result = (localizer.localize(name, pixels, intrinsics, prior=prior) if frame is None
              else frame.localize(localizer, name, pixels, intrinsics, prior))
    result.seconds = {"queue": start - submitted, "read": read_seconds, **result.seconds,
                      "total": time.perf_counter() - start}
    points = (None if result.inliers is None
              else localizer.map.points3d[result.inliers.point_ids].tolist())
    return {**result.to_json(), "inlier_points3d": points}
