"""Every installed plugin passes the contract of its kind."""

import pytest

from rlocs_core.registry import default_registry
from rlocs_core.testing import check_plugin

PLUGINS = default_registry().all()


@pytest.mark.parametrize("info", PLUGINS, ids=lambda info: f"{info.kind}:{info.name}")
def test_plugin_meets_its_contract(info):
    if not getattr(info.cls, "describes_pixels", True):
        pytest.skip("looks descriptors up by image name: its contract needs data, so "
                    "tests/test_precomputed.py runs check_named_global_descriptor on it")
    if getattr(info.cls, "needs_dataset_files", False):
        pytest.skip("needs dataset files; covered by tests/test_label_images.py")
    check_plugin(info.cls())
