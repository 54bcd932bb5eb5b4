"""The work an ablation shares between cells, content-addressed so that nothing is done twice:
maps, night-like query sessions and localization runs, each in a directory named by the
digest of its inputs. Every one is written atomically, so a directory that exists is whole.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlocs_core.ablation.data import session_identity
from rlocs_core.ablation.plan import localization_part, mapping_key
from rlocs_core.config.recipe import Recipe
from rlocs_core.datasets.night import NIGHT_PRESETS, make_night_session
from rlocs_core.execution.outputs import write_json
from rlocs_core.localization.session import localize_session
from rlocs_core.mapping import build_map
from rlocs_core.registry.digests import json_digest
from rlocs_core.registry.discovery import Registry

KEY_LENGTH = 24


@dataclass
class Counters:
    """What was computed and what was found done, for the journal and the tests."""

    maps_built: int = 0
    maps_reused: int = 0
    runs_done: int = 0
    runs_reused: int = 0


@dataclass
class Workspace:
    """``root`` holds maps/, night/ and runs/; ``feature_cache`` the feature cache (or None)."""

    root: Path
    feature_cache: Path | None
    registry: Registry
    show_progress: bool = True
    counters: Counters = field(default_factory=Counters)
    _identities: dict[Path, str] = field(default_factory=dict)
    _failed_maps: dict[str, Exception] = field(default_factory=dict)

    def identity(self, session: Path) -> str:
        """The session's digest (``session_identity``), computed once per run."""
        session = Path(session)
        if session not in self._identities:
            self._identities[session] = session_identity(session)
        return self._identities[session]

    def map_key(self, recipe: Recipe, mapping_dir: Path) -> str:
        return mapping_key(recipe, self.registry, self.identity(mapping_dir))[:KEY_LENGTH]

    def map_for(self, recipe: Recipe, mapping_dir: Path) -> Path:
        """The map of ``mapping_dir`` built by ``recipe``'s mapping part, built if absent.
        A map that failed to build fails again at once for every cell that needs it."""
        key = self.map_key(recipe, mapping_dir)
        target = self.root / "maps" / key
        if key in self._failed_maps:
            raise self._failed_maps[key]
        if (target / "rlocs" / "manifest.json").is_file():
            self.counters.maps_reused += 1
            return target
        try:
            build_map(recipe, mapping_dir, target, self.feature_cache, self.registry,
                      show_progress=self.show_progress)
        except Exception as error:
            self._failed_maps[key] = error
            raise
        self.counters.maps_built += 1
        return target

    def query_identity(self, query_dir: Path, night: str | None) -> str:
        base = self.identity(query_dir)
        if night is None:
            return base
        return json_digest({"session": base, "night": NIGHT_PRESETS[night].model_dump()})

    def query_session(self, query_dir: Path, night: str | None) -> Path:
        """``query_dir``, or its night-like version at preset ``night`` (made once)."""
        if night is None:
            return query_dir
        target = self.root / "night" / self.query_identity(query_dir, night)[:KEY_LENGTH]
        if not (target / "sensors" / "records_camera.txt").is_file():
            make_night_session(query_dir, target, NIGHT_PRESETS[night])
        return target

    def run_key(self, recipe: Recipe, map_key: str, query_identity: str) -> str:
        return json_digest({"map": map_key, "query": query_identity,
                            "localization": localization_part(recipe, self.registry)}
                           )[:KEY_LENGTH]

    def localize(self, recipe: Recipe, map_dir: Path, query_dir: Path, key: str) -> Path:
        """The results directory of ``rlocs localize`` for this recipe, map and queries."""
        target = self.root / "runs" / key
        if (target / "localization.json").is_file():
            self.counters.runs_reused += 1
            return target
        localize_session(recipe, map_dir, query_dir, target, self.registry,
                         show_progress=self.show_progress, feature_cache=self.feature_cache)
        self.counters.runs_done += 1
        return target

    def cached(self, kind: str, key: str, compute: Callable[[], dict[str, Any]]
               ) -> dict[str, Any]:
        """``compute()``'s JSON result, stored once under ``root/kind/key.json``."""
        target = self.root / kind / f"{key[:KEY_LENGTH]}.json"
        if target.is_file():
            self.counters.runs_reused += 1
            return json.loads(target.read_text())
        result = compute()
        target.parent.mkdir(parents=True, exist_ok=True)
        write_json(target, result)
        self.counters.runs_done += 1
        return result
