"""Contract checks any plugin of a kind must pass; third parties run them on their plugins::

    from rlocs_core.testing import check_plugin
    check_plugin(MyMatcher())

``contract_instance(MyMatcher)`` builds the plugin with the params its ``contract_params()``
declares, or says why it cannot run the generic contract. A broken contract raises
``ContractError``, also under ``python -O``.
"""

from rlocs_core.testing.contracts import (
    ContractError,
    ContractWarning,
    check_feature_global_descriptor,
    check_global_descriptor,
    check_local_feature,
    check_matcher,
    check_named_global_descriptor,
    check_observation_filter,
    check_plugin,
    check_pose_solver,
    check_segmenter,
    contract_instance,
    filter_test_context,
    textured_image,
)

__all__ = [
    "ContractError",
    "ContractWarning",
    "check_feature_global_descriptor",
    "check_global_descriptor",
    "check_local_feature",
    "check_matcher",
    "check_named_global_descriptor",
    "check_observation_filter",
    "check_plugin",
    "check_pose_solver",
    "check_segmenter",
    "contract_instance",
    "filter_test_context",
    "textured_image",
]
