"""Fuzzing the readers of user input: every generated input loads, or raises the project's
own error (``InputError`` for kapture files, ``RecipeError`` for recipes and ``--set``) with
a message; no other exception, no traceback.

Each reader gets ``CASES`` generated inputs, derandomized so every run tries the same ones
(docs/robustness.md records the counts). One file of an otherwise valid session is fuzzed
at a time, so that inputs get past the parser into the checks behind it.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import event, given, settings
from hypothesis import strategies as st

from rlocs_core.errors import InputError, RecipeError
from rlocs_core.io.sessions import (
    RECORDS_FILE,
    SENSORS_FILE,
    TRAJECTORIES_FILE,
    read_session,
    read_trajectories,
)
from rlocs_core.registry.recipes import load_recipe

from .conftest import DEFAULT_RECIPE

CASES = 300
FUZZ = settings(max_examples=CASES, deadline=None, derandomize=True, database=None)
HEADER = "# kapture format: 1.1\n"
VALID = {
    SENSORS_FILE: "cam, synthetic, camera, PINHOLE, 320, 240, 256, 256, 160, 120\n",
    RECORDS_FILE: "0, cam, a.png\n1, cam, b.png\n",
    TRAJECTORIES_FILE: "0, cam, 1, 0, 0, 0, 0, 0, 0\n1, cam, 0.9, 0.1, 0, 0, 1, 0, 0\n",
}

# Text that survives UTF-8 (files are written as text), with kapture's separators common.
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=8)
NUMBER = st.one_of(
    st.integers(-5, 5000).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "-inf", "1e400", "0x10", "1,5", " 7 ", "-0", "3.5"]),
    TEXT,
)
FIELD = st.one_of(NUMBER, st.sampled_from(["cam", "cam2", "camera", "PINHOLE", "OPENCV",
                                           "SIMPLE_RADIAL", "FOV", "a.png", "b.png", "#"]))


def table(first_fields: st.SearchStrategy) -> st.SearchStrategy:
    """File contents: a kapture header or not, then lines of comma-separated fields that
    start like the real ones, or arbitrary text, or bytes that are not UTF-8."""
    line = st.builds(lambda head, rest: ", ".join([*head, *rest]), first_fields,
                     st.lists(FIELD, max_size=10))
    lines = st.lists(st.one_of(line, TEXT), max_size=5).map("\n".join)
    text = st.builds(lambda header, body: (HEADER if header else "") + body, st.booleans(), lines)
    return st.one_of(text.map(str.encode), st.binary(max_size=40))


def mutated(valid: str) -> st.SearchStrategy:
    """The lines of a valid file, each with up to two fields replaced and maybe cut short
    or extended, sometimes with an extra line: inputs that reach the checks past parsing."""
    rows = [[field.strip() for field in line.split(",")] for line in valid.splitlines()]

    def line(fields: list[str]) -> st.SearchStrategy:
        def build(changes: list[tuple[int, str]], length: int) -> str:
            out = [*fields, "1", "1"]
            for index, value in changes:
                out[index] = value
            return ", ".join(out[:length])
        return st.builds(build, st.lists(st.tuples(st.integers(0, len(fields) - 1), FIELD),
                                         max_size=2),
                         st.sampled_from([len(fields)] * 4 + [len(fields) - 1, len(fields) + 1]))

    body = st.tuples(*(line(fields) for fields in rows)).map("\n".join)
    extra = st.one_of(st.just(""), line(rows[0]).map("\n".__add__))
    return st.builds(lambda text, more: (HEADER + text + more + "\n").encode(), body, extra)


SENSOR_HEAD = st.tuples(st.sampled_from(["cam", "cam2", ""]), TEXT,
                        st.sampled_from(["camera", "lidar", "", "gnss"]),
                        st.sampled_from(["PINHOLE", "OPENCV", "SIMPLE_PINHOLE", "RADIAL",
                                         "SIMPLE_RADIAL", "FOV", "UNKNOWN_CAMERA", "", "pinhole"]))
RECORD_HEAD = st.tuples(NUMBER, st.sampled_from(["cam", "cam2", "", " cam"]))
POSE_HEAD = st.tuples(st.sampled_from(["0", "1", "2", "-1", "x", ""]),
                      st.sampled_from(["cam", "cam2", ""]))


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fuzz") / "session"
    (root / "sensors").mkdir(parents=True)
    return root


def read_with(root: Path, relative: Path, content: bytes) -> None:
    """Write a valid session with ``content`` as ``relative`` and read it."""
    for path, text in VALID.items():
        (root / path).write_text(HEADER + text)
    (root / relative).write_bytes(content)
    try:
        session = read_session(root, require_poses=True, check_images=False)
    except InputError as error:
        assert str(error).strip()
        event("InputError")
        return
    # What loads is usable: sizes and intrinsics a camera can have, finite poses.
    assert session.images and set(session.poses) == {image.name for image in session.images}
    for image in session.images:
        camera = image.camera
        assert camera.width > 0 and camera.height > 0 and np.isfinite(camera.params).all()
        assert np.isfinite(session.poses[image.name].rotation).all()
        assert np.isfinite(session.poses[image.name].translation).all()
    event("loaded")


@FUZZ
@given(content=st.one_of(mutated(VALID[SENSORS_FILE]), table(SENSOR_HEAD)))
def test_fuzzed_sensors_file(session_dir, content):
    read_with(session_dir, SENSORS_FILE, content)


@FUZZ
@given(content=st.one_of(mutated(VALID[RECORDS_FILE]), table(RECORD_HEAD)))
def test_fuzzed_records_file(session_dir, content):
    read_with(session_dir, RECORDS_FILE, content)


@FUZZ
@given(content=st.one_of(mutated(VALID[TRAJECTORIES_FILE]), table(POSE_HEAD)))
def test_fuzzed_trajectories_file(session_dir, content):
    read_with(session_dir, TRAJECTORIES_FILE, content)


@FUZZ
@given(content=st.one_of(mutated(VALID[TRAJECTORIES_FILE]), table(POSE_HEAD)))
def test_fuzzed_ground_truth_file(session_dir, content):
    path = session_dir / "ground_truth.txt"
    path.write_bytes(content)
    try:
        read_trajectories(path)
        event("loaded")
    except InputError as error:
        assert str(error).strip()
        event("InputError")


RECIPE_KEYS = ["name", "description", "local_feature", "matcher", "global_descriptor",
               "segmenter", "pose_solver", "observation_filters", "mapping", "localization",
               "evaluation", "execution", "versions", "plugin", "params", "pairs", "top_k",
               "method", "retrieval_top_k", "thresholds", "workers", "coarse", "refinement",
               "clustering", "max_keypoints", "subset_fractions", "enabled"]
PLUGINS = ["sift", "mnn", "densevlad", "opencv_ransac", "pycolmap_lo_ransac", "label_images",
           "precomputed", "nope"]
SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-3, 10), st.floats(allow_nan=True),
                   st.sampled_from(PLUGINS), TEXT)
VALUE = st.recursive(
    SCALAR, lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(st.one_of(st.sampled_from(RECIPE_KEYS), TEXT), inner, max_size=3)),
    max_leaves=12)
RECIPE = st.dictionaries(st.one_of(st.sampled_from(RECIPE_KEYS), TEXT), VALUE, max_size=5)


def _key_paths(data: dict, prefix: str = "") -> list[str]:
    """Every dotted key path of a nested mapping, e.g. ``localization.coarse.pose``."""
    paths = []
    for key, value in data.items():
        path = f"{prefix}{key}"
        paths.append(path)
        if isinstance(value, dict):
            paths += _key_paths(value, f"{path}.")
    return paths


# The real key paths of the default recipe, so that most inputs get past "unknown key".
KEY_PATHS = _key_paths(yaml.safe_load(DEFAULT_RECIPE.read_text())
                       | load_recipe(DEFAULT_RECIPE).model_dump(mode="json"))
LEAF_VALUE = st.one_of(st.integers(-2, 20), st.floats(-1.0, 100.0), st.booleans(), SCALAR)


def _nested(path: str, value: object) -> dict:
    for key in reversed(path.split(".")):
        value = {key: value}
    return value


def recipe_text() -> st.SearchStrategy:
    """YAML recipes extending the default one with a few real keys set to odd values,
    recipe-shaped mappings with odd keys, or raw text."""
    changes = st.lists(st.builds(_nested, st.sampled_from(KEY_PATHS),
                                 st.one_of(LEAF_VALUE, VALUE)), min_size=1, max_size=3)
    variant = changes.map(lambda parts: {"extends": str(DEFAULT_RECIPE),
                                         **{k: v for part in parts for k, v in part.items()}})
    extending = st.builds(lambda data, extend: {**({"extends": str(DEFAULT_RECIPE)}
                                                    if extend else {}), **data},
                          RECIPE, st.booleans())
    return st.one_of(
        st.one_of(variant, extending).map(lambda data: yaml.safe_dump(data, allow_unicode=True)),
        TEXT.map(lambda text: f"extends: {DEFAULT_RECIPE}\n{text}"), TEXT)


def loads_or_recipe_error(path: Path, overrides: list[str] = ()) -> None:
    try:
        load_recipe(path, overrides)
        event("loaded")
    except RecipeError as error:
        assert str(error).strip()
        event("RecipeError")


@FUZZ
@given(text=recipe_text())
def test_fuzzed_recipe_yaml(tmp_path_factory, text):
    path = tmp_path_factory.getbasetemp() / "fuzzed_recipe.yaml"
    path.write_text(text)
    loads_or_recipe_error(path)


OVERRIDE_KEYS = [*KEY_PATHS, "segmenter.plugin", "versions", "extends", "a.b.c", "", "."]
YAML_VALUES = st.one_of(TEXT, LEAF_VALUE.map(str), st.sampled_from([
    "0", "-1", "null", "[1, 2]", "{a: 1}", "1e9", "true", "'x'", "[", "{", ": :", "!!binary x",
    "!!python/object/apply:os.system [echo]", "&a [*a]", "sift", "{plugin: sift}",
    "[[0.25, 2], [0.5, 5]]", "{plugin: mnn, params: {ratio_threshold: 2}}",
]))


@FUZZ
@given(key=st.one_of(st.sampled_from(OVERRIDE_KEYS), TEXT), equals=st.booleans(),
       value=YAML_VALUES)
def test_fuzzed_set_values(key, equals, value):
    loads_or_recipe_error(DEFAULT_RECIPE, [f"{key}={value}" if equals else f"{key}{value}"])
