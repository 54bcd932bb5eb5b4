"""rlocs installs from its wheel: built from a copy of the sources, installed into a fresh
virtual environment, and run from outside the checkout, it finds every shipped recipe, table
spec and segmenter config by name and localizes the small synthetic street's day queries
(its entry points find the built-in plugins; the map is the session's ``small_map``, built by
the checkout's rlocs of the same sources: mapping from the wheel is the same code, and
``make demo`` runs it from the checkout).

What comes from the wheel is rlocs itself: code, recipes, entry points and the `rlocs`
script (the test checks that ``rlocs_core`` is imported from the new environment and that
the checkout is not on its path). The dependencies (torch, pycolmap, ... about 1.5 GB) are
the dev environment's, reached through a ``.pth`` path entry: installing them again from
the disk takes minutes and tests pip, not rlocs. A path entry does not run the dev
environment's own ``.pth`` files, so the editable install there stays invisible.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from .conftest import REPO

# Run by the wheel's Python from outside the checkout: every shipped file, found by name and
# loaded as the commands load it; prints the names found, by kind.
RESOLVE_SHIPPED = """
import json
from pathlib import Path
from rlocs_core.ablation.command import resolve_spec_path
from rlocs_core.ablation.spec import load_spec
from rlocs_core.config.catalog import resolve_recipe_path, shipped_recipes
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.segmentation.training import load_training_config, resolve_config_path

import sys, rlocs_core
found = {kind: [p.stem for p in shipped_recipes(kind)] for kind in ("", "tables", "segmentation")}
for name in found[""]:
    load_recipe(resolve_recipe_path(Path(name)))
for name in found["tables"]:
    for row in load_spec(resolve_spec_path(Path(name))).rows:
        assert resolve_recipe_path(Path(row.recipe)).is_file(), (name, row.recipe)
for name in found["segmentation"]:
    load_training_config(resolve_config_path(Path(name)))
print(json.dumps({"module": rlocs_core.__file__, "path": sys.path, "found": found}))
"""
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "recipes", "rlocs_core", "rlocs_plugins")
TIMEOUT_S = 600


def without_pythonpath() -> dict[str, str]:
    """The environment less PYTHONPATH: with the checkout on it, pip takes the checkout's
    rlocs for an installed one of the wheel's version and installs nothing."""
    return {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}


def run(command: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT_S,
                          env=without_pythonpath() if env is None else env)
    assert done.returncode == 0, f"{command}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def build_wheel(tmp_path: Path) -> Path:
    """The wheel of a copy of the sources (a build in the checkout would write build/ there)."""
    source = tmp_path / "source"
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, source / name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
        else:
            source.mkdir(exist_ok=True)
            shutil.copy2(REPO / name, source / name)
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
         "-w", str(tmp_path / "dist"), str(source)], tmp_path)
    (wheel,) = (tmp_path / "dist").glob("rlocs-*.whl")
    return wheel


def fresh_environment(tmp_path: Path, wheel: Path) -> Path:
    """A new virtual environment with the wheel installed; its ``bin`` directory."""
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    python = venv / "bin" / "python"
    purelib = Path(run([str(python), "-c", "import sysconfig; print(sysconfig.get_path("
                        "'purelib'))"], tmp_path).strip())
    (purelib / "dev-dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
         "--no-deps", "--no-index", str(wheel)], tmp_path)
    return venv / "bin"


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path, small_scene, small_map):
    wheel = build_wheel(tmp_path)
    bin_dir = fresh_environment(tmp_path, wheel)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = without_pythonpath()
    env["RLOCS_CACHE"] = str(tmp_path / "cache")

    shipped = json.loads(run([str(bin_dir / "python"), "-c", RESOLVE_SHIPPED], elsewhere, env))
    assert shipped["module"].startswith(str(tmp_path / "venv")), shipped["module"]
    assert str(REPO) not in shipped["path"], shipped["path"]
    for kind, names in shipped["found"].items():
        assert names == sorted(p.stem for p in (REPO / "recipes" / kind).glob("*.yaml")), kind

    listing = run([str(bin_dir / "rlocs"), "recipe", "list"], elsewhere, env)
    recipes = sorted(p.stem for p in (REPO / "recipes").glob("*.yaml"))
    assert [line.split()[0] for line in listing.splitlines()[1:]] == recipes
    assert str(tmp_path / "venv") in listing.splitlines()[0]
    assert "default  " in listing and "Offline RLOCS" in listing
    table_help = run([str(bin_dir / "rlocs"), "ablate", "table5", "--help"], elsewhere, env)
    assert ", ".join(shipped["found"]["tables"]) in " ".join(table_help.split()), table_help

    run([str(bin_dir / "rlocs"), "--quiet", "localize", "default", "--map", str(small_map),
         "--query", str(small_scene / "query_day"), "--out", "day"], elsewhere, env)
    records = json.loads((elsewhere / "day" / "queries.json").read_text())
    assert records and all(record["localized"] for record in records), records
