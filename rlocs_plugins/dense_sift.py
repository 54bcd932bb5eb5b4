"""Dense SIFT from whole-image gradient histograms (the idea of VLFeat's ``dsift``).

OpenCV's ``SIFT.compute`` describes each grid point on its own: at DenseVLAD's 640 px that is
11,400 windows of up to 57x57 samples, 0.18 s per image on one core. On a regular grid every
window sees the same gradients, so here the gradient orientations are binned once for the
image, each orientation channel is smoothed once per cell width with the triangular kernel
of SIFT's bilinear spatial binning, and each descriptor reads its 4x4 cells at their centres:
the same 4x4x8 layout, upright, for a few hundredths of a second. The values are not OpenCV's
(no per-window interpolation of orientation and position), so a codebook fitted with one
implementation serves only that one.
"""

from __future__ import annotations

import cv2
import numpy as np

ORIENTATIONS = 8
CELLS = 4
# SIFT weights the window by a Gaussian of half its width: sigma = 2 cells.
_CELL_CENTRES = np.arange(CELLS) - (CELLS - 1) / 2
_WINDOW_WEIGHTS = np.exp(-(_CELL_CENTRES[:, None] ** 2 + _CELL_CENTRES[None] ** 2) / 8.0)
# SIFT's normalisation: unit length, entries clipped at 0.2, unit length again, times 512.
CLIP, SCALE = 0.2, 512.0
# SIFT takes gradients on its base image: blurred to sigma 1.6 from an assumed 0.5.
BASE_BLUR = float(np.sqrt(1.6**2 - 0.5**2))


def orientation_channels(grey: np.ndarray) -> np.ndarray:
    """(8, H, W) float32: each pixel's gradient magnitude (on the image blurred as SIFT's
    base image) split between its two nearest of 8 orientation bins (linear in the angle)."""
    image = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), BASE_BLUR)
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1)
    magnitude, angle = cv2.cartToPolar(gx, gy)  # angle in [0, 2 pi)
    position = angle * (ORIENTATIONS / (2 * np.pi))
    lower = np.floor(position)
    upper_share = position - lower
    lower = lower.astype(np.int64).ravel() % ORIENTATIONS
    pixels = np.arange(lower.size)
    channels = np.zeros((ORIENTATIONS, lower.size), np.float32)
    magnitude, upper_share = magnitude.ravel(), upper_share.ravel()
    # Each pixel adds to two different bins: no index repeats within one assignment.
    channels[lower, pixels] = magnitude * (1.0 - upper_share)
    channels[(lower + 1) % ORIENTATIONS, pixels] += magnitude * upper_share
    channels = channels.reshape(ORIENTATIONS, *grey.shape)
    return channels


def dense_sift_grid(grey: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                    patch_widths: list[float]) -> np.ndarray:
    """(len(patch_widths) * len(ys) * len(xs), 128) uint8 descriptors of the grid points,
    ordered by patch width, then row, then column (as DenseVLAD lays its keypoints out)."""
    channels = orientation_channels(grey)
    rows, columns = np.meshgrid(ys, xs, indexing="ij")
    found = [_describe_at(channels, rows.ravel(), columns.ravel(), width / CELLS)
             for width in patch_widths]
    return _normalised(np.concatenate(found))


def _describe_at(channels: np.ndarray, ys: np.ndarray, xs: np.ndarray,
                 cell: float) -> np.ndarray:
    """(N, 4, 4, 8) cell histograms of the points, cells ``cell`` px wide."""
    half = max(1, round(cell))
    kernel = (1.0 - np.abs(np.arange(-half + 1, half)) / half).astype(np.float32)
    smoothed = np.stack([cv2.sepFilter2D(channel, -1, kernel, kernel,
                                         borderType=cv2.BORDER_REFLECT)
                         for channel in channels], axis=-1)
    height, width = channels.shape[1:]
    offsets = _CELL_CENTRES * cell
    cell_y = np.clip(np.rint(ys[:, None] + offsets[None]), 0, height - 1).astype(np.int64)
    cell_x = np.clip(np.rint(xs[:, None] + offsets[None]), 0, width - 1).astype(np.int64)
    histograms = smoothed[cell_y[:, :, None], cell_x[:, None, :]]  # (N, 4, 4, 8)
    return histograms * _WINDOW_WEIGHTS[None, :, :, None].astype(np.float32)


def _normalised(histograms: np.ndarray) -> np.ndarray:
    """SIFT's normalisation of (N, 4, 4, 8) histograms, as (N, 128) uint8."""
    flat = histograms.reshape(len(histograms), -1)
    flat = flat / np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-12)
    flat = np.minimum(flat, CLIP)
    flat = flat / np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-12)
    return np.minimum(np.rint(flat * SCALE), 255).astype(np.uint8)
