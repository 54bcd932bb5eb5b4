"""A third party's plugin package, installed with pip, is found and used from a recipe."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FIXTURE = Path(__file__).parent / "fixtures" / "rlocs_example_plugin"


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    source = tmp_path_factory.mktemp("source") / "rlocs_example_plugin"
    shutil.copytree(FIXTURE, source)  # setuptools writes build files beside the sources
    site = tmp_path_factory.mktemp("site")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--no-index", "--target", str(site), str(source)],
        check=True, capture_output=True,
    )
    return site


def rlocs(site: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-m", "rlocs_core.cli.main", "--quiet", *args], env=env,
                          capture_output=True, text=True)


def test_installed_package_is_listed_with_its_version(plugin_site):
    listing = rlocs(plugin_site, "plugins")
    assert listing.returncode == 0, listing.stderr
    assert ["matcher", "kdtree", "rlocs-example-plugin", "0.3.1"] in [
        line.split() for line in listing.stdout.splitlines()
    ]


def test_recipe_uses_the_third_party_matcher(plugin_site, small_scene, tmp_path):
    out = tmp_path / "out"
    result = rlocs(
        plugin_site, "run", str(FIXTURE / "recipe.yaml"),
        "--mapping", str(small_scene / "mapping"), "--query", str(small_scene / "query_day"),
        "--ground-truth", str(small_scene / "ground_truth" / "query_day" / "trajectories.txt"),
        "--out", str(out), "--no-cache",
    )
    assert result.returncode == 0, result.stderr
    assert "rlocs-example-plugin" in (out / "recipe.yaml").read_text()
    manifest = json.loads((out / "map" / "rlocs" / "manifest.json").read_text())
    assert manifest["matcher"]["plugin"] == "kdtree"
    assert manifest["matcher"]["package"] == "rlocs-example-plugin"
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["num_localized"] >= 2


def test_without_the_package_the_recipe_is_refused(small_scene, tmp_path):
    result = rlocs(Path(tmp_path), "recipe", "check", str(FIXTURE / "recipe.yaml"))
    assert result.returncode == 2
    assert "matcher.plugin: unknown matcher plugin 'kdtree'" in result.stderr
