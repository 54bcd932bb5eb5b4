"""The one rule by which every network of rlocs (plugins and training) picks its device."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rlocs_core.errors import PluginError

if TYPE_CHECKING:  # imported when a device is chosen: the registry loads without torch
    import torch


def choose_device(choice: str) -> torch.device:
    """``auto`` is CUDA when torch sees a GPU, else CPU; ``cuda`` without one is an error."""
    import torch

    if choice == "cuda" and not torch.cuda.is_available():
        raise PluginError("device: cuda was asked for, but torch sees no CUDA GPU; use "
                          "device: auto or cpu")
    if choice == "auto":
        choice = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(choice)
