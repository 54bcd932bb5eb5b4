"""Label spaces: the Cityscapes train ids every rlocs segmenter predicts, and what
localization makes of them (stable and dynamic classes, groups that count as consistent).

The observation filters (``rlocs_plugins.observation_filters``) and the segmenters read these
definitions from here, so a map's voted labels, a query's labels and the semantic check agree
on one label space. See docs/segmentation.md.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rlocs_core.errors import InputError

IGNORE_ID = 255
"""Cityscapes' "ignore" train id: void pixels, and pixels a segmenter gives no class."""

CITYSCAPES_TRAIN_NAMES: tuple[str, ...] = (
    "road", "sidewalk", "building", "wall", "fence", "pole", "traffic light", "traffic sign",
    "vegetation", "terrain", "sky", "person", "rider", "car", "truck", "bus", "train",
    "motorcycle", "bicycle",
)
"""Names of train ids 0..18, in order (cityscapesscripts' ``labels.py``)."""

NUM_CITYSCAPES_CLASSES = len(CITYSCAPES_TRAIN_NAMES)

CITYSCAPES_PALETTE = np.array([
    (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153),
    (153, 153, 153), (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152),
    (70, 130, 180), (220, 20, 60), (255, 0, 0), (0, 0, 142), (0, 0, 70), (0, 60, 100),
    (0, 80, 100), (0, 0, 230), (119, 11, 32),
], dtype=np.uint8)
"""RGB colour of each train id, Cityscapes' own; ignore (255) is drawn black."""

CITYSCAPES_DYNAMIC: tuple[int, ...] = (11, 12, 13, 14, 15, 16, 17, 18)
"""Things that move: person, rider, car, truck, bus, train, motorcycle, bicycle."""

CITYSCAPES_STABLE: tuple[int, ...] = tuple(
    i for i in range(NUM_CITYSCAPES_CLASSES) if i not in CITYSCAPES_DYNAMIC)
"""The scene itself: road, sidewalk, building, wall, fence, pole, traffic light and sign,
vegetation, terrain, sky."""

CITYSCAPES_GROUPS: tuple[tuple[int, ...], ...] = (
    (0, 1),  # road, sidewalk: flat ground, the boundary is often mislabelled
    (2, 3, 4),  # building, wall, fence: vertical structure
    (5, 6, 7),  # pole, traffic light, traffic sign: thin objects on poles
    (8, 9),  # vegetation, terrain
    (10,),  # sky
)
"""Labels that count as consistent with each other in the semantic check; a label in no
group (the dynamic classes) is consistent with itself only."""

def train_id_lookup(names: Sequence[str], source: str) -> np.ndarray:
    """A table from a network's class index to the Cityscapes train id of the same name.

    ``names`` are the network's classes in output order; ``background`` (and ``void`` or
    ``unlabeled``) become ``IGNORE_ID``. Any other unknown name is an ``InputError`` naming
    ``source`` (the labels file or network it came from).
    """
    known = {name: train_id for train_id, name in enumerate(CITYSCAPES_TRAIN_NAMES)}
    table = np.full(len(names), IGNORE_ID, np.uint8)
    for index, raw in enumerate(names):
        name = raw.strip().lower().replace("_", " ")
        if name in ("background", "void", "unlabeled", "unlabelled", "ignore"):
            continue
        if name not in known:
            raise InputError(f"{source}: class {index} is {raw!r}, which is not a Cityscapes "
                             f"class ({', '.join(CITYSCAPES_TRAIN_NAMES)}, or background)")
        table[index] = known[name]
    missing = sorted(set(known.values()) - set(table.tolist()))
    if missing:
        raise InputError(f"{source} lacks the Cityscapes classes "
                         f"{[CITYSCAPES_TRAIN_NAMES[i] for i in missing]}")
    return table


def colour_labels(labels: np.ndarray) -> np.ndarray:
    """An RGB uint8 (H, W, 3) image of train-id ``labels`` in the Cityscapes palette; ignore
    and any other id outside 0..18 are black."""
    labels = np.asarray(labels)
    palette = np.zeros((256, 3), np.uint8)
    palette[:NUM_CITYSCAPES_CLASSES] = CITYSCAPES_PALETTE
    inside = (labels >= 0) & (labels < 256)
    return palette[np.where(inside, labels, IGNORE_ID).astype(np.intp)]


def consistent_group(labels: np.ndarray,
                     groups: Sequence[Sequence[int]] = CITYSCAPES_GROUPS) -> np.ndarray:
    """Each label replaced by the smallest label of its group in ``groups``; labels in no
    group (the dynamic classes, ignore) stay themselves. Two labels are consistent in the
    semantic check exactly when their groups are equal."""
    labels = np.asarray(labels).astype(np.int64)
    lookup = np.arange(max(IGNORE_ID, int(labels.max(initial=0))) + 1)
    for members in groups:
        if len(members):
            lookup[list(members)] = min(members)
    return np.where(labels >= 0, lookup[np.clip(labels, 0, None)], labels)


def sample_labels(label_map: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    """The label under each keypoint (COLMAP pixels: pixel (i, j) covers [j, j+1) x [i, i+1))."""
    height, width = label_map.shape
    columns = np.clip(np.floor(keypoints[:, 0]).astype(np.int64), 0, width - 1)
    rows = np.clip(np.floor(keypoints[:, 1]).astype(np.int64), 0, height - 1)
    return label_map[rows, columns]
