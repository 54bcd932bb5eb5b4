"""Write a night-like copy of a kapture query session (see rlocs_core/datasets/night.py).

    .venv/bin/python benchmarks/make_night_queries.py QUERY_DIR OUT_DIR [--seed 0]

The records keep their names and keys, so the day session's ground truth applies unchanged.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rlocs_core.datasets import NightSettings, make_night_session
from rlocs_core.errors import RlocsError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("query_dir", type=Path, help="kapture query session to degrade")
    parser.add_argument("out_dir", type=Path, help="where to write the night session")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    args = parser.parse_args()
    start = time.perf_counter()
    try:
        out = make_night_session(args.query_dir, args.out_dir, NightSettings(seed=args.seed))
    except RlocsError as error:
        parser.exit(1, f"error: {error}\n")
    print(f"wrote {out} in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
