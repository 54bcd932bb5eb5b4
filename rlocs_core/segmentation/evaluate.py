"""``rlocs evaluate segmentation``: segmenters against ground-truth train-id label images.

Each segmenter, from a recipe's ``segmenter:`` (``--recipe``) or named with its params
(``--segmenter NAME[:key=value,...]``), labels every image of the data directory; a confusion
matrix over the 19 Cityscapes classes (``metrics``) gives mIoU and IoU per class. Its speed is
the median of ``--timing-repeats`` runs on the first image resized to 1024x512, after one
warm-up run. The results print as Table 2 of the paper (``tables``) and, with ``--out``, go to
``segmentation.json``, ``segmentation.csv`` and one train-id label PNG per image (and a colour
one beside it with ``--colour-labels``).
"""

from __future__ import annotations

import re
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.errors import InputError, OutputError, PluginError, RecipeError
from rlocs_core.execution.outputs import OutputKind, atomic_directory, write_json, write_text
from rlocs_core.interfaces import Segmenter
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.segmentation.datasets import IMAGE_SUFFIX, Sample, find_samples, read_sample
from rlocs_core.segmentation.labels import colour_labels
from rlocs_core.segmentation.metrics import (
    confusion_matrix,
    iou_per_class,
    mean_iou,
    pixel_accuracy,
    unlabelled_counts,
)
from rlocs_core.segmentation.resizing import resize_image
from rlocs_core.segmentation.tables import SegmentationRow, format_table, table_csv

TIMING_SIZE = (1024, 512)
RESULTS_JSON = "segmentation.json"
RESULTS_CSV = "segmentation.csv"
LABEL_SUFFIX = "_labelTrainIds.png"
COLOUR_SUFFIX = "_colour.png"


@dataclass(frozen=True)
class Candidate:
    """A segmenter configuration to evaluate: a row of the table."""

    label: str
    plugin: str
    params: dict[str, Any]


def parse_segmenter_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``NAME`` or ``NAME:key=value,key=value`` (values in YAML: ``input_size=[512,256]``)."""
    name, _, rest = spec.partition(":")
    if not rest.strip():
        return name.strip(), {}
    text = "{" + re.sub(r"(^|,)\s*([A-Za-z_]\w*)\s*=", r"\1\2: ", rest) + "}"
    try:
        params = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RecipeError(f"--segmenter {spec!r}: the params after ':' must be key=value "
                          f"pairs separated by commas ({str(error).splitlines()[0]})") from None
    if not isinstance(params, dict):
        raise RecipeError(f"--segmenter {spec!r}: write the params as key=value,key=value")
    return name.strip(), params


def candidates(recipes: list[Path], specs: list[str], overrides: list[str]) -> list[Candidate]:
    """The rows to evaluate: each recipe's segmenter (``overrides`` applied), each spec."""

    if not recipes and not specs:
        raise RecipeError("rlocs evaluate segmentation: name what to evaluate with --recipe "
                          "RECIPE (its segmenter:) or --segmenter NAME[:key=value,...]")
    found = []
    for path in recipes:
        recipe = load_recipe(resolve_recipe_path(path), overrides)
        if recipe.segmenter is None:
            raise RecipeError(f"recipe {path} has no `segmenter:` to evaluate; add one or use "
                              "--segmenter NAME")
        found.append(Candidate(recipe.name, recipe.segmenter.plugin, recipe.segmenter.params))
    for spec in specs:
        name, params = parse_segmenter_spec(spec)
        found.append(candidate(spec, name, params, f"--segmenter {spec}"))
    return found


def candidate(label: str, plugin: str, params: dict[str, Any], where: str = "") -> Candidate:
    """A row for segmenter ``plugin`` with ``params`` validated and defaults filled in."""
    validated = default_registry().validate_params("segmenter", plugin, params,
                                                   where or f"segmenter {label}")
    return Candidate(label, plugin, validated.model_dump(mode="json"))


def build_segmenter(candidate: Candidate) -> Segmenter:
    segmenter = default_registry().create("segmenter", candidate.plugin, candidate.params,
                                          f"segmenter {candidate.label}")
    if segmenter.label_space != "cityscapes_train_ids":
        raise PluginError(f"segmenter {candidate.plugin} labels in {segmenter.label_space!r}; "
                          "this evaluation compares Cityscapes train ids")
    return segmenter  # type: ignore[return-value]


def seconds_at_1024x512(segmenter: Segmenter, image: np.ndarray, repeats: int
                        ) -> tuple[float | None, float | None]:
    """The median wall-clock and CPU seconds (all threads of the process) of ``repeats`` runs
    on ``image`` resized to 1024x512, after one warm-up run; (None, None) for 0 repeats.

    On a machine shared with other work the wall-clock time grows with the load; the CPU
    time does not, so divided by the threads used it estimates the time on idle cores.
    """
    if repeats == 0:
        return None, None
    resized = resize_image(image, TIMING_SIZE)
    segmenter.segment(resized)
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        segmenter.segment(resized)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)


class LabelWriter:
    """Writes each prediction as a train-id PNG (and a colour PNG beside it) under ``root``,
    keeping the image's path relative to the data directory."""

    def __init__(self, root: Path | None, data: Path, colour: bool) -> None:
        self.root, self.data, self.colour = root, data, colour

    def write(self, sample: Sample, labels: np.ndarray) -> None:
        if self.root is None:
            return
        relative = sample.image.relative_to(self.data)
        stem = relative.name.removesuffix(IMAGE_SUFFIX).removesuffix(relative.suffix)
        target = self.root / relative.parent / stem
        target.parent.mkdir(parents=True, exist_ok=True)
        clipped = np.where((labels >= 0) & (labels < 256), labels, 255).astype(np.uint8)
        cv2.imwrite(f"{target}{LABEL_SUFFIX}", clipped)
        if self.colour:
            cv2.imwrite(f"{target}{COLOUR_SUFFIX}", colour_labels(clipped)[..., ::-1])


def evaluate_candidate(candidate: Candidate, samples: list[Sample], writer: LabelWriter,
                       timing_repeats: int, show_progress: bool) -> SegmentationRow:
    """Label every sample with the candidate's segmenter; its row of the table."""
    segmenter = build_segmenter(candidate)
    confusion = np.zeros((19, 19), np.int64)
    missed = np.zeros(19, np.int64)
    seconds = []
    first_image = None
    for sample in tqdm(samples, desc=candidate.label, unit="image", disable=not show_progress):
        image, truth = read_sample(sample)
        first_image = image if first_image is None else first_image
        start = time.perf_counter()
        labels = np.asarray(segmenter.segment(image))
        seconds.append(time.perf_counter() - start)
        confusion_matrix(labels, truth, accumulate=confusion)
        missed += unlabelled_counts(labels, truth)
        writer.write(sample, labels)
    defaults = type(segmenter).Params().model_dump(mode="json")
    wall, cpu = seconds_at_1024x512(segmenter, first_image, timing_repeats)
    return SegmentationRow(
        candidate.label, candidate.plugin, candidate.params, len(samples),
        mean_iou(confusion, missed), pixel_accuracy(confusion, missed),
        tuple(iou_per_class(confusion, missed)), float(np.mean(seconds)), wall, cpu, defaults)


def _results(rows: list[SegmentationRow], data: Path, split: str) -> dict[str, Any]:
    registry = default_registry()
    versions = {"rlocs": __version__}
    for row in rows:
        info = registry.get("segmenter", row.plugin)
        versions[row.plugin] = f"{info.package} {info.version}"
    return {"data": str(data.resolve()), "split": split,
            "timing": f"median wall-clock and CPU seconds per {TIMING_SIZE[0]}x"
                      f"{TIMING_SIZE[1]} image",
            "rows": [row.to_json() for row in rows], "versions": versions}


def evaluate_segmentation(candidates_: list[Candidate], data: Path, split: str = "val",
                          out: Path | None = None, colour: bool = False,
                          timing_repeats: int = 3, limit: int | None = None,
                          show_progress: bool = True) -> list[SegmentationRow]:
    """Evaluate each candidate on the samples of ``data``; write the outputs to ``out``."""
    if colour and out is None:
        raise OutputError("--colour-labels writes colour label images beside the label "
                          "images of --out: give --out DIR")
    if not Path(data).is_dir():
        raise InputError(f"--data {data} is not a directory; give a Cityscapes directory "
                         "(leftImg8bit/, gtFine/), the two files side by side, or a synthetic "
                         "scene")
    samples = find_samples(data, split)[:limit]
    if out is None:
        writer = LabelWriter(None, data, colour)
        return [evaluate_candidate(c, samples, writer, timing_repeats, show_progress)
                for c in candidates_]
    with atomic_directory(out, inputs=[data], kind=OutputKind.SEGMENTATION_EVALUATION) as staging:
        rows = []
        for index, candidate in enumerate(candidates_):
            folder = staging / "labels" / f"{index}-{candidate.plugin}"
            writer = LabelWriter(folder, data, colour)
            rows.append(evaluate_candidate(candidate, samples, writer, timing_repeats,
                                           show_progress))
        write_json(staging / RESULTS_JSON, _results(rows, data, split))
        write_text(staging / RESULTS_CSV, table_csv(rows))
    return rows


def command_evaluate_segmentation(args: Any) -> None:
    """The handler of ``rlocs evaluate segmentation`` (see ``rlocs_core.cli.main``)."""
    found = candidates(args.recipes, args.segmenters, args.overrides)
    rows = evaluate_segmentation(found, args.data, args.split, args.out, args.colour_labels,
                                 args.timing_repeats, args.limit, show_progress=not args.quiet)
    print(format_table(rows))
