"""The HTTP service on the small synthetic map, served by a real uvicorn on a free port:
a good upload gets the offline localizer's answer (and the ground truth), every bad one a
4xx naming its field, and /v1/map, /v1/health and /openapi.json describe what they should."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from rlocs_core.config.settings import SequenceSettings
from rlocs_core.geometry import Pose, position_error, rotation_error_deg
from rlocs_core.io.exif import ExifCamera, with_exif
from rlocs_core.io.sessions import SessionImage, read_session, read_trajectories
from rlocs_core.localization import Candidate, Failure, Inliers, Localizer, QueryResult
from rlocs_core.localization.covariance import PoseCovariance
from rlocs_core.localization.records import Iteration, Uncertainty
from rlocs_core.maps.storage import RECIPE_SNAPSHOT, load_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.service.app import load_service
from rlocs_core.service.schemas import (
    CandidateRecord,
    CovarianceRecord,
    InliersRecord,
    IterationRecord,
    LocalizeResponse,
    UncertaintyRecord,
)
from rlocs_core.service.server import BackgroundServer
from rlocs_core.service.sessions import SequenceSessions
from rlocs_core.service.settings import MIN_IMAGE_SIDE_PX, ServiceSettings
from rlocs_core.testing.hostile_images import png_of_size
from rlocs_core.testing.query_variants import focal_35mm, focal_px

MAX_IMAGE_BYTES = 1 << 20  # the synthetic PNGs are ~150 kB
SERVICE_EXTRAS = {"inlier_points3d"}


def day_queries(scene: Path) -> tuple[list[SessionImage], dict]:
    """The day query images and their true poses, by record key."""
    session = read_session(scene / "query_day", require_poses=False)
    return session.images, read_trajectories(scene / "ground_truth" / "query_day" /
                                             "trajectories.txt")


def camera_fields(image: SessionImage) -> dict[str, str]:
    camera = image.camera
    return {"model": camera.model, "width": str(camera.width), "height": str(camera.height),
            "params": ", ".join(repr(v) for v in camera.params), "name": image.name}


def upload(image: SessionImage, data: bytes | None = None, **fields: str) -> dict[str, Any]:
    """httpx keyword arguments posting ``image`` (or other bytes) with its camera fields."""
    content = image.path.read_bytes() if data is None else data
    return {"files": {"image": (image.name, content, "application/octet-stream")},
            "data": {**camera_fields(image), **fields}}


def start_service(map_dir: Path, localizer_class: type[Localizer] = Localizer,
                  **settings: Any) -> BackgroundServer:
    """The map served with its own recipe on a free port."""
    recipe = load_recipe(map_dir / RECIPE_SNAPSHOT)
    return BackgroundServer(load_service(map_dir, recipe, ServiceSettings(port=0, **settings),
                                         localizer_class=localizer_class))


@pytest.fixture(scope="module")
def client(small_map) -> Iterator[httpx.Client]:
    with start_service(small_map, workers=1, queue_limit=4,
                       max_image_bytes=MAX_IMAGE_BYTES) as url, httpx.Client(
            base_url=url, timeout=120) as http:
        yield http


@pytest.fixture(scope="module")
def answer(client, small_scene) -> tuple[SessionImage, dict[str, Any]]:
    """The first day query, localized once by the service for the tests below."""
    image = day_queries(small_scene)[0][0]
    response = client.post("/v1/localize", **upload(image))
    assert response.status_code == 200, response.text
    return image, response.json()


def test_a_day_query_gets_the_offline_answer_and_the_true_pose(answer, small_map,
                                                               small_scene):
    image, record = answer
    truth = day_queries(small_scene)[1][image.key]
    pose = Pose.from_quaternion(np.array(record["qvec_wxyz"]), np.array(record["tvec"]))
    assert record["localized"] and record["failure"] is None
    assert record["covariance"]["position_std_m"] > 0 and record["rejected_pose"] is None
    assert position_error(pose, truth) < 0.05
    assert rotation_error_deg(pose, truth) < 0.5
    np.testing.assert_allclose(record["center"], pose.center, atol=1e-9)
    # `rlocs localize` on the same file: the same record, bar the service's timings.
    offline = Localizer(load_map(small_map), load_recipe(small_map / RECIPE_SNAPSHOT)
                        ).localize_file(image).to_json()
    assert set(record) == set(offline) | SERVICE_EXTRAS
    for key in set(offline) - {"seconds"}:
        assert _timeless(record[key]) == _timeless(offline[key]), key
    assert set(record["seconds"]) == {"queue"} | set(offline["seconds"])


def _timeless(value: Any) -> Any:
    """A record without its ``seconds`` entries, which differ between any two runs."""
    if isinstance(value, dict):
        return {k: _timeless(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    return value


def test_the_inliers_reproject_under_the_returned_pose(answer, small_map):
    _, record = answer
    keypoints = np.array(record["inliers"]["pixels"])
    points = np.array(record["inlier_points3d"])
    assert len(keypoints) == len(points) == record["num_inliers"] >= 12
    scene_map = load_map(small_map)
    assert all((scene_map.points3d == point).all(axis=1).any() for point in points)
    pose = Pose.from_quaternion(np.array(record["qvec_wxyz"]), np.array(record["tvec"]))
    image = scene_map.images[0]  # every synthetic camera is the same
    errors = np.linalg.norm(image.camera.project(pose.transform(points)) - keypoints, axis=1)
    # RANSAC's inlier threshold applies before the final refinement, which can push a
    # marginal inlier past it; a keypoint paired with the wrong point would be far off.
    max_error = load_recipe(small_map / RECIPE_SNAPSHOT).pose_solver.params["max_error_px"]
    assert np.median(errors) < 1.5
    assert np.percentile(errors, 90) <= max_error


def test_the_response_model_is_the_queries_json_record():
    """The pydantic models list exactly the record's keys, so the schema documents it."""
    uncertainty = Uncertainty(0.1, 1.0, 2.0, 8)
    pairs = [
        (LocalizeResponse, QueryResult("q", None).to_json(), SERVICE_EXTRAS),
        (CandidateRecord, Candidate("m", 0, 0.5).to_json(), set()),
        (IterationRecord, Iteration(1, 2, 3, 4, 5, uncertainty, True, 0.1).to_json(), set()),
        (UncertaintyRecord, uncertainty.to_json(), set()),
        (InliersRecord, Inliers(np.zeros((1, 2)), np.zeros(1, int)).to_json(), set()),
        (CovarianceRecord, PoseCovariance(0.01, 0.1, 0.5, 0.6, 10.0, 3.0, 0.4).to_json(),
         set()),
    ]
    for model, record, extras in pairs:
        assert set(model.model_fields) == set(record) | extras, model.__name__


def _cut_jpeg(image: SessionImage) -> bytes:
    jpeg = cv2.imencode(".jpg", cv2.imread(str(image.path)))[1].tobytes()
    return jpeg[: len(jpeg) // 2]


def _png_header_claiming(width: int, height: int) -> bytes:
    return (b"\x89PNG\r\n\x1a\n" + (13).to_bytes(4, "big") + b"IHDR" +
            width.to_bytes(4, "big") + height.to_bytes(4, "big") + b"\x08\x02\x00\x00\x00" +
            b"\x00" * 64)


def _without(field: str) -> Callable[[SessionImage], dict[str, Any]]:
    def make(image: SessionImage) -> dict[str, Any]:
        request = upload(image)
        if field == "image":
            request.pop("files")
        else:
            request["data"].pop(field)
        return request
    return make


def _uncalibrated(data: bytes) -> Callable[[SessionImage], dict[str, Any]]:
    """``data`` uploaded without camera fields: its size is then its header's alone."""
    def make(image: SessionImage) -> dict[str, Any]:
        request = upload(image, data)
        for field in ("model", "params", "width", "height"):
            request["data"].pop(field)
        return request
    return make


def _streamed_oversize(image: SessionImage) -> dict[str, Any]:
    """A well-formed multipart upload with no Content-Length, larger than the limit."""
    boundary = b"rlocsboundary"
    head = (b"--" + boundary + b'\r\nContent-Disposition: form-data; name="image"; '
            b'filename="big.png"\r\nContent-Type: image/png\r\n\r\n')

    def body() -> Iterator[bytes]:
        yield head + b"\x89PNG\r\n\x1a\n"
        for _ in range(2 * MAX_IMAGE_BYTES // (64 << 10)):
            yield b"\x00" * (64 << 10)

    return {"content": body(),
            "headers": {"content-type": f"multipart/form-data; boundary={boundary.decode()}"}}


# (case, request from a query image, status, field, error code, words in the message)
BAD_REQUESTS = [
    ("not_an_image", lambda i: upload(i, b"GIF89a" + b"\x00" * 100), 415, "image",
     "not_an_image", "not a JPEG or PNG"),
    ("text_file", lambda i: upload(i, b"hello, world\n"), 415, "image", "not_an_image", "PNG"),
    ("truncated_jpeg", lambda i: upload(i, _cut_jpeg(i)), 422, "image", "damaged_image",
     "truncated"),
    ("jpeg_without_frame", lambda i: upload(i, b"\xff\xd8\xff\xda\x00\x04" + b"\x00" * 99),
     422, "image", "damaged_image", "frame header"),
    ("empty_file", lambda i: upload(i, b""), 422, "image", "missing_field", "empty"),
    ("missing_image", _without("image"), 422, "image", "missing_field", "required"),
    ("over_the_byte_limit", lambda i: upload(i, b"\x89PNG" + b"\x00" * 2 * MAX_IMAGE_BYTES),
     413, "image", "too_large", "limit"),
    ("over_the_limit_streamed", _streamed_oversize, 413, "image", "too_large", "limit"),
    ("over_the_pixel_limit", lambda i: upload(i, _png_header_claiming(20_000, 20_000)), 413,
     "image", "too_large", "20000x20000"),
    ("one_pixel", _uncalibrated(png_of_size(1, 1)), 422, "image", "too_small",
     f"at least {MIN_IMAGE_SIDE_PX} pixels"),
    ("one_pixel_high", _uncalibrated(png_of_size(60_000, 1)), 422, "image", "too_small",
     "60000x1"),
    ("two_pixels_wide", _uncalibrated(png_of_size(2, 30_000)), 422, "image", "too_small",
     "2x30000"),
    ("nan_intrinsic", lambda i: upload(i, params="256, nan, 160, 120"), 422, "params",
     "invalid_field", "finite"),
    ("json_nan_intrinsic", lambda i: upload(i, params="[256, NaN, 160, 120]"), 422, "params",
     "invalid_field", "finite"),
    ("infinite_intrinsic", lambda i: upload(i, params="[256, 256, 1e999, 120]"), 422, "params",
     "invalid_field", "finite"),
    ("missing_params", _without("params"), 422, "params", "missing_field", "required"),
    ("too_few_params", lambda i: upload(i, params="256,256,160"), 422, "params",
     "invalid_field", "takes 4"),
    ("params_not_numbers", lambda i: upload(i, params="fx,fy,cx,cy"), 422, "params",
     "invalid_field", "not a list of numbers"),
    ("zero_focal_length", lambda i: upload(i, params="0,256,160,120"), 422, "params",
     "invalid_field", "focal"),
    ("unknown_model", lambda i: upload(i, model="FISHEYE"), 422, "model", "invalid_field",
     "SIMPLE_PINHOLE"),
    ("missing_model", _without("model"), 422, "model", "missing_field", "required"),
    ("width_not_a_number", lambda i: upload(i, width="wide"), 422, "width", "invalid_field",
     "integer"),
    ("negative_height", lambda i: upload(i, height="-240"), 422, "height", "invalid_field",
     "-240"),
    ("width_not_the_image_width", lambda i: upload(i, width="640"), 422, "width",
     "invalid_field", "320x240"),
    ("height_not_the_image_height", lambda i: upload(i, height="480"), 422, "height",
     "invalid_field", "320x480"),
    ("name_too_long", lambda i: upload(i, name="n" * 300), 422, "name", "invalid_field",
     "256"),
    ("not_multipart", lambda i: {"content": b'{"model": "PINHOLE"}',
                                 "headers": {"content-type": "application/json"}},
     422, "image", "missing_field", "required"),
    ("broken_multipart", lambda i: {"content": b"no parts here",
                                    "headers": {"content-type": "multipart/form-data; "
                                                "boundary=xyz"}},
     400, "body", "bad_request", ""),
]


@pytest.mark.parametrize(("make", "status", "field", "code", "words"),
                         [case[1:] for case in BAD_REQUESTS], ids=[c[0] for c in BAD_REQUESTS])
def test_bad_input_is_a_4xx_naming_the_field(client, small_scene, make, status, field, code,
                                             words):
    response = client.post("/v1/localize", **make(day_queries(small_scene)[0][0]))
    assert response.status_code == status, response.text
    body = response.json()
    assert (body["status"], body["field"], body["error"]) == (status, field, code)
    assert words in body["message"]


def test_bad_input_leaves_the_service_whole(client, small_scene):
    """After every bad request: still up, and every admission place given back."""
    image = day_queries(small_scene)[0][0]
    for _, make, status, *_ in BAD_REQUESTS:
        assert client.post("/v1/localize", **make(image)).status_code == status
    health = client.get("/v1/health").json()
    assert health["status"] == "ok"
    assert (health["admitted"], health["busy"]) == (0, 0)


def test_map_describes_images_points_recipe_and_versions(client, small_map):
    info = client.get("/v1/map").json()
    scene_map = load_map(small_map)
    assert info["num_images"] == len(scene_map.images) == 8
    assert [i["name"] for i in info["images"]] == [i.name for i in scene_map.images]
    np.testing.assert_allclose(info["images"][0]["center"],
                               scene_map.images[0].cam_from_world.center)
    assert info["num_points"] == len(scene_map.points3d)
    assert (info["local_feature"], info["global_descriptor"]) == ("sift", "densevlad")
    assert info["recipe"]["name"] == "default"
    assert info["recipe"]["localization"]["retrieval_top_k"] == 3
    assert info["versions"]["local_feature"]["package"] == "rlocs"
    assert "rlocs" in info["versions"]
    assert info["camera_models"]["PINHOLE"] == 4


def test_health_reports_the_pool(client):
    health = client.get("/v1/health").json()
    assert health["status"] == "ok"
    assert (health["workers"], health["capacity"]) == (1, 5)


def test_openapi_documents_the_request_and_every_answer(client):
    schema = client.get("/openapi.json").json()
    schemas = schema["components"]["schemas"]
    assert {"LocalizeResponse", "CandidateRecord", "ErrorBody", "MapResponse",
            "HealthResponse"} <= set(schemas)
    assert {"qvec_wxyz", "tvec", "center", "localized", "num_inliers", "retrieved", "seconds",
            "inliers", "inlier_points3d"} <= set(schemas["LocalizeResponse"]["properties"])
    assert schemas["Failure"]["enum"] == [failure.value for failure in Failure]
    operation = schema["paths"]["/v1/localize"]["post"]
    body_ref = operation["requestBody"]["content"]["multipart/form-data"]["schema"]["$ref"]
    form = schemas[body_ref.rsplit("/", 1)[1]]
    # The camera fields are optional: without them the focal length is estimated.
    assert set(form["required"]) == {"image"}
    assert {"model", "width", "height", "params"} <= set(form["properties"])
    assert "IntrinsicsRecord" in schemas
    responses = operation["responses"]
    assert responses["200"]["content"]["application/json"]["schema"]["$ref"].endswith(
        "/LocalizeResponse")
    for status in ("401", "413", "415", "422", "503"):
        assert responses[status]["content"]["application/json"]["schema"]["$ref"].endswith(
            "/ErrorBody"), status
    assert "HTTPBearer" in schema["components"]["securitySchemes"]


def test_unknown_paths_and_methods_answer_json(client):
    assert client.get("/v1/nothing").json()["error"] == "not_found"
    response = client.get("/v1/localize")
    assert response.status_code == 405 and response.json()["error"] == "method_not_allowed"


def phone_jpeg(image: SessionImage, orientation: int | None) -> bytes:
    """The query as a phone would send it: a JPEG with a 35 mm focal length in its EXIF
    and, with ``orientation``, a rotation tag."""
    jpeg = cv2.imencode(".jpg", cv2.imread(str(image.path)),
                        [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    return with_exif(jpeg, ExifCamera(orientation=orientation,
                                      focal_length_35mm=focal_35mm(image.camera)))


def test_an_upload_without_camera_fields_gets_a_pose_and_its_intrinsics(client, small_scene):
    """No camera fields: the focal length is estimated (its prior from the EXIF), and the
    answer holds the camera; a rotated twin (EXIF orientation 6) gets the same answer."""
    images, truth = day_queries(small_scene)
    image = images[0]
    answers = []
    for orientation in (None, 6):
        response = client.post("/v1/localize", files={
            "image": ("phone.jpg", phone_jpeg(image, orientation), "image/jpeg")},
            data={"name": "phone"})
        assert response.status_code == 200, response.text
        answers.append(response.json())
    plain, turned = answers
    pose = Pose.from_quaternion(np.array(plain["qvec_wxyz"]), np.array(plain["tvec"]))
    assert position_error(pose, truth[image.key]) < 0.25
    assert rotation_error_deg(pose, truth[image.key]) < 2.0
    intrinsics = plain["intrinsics"]
    assert intrinsics["source"] == "exif_35mm" and intrinsics["estimated"]
    assert abs(intrinsics["camera"]["params"][0] / focal_px(image.camera) - 1) < 0.03
    assert (turned["qvec_wxyz"], turned["tvec"]) == (plain["qvec_wxyz"], plain["tvec"])
    assert turned["intrinsics"]["camera"] == intrinsics["camera"]
    assert turned["intrinsics"]["exif"]["orientation"] == 6


def test_a_device_s_uploads_are_localized_as_one_sequence(client, small_scene):
    image = day_queries(small_scene)[0][0]
    paths = []
    for timestamp in ("5", "6", "7"):
        response = client.post("/v1/localize", **upload(image, session="phone-1",
                                                         timestamp=timestamp))
        assert response.status_code == 200, response.text
        paths.append(response.json()["sequence"])
    # The third frame is tracked from the motion of the first two: the service kept the
    # session (one pose alone predicts nothing).
    assert paths == ["full", "full", "tracked"]
    other = client.post("/v1/localize", **upload(image, session="phone-2"))
    assert other.json()["sequence"] == "full"
    alone = client.post("/v1/localize", **upload(image))
    assert alone.json()["sequence"] is None
    again = client.post("/v1/localize", **upload(image, session="phone-1", timestamp="7"))
    assert again.status_code == 422 and again.json()["field"] == "timestamp"
    bad = client.post("/v1/localize", **upload(image, session="../etc"))
    assert bad.status_code == 422


def test_sessions_are_bounded_in_number_and_age():
    now = [0.0]
    sessions = SequenceSessions(SequenceSettings(), max_sessions=2, ttl_s=10.0,
                                clock=lambda: now[0])
    for device in ("a", "b", "c"):
        with sessions.held(device):
            pass
    assert len(sessions) == 2  # "a", the least recently used, is forgotten
    with sessions.held("b") as kept:
        kept._frames = 7  # a mark to find it again
    now[0] = 5.0
    with sessions.held("b") as same:
        assert same is kept
    now[0] = 16.0  # "c" unused for 16 s, "b" for 11 s
    with sessions.held("d"):
        pass
    assert len(sessions) == 1


def test_a_prior_position_narrows_the_search_and_a_bad_prior_names_its_field(client,
                                                                             small_scene):
    images, truth = day_queries(small_scene)
    centre = truth[images[0].key].center
    near = client.post("/v1/localize", **upload(images[0], prior_position=", ".join(
        f"{v:.3f}" for v in centre), prior_sigma_m="2"))
    assert near.status_code == 200, near.text
    prior = near.json()["prior"]
    assert prior["source"] == "caller" and prior["used"] and prior["radius_m"] == 15.0
    assert near.json()["localized"]
    for fields, field in (({"latitude": "48.85"}, "longitude"),
                          ({"latitude": "48.85", "longitude": "2.35"}, "latitude"),
                          ({"prior_position": "1, 2"}, "prior_position"),
                          ({"prior_position": "1, 2, 3", "prior_sigma_m": "-1"},
                           "prior_sigma_m")):
        bad = client.post("/v1/localize", **upload(images[0], **fields))
        assert bad.status_code == 422 and bad.json()["field"] == field, (fields, bad.text)
    assert client.post("/v1/localize", **upload(images[0])).json()["prior"] is None
