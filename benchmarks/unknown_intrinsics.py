"""Queries without intrinsics (issue 21): recall, focal error and seconds per query when the
query's camera is given, unknown, known only through EXIF, or known through a wrong EXIF.

For each shared Strecha scene and the synthetic street, one default map is built; its query
session is then localized four ways:

* ``true``: the session's own calibrated cameras;
* ``none``: ``UNKNOWN_CAMERA, W, H`` cameras, images without EXIF (the default field of view
  is the prior);
* ``exif``: ``UNKNOWN_CAMERA`` cameras, images with an EXIF 35 mm focal length written from the
  true focal length;
* ``prior_20pc_off``: the same with the EXIF focal length 20% too long.

The EXIF block is spliced into the JPEG without re-encoding it, so every variant localizes the
same pixels (the synthetic street's PNGs are encoded once as JPEG, quality 95, for all four).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/unknown_intrinsics.py \\
        [--scenes fountain-P11 ...] [--no-synthetic] [--set KEY=VALUE ...]
        [--json benchmarks/results/unknown_intrinsics.json]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from bench_common import (
    PAPER_THRESHOLDS,
    STRECHA,
    STRECHA_SCENES,
    QuerySet,
    build_scene_map,
    load_recipes,
    localize_with,
    write_results,
)

from rlocs_core.geometry import Camera
from rlocs_core.io.exif import ExifCamera, with_exif
from rlocs_core.io.intrinsics import FULL_FRAME_DIAGONAL_MM
from rlocs_core.io.sessions import IMAGES_DIR, RECORDS_FILE, SENSORS_FILE, read_session
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

VARIANTS = {"true": None, "none": None, "exif": 1.0, "prior_20pc_off": 1.2}


def focal_px(camera: Camera) -> float:
    """One focal length: the mean of fx and fy."""
    k = camera.calibration_matrix()
    return float((k[0, 0] + k[1, 1]) / 2)


def write_variant(source: Path, out: Path, variant: str, synthetic: bool) -> Path:
    """The query session ``source`` as ``variant`` at ``out``."""
    session = read_session(source, require_poses=False)
    (out / IMAGES_DIR).mkdir(parents=True)
    shutil.copy(source / RECORDS_FILE, out / RECORDS_FILE)
    lines = ["# kapture format: 1.1", "# sensor_id, name, sensor_type, [sensor_params]+"]
    written: set[str] = set()
    records = (source / RECORDS_FILE).read_text()
    for image in session.images:
        camera, sensor = image.camera, image.key[1]
        data = image.path.read_bytes()
        if synthetic:  # the same JPEG pixels for every variant
            pixels = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            data = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
        factor = VARIANTS[variant]
        if factor is not None:
            diagonal = float(np.hypot(camera.width, camera.height))
            f35 = factor * focal_px(camera) * FULL_FRAME_DIAGONAL_MM / diagonal
            data = with_exif(data, ExifCamera(make="rlocs", model="benchmark",
                                              focal_length_35mm=f35))
        name = Path(image.name).with_suffix(".jpg").as_posix() if synthetic else image.name
        records = records.replace(f", {image.name}", f", {name}")
        target = out / IMAGES_DIR / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        if sensor not in written:
            written.add(sensor)
            params = ([camera.model, camera.width, camera.height, *camera.params]
                      if variant == "true" else ["UNKNOWN_CAMERA", camera.width, camera.height])
            lines.append(", ".join([sensor, sensor, "camera", *map(str, params)]))
    (out / RECORDS_FILE).write_text(records)
    (out / SENSORS_FILE).write_text("\n".join(lines) + "\n")
    return out


def focal_errors(records: list[dict[str, Any]], truth: dict[str, float]) -> list[float]:
    """Relative focal errors (%) of the localized queries with an estimated camera."""
    errors = []
    for record in records:
        intrinsics = record.get("intrinsics")
        if record["localized"] and intrinsics and intrinsics["estimated"]:
            estimated = intrinsics["camera"]["params"][0]
            errors.append(100 * abs(estimated - truth[record["name"]]) / truth[record["name"]])
    return errors


def scene_sets(args: argparse.Namespace, work: Path) -> list[tuple[str, Path, Path, bool]]:
    """(label, mapping dir, query dir, ground truth, synthetic?) of each scene."""
    sets = [(name, STRECHA / name, False) for name in args.scenes]
    if not args.no_synthetic:
        street = generate_scene(work / "street", SyntheticSceneConfig(
            seed=3, width=640, height=480, num_mapping=12, num_query_day=6,
            num_query_night=0))
        sets.append(("synthetic-street", street, True))
    return [(label, root / "mapping",
             root / ("query_day" if synthetic else "query"),
             root / "ground_truth" / ("query_day" if synthetic else "") / "trajectories.txt",
             synthetic) for label, root, synthetic in sets]


def run_scene(recipe, label: str, mapping: Path, query: Path, truth_file: Path,
              synthetic: bool, work: Path) -> list[dict[str, Any]]:
    map_dir = build_scene_map(recipe, mapping, work / label / "map")
    session = read_session(query, require_poses=False)
    truth_focal = {(Path(i.name).with_suffix(".jpg").as_posix() if synthetic else i.name):
                   focal_px(i.camera) for i in session.images}
    rows = []
    for variant in VARIANTS:
        query_dir = write_variant(query, work / label / variant, variant, synthetic)
        run = localize_with(recipe, map_dir, QuerySet(f"{label}/{variant}", query_dir,
                                                      truth_file),
                            work / label / f"out-{variant}", PAPER_THRESHOLDS)
        errors = focal_errors(run.records, truth_focal)
        row = {"scene": label, "variant": variant,
               "num_queries": run.evaluation.num_queries,
               "recall_0.25m_2deg": run.evaluation.recall[0],
               "median_position_error_m": run.evaluation.median_position_error_m,
               "median_rotation_error_deg": run.evaluation.median_rotation_error_deg,
               "median_focal_error_pct": statistics.median(errors) if errors else None,
               "max_focal_error_pct": max(errors) if errors else None,
               "seconds_per_query": run.seconds_per_query}
        print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in row.items()), flush=True)
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="*", default=STRECHA_SCENES)
    parser.add_argument("--no-synthetic", action="store_true")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a recipe override, as for `rlocs localize --set`")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    recipe = load_recipes(["default"], args.set)[0]
    rows = []
    with tempfile.TemporaryDirectory(prefix="rlocs-intrinsics-") as tmp:
        for scene in scene_sets(args, Path(tmp)):
            rows += run_scene(recipe, *scene, Path(tmp))
    if args.json is not None:
        write_results(args.json, {"thresholds": PAPER_THRESHOLDS[:1], "rows": rows})


if __name__ == "__main__":
    main()
