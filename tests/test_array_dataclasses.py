"""Dataclasses that hold arrays (or objects that do) compare by identity: the generated
``==`` compares fields as tuples, and an array field makes it raise ("truth value of an
array is ambiguous") or, for one-element arrays, answer by value by accident."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARRAY = re.compile(r"\b(np\.ndarray|torch\.Tensor)\b")


def _dataclasses() -> dict[str, tuple[str, ast.expr, str]]:
    """Every dataclass of rlocs_core, rlocs_plugins and benchmarks: qualified name ->
    (class name, its decorator, the source of its field annotations)."""
    found = {}
    for path in sorted([*ROOT.glob("rlocs_core/**/*.py"), *ROOT.glob("rlocs_plugins/*.py"),
                        *ROOT.glob("benchmarks/*.py")]):
        source = path.read_text()
        for node in ast.walk(ast.parse(source, str(path))):
            if not isinstance(node, ast.ClassDef):
                continue
            for decorator in node.decorator_list:
                target = decorator.func if isinstance(decorator, ast.Call) else decorator
                if isinstance(target, ast.Name) and target.id == "dataclass":
                    fields = " ".join(ast.get_source_segment(source, item.annotation)
                                      for item in node.body if isinstance(item, ast.AnnAssign))
                    found[f"{path.relative_to(ROOT)}:{node.name}"] = (node.name, decorator,
                                                                     fields)
    return found


def _array_holders(classes: dict[str, tuple[str, ast.expr, str]]) -> set[str]:
    """Those with an array field, or a field of another such class (by name)."""
    holders = {key for key, (_, _, fields) in classes.items() if ARRAY.search(fields)}
    while True:
        names = "|".join(re.escape(classes[key][0]) for key in holders)
        more = {key for key, (_, _, fields) in classes.items()
                if key not in holders and re.search(rf"\b({names})\b", fields)}
        if not more:
            return holders
        holders |= more


def _eq_false(decorator: ast.expr) -> bool:
    return isinstance(decorator, ast.Call) and any(
        keyword.arg == "eq" and isinstance(keyword.value, ast.Constant)
        and keyword.value.value is False for keyword in decorator.keywords)


def test_every_dataclass_holding_arrays_compares_by_identity():
    classes = _dataclasses()
    holders = _array_holders(classes)
    assert {"rlocs_core/geometry.py:Pose", "rlocs_core/features.py:Features",
            "rlocs_core/localization/records.py:QueryResult"} <= holders
    assert sorted(key for key in holders if not _eq_false(classes[key][1])) == []
