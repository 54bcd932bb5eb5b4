"""The shipped recipes: one source (recipes/), found by name from any directory, listed by
`rlocs recipe list`."""

from __future__ import annotations

import yaml

from rlocs_core.cli.main import main
from rlocs_core.config.catalog import SHIPPED_RECIPES_DIR, describe, shipped_recipes
from rlocs_core.registry.recipes import load_recipe

from .conftest import REPO


def test_the_package_reaches_recipes_itself_not_a_copy():
    assert SHIPPED_RECIPES_DIR.resolve() == (REPO / "recipes").resolve()
    assert [p.name for p in shipped_recipes()] == sorted(
        (p.name for p in (REPO / "recipes").glob("*.yaml")), key=lambda n: n[:-5])


def test_recipe_list_names_and_describes_every_shipped_recipe(capsys):
    assert main(["recipe", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert str(SHIPPED_RECIPES_DIR) in lines[0]
    listed = {line.split()[0]: line.split(maxsplit=1)[1] for line in lines[1:]}
    for path in (REPO / "recipes").glob("*.yaml"):
        description = yaml.safe_load(path.read_text())["description"]
        assert listed[path.stem] == description, path.name


def test_a_recipe_without_description_is_described_by_its_top_comment(tmp_path):
    recipe = tmp_path / "r.yaml"
    recipe.write_text("# A recipe of my own: SIFT at night.\n# More words.\nname: r\n")
    assert describe(recipe) == "A recipe of my own: SIFT at night."


def test_shipped_recipes_are_found_by_name_from_anywhere(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["recipe", "check", "default"]) == 0
    assert main(["recipe", "check", "--recipe", "oc-geometric.yaml"]) == 0
    assert capsys.readouterr().out.rstrip().endswith("# oc-geometric.yaml: valid")
    assert main(["recipe", "check", "no-such-recipe"]) == 2
    assert "`rlocs recipe list`" in capsys.readouterr().err


def test_extends_finds_a_shipped_recipe_when_no_file_is_beside(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("extends: default\nname: mine\nlocalization: {retrieval_top_k: 7}\n")
    recipe = load_recipe(mine)
    assert recipe.name == "mine" and recipe.localization.retrieval_top_k == 7
    assert recipe.local_feature == load_recipe(SHIPPED_RECIPES_DIR / "default.yaml").local_feature
