"""Which SIFT to build the `sift` plugin on: speed and keypoint precision of the candidates.

For each implementation at hand (OpenCV, OpenCV without precise upscaling, pycolmap, and
kornia when installed) on a Strecha image pair with known poses: seconds per 1536x1024
image, keypoints, matches (mutual NN + ratio 0.8) and their Sampson distance to the true
epipolar geometry. A biased detector shows as a larger median error.

    .venv/bin/python benchmarks/sift_implementations.py [--scene fountain-P11] [--json OUT]
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from rlocs_core.execution.outputs import write_json
from rlocs_core.features import Features, Matches
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session
from rlocs_core.mapping.two_view import sampson_distances_px
from rlocs_plugins.image_ops import root_sift, to_grey
from rlocs_plugins.mnn_matcher import MutualNearestNeighbourMatcher
from rlocs_plugins.sift import OpenCVSift, SiftParams

STRECHA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "strecha"
Extractor = Callable[[np.ndarray], Features]


def pycolmap_sift() -> Extractor:
    options = pycolmap.FeatureExtractionOptions()
    options.sift.max_num_features = 8192
    with warnings.catch_warnings():  # pycolmap 4.2 deprecates Sift for FeatureExtractor
        warnings.simplefilter("ignore", DeprecationWarning)
        sift = pycolmap.Sift(options, device=pycolmap.Device.cpu)

    def extract(image: np.ndarray) -> Features:
        keypoints, descriptors = sift.extract(to_grey(image).astype(np.float32) / 255.0)
        n = len(keypoints)
        return Features(keypoints[:, :2].astype(np.float32), np.ones(n, np.float32),
                        root_sift(np.asarray(descriptors, np.float32)))

    return extract


def kornia_sift() -> Extractor | None:
    try:
        import kornia.feature as kf
        import torch
    except ImportError:
        return None
    sift = kf.SIFTFeature(num_features=8192)

    def extract(image: np.ndarray) -> Features:
        tensor = torch.from_numpy(to_grey(image)).float()[None, None] / 255.0
        with torch.inference_mode():
            lafs, responses, descriptors = sift(tensor)
        centres = kf.get_laf_center(lafs)[0].numpy() + 0.5
        return Features(centres.astype(np.float32), responses[0].numpy().astype(np.float32),
                        descriptors[0].numpy().astype(np.float32))

    return extract


def candidates() -> dict[str, Extractor]:
    found: dict[str, Extractor] = {
        "opencv (precise upscale, the plugin)": OpenCVSift().extract,
        "opencv (default upscale)": OpenCVSift(SiftParams(precise_upscale=False)).extract,
        "pycolmap (VLFeat port, CPU)": pycolmap_sift(),
    }
    kornia = kornia_sift()
    if kornia is not None:
        found["kornia"] = kornia
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="fountain-P11")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args()
    session = read_session(STRECHA / args.scene / "mapping", require_poses=True)
    first, second = session.images[2], session.images[3]
    images = [read_image(first.path), read_image(second.path)]
    matcher = MutualNearestNeighbourMatcher()
    rows = []
    for label, extract in candidates().items():
        extract(images[0])  # warm-up: allocations, thread pools
        start = time.perf_counter()
        features = [extract(image) for image in images]
        seconds = (time.perf_counter() - start) / len(images)
        matches: Matches = matcher.match(*features)
        errors = sampson_distances_px(
            features[0].keypoints, first.camera, session.poses[first.name],
            features[1].keypoints, second.camera, session.poses[second.name], matches,
        )
        rows.append({
            "implementation": label,
            "seconds_per_image": seconds,
            "keypoints": int(np.mean([len(f) for f in features])),
            "matches": len(matches),
            "inliers_1px": int(np.sum(errors < 1.0)),
            # None where no match is within 4 px (strict JSON has no NaN).
            "median_sampson_px": (float(np.median(errors[errors < 4.0]))
                                  if np.any(errors < 4.0) else None),
        })
    print(f"scene {args.scene}, images {first.name} / {second.name}, "
          f"{images[0].shape[1]}x{images[0].shape[0]}, {cv2.getNumThreads()} OpenCV threads")
    print(f"{'implementation':<38} {'s/image':>8} {'kpts':>6} {'matches':>8} {'<1px':>6} "
          f"{'median px':>9}")
    for row in rows:
        median = row["median_sampson_px"]
        print(f"{row['implementation']:<38} {row['seconds_per_image']:>8.3f} {row['keypoints']:>6} "
              f"{row['matches']:>8} {row['inliers_1px']:>6} "
              f"{float('nan') if median is None else median:>9.3f}")
    if args.json:
        write_json(args.json, rows)


if __name__ == "__main__":
    main()
