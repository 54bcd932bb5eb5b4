"""The public extension surface: the hooks a plugin package implements.

A package registers a module under the ``rlocs`` entry-point group; the module holds
functions marked ``@hookimpl``::

    [project.entry-points.rlocs]
    my_package = "my_package.rlocs_hooks"

    # my_package/rlocs_hooks.py
    from rlocs_core.hookspecs import hookimpl

    @hookimpl
    def rlocs_plugin_classes():
        return [MyMatcher]
"""

import pluggy

PROJECT_NAME = "rlocs"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def rlocs_plugin_classes() -> list[type]:
    """Return the plugin classes (subclasses of the kinds in ``rlocs_core.interfaces``)."""
