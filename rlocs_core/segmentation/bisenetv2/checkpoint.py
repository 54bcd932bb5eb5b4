"""Checkpoints of the paper's network: its config, state dict and the versions that wrote it.

A file is a dict saved by ``torch.save``: ``format`` (``rlocs-bisenetv2``),
``format_version``, ``config`` (``BiSeNetV2Config`` as a dict), ``state_dict``,
``versions`` (rlocs, torch, torchvision) and, for checkpoints written during training,
``training`` (the run's state: see ``rlocs_core.segmentation.training``). Loading rebuilds the
network from the config and loads the state dict strictly, so a file either loads whole or is
refused with a message that names it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
import torchvision
from pydantic import ValidationError

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.segmentation.bisenetv2.config import TRAIN_HINT, BiSeNetV2Config
from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2

FORMAT = "rlocs-bisenetv2"
FORMAT_VERSION = 1


def versions() -> dict[str, str]:
    """The versions recorded in every checkpoint."""
    return {"rlocs": __version__, "torch": str(torch.__version__),
            "torchvision": str(torchvision.__version__)}


def checkpoint_dict(network: BiSeNetV2, training: dict[str, Any] | None = None
                    ) -> dict[str, Any]:
    """What ``save_checkpoint`` writes (tensors copied to CPU)."""
    state = {key: value.detach().cpu() for key, value in network.state_dict().items()}
    data: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION,
                            "config": network.config.model_dump(mode="json"),
                            "state_dict": state, "versions": versions()}
    if training is not None:
        data["training"] = training
    return data


def save_checkpoint(path: Path, network: BiSeNetV2, training: dict[str, Any] | None = None
                    ) -> Path:
    """Write ``network`` (and a training state) to ``path`` atomically: through a temporary
    file renamed into place, so a kill while saving leaves the previous file whole."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(checkpoint_dict(network, training), temporary)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The checked contents of a checkpoint file; ``InputError`` naming the file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"BiSeNetV2 checkpoint {path} does not exist; {TRAIN_HINT}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # pickle, zip and EOF errors of damaged files
        raise InputError(f"BiSeNetV2 checkpoint {path} cannot be read ({type(error).__name__}: "
                         f"{str(error).splitlines()[0][:120] if str(error) else ''}); it is "
                         f"damaged or not a checkpoint: {TRAIN_HINT}") from error
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{path} is not a {FORMAT} checkpoint (no format: {FORMAT!r} key); "
                         f"give a file written by rlocs' own training, or {TRAIN_HINT}")
    if data.get("format_version") != FORMAT_VERSION:
        raise InputError(f"BiSeNetV2 checkpoint {path} has format_version "
                         f"{data.get('format_version')!r}; this rlocs reads {FORMAT_VERSION}")
    return data


def checkpoint_config(data: dict[str, Any], path: Path) -> BiSeNetV2Config:
    """The network config stored in a checkpoint."""
    try:
        return BiSeNetV2Config.model_validate(data.get("config"))
    except ValidationError as error:
        raise InputError(f"BiSeNetV2 checkpoint {path} holds an invalid network config: "
                         f"{error.errors()[0]['loc']}: {error.errors()[0]['msg']}") from None


def load_state_strictly(network: BiSeNetV2, state: Any, path: Path) -> None:
    """Load ``state`` with every key and shape matching ``network``, else ``InputError``."""
    if not isinstance(state, dict):
        raise InputError(f"BiSeNetV2 checkpoint {path} has no state_dict")
    try:
        network.load_state_dict(state, strict=True)
    except RuntimeError as error:
        details = " ".join(str(error).split())[:400]
        raise InputError(f"BiSeNetV2 checkpoint {path} does not fit the network its config "
                         f"describes ({details}); the file is damaged or was edited") from None


def load_network(path: Path, device: torch.device | str = "cpu"
                 ) -> tuple[BiSeNetV2, dict[str, Any]]:
    """The network a checkpoint describes, its weights loaded strictly, on ``device`` in
    evaluation mode; and the checkpoint's contents."""
    data = read_checkpoint(path)
    network = BiSeNetV2(checkpoint_config(data, Path(path)))
    load_state_strictly(network, data.get("state_dict"), Path(path))
    return network.to(device).eval(), data
