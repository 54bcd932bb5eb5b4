"""Shared fixtures: paths of the repository and of ../shared, which may be absent."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
STRECHA = SHARED / "datasets" / "strecha"
DEFAULT_RECIPE = REPO / "recipes" / "default.yaml"


def strecha_scene(name: str) -> Path:
    scene = STRECHA / name
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent: the Strecha scenes come with ../shared (see README)")
    return scene


@pytest.fixture(scope="session")
def small_scene(tmp_path_factory) -> Path:
    """A small synthetic street, rendered once per test session."""
    from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

    root = tmp_path_factory.mktemp("synthetic") / "scene"
    return generate_scene(root, SyntheticSceneConfig(
        seed=3, width=320, height=240, num_mapping=8, num_query_day=3, num_query_night=3,
    ))


@pytest.fixture(scope="session")
def small_map(small_scene, tmp_path_factory) -> Path:
    """The default recipe's map of ``small_scene``."""
    from rlocs_core.mapping import build_map
    from rlocs_core.recipe import load_recipe

    out = tmp_path_factory.mktemp("map") / "map"
    build_map(load_recipe(DEFAULT_RECIPE), small_scene / "mapping", out, None, show_progress=False)
    return out
