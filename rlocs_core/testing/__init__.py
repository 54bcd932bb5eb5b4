"""Contract checks any plugin of a kind must pass; third parties run them on their plugins::

    from rlocs_core.testing import check_plugin
    check_plugin(MyMatcher())
"""

from rlocs_core.testing.contracts import (
    check_global_descriptor,
    check_local_feature,
    check_matcher,
    check_named_global_descriptor,
    check_observation_filter,
    check_plugin,
    check_pose_solver,
    check_segmenter,
    filter_test_context,
    textured_image,
)

__all__ = [
    "check_global_descriptor",
    "check_local_feature",
    "check_matcher",
    "check_named_global_descriptor",
    "check_observation_filter",
    "check_plugin",
    "check_pose_solver",
    "check_segmenter",
    "filter_test_context",
    "textured_image",
]
