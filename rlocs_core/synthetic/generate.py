"""Generating a complete synthetic re-localization data set on disk.

See :mod:`rlocs_core.synthetic` for the layout written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rlocs_core.execution.outputs import OutputKind, atomic_directory, strict_json
from rlocs_core.synthetic.appearance import day_query_image, night_image
from rlocs_core.synthetic.camera import PinholeCamera
from rlocs_core.synthetic.config import SyntheticSceneConfig
from rlocs_core.synthetic.render import render
from rlocs_core.synthetic.scene import build_scene
from rlocs_core.synthetic.trajectory import mapping_poses, query_poses
from rlocs_core.synthetic.writer import SessionWriter

DESCRIPTION = (
    "Synthetic pedestrian street (z-up metric world, x along the street) rendered by ray casting: "
    "day mapping images, day queries, and night queries taken at the day queries' poses."
)


def _write_contents(root: Path, config: SyntheticSceneConfig) -> None:
    # Independent streams, so that e.g. more queries do not change the scene or the mapping images.
    scene_rng, path_rng, look_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(3)
    )
    scene = build_scene(scene_rng)
    camera = PinholeCamera.centred(config.width, config.height, config.focal_px)
    mapping = SessionWriter(root, "mapping", camera, poses_public=True)
    for i, pose in enumerate(mapping_poses(scene.layout, config.num_mapping, path_rng)):
        view = render(scene, camera, pose, config.supersample)
        mapping.add(f"map_{i:04d}.png", view.rgb, view.labels, view.depth, pose)
    mapping.close()
    day = SessionWriter(root, "query_day", camera, poses_public=False)
    night = SessionWriter(root, "query_night", camera, poses_public=False)
    num_queries = max(config.num_query_day, config.num_query_night)
    for i, pose in enumerate(query_poses(scene.layout, config.num_mapping, num_queries, path_rng)):
        view = render(scene, camera, pose, config.supersample)
        if i < config.num_query_day:
            day.add(
                f"day_{i:04d}.png",
                day_query_image(view.rgb, look_rng),
                view.labels,
                view.depth,
                pose,
            )
        if i < config.num_query_night:
            image = night_image(view, camera, pose, scene.lamp_positions, look_rng)
            night.add(f"night_{i:04d}.png", image, view.labels, view.depth, pose)
    day.close()
    night.close()
    manifest = {"description": DESCRIPTION, "config": config.model_dump(mode="json")}
    (root / "scene.json").write_text(strict_json(manifest, indent=2, sort_keys=True) + "\n")


def generate_scene(out_dir: Path | str, config: SyntheticSceneConfig | None = None) -> Path:
    """Generate the data set into ``out_dir`` (which must not exist, or be empty) and return it.

    Everything is built in a hidden sibling directory that is renamed into place at the end,
    so ``out_dir`` is either complete or absent; the temporary directory is removed on failure.
    """
    config = config or SyntheticSceneConfig()
    out_dir = Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(
            f"{out_dir} already exists and is not an empty directory; refusing to overwrite it"
        )
    with atomic_directory(out_dir, kind=OutputKind.SYNTHETIC_SCENE) as staging:
        _write_contents(staging, config)
    return out_dir
