"""Each kind of bad input: one clear message naming the file or field, exit code 2, and no
partial output."""

import shutil
from pathlib import Path

import pytest
import yaml

from rlocs_core.cli import main

from .conftest import DEFAULT_RECIPE


def copy_scene(scene: Path, tmp_path: Path) -> Path:
    target = tmp_path / "scene"
    shutil.copytree(scene, target)
    return target


def first_image(session: Path) -> Path:
    return sorted((session / "sensors" / "records_data").iterdir())[0]


def run(scene: Path, out: Path, recipe: Path = DEFAULT_RECIPE, *extra: str) -> int:
    return main([
        "--quiet", "run", str(recipe), "--mapping", str(scene / "mapping"),
        "--query", str(scene / "query_day"),
        "--ground-truth", str(scene / "ground_truth" / "query_day" / "trajectories.txt"),
        "--out", str(out), "--no-cache", *extra,
    ])


def assert_failed_cleanly(code: int, capsys, out: Path, *fragments: str) -> None:
    assert code == 2
    message = capsys.readouterr().err
    assert message.startswith("rlocs: error: ")
    for fragment in fragments:
        assert fragment in message, message
    assert not out.exists()
    assert not any(p.name.startswith(f".{out.name}.") for p in out.parent.iterdir()), (
        "a temporary output was left behind"
    )


def test_missing_mapping_image(small_scene, tmp_path, capsys):
    scene = copy_scene(small_scene, tmp_path)
    image = first_image(scene / "mapping")
    image.unlink()
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          str(image), "does not exist")


def test_truncated_query_image_fails_after_mapping_without_partial_output(
    small_scene, tmp_path, capsys
):
    scene = copy_scene(small_scene, tmp_path)
    image = first_image(scene / "query_day")
    data = image.read_bytes()
    image.write_bytes(data[: len(data) // 2])
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          str(image), "truncated")


def test_corrupt_image(small_scene, tmp_path, capsys):
    scene = copy_scene(small_scene, tmp_path)
    image = first_image(scene / "mapping")
    image.write_bytes(b"this is not an image at all" * 10)
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          str(image), "cannot be decoded")


@pytest.mark.parametrize("relative", ["mapping/sensors/trajectories.txt",
                                      "mapping/sensors/sensors.txt",
                                      "query_day/sensors/records_camera.txt"])
def test_kapture_folder_missing_a_required_file(small_scene, tmp_path, capsys, relative):
    scene = copy_scene(small_scene, tmp_path)
    (scene / relative).unlink()
    session, name = relative.split("/")[0], "/".join(relative.split("/")[1:])
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          str(scene / session), f"has no {name}")


def test_empty_query_session(small_scene, tmp_path, capsys):
    scene = copy_scene(small_scene, tmp_path)
    records = scene / "query_day" / "sensors" / "records_camera.txt"
    records.write_text("# kapture format: 1.1\n# timestamp, device_id, image_path\n")
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          str(scene / "query_day"), "has no images")


@pytest.mark.parametrize(
    ("change", "fragments"),
    [
        ({"matcher": {"plugin": "nope"}}, ["matcher.plugin", "unknown matcher plugin 'nope'"]),
        ({"pose_solver": {"params": {"max_error_px": -1}}},
         ["pose_solver.params", "max_error_px", "greater than 0"]),
    ],
)
def test_bad_recipe(small_scene, tmp_path, capsys, change, fragments):
    recipe = tmp_path / "bad.yaml"
    recipe.write_text(yaml.safe_dump({"extends": str(DEFAULT_RECIPE), **change}))
    assert_failed_cleanly(run(small_scene, tmp_path / "out", recipe), capsys, tmp_path / "out",
                          str(recipe), *fragments)


def test_map_built_with_other_features(small_scene, small_map, tmp_path, capsys):
    out = tmp_path / "loc"
    code = main([
        "--quiet", "localize", str(DEFAULT_RECIPE),
        "--set", "local_feature.params.max_keypoints=500", "--map", str(small_map),
        "--query", str(small_scene / "query_day"), "--out", str(out),
    ])
    assert_failed_cleanly(code, capsys, out, "the map was built with local_feature sift",
                          "'max_keypoints': 4096", "'max_keypoints': 500", "rlocs/recipe.yaml")


def test_not_a_map(small_scene, tmp_path, capsys):
    out = tmp_path / "loc"
    code = main(["--quiet", "localize", str(DEFAULT_RECIPE), "--map", str(small_scene),
                 "--query", str(small_scene / "query_day"), "--out", str(out)])
    assert_failed_cleanly(code, capsys, out, "is not an rlocs map")


def test_a_failed_run_leaves_the_previous_output_untouched(small_scene, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "earlier.txt").write_text("keep me")
    scene = copy_scene(small_scene, tmp_path)
    first_image(scene / "query_day").write_bytes(b"garbage")
    assert run(scene, out) == 2
    assert (out / "earlier.txt").read_text() == "keep me"


def test_mapping_poses_that_contradict_the_images(small_scene, tmp_path, capsys):
    """Camera-to-world poses given as world-to-camera: nothing passes the epipolar check."""
    scene = copy_scene(small_scene, tmp_path)
    trajectories = scene / "mapping" / "sensors" / "trajectories.txt"
    lines = []
    for line in trajectories.read_text().splitlines():
        if line.startswith("#"):
            lines.append(line)
            continue
        timestamp, sensor, qw, qx, qy, qz, tx, ty, tz = (v.strip() for v in line.split(","))
        lines.append(", ".join([timestamp, sensor, qw, qx, qy, qz, tz, tx, ty]))  # scrambled
    trajectories.write_text("\n".join(lines) + "\n")
    assert_failed_cleanly(run(scene, tmp_path / "out"), capsys, tmp_path / "out",
                          "no 3D point could be triangulated", "world-to-camera")
