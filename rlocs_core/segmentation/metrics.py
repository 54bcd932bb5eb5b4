"""Segmentation metrics as Cityscapes defines them: IoU per class from a confusion matrix.

The confusion matrix counts pixels, rows = ground truth, columns = prediction. Pixels whose
truth is ``ignore_index`` (255) or outside the classes are not counted. A valid pixel
predicted as no class (e.g. 255 where a segmenter abstains) fits no column: it is left out
of the matrix and counted per true class by ``unlabelled_counts``; pass those counts as
``missed`` to ``iou_per_class`` / ``mean_iou`` to count them as misses, as Cityscapes'
``evalPixelLevelSemanticLabeling`` does with predictions of ignored label ids.

IoU of class c = TP / (TP + FP + FN); classes absent from both truth and prediction have no
IoU (NaN) and are left out of the mean, as in Cityscapes' ``getScoreAverage``.
"""

from __future__ import annotations

import numpy as np

from rlocs_core.errors import InputError

NUM_CLASSES = 19
IGNORE_INDEX = 255


def _valid_pairs(prediction: np.ndarray, truth: np.ndarray, num_classes: int,
                 ignore_index: int) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (truth, prediction) of the pixels whose truth is a class."""
    prediction = np.asarray(prediction)
    truth = np.asarray(truth)
    if prediction.shape != truth.shape:
        raise InputError(f"prediction {prediction.shape} and ground truth {truth.shape} have "
                         "different shapes; resize the prediction to the label image's size")
    truth = truth.astype(np.int64).ravel()
    prediction = prediction.astype(np.int64).ravel()
    valid = (truth != ignore_index) & (truth >= 0) & (truth < num_classes)
    return truth[valid], prediction[valid]


def confusion_matrix(
    prediction: np.ndarray,
    truth: np.ndarray,
    num_classes: int = NUM_CLASSES,
    ignore_index: int = IGNORE_INDEX,
    accumulate: np.ndarray | None = None,
) -> np.ndarray:
    """The (num_classes, num_classes) int64 confusion matrix of one label map pair.

    Rows are true classes, columns predicted ones. ``accumulate``, when given, is the matrix
    of earlier images: the counts are added to it in place and it is returned, so a dataset
    is evaluated by passing one matrix for every image.
    """
    if accumulate is None:
        accumulate = np.zeros((num_classes, num_classes), np.int64)
    elif accumulate.shape != (num_classes, num_classes) or accumulate.dtype != np.int64:
        raise ValueError(f"accumulate must be ({num_classes}, {num_classes}) int64, got "
                         f"{accumulate.shape} {accumulate.dtype}")
    truth, prediction = _valid_pairs(prediction, truth, num_classes, ignore_index)
    known = (prediction >= 0) & (prediction < num_classes)
    counts = np.bincount(truth[known] * num_classes + prediction[known],
                         minlength=num_classes * num_classes)
    accumulate += counts.reshape(num_classes, num_classes)
    return accumulate


def unlabelled_counts(
    prediction: np.ndarray,
    truth: np.ndarray,
    num_classes: int = NUM_CLASSES,
    ignore_index: int = IGNORE_INDEX,
) -> np.ndarray:
    """(num_classes,) int64: per true class, the valid pixels predicted as no class."""
    truth, prediction = _valid_pairs(prediction, truth, num_classes, ignore_index)
    unknown = (prediction < 0) | (prediction >= num_classes)
    return np.bincount(truth[unknown], minlength=num_classes).astype(np.int64)


def iou_per_class(confusion: np.ndarray, missed: np.ndarray | None = None) -> np.ndarray:
    """(num_classes,) float64 IoU = TP / (TP + FP + FN); NaN where TP + FP + FN is 0.

    ``missed`` (from ``unlabelled_counts``) adds valid pixels predicted as no class to FN.
    """
    confusion = np.asarray(confusion, np.float64)
    if confusion.ndim != 2 or confusion.shape[0] != confusion.shape[1]:
        raise ValueError(f"a confusion matrix is square, got shape {confusion.shape}")
    true_positive = np.diag(confusion)
    false_negative = confusion.sum(axis=1) - true_positive
    if missed is not None:
        false_negative = false_negative + np.asarray(missed, np.float64)
    false_positive = confusion.sum(axis=0) - true_positive
    union = true_positive + false_positive + false_negative
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, true_positive / np.where(union > 0, union, 1), np.nan)


def mean_iou(confusion: np.ndarray, missed: np.ndarray | None = None) -> float:
    """The mean of ``iou_per_class`` over the classes that have one (NaN if none has)."""
    iou = iou_per_class(confusion, missed)
    return float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan")


def pixel_accuracy(confusion: np.ndarray, missed: np.ndarray | None = None) -> float:
    """The share of valid pixels labelled with their true class (NaN with no valid pixel)."""
    confusion = np.asarray(confusion, np.float64)
    total = confusion.sum() + (0.0 if missed is None else float(np.sum(missed)))
    return float(np.trace(confusion) / total) if total > 0 else float("nan")
