"""Tests of the synthetic street generator (rlocs_core.synthetic)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import kapture
import kapture.io.csv as kapture_csv
import numpy as np
import pydantic
import pytest
import quaternion

from rlocs_core.geometry import Pose
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene
from rlocs_core.synthetic import generate as generate_module
from rlocs_core.synthetic.appearance import day_query_image, night_image
from rlocs_core.synthetic.camera import PinholeCamera
from rlocs_core.synthetic.render import cast_rays, render
from rlocs_core.synthetic.scene import Quad, Scene, StreetLayout, TrainId, build_scene
from rlocs_core.synthetic.textures import Texture, sky_model
from rlocs_core.synthetic.trajectory import camera_pose, mapping_poses, query_poses

SMALL = SyntheticSceneConfig(
    seed=0, width=320, height=240, num_mapping=8, num_query_day=3, num_query_night=3
)
TINY = SyntheticSceneConfig(
    seed=0, width=48, height=36, num_mapping=2, num_query_day=1, num_query_night=1
)
VGA = PinholeCamera.centred(640, 480, 512.0)
SESSIONS = {"mapping": "map", "query_day": "day", "query_night": "night"}


def _scene_rng(seed: int) -> np.random.Generator:
    """The generator that generate_scene uses for the scene of ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])


@pytest.fixture(scope="module")
def scene() -> Scene:
    """The street of seed 0 (the same one that generate_scene renders for seed 0)."""
    return build_scene(_scene_rng(0))


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    return generate_scene(tmp_path_factory.mktemp("small") / "scene", SMALL)


@pytest.fixture(scope="module")
def default_poses(scene) -> tuple[list[Pose], list[Pose]]:
    rng = np.random.default_rng(7)
    mapping = mapping_poses(scene.layout, 24, rng)
    return mapping, query_poses(scene.layout, 24, 8, rng)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _load_session(root: Path, session: str) -> tuple[PinholeCamera, list[dict]]:
    """Camera, and per image: name, pose (read back from the kapture files), image, depth."""
    data = kapture_csv.kapture_from_dir(str(root / session))
    if session == "mapping":
        trajectories = data.trajectories
    else:
        truth = root / "ground_truth" / session / "trajectories.txt"
        trajectories = kapture_csv.trajectories_from_file(str(truth))
    w, h, fx, fy, cx, cy = (float(p) for p in data.sensors["cam"].camera_params)
    camera = PinholeCamera(int(w), int(h), fx, fy, cx, cy)
    views = []
    for timestamp, sensor, name in kapture.flatten(data.records_camera, is_sorted=True):
        transform = trajectories[timestamp, sensor]
        pose = Pose(quaternion.as_rotation_matrix(transform.r), transform.t.ravel())
        stem = Path(name).stem
        image = cv2.imread(str(root / session / "sensors" / "records_data" / name))
        depth = np.load(root / "annotations" / session / f"{stem}.depth.npy")
        views.append({"name": name, "pose": pose, "image": image, "depth": depth})
    return camera, views


def _backproject(camera: PinholeCamera, pose: Pose, uv: np.ndarray, depth: np.ndarray):
    """World points of pixel positions ``uv`` (N, 2) at z-depths ``depth`` (N,)."""
    return pose.inverse().transform((camera.rays(uv) * depth).T)


def _pixels(camera: PinholeCamera, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel indices (rows, cols) on a grid and their centres (u, v) = (col + .5, row + .5)."""
    rows, cols = np.mgrid[0 : camera.height : step, 0 : camera.width : step]
    rows, cols = rows.ravel(), cols.ravel()
    return (rows, cols), np.stack([cols + 0.5, rows + 0.5], axis=1)


def _nearest_mapping(mapping: list[Pose], query: Pose) -> int:
    """Index of the mapping pose closest in position with a similar viewing direction."""
    cost = [
        np.linalg.norm(m.center - query.center) + 5.0 * (1.0 - m.rotation[2] @ query.rotation[2])
        for m in mapping
    ]
    return int(np.argmin(cost))


def _sift_matches(image_a: np.ndarray, image_b: np.ndarray):
    """SIFT keypoints of a and b matched with Lowe's ratio test: (N, 2) and (N, 2) positions."""
    sift = cv2.SIFT_create()
    kp_a, desc_a = sift.detectAndCompute(image_a, None)
    kp_b, desc_b = sift.detectAndCompute(image_b, None)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(desc_a, desc_b, k=2)
    good = [m for m, n in pairs if m.distance < 0.8 * n.distance]
    uv_a = np.array([kp_a[m.queryIdx].pt for m in good]).reshape(-1, 2)
    uv_b = np.array([kp_b[m.trainIdx].pt for m in good]).reshape(-1, 2)
    return uv_a, uv_b


def _reprojection_errors(scene, camera, pose_a, pose_b, uv_a, uv_b) -> np.ndarray:
    """Distance between uv_b and the ground-truth transfer of uv_a into b (inf on sky)."""
    depth, _ = cast_rays(scene, camera, pose_a, uv_a)
    errors = np.full(len(uv_a), np.inf)
    solid = np.isfinite(depth)
    points = pose_b.transform(_backproject(camera, pose_a, uv_a[solid], depth[solid]))
    errors[solid] = np.linalg.norm(camera.project(points) - uv_b[solid], axis=1)
    return errors


# --------------------------------------------------------------------------- configuration


def test_config_defaults_and_validation():
    config = SyntheticSceneConfig()
    assert (config.width, config.height, config.num_mapping) == (640, 480, 24)
    assert (config.num_query_day, config.num_query_night, config.supersample) == (8, 8, 2)
    assert config.focal_px == pytest.approx(0.8 * 640)
    # The default focal length follows the width (constant field of view) unless given.
    assert SyntheticSceneConfig(width=320).focal_px == pytest.approx(256.0)
    assert SyntheticSceneConfig(width=320, focal_px=300).focal_px == 300.0
    for bad in (
        {"width": 0},
        {"height": -4},
        {"focal_px": 0},
        {"num_mapping": 1},
        {"num_query_day": -1},
        {"supersample": 0},
        {"seed": -1},
        {"colour": "red"},
    ):
        with pytest.raises(pydantic.ValidationError):
            SyntheticSceneConfig(**bad)


# --------------------------------------------------------------------------- camera and render


def test_pose_conventions():
    pose = camera_pose(np.array([1.0, 2.0, 1.6]), yaw=np.deg2rad(90.0), pitch=0.0)
    np.testing.assert_allclose(pose.center, [1.0, 2.0, 1.6], atol=1e-12)
    # Looking along world +y with z up: camera z is world +y, x is world +x, y is world -z.
    np.testing.assert_allclose(pose.rotation, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(pose.transform(np.array([[1.0, 7.0, 1.6]])), [[0, 0, 5]], atol=1e-12)
    q = pose.quaternion
    assert q[0] >= 0
    # Rays are K^-1 [u, v, 1] with the COLMAP pixel-centre convention.
    camera = PinholeCamera.centred(8, 6, 10.0)
    uv = np.array([[0.5, 0.5], [4.0, 3.0], [7.5, 5.5]])
    expected = np.linalg.inv(camera.matrix) @ np.c_[uv, np.ones(3)].T
    np.testing.assert_allclose(camera.rays(uv), expected, atol=1e-12)
    np.testing.assert_allclose(camera.rays(uv)[:, 1], [0, 0, 1])  # the principal point
    np.testing.assert_allclose(camera.pixel_rays()[:, 0, 0], expected[:, 0], atol=1e-6)
    np.testing.assert_allclose(camera.project(expected.T * 3.0), uv, atol=1e-12)
    np.testing.assert_allclose(
        quaternion.as_rotation_matrix(quaternion.from_float_array(q)), pose.rotation, atol=1e-12
    )


def test_depth_and_labels_are_those_of_the_pixel_centre_ray(scene, default_poses):
    camera = PinholeCamera.centred(64, 48, 52.0)
    pose = default_poses[0][3]
    (rows, cols), uv = _pixels(camera, 1)
    expected_depth, expected_index = cast_rays(scene, camera, pose, uv)
    lut = np.array([q.label for q in scene.quads] + [TrainId.SKY])
    for supersample in (1, 2, 3):
        view = render(scene, camera, pose, supersample)
        assert view.rgb.shape == (48, 64, 3) and view.rgb.dtype == np.uint8
        assert view.depth.dtype == np.float32 and view.labels.dtype == np.uint8
        np.testing.assert_allclose(view.depth[rows, cols], expected_depth, rtol=1e-5)
        np.testing.assert_array_equal(view.labels[rows, cols], lut[expected_index])


def _brute_force_depth(scene: Scene, camera: PinholeCamera, pose: Pose, uv: np.ndarray):
    """Nearest visible hit per ray, by solving origin + s d = o + a eu + b ev for every quad."""
    rays_cam = camera.rays(uv)
    rays = (pose.rotation.T @ rays_cam).T
    centre = pose.center
    best = np.full(len(uv), np.inf)
    for quad in scene.quads:
        front = np.cross(quad.edge_v, quad.edge_u)
        if not quad.two_sided and (centre - quad.origin) @ front <= 0:
            continue  # one-sided quads are invisible from behind
        system = np.stack(
            [
                rays,
                -np.broadcast_to(quad.edge_u, rays.shape),
                -np.broadcast_to(quad.edge_v, rays.shape),
            ],
            axis=2,
        )
        ok = np.abs(np.linalg.det(system)) > 1e-12
        s, a, b = np.full((3, len(uv)), -1.0)
        s[ok], a[ok], b[ok] = np.linalg.solve(
            system[ok], (quad.origin - centre)[None, :, None].repeat(ok.sum(), 0)
        )[..., 0].T
        hit = (s > 0.05) & (a >= 0) & (a < 1) & (b >= 0) & (b < 1)
        if quad.texture.alpha is not None:
            h, w = quad.texture.alpha.shape
            rows = np.clip((b * h).astype(int), 0, h - 1)
            cols = np.clip((a * w).astype(int), 0, w - 1)
            hit &= quad.texture.alpha[rows, cols]
        best = np.where(hit & (s < best), s, best)
    return best  # the rays have z = 1 in the camera frame, so s is the z-depth


def test_render_matches_a_brute_force_nearest_hit(scene, default_poses):
    camera = PinholeCamera.centred(64, 48, 52.0)
    (rows, cols), uv = _pixels(camera, 1)
    for pose in (default_poses[0][4], default_poses[0][15], default_poses[1][3]):
        expected = _brute_force_depth(scene, camera, pose, uv)
        depth = render(scene, camera, pose, supersample=1).depth[rows, cols]
        same = np.isclose(depth, expected, rtol=1e-4) | (np.isinf(depth) & np.isinf(expected))
        assert same.mean() > 0.995


def _two_quads(near_first: bool, alpha: np.ndarray | None = None) -> Scene:
    """A wall (building) 10 m ahead and a half-size panel (pole) 4 m ahead, facing the camera."""
    plain = Texture.from_srgb(np.full((8, 8, 3), 0.5, np.float32))
    panel = Texture.from_srgb(np.full((8, 8, 3), 0.9, np.float32), alpha=alpha)
    far = Quad(
        np.array([-5.0, 10.0, 5.0]),
        np.array([10.0, 0, 0]),
        np.array([0, 0, -10.0]),
        plain,
        TrainId.BUILDING,
    )
    near = Quad(
        np.array([-1.0, 4.0, 1.0]),
        np.array([2.0, 0, 0]),
        np.array([0, 0, -2.0]),
        panel,
        TrainId.POLE,
    )
    quads = (near, far) if near_first else (far, near)
    return Scene(
        quads,
        sky_model(np.random.default_rng(0)),
        np.array([0.0, 0.0, 1.0]),
        np.zeros((0, 3)),
        StreetLayout(),
    )


@pytest.mark.parametrize("near_first", [True, False])
def test_nearest_surface_wins_whatever_the_quad_order(near_first):
    camera = PinholeCamera.centred(40, 40, 40.0)
    pose = camera_pose(np.zeros(3), yaw=np.deg2rad(90.0), pitch=0.0)
    view = render(_two_quads(near_first), camera, pose, supersample=1)
    # The panel spans +-1 m at 4 m: +-10 px around the centre; the wall is behind it.
    np.testing.assert_allclose(view.depth[15:25, 15:25], 4.0, rtol=1e-6)
    assert (view.labels[15:25, 15:25] == TrainId.POLE).all()
    np.testing.assert_allclose(view.depth[2:8, 2:8], 10.0, rtol=1e-6)
    assert (view.labels[2:8, 2:8] == TrainId.BUILDING).all()
    # A ray to a wall point hidden by the panel reports the panel.
    hidden = pose.transform(np.array([[0.3, 10.0, -0.2]]))
    depth, _ = cast_rays(_two_quads(near_first), camera, pose, camera.project(hidden))
    assert depth[0] == pytest.approx(4.0, rel=1e-6)


def test_alpha_cut_out_shows_what_is_behind():
    alpha = np.zeros((8, 8), bool)
    alpha[:, :4] = True  # only the left half of the panel is solid
    camera = PinholeCamera.centred(40, 40, 40.0)
    pose = camera_pose(np.zeros(3), yaw=np.deg2rad(90.0), pitch=0.0)
    view = render(_two_quads(True, alpha), camera, pose, supersample=1)
    assert (view.labels[15:25, 11:19] == TrainId.POLE).all()
    assert (view.labels[15:25, 21:29] == TrainId.BUILDING).all()
    np.testing.assert_allclose(view.depth[15:25, 21:29], 10.0, rtol=1e-6)


def test_labels_and_sky_depth_in_street_views(scene, default_poses):
    camera = PinholeCamera.centred(160, 120, 128.0)
    allowed = {int(t) for t in TrainId}
    complete = 0
    for pose in default_poses[0]:
        view = render(scene, camera, pose, supersample=1)
        present = set(np.unique(view.labels).tolist())
        assert present <= allowed
        sky = view.labels == TrainId.SKY
        assert np.isinf(view.depth[sky]).all()
        assert np.isfinite(view.depth[~sky]).all() and (view.depth[~sky] > 0).all()
        ground = {TrainId.ROAD, TrainId.SIDEWALK} & present
        complete += bool({TrainId.BUILDING, TrainId.VEGETATION, TrainId.SKY} <= present and ground)
    assert complete >= 0.75 * len(default_poses[0])


def test_written_depth_maps_agree_between_views(scene, small_dataset):
    """Back-project view A with its depth map and GT pose, project into view B, compare."""
    camera, views = _load_session(small_dataset, "mapping")
    a, b = views[1], views[2]  # neighbours on the first walk
    (rows, cols), uv = _pixels(camera, 3)
    depth_a = a["depth"][rows, cols]
    solid = np.isfinite(depth_a)
    points_b = b["pose"].transform(_backproject(camera, a["pose"], uv[solid], depth_a[solid]))
    uv_b = camera.project(points_b)
    inside = (
        (points_b[:, 2] > 0.1)
        & (uv_b[:, 0] >= 1)
        & (uv_b[:, 0] < camera.width - 1)
        & (uv_b[:, 1] >= 1)
        & (uv_b[:, 1] < camera.height - 1)
    )
    z_b, uv_b = points_b[inside, 2], uv_b[inside]
    # Exact: the nearest surface along B's ray is never behind the point (it is the point
    # itself where visible, an occluder in front of it otherwise).
    hit, _ = cast_rays(scene, camera, b["pose"], uv_b)
    assert np.mean(hit <= z_b * (1 + 1e-4) + 1e-4) > 0.995
    visible = np.abs(hit - z_b) < 1e-4 * z_b + 1e-3
    assert visible.mean() > 0.4
    # The written depth map of B, interpolated at the pixel-centre convention (inverse depth
    # is bilinear on planes), matches to 0.1% on most visible points (edges excepted).
    inv = 1.0 / b["depth"].astype(np.float64)
    x, y = uv_b[visible, 0] - 0.5, uv_b[visible, 1] - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    interp = (
        inv[y0, x0] * (1 - fx) * (1 - fy)
        + inv[y0, x0 + 1] * fx * (1 - fy)
        + inv[y0 + 1, x0] * (1 - fx) * fy
        + inv[y0 + 1, x0 + 1] * fx * fy
    )
    relative = np.abs(interp * z_b[visible] - 1.0)
    assert np.mean(relative < 1e-3) > 0.9
    # Where B sees an occluder, its depth map shows the occluder, not the hidden point.
    occluded = hit < z_b * 0.95
    if occluded.any():
        px = np.floor(uv_b[occluded]).astype(int)
        assert np.mean(b["depth"][px[:, 1], px[:, 0]] < z_b[occluded]) > 0.9


# --------------------------------------------------------------------------- trajectories


def test_trajectories_walk_the_street_and_queries_overlap_mapping(scene, default_poses):
    mapping, queries = default_poses
    layout = scene.layout
    for pose in mapping + queries:
        x, y, z = pose.center
        assert 0 < x < layout.length and abs(y) < layout.road_half_width
        assert 1.4 < z < 1.8
        forward = pose.rotation[2]
        assert 0.05 < forward[2] < 0.35  # looking slightly up
        assert abs(np.linalg.norm(forward[:2])) > 0.9
    camera = PinholeCamera.centred(80, 60, 64.0)
    maps = [render(scene, camera, pose, supersample=1).depth for pose in mapping]
    (rows, cols), uv = _pixels(camera, 2)
    for query in queries:
        nearest = mapping[_nearest_mapping(mapping, query)]
        offset = np.linalg.norm(query.center - nearest.center)
        assert offset < 3.5  # within half a spacing (2 m) plus the ~1 m perturbation
        depth = render(scene, camera, query, supersample=1).depth[rows, cols]
        solid = np.isfinite(depth)
        world = _backproject(camera, query, uv[solid], depth[solid])
        overlapping = 0
        for pose, map_depth in zip(mapping, maps, strict=True):
            cam_points = pose.transform(world)
            proj = camera.project(cam_points)
            ok = (cam_points[:, 2] > 0.1) & (proj[:, 0] >= 0) & (proj[:, 0] < camera.width)
            ok &= (proj[:, 1] >= 0) & (proj[:, 1] < camera.height)
            px = np.floor(proj[ok]).astype(int)
            seen = (
                np.abs(map_depth[px[:, 1], px[:, 0]] - cam_points[ok, 2]) < 0.03 * cam_points[ok, 2]
            )
            overlapping += seen.sum() > 0.3 * len(world)
        assert overlapping >= 2


# --------------------------------------------------------------------------- features


@pytest.fixture(scope="module")
def vga_views(scene, default_poses):
    """A day query at 640x480 and the mapping image nearest to it."""
    mapping, queries = default_poses
    query = queries[2]
    nearest = mapping[_nearest_mapping(mapping, query)]
    return nearest, render(scene, VGA, nearest), query, render(scene, VGA, query)


def test_textures_give_repeatable_sift_matches_by_day(scene, vga_views):
    map_pose, map_view, query_pose, query_view = vga_views
    gray_map = cv2.cvtColor(map_view.rgb, cv2.COLOR_RGB2GRAY)
    assert len(cv2.SIFT_create().detect(gray_map, None)) > 500
    day = day_query_image(query_view.rgb, np.random.default_rng(0))
    uv_q, uv_m = _sift_matches(cv2.cvtColor(day, cv2.COLOR_RGB2GRAY), gray_map)
    errors = _reprojection_errors(scene, VGA, query_pose, map_pose, uv_q, uv_m)
    assert len(uv_q) > 200
    assert np.mean(errors < 3.0) > 0.7


def test_night_is_darker_but_still_matches_day(scene, vga_views):
    map_pose, map_view, query_pose, query_view = vga_views
    night = night_image(query_view, VGA, query_pose, scene.lamp_positions, np.random.default_rng(0))
    assert night.shape == query_view.rgb.shape and night.dtype == np.uint8
    assert night.mean() < 0.6 * query_view.rgb.mean()
    # Lit windows: emissive pixels are brighter at night than the unlit parts of facades.
    building = query_view.labels == TrainId.BUILDING
    lit = building & (query_view.emission > 0.5)
    assert lit.any() and night[lit].mean() > 2.0 * night[building & ~lit].mean()
    gray_map = cv2.cvtColor(map_view.rgb, cv2.COLOR_RGB2GRAY)
    uv_q, uv_m = _sift_matches(cv2.cvtColor(night, cv2.COLOR_RGB2GRAY), gray_map)
    errors = _reprojection_errors(scene, VGA, query_pose, map_pose, uv_q, uv_m)
    assert np.sum(errors < 3.0) >= 25
    assert np.mean(errors < 3.0) > 0.35


def test_retrieval_by_matching_finds_a_neighbouring_mapping_image(small_dataset):
    """Facades are distinct: a query matches best to a mapping image on its own walk, near it."""
    _, mapping = _load_session(small_dataset, "mapping")
    _, queries = _load_session(small_dataset, "query_day")
    for query in queries:
        counts = [len(_sift_matches(query["image"], m["image"])[0]) for m in mapping]
        best = mapping[int(np.argmax(counts))]["pose"]
        distance = np.linalg.norm(best.center - query["pose"].center)
        assert distance < 6.0 and best.rotation[2] @ query["pose"].rotation[2] > 0.9


# --------------------------------------------------------------------------- generated data set


def test_generated_layout_loads_with_kapture(small_dataset):
    root = small_dataset
    expected = {
        "mapping": SMALL.num_mapping,
        "query_day": SMALL.num_query_day,
        "query_night": SMALL.num_query_night,
    }
    for session, count in expected.items():
        data = kapture_csv.kapture_from_dir(str(root / session))
        assert list(data.sensors) == ["cam"]
        camera = data.sensors["cam"]
        assert camera.camera_type == kapture.CameraType.PINHOLE
        assert [float(p) for p in camera.camera_params] == [320, 240, 256, 256, 160, 120]
        names = [name for _, _, name in kapture.flatten(data.records_camera, is_sorted=True)]
        prefix = SESSIONS[session]
        assert names == [f"{prefix}_{i:04d}.png" for i in range(count)]
        assert sorted(data.records_camera) == list(range(count))
        for name in names:
            image = cv2.imread(str(root / session / "sensors" / "records_data" / name))
            assert image.shape == (240, 320, 3)
            stem = Path(name).stem
            labels = cv2.imread(
                str(root / "annotations" / session / f"{stem}.labels.png"), cv2.IMREAD_UNCHANGED
            )
            depth = np.load(root / "annotations" / session / f"{stem}.depth.npy")
            assert labels.shape == (240, 320) and labels.dtype == np.uint8
            assert depth.shape == (240, 320) and depth.dtype == np.float32
            np.testing.assert_array_equal(np.isinf(depth), labels == TrainId.SKY)
        if session == "mapping":
            assert data.trajectories is not None and len(data.trajectories) == count
        else:
            assert data.trajectories is None
            assert not (root / session / "sensors" / "trajectories.txt").exists()
            truth = kapture_csv.trajectories_from_file(
                str(root / "ground_truth" / session / "trajectories.txt")
            )
            assert sorted(truth.keys()) == sorted(data.records_camera.keys())
            assert all(list(truth[t]) == ["cam"] for t in truth)
    # Night query i is taken at the pose of day query i.
    _, day = _load_session(root, "query_day")
    _, night = _load_session(root, "query_night")
    for d, n in zip(day, night, strict=True):
        np.testing.assert_allclose(d["pose"].rotation, n["pose"].rotation)
        assert n["image"].mean() < 0.6 * d["image"].mean()
    manifest = json.loads((root / "scene.json").read_text())
    assert manifest["config"] == SMALL.model_dump(mode="json")
    assert manifest["description"]
    assert SyntheticSceneConfig(**manifest["config"]) == SMALL


def test_same_seed_gives_identical_files_and_another_seed_does_not(small_dataset, tmp_path):
    again = generate_scene(tmp_path / "again", SMALL)
    assert _files(again) == _files(small_dataset)
    # another seed's first mapping image is enough: its queries are not rendered
    other = generate_scene(tmp_path / "other", SMALL.model_copy(
        update={"seed": 1, "num_query_day": 0, "num_query_night": 0}))
    name = "mapping/sensors/records_data/map_0000.png"
    assert (other / name).read_bytes() != (small_dataset / name).read_bytes()
    assert not np.array_equal(cv2.imread(str(other / name)), cv2.imread(str(small_dataset / name)))


# --------------------------------------------------------------------------- atomic writing


@pytest.fixture()
def quick_generation(monkeypatch, scene):
    """Make generate_scene reuse the already built street (the layout logic is unchanged)."""
    monkeypatch.setattr(generate_module, "build_scene", lambda rng: scene)


def _leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".tmp-" in p.name]


def test_refuses_a_non_empty_out_dir(tmp_path):
    out = tmp_path / "scene"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(FileExistsError, match="not an empty directory"):
        generate_scene(out, TINY)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError):
        generate_scene(tmp_path / "file", TINY)
    assert _leftovers(tmp_path) == []


def test_writes_into_a_new_or_empty_dir_and_leaves_no_temp(tmp_path, quick_generation):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert generate_scene(empty, TINY) == empty
    assert generate_scene(str(tmp_path / "nested" / "new"), TINY) == tmp_path / "nested" / "new"
    for root in (empty, tmp_path / "nested" / "new"):
        assert (root / "scene.json").is_file()
        assert (root / "mapping" / "sensors" / "records_data" / "map_0001.png").is_file()
    assert _leftovers(tmp_path) == [] and _leftovers(tmp_path / "nested") == []


def test_failure_leaves_neither_output_nor_temp(tmp_path, quick_generation, monkeypatch):
    def broken(*args, **kwargs):
        # By now the mapping session is on disk in the temporary directory.
        assert (tmp_path / f".scene.tmp-{os.getpid()}" / "mapping").is_dir()
        raise RuntimeError("boom")

    monkeypatch.setattr(generate_module, "night_image", broken)
    with pytest.raises(RuntimeError, match="boom"):
        generate_scene(tmp_path / "scene", TINY)
    assert list(tmp_path.iterdir()) == []
