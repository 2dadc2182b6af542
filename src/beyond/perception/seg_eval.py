"""Segmentation figures at the frame's resolution (``beyond eval-seg``): the labels the agent
gets from ``LearnedPerception`` (thresholded, upsampled) against the simulator's ground truth."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from beyond.perception.learned import LearnedPerception
from beyond.perception.seg_data import load_seg_data
from beyond.perception.seg_metrics import DEFAULT_THRESHOLD, confusion_matrix, iou_table, mean_iou
from beyond.perception.seg_model import NUM_CLASSES


def evaluate_segmentation(data_dir, weights=None, threshold: float = DEFAULT_THRESHOLD, max_frames: int | None = None,
                          progress: bool = True, perception: LearnedPerception | None = None,
                          label_scale: int | None = None) -> dict:
    """mIoU over the categories present, pixel accuracy, per-category IoU, and the share of
    pixels labelled with a goal category that are right (precision: false labels mislead the
    map and the stop rule)."""
    data = load_seg_data(data_dir, max_frames=max_frames)
    perception = perception or LearnedPerception(weights, threshold=threshold, label_scale=label_scale)
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    n = len(data["labels"])
    for i in tqdm(range(n), desc="eval-seg", unit="frame", disable=not progress):
        obs = {"rgb": data["rgb"][i], "depth": data["depth"][i].astype(np.float32)[..., None]}
        pred = perception.labels(obs)
        conf += confusion_matrix(pred.astype(np.int64) + 1, data["labels"][i].astype(np.int64) + 1, NUM_CLASSES)
    labelled = conf[:, 1:].sum()
    return {"frames": n, "resolution": list(data["labels"].shape[1:][::-1]), "threshold": perception.threshold,
            "label_scale": perception.label_scale,
            "miou": mean_iou(conf), "pixel_accuracy": float(np.trace(conf) / conf.sum()),
            "label_precision": float(np.trace(conf[1:, 1:]) / labelled) if labelled else float("nan"),
            "per_category": iou_table(conf), "confusion": conf}


def render_seg_table(result: dict) -> None:
    from rich.table import Table

    from beyond.console import print_table

    t = Table(title=f"segmentation: {result['frames']} frames at {result['resolution'][0]}x{result['resolution'][1]}, "
                    f"threshold {result['threshold']:.2f}")
    t.add_column("category")
    t.add_column("IoU", justify="right")
    t.add_column("pixels %", justify="right")
    for row in result["per_category"]:
        t.add_row(row["category"], "-" if row["iou"] is None else f"{row['iou']:.3f}", f"{100 * row['pixels']:.2f}")
    t.add_section()
    t.add_row("mIoU", f"{result['miou']:.3f}", "")
    t.add_row("pixel accuracy", f"{result['pixel_accuracy']:.3f}", "")
    t.add_row("label precision", f"{result['label_precision']:.3f}", "")
    print_table(t)
