"""The conditioning trigger's statistics (median luminance, noise) of day, relit and night
queries: what ``localization.escalation.conditioning``'s thresholds were chosen from.

Per query set: the shared pavilion's queries at midday, sunset and night (and a tenth of its
midday mapping frames), each shared Strecha scene's queries clean, its mapping images, and
its queries made night-like by every preset of ``rlocs_core.datasets.night`` (the night-N
family, then the older presets); min / median / max over the set, and whether the recipe's
thresholds would condition each query.

    .venv/bin/python benchmarks/query_statistics.py [--recipe recipes/default.yaml]
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from bench_common import REPO, STRECHA, STRECHA_SCENES

from rlocs_core.config.settings import ConditioningSettings
from rlocs_core.datasets.night import NIGHT_PRESETS, degrade, image_rng
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session
from rlocs_core.localization.conditioning import (
    QueryStatistics,
    needs_conditioning,
    query_statistics,
)
from rlocs_core.registry.recipes import load_recipe

PAVILION = REPO.parent / "shared" / "datasets" / "pavilion"


def images(session: Path, step: int = 1) -> list[tuple[str, np.ndarray]]:
    found = read_session(session, require_poses=False).images[::step]
    return [(image.name, read_image(image.path)) for image in found]


def query_sets() -> Iterator[tuple[str, list[QueryStatistics]]]:
    """(label, the statistics of each image) per set, in the order of the docstring."""
    if PAVILION.is_dir():
        yield "pavilion/mapping", [query_statistics(p) for _, p in
                                   images(PAVILION / "chair-midday" / "mapping", 5)]
        for light in ("midday", "sunset", "night"):
            yield f"pavilion/{light}", [query_statistics(p) for _, p in
                                        images(PAVILION / f"chair-{light}" / "query")]
    for scene in STRECHA_SCENES:
        if not (STRECHA / scene).is_dir():
            continue
        yield f"{scene}/mapping", [query_statistics(p) for _, p in
                                   images(STRECHA / scene / "mapping")]
        day = images(STRECHA / scene / "query")
        yield f"{scene}/clean", [query_statistics(p) for _, p in day]
        for name, preset in NIGHT_PRESETS.items():
            yield f"{scene}/{name}", [
                query_statistics(degrade(p, preset, image_rng(preset.seed, n))) for n, p in day]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", type=Path, default=REPO / "recipes" / "default.yaml")
    settings: ConditioningSettings = load_recipe(
        parser.parse_args().recipe).localization.escalation.conditioning
    print(f"conditioned: median luminance <= {settings.max_luminance} or noise >= "
          f"{settings.min_noise}")
    print(f"{'set':<26}{'n':>4}{'luminance min/med/max':>24}{'noise min/med/max':>23}"
          f"{'conditioned':>13}")
    for label, stats in query_sets():
        luminance = np.array([s.luminance for s in stats])
        noise = np.array([s.noise for s in stats])
        fired = sum(needs_conditioning(s, settings) for s in stats)
        print(f"{label:<26}{len(stats):>4}{_spread(luminance, 0):>24}{_spread(noise, 2):>23}"
              f"{fired:>9} / {len(stats)}", flush=True)


def _spread(values: np.ndarray, digits: int) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in (values.min(), np.median(values), values.max()))


if __name__ == "__main__":
    main()
