"""Maps without the points of excluded labels (``mapping.exclude_labels``, e.g. dynamic
classes), from the synthetic street's label images."""

import numpy as np
import pytest

from rlocs_core.errors import RecipeError
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import load_map
from rlocs_core.point_attributes import SEMANTIC_LABEL, TRACK_LENGTH
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import REPO


def test_mapping_drops_points_of_excluded_labels(small_scene, tmp_path):
    """``mapping.exclude_labels``: no point voted one of those labels stays in the map, the
    rest are kept with their tracks renumbered."""
    roots = [str(small_scene / "annotations" / name) for name in ("mapping", "query_day")]
    semantic = [f"segmenter.params.roots={roots}"]
    recipe = load_recipe(REPO / "recipes" / "oc-semantic.yaml", semantic)
    full, _ = build_map(recipe, small_scene / "mapping", tmp_path / "full", None,
                        show_progress=False)
    labels = full.point_attributes[SEMANTIC_LABEL]
    excluded = int(np.bincount(labels[labels != 255]).argmax())  # the commonest label
    recipe = load_recipe(REPO / "recipes" / "oc-semantic.yaml",
                         [*semantic, f"mapping.exclude_labels=[{excluded}]"])
    build_map(recipe, small_scene / "mapping", tmp_path / "kept", None, show_progress=False)
    kept = load_map(tmp_path / "kept")
    assert len(kept.points3d) == int(np.count_nonzero(labels != excluded)) > 0
    assert excluded not in kept.point_attributes[SEMANTIC_LABEL]
    np.testing.assert_allclose(kept.points3d, full.points3d[labels != excluded], atol=1e-8)
    observed = np.concatenate([ids[ids >= 0] for ids in kept.point_ids.values()])
    np.testing.assert_array_equal(np.bincount(observed), kept.point_attributes[TRACK_LENGTH])


def test_excluding_labels_needs_a_segmenter():
    with pytest.raises(RecipeError, match=r"exclude_labels.*no `segmenter:`"):
        load_recipe(REPO / "recipes" / "default.yaml", ["mapping.exclude_labels=[11]"])
