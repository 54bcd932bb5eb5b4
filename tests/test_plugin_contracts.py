"""Every installed plugin passes the contract of its kind, built with the params it declares
for the contract (``Plugin.contract_params``)."""

import pytest

from rlocs_core.registry.discovery import default_registry
from rlocs_core.testing import check_plugin, contract_instance

PLUGINS = default_registry().all()


@pytest.mark.parametrize("info", PLUGINS, ids=lambda info: f"{info.kind}:{info.name}")
def test_plugin_meets_its_contract(info):
    # label_images predates contract_params; its own tests run check_segmenter on its files.
    if getattr(info.cls, "needs_dataset_files", False):
        pytest.skip("needs dataset files; covered by tests/test_label_images.py")
    plugin = contract_instance(info.cls)
    if isinstance(plugin, str):
        pytest.skip(plugin)
    check_plugin(plugin)
