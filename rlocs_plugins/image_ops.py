"""Image helpers shared by the OpenCV-based plugins."""

import cv2
import numpy as np


def to_grey(image: np.ndarray) -> np.ndarray:
    """RGB uint8 (H, W, 3) to grey uint8 (H, W); grey input passes through."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def root_sift(descriptors: np.ndarray) -> np.ndarray:
    """RootSIFT (Arandjelović & Zisserman 2012): L1-normalise, then square root.

    The result has unit L2 norm, so Euclidean distance equals Hellinger distance on SIFT.
    """
    descriptors = descriptors.astype(np.float32)
    descriptors /= np.maximum(descriptors.sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(descriptors)


def l2_normalise(vectors: np.ndarray) -> np.ndarray:
    vectors = vectors.astype(np.float32)
    return vectors / np.maximum(np.linalg.norm(vectors, axis=-1, keepdims=True), 1e-12)
