"""The paper's Table 2 configs of BiSeNetV2: milliseconds per 1024x512 image, parameters,
FLOPs, and mIoU where a trained checkpoint is given.

Each config of recipes/segmentation/ is built with random weights (no trained ones exist
here) and timed on a 1024x512 input after warm-up runs; the booster heads, which inference
does not run, are left out of the parameter count. ``--checkpoint NAME=FILE`` adds the mIoU
of a checkpoint written by `rlocs train segmenter` on the images of ``--data``.

    .venv/bin/python benchmarks/segmentation_table2.py [--configs bisenetv2-full ...]
        [--repeats 5] [--threads 2] [--device auto] [--data DIR --checkpoint NAME=FILE ...]
        [--json benchmarks/results/segmentation_table2.json]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from bench_common import write_results
from torch.utils.flop_counter import FlopCounterMode

from rlocs_core.segmentation.bisenetv2.checkpoint import load_network
from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2
from rlocs_core.segmentation.datasets import find_samples
from rlocs_core.segmentation.metrics import mean_iou
from rlocs_core.segmentation.training import CONFIGS_DIR, confusion_on, load_training_config

CONFIGS = ["bisenetv2-baseline", "bisenetv2-aspp", "bisenetv2-aspp-dcn",
           "bisenetv2-aspp-dcn-espcn", "bisenetv2-full"]
SIZE = (512, 1024)


def inference_parameters(network: BiSeNetV2) -> int:
    return sum(p.numel() for name, p in network.named_parameters()
               if not name.startswith("boosters."))


@torch.inference_mode()
def milliseconds(network: BiSeNetV2, device: torch.device, repeats: int) -> list[float]:
    image = torch.randn(1, 3, *SIZE, device=device)
    for _ in range(2):  # warm-up: allocator, cuDNN algorithm choice
        network(image)
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        network(image)
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(1000 * (time.perf_counter() - start))
    return times


def _deform_conv_flops(input_shape, weight_shape, *args, out_shape=None, **kwargs) -> int:
    # Counted like a plain conv of the same shapes (2 per multiply-add); the bilinear
    # sampling at the offsets is left out. torch's counter does not know torchvision's op.
    batch, out_channels, height, width = out_shape
    _, in_per_group, kernel_h, kernel_w = weight_shape
    return 2 * batch * out_channels * height * width * in_per_group * kernel_h * kernel_w


@torch.inference_mode()
def gflops(network: BiSeNetV2, device: torch.device) -> float:
    """FLOPs (2 per multiply-add) of one 1024x512 forward pass, in billions."""
    mapping = {torch.ops.torchvision.deform_conv2d: _deform_conv_flops}
    with FlopCounterMode(display=False, custom_mapping=mapping) as counter:
        network(torch.zeros(1, 3, *SIZE, device=device))
    return counter.get_total_flops() / 1e9


def row(name: str, device: torch.device, repeats: int) -> dict[str, object]:
    config = load_training_config(CONFIGS_DIR / f"{name}.yaml").network
    torch.manual_seed(0)
    network = BiSeNetV2(config).to(device).eval()
    times = milliseconds(network, device, repeats)
    return {"config": name, "aspp": config.aspp, "dcn": config.dcn, "espcn": config.espcn,
            "issa": config.issa, "parameters": inference_parameters(network),
            "gflops": gflops(network, device),
            "ms_median": statistics.median(times), "ms_all": times}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=CONFIGS)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--data", type=Path, default=None, help="images for --checkpoint mIoU")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="NAME=FILE")
    parser.add_argument("--json", type=Path, default=Path(__file__).parent / "results"
                        / "segmentation_table2.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available()
                          else "cpu" if args.device == "auto" else args.device)
    rows = [row(name, device, args.repeats) for name in args.configs]
    print(f"{'config':26s} ASPP DCN ESPCN ISA  params  GFLOPs  ms/1024x512 ({device})")
    for r in rows:
        marks = " ".join("x" if r[k] else "-" for k in ("aspp", "dcn", "espcn", "issa"))
        print(f"{r['config']:26s} {marks:12s} {r['parameters'] / 1e6:5.2f}M "
              f"{r['gflops']:7.1f} {r['ms_median']:9.1f}")
    trained = []
    for spec in args.checkpoint:
        name, _, path = spec.partition("=")
        network, data = load_network(Path(path), device)
        miou = mean_iou(confusion_on(network, find_samples(args.data, "val")))
        trained.append({"name": name, "checkpoint": path, "miou": miou,
                        "iterations": data.get("training", {}).get("iteration")})
        print(f"{name}: mIoU {100 * miou:.1f} on {args.data}")
    write_results(args.json, {"device": str(device), "torch_threads": torch.get_num_threads(),
                              "gpu": torch.cuda.get_device_name() if device.type == "cuda"
                              else None, "input": f"{SIZE[1]}x{SIZE[0]}", "rows": rows,
                              "trained": trained})


if __name__ == "__main__":
    main()
