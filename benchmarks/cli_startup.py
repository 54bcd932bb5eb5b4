"""CLI start-up: the median wall time of `rlocs --help`, `rlocs plugins` and `rlocs recipe
check default`, each run in a fresh process, and whether it imported torch or scikit-learn.

Each command runs ``--repeats`` times as ``python -m rlocs_core.cli.main ...`` (what the
``rlocs`` script runs); a bare ``python -c pass`` gives the interpreter's own start-up for
comparison. One more run per command, untimed, reports which heavy packages it imported
and leaves the bytecode cached, as an installed rlocs has it (PYTHONDONTWRITEBYTECODE is
cleared for the children).

    .venv/bin/python benchmarks/cli_startup.py [--repeats 7] [--repo DIR]

``--repo`` times another source tree (e.g. a checkout before a change) with this script.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench_common import REPO, write_results

RESULTS = Path(__file__).resolve().parent / "results" / "cli_startup.json"
COMMANDS = {
    "rlocs --help": ["--help"],
    "rlocs plugins": ["plugins"],
    "rlocs recipe check default": ["recipe", "check", "default"],
}
HEAVY = ("torch", "sklearn", "kornia", "torchvision", "cv2", "pycolmap", "faiss")
# Runs one command in-process, then names the heavy packages it imported (on stderr's last
# line, so the command's own output cannot be mistaken for it).
_REPORT = """
import json, sys
from rlocs_core.cli.main import main
try:
    main({args!r})
except SystemExit:
    pass
print("imported:", json.dumps([m for m in {heavy!r} if m in sys.modules]), file=sys.stderr)
"""


def _environment(repo: Path) -> dict[str, str]:
    """This environment with ``repo`` first on the module path, bytecode written."""
    environment = {key: value for key, value in os.environ.items()
                   if key != "PYTHONDONTWRITEBYTECODE"}
    return {**environment, "PYTHONPATH": os.pathsep.join(
        [str(repo), *filter(None, [os.environ.get("PYTHONPATH")])])}


def wall_seconds(argv: list[str], repeats: int, repo: Path) -> list[float]:
    """Wall seconds of ``repeats`` fresh runs of ``python argv``; each must succeed."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, *argv], cwd=repo, env=_environment(repo),
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - start)
    return times


def imported(args: list[str], repo: Path) -> list[str]:
    """The heavy packages a fresh process running ``rlocs args`` has imported."""
    done = subprocess.run([sys.executable, "-c", _REPORT.format(args=args, heavy=HEAVY)],
                          cwd=repo, env=_environment(repo), capture_output=True, text=True,
                          check=True)
    last = done.stderr.strip().splitlines()[-1]
    return json.loads(last.removeprefix("imported: "))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--repo", type=Path, default=REPO, help="source tree to time")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args()
    repo = args.repo.resolve()
    rows = [{"command": "python -c pass", "imported": [],
             "seconds": wall_seconds(["-c", "pass"], args.repeats, repo)}]
    for label, argv in COMMANDS.items():
        rows.append({"command": label, "imported": imported(argv, repo),
                     "seconds": wall_seconds(["-m", "rlocs_core.cli.main", *argv],
                                             args.repeats, repo)})
    print(f"{'command':<28} {'median s':>9} {'min s':>7} {'max s':>7}  imported")
    for row in rows:
        row["median_seconds"] = statistics.median(row["seconds"])
        print(f"{row['command']:<28} {row['median_seconds']:>9.3f} {min(row['seconds']):>7.3f} "
              f"{max(row['seconds']):>7.3f}  {', '.join(row['imported']) or '-'}")
    write_results(args.json, {"repo": str(repo), "repeats": args.repeats,
                              "python": sys.version.split()[0], "rows": rows})


if __name__ == "__main__":
    main()
