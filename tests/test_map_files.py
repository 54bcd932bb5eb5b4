"""A map directory with a missing, cut or damaged file: ``load_map`` raises an
``InputError`` that names the file, never a reader's own exception."""

import json
import shutil
from pathlib import Path

import pytest

from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import MARKER
from rlocs_core.maps.storage import (
    FILES_KEY,
    MANIFEST,
    MAP_FORMAT_VERSION,
    RECIPE_SNAPSHOT,
    load_map,
)


@pytest.fixture(scope="module")
def damaged_map(small_map, tmp_path_factory) -> Path:
    """A copy of the small map, to damage one file at a time (each test restores it)."""
    root = tmp_path_factory.mktemp("damaged") / "map"
    shutil.copytree(small_map, root)
    return root


def map_files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_file() and p.name != MARKER)


@pytest.fixture()
def without_sizes(damaged_map):
    """The map as written before its manifest recorded file sizes: only the readers' own
    checks can tell."""
    manifest = damaged_map / MANIFEST
    original = manifest.read_bytes()
    data = json.loads(original)
    del data[FILES_KEY]
    manifest.write_text(json.dumps(data))
    yield damaged_map
    manifest.write_bytes(original)


def assert_named(root: Path, relative: str, change) -> None:
    """Apply ``change`` to the file's bytes, load the map, restore the file."""
    path = root / relative
    original = path.read_bytes()
    try:
        change(path, original)
        with pytest.raises(InputError) as error:
            load_map(root)
        assert relative in str(error.value) or (
            relative == MANIFEST.as_posix() and "is not an rlocs map" in str(error.value))
    finally:
        path.write_bytes(original)


def delete(path: Path, _original: bytes) -> None:
    path.unlink()


def cut_in_half(path: Path, original: bytes) -> None:
    path.write_bytes(original[: len(original) // 2])


def garbage_of_the_same_size(path: Path, original: bytes) -> None:
    path.write_bytes(bytes((b * 7 + 3) % 256 for b in original))


def test_every_missing_or_cut_file_is_named(damaged_map):
    files = map_files(damaged_map)
    assert len(files) > 30
    for relative in files:
        assert_named(damaged_map, relative, delete)
        assert_named(damaged_map, relative, cut_in_half)
    load_map(damaged_map)


def test_without_recorded_sizes_the_readers_name_the_file(without_sizes):
    for relative in map_files(without_sizes):
        assert_named(without_sizes, relative, delete)
        if relative != RECIPE_SNAPSHOT.as_posix():  # half a YAML file is often valid YAML
            assert_named(without_sizes, relative, cut_in_half)
    load_map(without_sizes)


def test_garbage_in_text_and_archive_files_is_named(without_sizes):
    for relative in map_files(without_sizes):
        if relative.endswith((".txt", ".npz", ".json")):
            assert_named(without_sizes, relative, garbage_of_the_same_size)


@pytest.mark.parametrize("version", [2, 3])
def test_a_map_of_an_older_format_asks_for_a_rebuild(damaged_map, version):
    """Format 3 kept the parts of hybrid features as descriptor columns: its maps, like
    format 2's, are rebuilt, not misread."""
    manifest = damaged_map / MANIFEST
    original = manifest.read_bytes()
    manifest.write_text(json.dumps({**json.loads(original), "format_version": version}))
    try:
        with pytest.raises(InputError, match=f"map format {version} is not "
                           f"{MAP_FORMAT_VERSION}; rebuild the map with this version of rlocs"):
            load_map(damaged_map)
    finally:
        manifest.write_bytes(original)
