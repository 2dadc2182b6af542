"""Segmentation math: thresholded labels from probabilities, confusion matrices and IoU."""

from __future__ import annotations

import numpy as np

from beyond.sim.categories import CATEGORY_NAMES

DEFAULT_THRESHOLD = 0.55  # the paper keeps pixels of confidence >= 0.55


def labels_from_probabilities(probs: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """(C, H, W) class probabilities (class 0 = background, class k+1 = task id k) -> (H, W) int16
    task ids: the most probable class, or -1 where it is the background or its probability is
    below ``threshold`` (unsure pixels count as unlabelled, as in the paper)."""
    probs = np.asarray(probs)
    if probs.ndim != 3 or probs.shape[0] < 2:
        raise ValueError(f"probabilities must have shape (C>=2, H, W), got {probs.shape}")
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold}")
    best = probs.argmax(axis=0)
    conf = np.take_along_axis(probs, best[None], axis=0)[0]
    out = best.astype(np.int16) - 1
    out[conf < threshold] = -1
    return out


def confusion_matrix(pred: np.ndarray, target: np.ndarray, num_classes: int) -> np.ndarray:
    """(num_classes, num_classes) int64 counts, rows = ground truth, columns = prediction, over
    class indices 0..num_classes-1 (shift task ids by +1 so that -1 becomes class 0)."""
    pred = np.asarray(pred).ravel().astype(np.int64)
    target = np.asarray(target).ravel().astype(np.int64)
    if pred.shape != target.shape:
        raise ValueError(f"prediction and target sizes differ: {pred.size} vs {target.size}")
    for name, a in (("prediction", pred), ("target", target)):
        if a.size and (a.min() < 0 or a.max() >= num_classes):
            raise ValueError(f"{name} has class indices outside [0, {num_classes})")
    return np.bincount(target * num_classes + pred, minlength=num_classes * num_classes).reshape(num_classes,
                                                                                                 num_classes)


def iou_per_class(conf: np.ndarray) -> np.ndarray:
    """IoU of every class from a confusion matrix (NaN for a class absent from both)."""
    conf = np.asarray(conf, dtype=np.float64)
    tp = np.diag(conf)
    union = conf.sum(axis=0) + conf.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / union, np.nan)


def mean_iou(conf: np.ndarray, classes=None) -> float:
    """Mean IoU over ``classes`` (default: all but class 0) that occur in the ground truth."""
    conf = np.asarray(conf)
    iou = iou_per_class(conf)
    idx = np.arange(1, conf.shape[0]) if classes is None else np.asarray(classes)
    present = idx[conf.sum(axis=1)[idx] > 0]
    if len(present) == 0:
        raise ValueError("no class of interest occurs in the ground truth")
    return float(np.mean(iou[present]))


def iou_table(conf: np.ndarray) -> list[dict]:
    """Per-category rows: name, IoU, ground-truth pixel share (categories absent from the data
    have IoU None)."""
    iou = iou_per_class(conf)
    gt = conf.sum(axis=1)
    rows = []
    for k, name in enumerate(CATEGORY_NAMES):
        c = k + 1
        rows.append({"category": name, "iou": None if gt[c] == 0 else float(iou[c]),
                     "pixels": float(gt[c] / conf.sum())})
    return rows


# Distance bands (metres of z-depth) of ``by_distance``: the depth sensor's range, in 1 m steps
# past the first 1.5 m; the last band holds the clipped far pixels too.
DISTANCE_BANDS = (0.5, 1.5, 2.5, 3.5, 5.0)


def by_distance(pred: np.ndarray, target: np.ndarray, metres: np.ndarray, num_categories: int,
                bands=DISTANCE_BANDS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Counts per goal category (task ids, -1 = none) and distance band of one frame: (its true
    pixels, those labelled it, pixels labelled with it, those right), each (num_categories,
    len(bands) - 1). A pixel at ``metres`` falls in band b when bands[b] <= metres < bands[b + 1]
    (the last band closed)."""
    pred, target = np.asarray(pred).ravel(), np.asarray(target).ravel()
    edges = np.asarray(bands, dtype=np.float64)
    band = np.clip(np.searchsorted(edges, np.asarray(metres, dtype=np.float64).ravel(), side="right") - 1,
                   0, len(edges) - 2)
    nb = len(edges) - 1
    out = []
    for cat, keep in ((target, target >= 0), (target, (target >= 0) & (pred == target)),
                      (pred, pred >= 0), (pred, (pred >= 0) & (pred == target))):
        out.append(np.bincount(cat[keep] * nb + band[keep], minlength=num_categories * nb).reshape(num_categories, nb))
    return tuple(out)
