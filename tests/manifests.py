"""The manifest of a map that a test puts together in memory, not built by ``rlocs map``."""

from __future__ import annotations

from rlocs_core.maps.manifest import ComponentRecord, MapManifest


def _record(kind: str, plugin: str) -> ComponentRecord:
    return ComponentRecord(kind=kind, plugin=plugin, package="rlocs", version="test", params={})


def in_memory_manifest(num_images: int, num_points: int,
                       part_widths: tuple[int, ...] | None = None) -> MapManifest:
    """A manifest naming the default recipe's plugins, with these counts and no segmenter."""
    return MapManifest(
        rlocs_version="test", recipe="in-memory", mapping_session="", num_images=num_images,
        num_points=num_points, descriptor_dtype="float32", part_widths=part_widths,
        local_feature=_record("local_feature", "sift"), matcher=_record("matcher", "mnn"),
        global_descriptor=_record("global_descriptor", "densevlad"), segmenter=None,
        pose_solver=_record("pose_solver", "pycolmap_lo_ransac"))
