"""Are the poses of two rlocs checkouts bit-identical? The "no behaviour change" check.

``record`` runs one checkout through its public CLI only (``rlocs demo`` on the synthetic
street, ``rlocs run`` on each shared Strecha scene, in a subprocess, with the feature cache
off) and writes every query's pose from ``queries.json`` as exact floats (``float.hex``).
``compare`` reads two such files and prints, per scene, the queries, how many poses are
bit-identical, and the largest camera-centre (m) and rotation (deg) differences; it writes
the comparison as JSON and exits 1 if any pose differs, or with ``--tolerance-mm`` if a
camera centre moved by more than that (for the recipes named by ``--tolerant``, all if none).

The checkout recorded is the one ``rlocs_core`` imports from (PYTHONPATH first, else the
installed one); its own ``recipes/`` and ``../shared/datasets/strecha`` are used, and the old
layout (``rlocs_core/cli.py``) is run as well as the new (``rlocs_core/cli/main.py``):

    cd /work/baseline && PYTHONPATH=$PWD /work/main/.venv/bin/python \\
        /work/main/benchmarks/identical_poses.py record --out /tmp/poses_cda56f7.json
    cd /work/main && PYTHONPATH=$PWD .venv/bin/python benchmarks/identical_poses.py \\
        record --out /tmp/poses_main.json [--recipes default hybrid-r2d2-sift] [--small-demo]
    PYTHONPATH=$PWD .venv/bin/python benchmarks/identical_poses.py compare \\
        /tmp/poses_cda56f7.json /tmp/poses_main.json [--tolerance-mm 1 --tolerant hybrid-r2d2-sift]
        [--json benchmarks/results/identical_poses.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

DEMO_SESSIONS = ("query_day", "query_night")
QUERY_RECORDS = "queries.json"  # rlocs_core.localization.session.QUERY_RECORDS, not imported:
# record mode must not import rlocs internals, whose layout differs between checkouts.

Poses = dict[str, list[dict[str, Any]]]  # "recipe/scene" -> one entry per query


def checkout_root() -> Path:
    """The checkout ``rlocs_core`` is imported from, found without importing it."""
    spec = importlib.util.find_spec("rlocs_core")
    if spec is None or spec.origin is None:
        raise SystemExit("rlocs_core is not importable; set PYTHONPATH to a checkout")
    return Path(spec.origin).resolve().parents[1]


def run_cli(root: Path, arguments: list[str]) -> None:
    """``rlocs ARGUMENTS`` of the checkout at ``root``, as a subprocess of this Python."""
    module = ("rlocs_core.cli.main" if (root / "rlocs_core" / "cli" / "main.py").is_file()
              else "rlocs_core.cli")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(root), *filter(None, [os.environ.get("PYTHONPATH")])])}
    weights = root.parent / "shared" / "weights"
    if "RLOCS_WEIGHTS" not in env and weights.is_dir():  # learned recipes' official weights
        env["RLOCS_WEIGHTS"] = str(weights)
    command = [sys.executable, "-m", module, "--quiet", *arguments]
    print("$", " ".join(command), flush=True)
    completed = subprocess.run(command, cwd=root, env=env, check=False)
    if completed.returncode != 0:
        raise SystemExit(f"rlocs failed (exit {completed.returncode}): {' '.join(arguments)}")


def read_poses(records_file: Path) -> list[dict[str, Any]]:
    """Name, failure and exact pose (hex floats; None where not localized) of each query."""
    return [{"name": record["name"], "failure": record["failure"],
             "qvec_wxyz": _hex(record["qvec_wxyz"]), "tvec": _hex(record["tvec"])}
            for record in json.loads(records_file.read_text())]


def _hex(values: list[float] | None) -> list[str] | None:
    return None if values is None else [float(value).hex() for value in values]


def record_demo(root: Path, recipe_arguments: list[str], work: Path, small: bool) -> Poses:
    """``rlocs demo``: the synthetic street's day and night queries."""
    run_cli(root, ["demo", "--recipe", *recipe_arguments, "--out", str(work), "--no-cache",
                   *(["--small"] if small else [])])
    results = work / "results"
    return {f"demo-{session}": read_poses(results / session / "localization" / QUERY_RECORDS)
            for session in DEMO_SESSIONS}


def record_strecha(root: Path, recipe_arguments: list[str], scene: Path,
                   work: Path) -> list[dict[str, Any]]:
    """``rlocs run`` on one Strecha scene: map its mapping session, localize its queries."""
    run_cli(root, ["run", "--recipe", *recipe_arguments, "--mapping", str(scene / "mapping"),
                   "--query", str(scene / "query"),
                   "--ground-truth", str(scene / "ground_truth" / "trajectories.txt"),
                   "--out", str(work), "--no-cache"])
    return read_poses(work / "localization" / QUERY_RECORDS)


def strecha_scenes(strecha: Path) -> list[Path]:
    if not strecha.is_dir():
        print(f"skipping the Strecha scenes: {strecha} is absent (link ../shared beside the "
              "checkout, or give --strecha)", flush=True)
        return []
    return sorted(path for path in strecha.iterdir() if (path / "mapping").is_dir())


def record_recipe(root: Path, name: str, args: argparse.Namespace, work: Path) -> Poses:
    """Every scene with one recipe, keyed ``recipe/scene``."""
    # What follows `--recipe` on the command line: the checkout's own recipe file, then the
    # --set overrides.
    recipe = [str(root / "recipes" / f"{name}.yaml"),
              *(argument for value in args.overrides for argument in ("--set", value))]
    poses = record_demo(root, recipe, work / "demo", args.small_demo)
    for scene in strecha_scenes(args.strecha or root.parent / "shared/datasets/strecha"):
        poses[scene.name] = record_strecha(root, recipe, scene, work / scene.name)
    return {f"{name}/{scene}": entries for scene, entries in poses.items()}


def git_state(root: Path) -> dict[str, Any]:
    """The commit recorded, and whether the work tree had changes beside it."""
    def git(*arguments: str) -> str:
        return subprocess.run(["git", "-C", str(root), *arguments], capture_output=True,
                              text=True, check=False).stdout.strip()
    return {"commit": git("rev-parse", "HEAD") or None,
            "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}


def command_record(args: argparse.Namespace) -> None:
    root = checkout_root()
    print(f"recording {root}", flush=True)
    poses: Poses = {}
    with tempfile.TemporaryDirectory(prefix="rlocs-poses-") as work:
        for name in args.recipes:
            poses |= record_recipe(root, name, args, Path(work) / name)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    # Strict JSON (no NaN or infinity); this script imports no rlocs of its own: it records
    # checkouts of any version.
    args.out.write_text(json.dumps({
        "checkout": str(root), **git_state(root), "recipes": args.recipes,
        "overrides": args.overrides, "small_demo": args.small_demo, "poses": poses},
        indent=1, allow_nan=False))
    print(f"written {args.out}: {sum(map(len, poses.values()))} queries in "
          f"{len(poses)} scenes")


def entry_pose(entry: dict[str, Any]) -> Any:
    """The entry's ``rlocs_core.geometry.Pose``, or None where the query was not localized."""
    from rlocs_core.geometry import Pose  # here: record mode imports no rlocs module

    if entry["qvec_wxyz"] is None:
        return None
    return Pose.from_quaternion(np.array([float.fromhex(v) for v in entry["qvec_wxyz"]]),
                                np.array([float.fromhex(v) for v in entry["tvec"]]))


def pose_difference(a: dict[str, Any], b: dict[str, Any]) -> tuple[float, float]:
    """Camera-centre (m) and rotation (deg) difference; inf where only one is localized."""
    from bench_common import pose_errors

    pose_a, pose_b = entry_pose(a), entry_pose(b)
    if pose_a is None and pose_b is None:
        return 0.0, 0.0
    return pose_errors(pose_a, pose_b) if pose_b is not None else pose_errors(pose_b, pose_a)


def compare_scene(before: list[dict[str, Any]], after: list[dict[str, Any]],
                  tolerance_m: float | None) -> dict[str, Any]:
    """One scene's queries, matched by name: identical, within tolerance, largest change."""
    by_name = {entry["name"]: entry for entry in after}
    missing = sorted({e["name"] for e in before} ^ by_name.keys())
    pairs = [(entry, by_name[entry["name"]]) for entry in before if entry["name"] in by_name]
    same = [a == b for a, b in pairs]  # hex floats: equal strings are equal bits
    identical = sum(same)
    # Identical poses differ by 0 exactly, not by arccos's rounding near 1 (~1e-6 deg).
    differences = [(0.0, 0.0) if equal else pose_difference(a, b)
                   for equal, (a, b) in zip(same, pairs, strict=True)]
    position = max((d[0] for d in differences), default=0.0)
    passed = not missing and (identical == len(pairs) if tolerance_m is None
                              else all(d[0] <= tolerance_m for d in differences))
    return {"queries": len(pairs) + len(missing), "identical": identical,
            "missing": missing, "tolerance_mm": None if tolerance_m is None
            else tolerance_m * 1000.0, "passed": passed,
            "max_position_difference_m": _finite(position),
            "max_rotation_difference_deg": _finite(max((d[1] for d in differences),
                                                       default=0.0))}


def _finite(value: float) -> float | None:
    """None for inf (a query localized on one side only): JSON holds no infinity."""
    return value if value != float("inf") else None


def print_comparison(rows: dict[str, dict[str, Any]]) -> None:
    width = max(24, *map(len, rows)) if rows else 24
    print(f"{'scene':<{width}}{'queries':>9}{'identical':>11}{'max pos (m)':>14}"
          f"{'max rot (deg)':>15}  verdict")
    for scene, row in rows.items():
        position, rotation = (row["max_position_difference_m"],
                              row["max_rotation_difference_deg"])
        verdict = "ok" if row["passed"] else "DIFFERS"
        if row["missing"]:
            verdict += f" (missing on one side: {', '.join(row['missing'])})"
        print(f"{scene:<{width}}{row['queries']:>9}{row['identical']:>11}"
              f"{_number(position, 14)}{_number(rotation, 15)}  {verdict}")


def _number(value: float | None, width: int) -> str:
    return f"{'inf':>{width}}" if value is None else f"{value:>{width}.3e}"


def command_compare(args: argparse.Namespace) -> int:
    from bench_common import write_results

    before, after = (json.loads(path.read_text()) for path in (args.before, args.after))
    scenes = list(dict.fromkeys([*before["poses"], *after["poses"]]))
    rows = {scene: compare_scene(before["poses"].get(scene, []), after["poses"].get(scene, []),
                                 _tolerance_m(scene, args))
            for scene in scenes}
    print(f"before: {before['checkout']} {before['commit']}{' (dirty)' * before['dirty']}")
    print(f"after:  {after['checkout']} {after['commit']}{' (dirty)' * after['dirty']}")
    print_comparison(rows)
    write_results(args.json, {"before": {k: before[k] for k in ("checkout", "commit", "dirty")},
                              "after": {k: after[k] for k in ("checkout", "commit", "dirty")},
                              "scenes": rows})
    passed = all(row["passed"] for row in rows.values())
    print("every pose identical" if passed and args.tolerance_mm is None
          else "every pose within tolerance" if passed else "poses differ")
    return 0 if passed else 1


def _tolerance_m(scene: str, args: argparse.Namespace) -> float | None:
    """``--tolerance-mm`` in metres where it applies to ``scene``'s recipe, else None."""
    recipe = scene.split("/", 1)[0]
    if args.tolerance_mm is None or (args.tolerant and recipe not in args.tolerant):
        return None
    return args.tolerance_mm / 1000.0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    modes = parser.add_subparsers(dest="mode", required=True)
    record = modes.add_parser("record", help="run a checkout, write its poses")
    record.add_argument("--out", type=Path, required=True, help="JSON file to write")
    record.add_argument("--recipes", nargs="+", default=["default"],
                        help="shipped recipe names (default: default)")
    record.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a recipe override, given to every run "
                        "(e.g. R2D2's faster checkpoint for hybrid-r2d2-sift on a CPU)")
    record.add_argument("--strecha", type=Path, default=None,
                        help="the Strecha scenes (default: CHECKOUT/../shared/datasets/strecha)")
    record.add_argument("--small-demo", action="store_true", help="`rlocs demo --small`")
    compare = modes.add_parser("compare", help="compare two recorded files")
    compare.add_argument("before", type=Path)
    compare.add_argument("after", type=Path)
    compare.add_argument("--tolerance-mm", type=float, default=None,
                         help="pass where camera centres moved by at most this")
    compare.add_argument("--tolerant", nargs="+", default=[], metavar="RECIPE",
                         help="the recipes --tolerance-mm applies to (default: all)")
    compare.add_argument("--json", type=Path, default=Path(__file__).resolve().parent
                         / "results" / "identical_poses.json")
    return parser


def main() -> int:
    args = build_parser().parse_args()
    if args.mode == "record":
        command_record(args)
        return 0
    return command_compare(args)


if __name__ == "__main__":
    sys.exit(main())
