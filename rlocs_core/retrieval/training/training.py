"""The ArcFace training loop of ResNet-GeM, with checkpoints and exact resume.

Every random choice is a function of the seed and the position in the sample stream: the
batch at iteration t holds stream positions t*B ... t*B + B - 1, position p is sample
``permutation(seed, epoch = p // N)[p % N]`` augmented with ``default_rng((seed, p))``. So a
run killed after its last checkpoint and started again continues with the batches it would
have drawn, and the learning rate (cosine decay over ``iterations``) is a function of t.

``OUT/training_state.pt`` (network, ArcFace head, optimizer, iteration, losses) is replaced
atomically every ``checkpoint_every`` iterations; ``OUT/resnet_gem.pt`` (what the
``resnet_gem`` plugin loads) and ``OUT/training.json`` are written when training ends.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torchvision
from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import (
    OutputKind,
    check_output_directory,
    write_json,
    write_marker,
)
from rlocs_core.registry.devices import choose_device
from rlocs_core.registry.weights import load_checkpoint
from rlocs_core.retrieval.training.data import Augmentation, ImageStore, TrainingSet, batch_tensor
from rlocs_core.retrieval.training.losses import ArcFaceHead
from rlocs_core.retrieval.training.network import (
    NetworkConfig,
    ResNetGeM,
    atomic_torch_save,
    save_network,
)

STATE_FILE = "training_state.pt"
WEIGHTS_FILE = "resnet_gem.pt"
REPORT_FILE = "training.json"
#: sets up to this size are held in memory, downscaled, instead of re-read every batch
KEEP_IN_MEMORY_MAX = 1000
#: images for the same/other-landmark similarity figure in training.json
SEPARATION_SAMPLES = 400


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that defines a run; all but ``iterations``, ``device`` and
    ``checkpoint_every`` must match for a run to resume."""

    depth: int = 50
    dim: int = 512
    gem_p: float = 3.0
    learn_p: bool = False
    scale: float = 30.0
    margin: float = 0.15
    iterations: int = 1000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    image_size: int = 224
    seed: int = 0
    device: str = "auto"
    checkpoint_every: int = 50

    def network_config(self) -> NetworkConfig:
        return NetworkConfig(self.depth, self.dim, self.gem_p, self.learn_p)

    def identity(self) -> dict[str, Any]:
        """The fields a resumed run must share with the saved one."""
        mutable = ("iterations", "device", "checkpoint_every")
        return {k: v for k, v in asdict(self).items() if k not in mutable}


@dataclass
class Run:
    """The live objects of a training run."""

    network: ResNetGeM
    head: ArcFaceHead
    optimizer: torch.optim.Optimizer
    iteration: int
    losses: list[float]


def iterations_for_epochs(epochs: float, num_samples: int, batch_size: int) -> int:
    """Iterations that show every sample ``epochs`` times."""
    return max(1, math.ceil(epochs * num_samples / batch_size))


def train(config: TrainingConfig, data: TrainingSet, out_dir: Path,
          show_progress: bool = True) -> dict[str, Any]:
    """Train (or resume) into ``out_dir``; returns what ``training.json`` records."""
    out_dir = _prepare_output(out_dir)
    device = choose_device(config.device)
    torch.manual_seed(config.seed)
    run = _new_run(config, len(data.landmarks))
    _resume(run, config, data, out_dir / STATE_FILE)
    run.network.to(device)
    run.head.to(device)
    _move_optimizer_state(run.optimizer, device)
    store = ImageStore(data.paths, 2 * config.image_size, len(data.paths) <= KEEP_IN_MEMORY_MAX)
    before = landmark_separation(run.network, store, data.labels, config) if not run.iteration \
        else None
    start = time.perf_counter()
    _loop(run, config, data, store, out_dir, device, show_progress)
    report = _report(config, data, run, before, landmark_separation(
        run.network, store, data.labels, config), time.perf_counter() - start, device)
    save_network(run.network.cpu(), out_dir / WEIGHTS_FILE)
    write_json(out_dir / REPORT_FILE, report)
    return report


def _prepare_output(out_dir: Path) -> Path:
    out_dir = check_output_directory(Path(out_dir), kind=OutputKind.RETRIEVAL_TRAINING,
                                     unkinded=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_marker(out_dir, OutputKind.RETRIEVAL_TRAINING)
    return out_dir


def _new_run(config: TrainingConfig, num_classes: int) -> Run:
    network = ResNetGeM(config.network_config())
    head = ArcFaceHead(config.dim, num_classes, config.scale, config.margin)
    optimizer = torch.optim.AdamW([*network.parameters(), *head.parameters()], lr=config.lr,
                                  weight_decay=config.weight_decay)
    return Run(network, head, optimizer, 0, [])


def _resume(run: Run, config: TrainingConfig, data: TrainingSet, state_path: Path) -> None:
    """Load ``state_path`` into ``run`` when it exists and belongs to this configuration."""
    if not state_path.is_file():
        return
    state = load_checkpoint(state_path)
    saved = state.get("config", {}) if isinstance(state, dict) else {}
    if {k: saved.get(k) for k in config.identity()} != config.identity():
        changed = sorted(k for k, v in config.identity().items() if saved.get(k) != v)
        raise InputError(f"{state_path} is a run with other settings ({', '.join(changed)} "
                         "differ); resume with the same ones or give another --out")
    if state.get("landmarks") != data.landmarks:
        raise InputError(f"{state_path} was trained on other landmarks than the CSV lists; "
                         "resume with the same CSV or give another --out")
    run.network.load_state_dict(state["network"])
    run.head.load_state_dict(state["head"])
    run.optimizer.load_state_dict(state["optimizer"])
    run.iteration = int(state["iteration"])
    run.losses = [float(x) for x in state["losses"]]


def _move_optimizer_state(optimizer: torch.optim.Optimizer, device: torch.device) -> None:
    for values in optimizer.state.values():
        for key, value in values.items():
            if isinstance(value, torch.Tensor) and key != "step":
                values[key] = value.to(device)


def _loop(run: Run, config: TrainingConfig, data: TrainingSet, store: ImageStore,
          out_dir: Path, device: torch.device, show_progress: bool) -> None:
    augment = Augmentation(config.image_size)
    labels = torch.from_numpy(data.labels)
    run.network.train()
    progress = tqdm(total=config.iterations, initial=min(run.iteration, config.iterations),
                    desc="training retrieval", disable=not show_progress, unit="it")
    while run.iteration < config.iterations:
        indices, images = _batch(run.iteration, config, data, store, augment)
        for group in run.optimizer.param_groups:
            group["lr"] = _learning_rate(run.iteration, config)
        loss = run.head(run.network.embed(batch_tensor(images).to(device)),
                        labels[indices].to(device))
        run.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        run.optimizer.step()
        run.iteration += 1
        run.losses.append(float(loss.detach()))
        progress.update(1)
        progress.set_postfix(loss=f"{run.losses[-1]:.3f}")
        if run.iteration % config.checkpoint_every == 0 or run.iteration == config.iterations:
            _save_state(run, config, data, out_dir / STATE_FILE)
    progress.close()
    run.network.eval()


def _batch(iteration: int, config: TrainingConfig, data: TrainingSet, store: ImageStore,
           augment: Augmentation) -> tuple[np.ndarray, list[np.ndarray]]:
    """The sample indices and augmented images of iteration ``iteration`` (module docstring)."""
    count = len(data.paths)
    positions = range(iteration * config.batch_size, (iteration + 1) * config.batch_size)
    indices = np.array([_permutation(config.seed, p // count, count)[p % count]
                        for p in positions])
    images = [augment(store[int(i)], np.random.default_rng((config.seed, p)))
              for i, p in zip(indices, positions, strict=True)]
    return indices, images


@lru_cache(maxsize=4)
def _permutation(seed: int, epoch: int, count: int) -> np.ndarray:
    return np.random.default_rng((seed, epoch, count)).permutation(count)


def _learning_rate(iteration: int, config: TrainingConfig) -> float:
    return config.lr * 0.5 * (1.0 + math.cos(math.pi * iteration / config.iterations))


def _save_state(run: Run, config: TrainingConfig, data: TrainingSet, path: Path) -> None:
    atomic_torch_save({
        "config": asdict(config),
        "landmarks": data.landmarks,
        "iteration": run.iteration,
        "losses": run.losses,
        "network": run.network.state_dict(),
        "head": run.head.state_dict(),
        "optimizer": run.optimizer.state_dict(),
    }, path)


@torch.inference_mode()
def landmark_separation(network: ResNetGeM, store: ImageStore, labels: np.ndarray,
                        config: TrainingConfig) -> dict[str, float]:
    """Mean cosine similarity of descriptor pairs of the same landmark and of different
    ones, on whole (un-augmented) images with the longer side ``image_size``; up to
    ``SEPARATION_SAMPLES`` images drawn with the seed."""
    was_training = network.training
    network.eval()
    device = next(network.parameters()).device
    chosen = np.random.default_rng(config.seed).permutation(len(labels))[:SEPARATION_SAMPLES]
    vectors = torch.cat([network(batch_tensor([_whole(store[int(i)], config.image_size)])
                                 .to(device)).cpu() for i in chosen]).numpy()
    network.train(was_training)
    return separation_of(vectors, labels[chosen])


def separation_of(vectors: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Mean cosine of same-label pairs and of other-label pairs of unit ``vectors``, and
    their difference (``margin``)."""
    similarity = vectors @ vectors.T
    same = labels[:, None] == labels[None, :]
    off_diagonal = ~np.eye(len(labels), dtype=bool)
    same_mean = float(similarity[same & off_diagonal].mean()) if (same & off_diagonal).any() \
        else float("nan")
    other_mean = float(similarity[~same].mean()) if (~same).any() else float("nan")
    return {"same": same_mean, "other": other_mean, "margin": same_mean - other_mean}


def _whole(image: np.ndarray, size: int) -> np.ndarray:
    import cv2

    factor = size / max(image.shape[:2])
    resized = cv2.resize(image, (max(1, round(image.shape[1] * factor)),
                                 max(1, round(image.shape[0] * factor))),
                         interpolation=cv2.INTER_AREA)
    return resized.astype(np.float32) / 255.0


def _report(config: TrainingConfig, data: TrainingSet, run: Run, before: dict | None,
            after: dict, seconds: float, device: torch.device) -> dict[str, Any]:
    window = max(1, min(10, len(run.losses) // 4))
    return {
        "config": asdict(config),
        "num_images": len(data.paths),
        "num_landmarks": len(data.landmarks),
        "landmarks": data.landmarks[:100],
        "iterations_done": run.iteration,
        "first_loss": float(np.mean(run.losses[:window])) if run.losses else None,
        "last_loss": float(np.mean(run.losses[-window:])) if run.losses else None,
        "losses": run.losses,
        "separation_before": before,
        "separation_after": after,
        "seconds_this_session": seconds,
        "device": str(device),
        "versions": {"rlocs": __version__, "torch": torch.__version__,
                     "torchvision": torchvision.__version__, "python": platform.python_version()},
        "weights": WEIGHTS_FILE,
    }
