"""`rlocs evaluate retrieval`: revisited Oxford / Paris mAP of rankings, as Table 1.

One row per run (``--label``), per dataset the Medium and Hard mAP of the paper's Table 1
plus Easy; then mP@k per dataset and protocol. ``--out DIR`` writes
``retrieval_evaluation.json`` and ``retrieval_evaluation.csv``.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import write_json, write_text
from rlocs_core.retrieval.revisited import (
    KAPPAS,
    ProtocolResult,
    evaluate_revisited,
    read_ground_truth,
    read_ranks,
)

JSON_FILE = "retrieval_evaluation.json"
CSV_FILE = "retrieval_evaluation.csv"
TABLE_PROTOCOLS = ("medium", "hard", "easy")  # Table 1's columns first


def command_evaluate_retrieval(args: Any) -> None:
    """Evaluate each ``--ranks`` file against the ``--gnd`` file given with it."""
    if len(args.gnd) != len(args.ranks):
        raise InputError(f"give one --ranks per --gnd (got {len(args.gnd)} --gnd and "
                         f"{len(args.ranks)} --ranks), in the same order")
    datasets: dict[str, dict[str, Any]] = {}
    for gnd_path, ranks_path in zip(args.gnd, args.ranks, strict=True):
        ground_truth = read_ground_truth(gnd_path)
        name = _unique(ground_truth.name or Path(gnd_path).stem, datasets)
        results = evaluate_revisited(read_ranks(ranks_path, ground_truth), ground_truth)
        datasets[name] = {"ground_truth": str(Path(gnd_path).resolve()),
                          "ranks": str(Path(ranks_path).resolve()), "protocols": results}
    label = args.label or Path(args.ranks[0]).stem
    print(format_map_table(label, datasets))
    print()
    print(format_precision_table(datasets))
    if args.out is not None:
        write_evaluation_files(Path(args.out), label, datasets)


def _unique(name: str, taken: dict[str, Any]) -> str:
    candidate, number = name, 2
    while candidate in taken:
        candidate, number = f"{name}-{number}", number + 1
    return candidate


def format_map_table(label: str, datasets: dict[str, dict[str, Any]]) -> str:
    """mAP (%) in Table 1's shape: per dataset Medium, Hard, then Easy."""
    width = max(8, len(label))
    group = 8 * len(TABLE_PROTOCOLS)
    top = f"{'mAP (%)':<{width}}" + "".join(f"  {name:^{group}}" for name in datasets)
    middle = f"{'':<{width}}" + "".join(
        "  " + "".join(f"{p.capitalize():>8}" for p in TABLE_PROTOCOLS) for _ in datasets)
    row = f"{label:<{width}}" + "".join(
        "  " + "".join(f"{_cell(d['protocols'][p].mean_ap):>8}" for p in TABLE_PROTOCOLS)
        for d in datasets.values())
    return "\n".join([top, middle, row])


def format_precision_table(datasets: dict[str, dict[str, Any]]) -> str:
    """mP@k (%) per dataset and protocol."""
    width = max(16, *(len(name) + 8 for name in datasets))
    lines = [f"{'mP@k (%)':<{width}}" + "".join(f"{f'mP@{k}':>8}" for k in KAPPAS)]
    for name, dataset in datasets.items():
        for protocol in TABLE_PROTOCOLS:
            result: ProtocolResult = dataset["protocols"][protocol]
            lines.append(f"{f'{name} {protocol.capitalize()}':<{width}}" + "".join(
                f"{_cell(result.mean_precision[k]):>8}" for k in KAPPAS))
    return "\n".join(lines)


def _cell(value: float) -> str:
    return "-" if value != value else f"{100 * value:.2f}"  # NaN: no query had positives


def write_evaluation_files(out: Path, label: str, datasets: dict[str, dict[str, Any]]) -> None:
    """JSON with every figure (percent) and per-query AP; CSV with one row per protocol."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {out}: cannot create the directory ({error.strerror})") from None
    payload = {
        "label": label,
        "protocol": "revisited Oxford/Paris (Radenovic et al. 2018), revisitop compute_map",
        "kappas": list(KAPPAS),
        "datasets": {name: {"ground_truth": d["ground_truth"], "ranks": d["ranks"],
                            **{p: r.to_json() for p, r in d["protocols"].items()}}
                     for name, d in datasets.items()},
        "versions": {"rlocs": __version__},
    }
    write_json(out / JSON_FILE, payload)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["label", "dataset", "protocol", "mAP", *(f"mP@{k}" for k in KAPPAS),
                     "num_queries_evaluated"])
    for name, dataset in payload["datasets"].items():
        for protocol in TABLE_PROTOCOLS:
            figures = dataset[protocol]
            writer.writerow([label, name, protocol, figures["mAP"],
                             *(figures[f"mP@{k}"] for k in KAPPAS),
                             figures["num_queries_evaluated"]])
    write_text(out / CSV_FILE, buffer.getvalue())
