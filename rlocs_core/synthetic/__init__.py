"""Synthetic street scenes for visual re-localization demos and end-to-end tests.

A procedurally textured pedestrian street (facades with windows, shops, signs and graffiti;
road and sidewalks; trees, hedges, fences, walls, lamps; sky) is ray cast in numpy from
camera paths walking through it, by day and relit at night.

Conventions:

* World frame: metric, **z up**, x along the street, y across it (see :mod:`.scene`).
* Cameras: kapture/COLMAP ``PINHOLE`` with cx = w/2, cy = h/2; the centre of the top-left
  pixel is (0.5, 0.5); camera frame x right, y down, z forward; poses are world-to-camera
  (``x_cam = R x_world + t``), quaternions (w, x, y, z).
* Depth: z-depth in the camera frame, metres, float32, ``inf`` for sky. Labels: Cityscapes
  train ids (road 0, sidewalk 1, building 2, wall 3, fence 4, pole 5, vegetation 8,
  terrain 9, sky 10; 255 is never produced).
* Night query ``i`` has the same pose as day query ``i``.

Layout written by :func:`generate_scene` (kapture 1.1)::

    SCENE/mapping/sensors/{sensors.txt, records_camera.txt, trajectories.txt}
    SCENE/mapping/sensors/records_data/map_0000.png ...
    SCENE/query_day/sensors/{sensors.txt, records_camera.txt, records_data/day_0000.png ...}
    SCENE/query_night/sensors/{sensors.txt, records_camera.txt, records_data/night_0000.png ...}
    SCENE/ground_truth/{query_day, query_night}/trajectories.txt
    SCENE/annotations/<session>/<stem>.labels.png   (uint8 train ids)
    SCENE/annotations/<session>/<stem>.depth.npy    (float32 z-depth)
    SCENE/scene.json                                (config and description)

Modules: ``config`` (SyntheticSceneConfig), ``camera`` (PinholeCamera, Pose), ``colour``
(sRGB conversions), ``patterns`` (noise, tilings, lettering, graffiti, wall materials),
``facades`` (building faces), ``textures`` (Texture, sky, ground and props), ``scene``
(geometry and layout: :func:`~.scene.build_scene`), ``render`` (ray casting:
:func:`~.render.render`, :func:`~.render.cast_rays`), ``appearance`` (day-query variation,
night relighting), ``trajectory`` (camera paths), ``writer`` (kapture output), ``generate``.
"""

from rlocs_core.synthetic.config import SMALL_STREET, SyntheticSceneConfig
from rlocs_core.synthetic.generate import generate_scene

__all__ = ["SMALL_STREET", "SyntheticSceneConfig", "generate_scene"]
