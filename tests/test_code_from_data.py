"""Data files never run code: kapture features configs are read by rlocs_core.io.feature_configs,
not by kapture's readers, which ``eval`` the dtype field (docs/robustness.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from rlocs_core.io.feature_configs import (
    DESCRIPTORS_FIELDS,
    GLOBAL_FEATURES_FIELDS,
    KEYPOINTS_FIELDS,
    read_feature_config,
)

ROOT = Path(__file__).resolve().parents[1]
# kapture.io.csv's readers that eval a dtype, directly or through the config readers.
EVALUATING_READERS = {
    "keypoints_config_from_file", "descriptors_config_from_file",
    "global_features_config_from_file", "keypoints_from_dir", "descriptors_from_dir",
    "global_features_from_dir", "kapture_from_dir",
}


def _names_used(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    return ({node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
            | {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
               for alias in node.names})


def test_no_code_calls_a_kapture_reader_that_evaluates():
    files = [path for folder in ("rlocs_core", "rlocs_plugins", "benchmarks")
             for path in (ROOT / folder).rglob("*.py")]
    found = {str(path.relative_to(ROOT)): sorted(_names_used(path) & EVALUATING_READERS)
             for path in files}
    assert {path: names for path, names in found.items() if names} == {}


@pytest.mark.parametrize("fields", [KEYPOINTS_FIELDS, DESCRIPTORS_FIELDS,
                                    GLOBAL_FEATURES_FIELDS])
def test_a_hostile_dtype_is_refused_unevaluated(tmp_path, fields):
    pwned = tmp_path / "PWNED"
    values = ["sift", f'__import__("pathlib").Path("{pwned}").touch() or float32', "128",
              "sift", "L2"][:len(fields)]
    config = tmp_path / "config.txt"
    config.write_text(", ".join(values) + "\n")
    with pytest.raises(ValueError, match="is not one of float32"):
        read_feature_config(config, fields, ("float32",))
    assert not pwned.exists()


@pytest.mark.parametrize(("text", "detail"), [
    ("", "expected one line"),
    ("a, float32, 16, L2\nb, float32, 16, L2\n", "found 2"),
    ("a, float32, 16\n", "found 3"),
    ("a, float32, -4, L2\n", "positive whole number"),
    ("a, float32, 1e3, L2\n", "positive whole number"),
])
def test_a_malformed_config_says_what_is_wrong(tmp_path, text, detail):
    config = tmp_path / "global_features.txt"
    config.write_text(text)
    with pytest.raises(ValueError, match=detail):
        read_feature_config(config, GLOBAL_FEATURES_FIELDS, ("float32",))


def test_a_config_as_kapture_writes_it_is_read(tmp_path):
    config = tmp_path / "descriptors.txt"
    config.write_text("# name, dtype, dsize, keypoints_type, metric_type\n"
                      "sift, float16, 128, sift, L2\n")
    read = read_feature_config(config, DESCRIPTORS_FIELDS, ("float32", "float16"))
    assert (read.dtype.name, read.dsize, read.fields[3]) == ("float16", 128, "sift")
