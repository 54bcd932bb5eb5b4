import types

import pytest

from rlocs_core.errors import PluginError
from rlocs_core.hookspecs import hookimpl
from rlocs_core.registry.discovery import Registry
from rlocs_plugins.mnn_matcher import MutualNearestNeighbourMatcher


def test_builtins_are_found_through_entry_points_with_their_package():
    infos = {(p.kind, p.name): p for p in Registry.from_entry_points().all()}
    for key in [("local_feature", "sift"), ("matcher", "mnn"), ("global_descriptor", "densevlad"),
                ("pose_solver", "pycolmap_lo_ransac"), ("pose_solver", "opencv_ransac")]:
        assert key in infos
        assert infos[key].package == "rlocs"
        assert infos[key].version != "unknown"


def module_with(*classes):
    module = types.ModuleType("fake_plugin_package")

    @hookimpl
    def rlocs_plugin_classes():
        return list(classes)

    module.rlocs_plugin_classes = rlocs_plugin_classes
    return module


def test_two_plugins_with_one_name_is_an_error_naming_both():
    class Clash(MutualNearestNeighbourMatcher):
        name = "mnn"

    with pytest.raises(PluginError, match=r"two matcher plugins are named 'mnn': one from "
                                          r"package rlocs .* one from fake_plugin_package"):
        Registry.from_entry_points(extra_modules=(module_with(Clash),))


def test_a_class_that_is_no_plugin_is_refused():
    with pytest.raises(PluginError, match="is not a plugin class"):
        Registry.from_entry_points(extra_modules=(module_with(dict),))


def test_unknown_plugin_lists_the_installed_ones():
    with pytest.raises(PluginError, match="installed pose_solver plugins: opencv_ransac, "
                                          "pycolmap_lo_ransac"):
        Registry.from_entry_points().get("pose_solver", "magic")


def test_bad_params_name_the_field():
    with pytest.raises(PluginError, match="ratio_threshold"):
        Registry.from_entry_points().create("matcher", "mnn", {"ratio_threshold": 2.0})
