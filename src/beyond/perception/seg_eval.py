"""Segmentation figures at the frame's resolution (``beyond eval-seg``): the labels the agent
gets from ``LearnedPerception`` (thresholded, upsampled) against the simulator's ground truth."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from beyond.perception.learned import LearnedPerception
from beyond.perception.seg_data import load_seg_data
from beyond.perception.seg_metrics import DISTANCE_BANDS, DEFAULT_THRESHOLD, by_distance, confusion_matrix, iou_table, mean_iou
from beyond.perception.seg_model import NUM_CLASSES


def evaluate_segmentation(data_dir, weights=None, threshold: float = DEFAULT_THRESHOLD, max_frames: int | None = None,
                          progress: bool = True, perception: LearnedPerception | None = None,
                          label_scale: int | None = None, stop_rule=None, truth_rule=None) -> dict:
    """mIoU over the categories present, pixel accuracy, per-category IoU, the share of pixels
    labelled with a goal category that are right (precision: false labels mislead the map and the
    stop rule) and the confusion matrix (rows: truth, columns: prediction; class 0 = none).

    With ``stop_rule`` (the learned agent's ``StopRule``) and ``truth_rule`` (the ground-truth
    agent's), the stop decision as a per-frame classifier: for every category in view (in the
    truth or the stop labels), the learned agent's decision (stop labels, the mirror's second
    opinion, ``stop_rule``) against ``truth_rule`` on the true labels: ``stop`` = {"fired",
    "right", "chances", "precision", "recall"} and ``wrong_stops``, {(target, true category under
    most of the fired pixels): frames}. The map's votes are not part of it (a frame has no map).

    ``by_distance``: per category and band of ``DISTANCE_BANDS`` (z-depth), the recall (the share
    of its pixels labelled it) and the precision (the share of the pixels labelled it that are it),
    with the pixel counts: far objects are what an exploring agent must recognise to head for them."""
    from beyond.perception.seg_data import read_meta
    from beyond.sim.categories import CATEGORY_NAMES, NUM_CATEGORIES
    from beyond.sim.config import SensorConfig

    data = load_seg_data(data_dir, max_frames=max_frames)
    sensor = SensorConfig(**read_meta(data_dir)["config"]["sensor"])  # the camera the frames were taken with
    per_band = [np.zeros((NUM_CATEGORIES, len(DISTANCE_BANDS) - 1), np.int64) for _ in range(4)]
    perception = perception or LearnedPerception(weights, threshold=threshold, label_scale=label_scale)
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    fired = right = chances = 0
    wrong: dict[tuple[str, str], int] = {}
    n = len(data["labels"])
    for i in tqdm(range(n), desc="eval-seg", unit="frame", disable=not progress):
        obs = {"rgb": data["rgb"][i], "depth": data["depth"][i].astype(np.float32)[..., None]}
        truth = data["labels"][i].astype(np.int16)
        if stop_rule is None:
            pred = perception.labels(obs)
        else:
            pred, stop_labels = perception.segment(obs)
            pitch = float(data["poses"][i, 4])
            for c in sorted((set(np.unique(truth).tolist()) | set(np.unique(stop_labels).tolist())) - {-1}):
                chance = truth_rule.should_stop(obs["depth"], truth, c, pitch)
                chances += chance
                frame, _ = stop_rule.agreed_evidence(obs["depth"], stop_labels, c, pitch, perception.second_opinion)
                if frame is not None:
                    fired += 1
                    right += chance
                    if not chance:
                        under = truth[frame]
                        ids, counts = np.unique(under, return_counts=True)
                        top = int(ids[np.argmax(counts)])
                        key = (CATEGORY_NAMES[c], CATEGORY_NAMES[top] if top >= 0 else "none")
                        wrong[key] = wrong.get(key, 0) + 1
        conf += confusion_matrix(pred.astype(np.int64) + 1, truth.astype(np.int64) + 1, NUM_CLASSES)
        metres = sensor.depth_as_metres(obs["depth"][..., 0])
        for total, part in zip(per_band, by_distance(pred, truth, metres, NUM_CATEGORIES)):
            total += part
    labelled = conf[:, 1:].sum()
    out = {"frames": n, "resolution": list(data["labels"].shape[1:][::-1]), "threshold": perception.threshold,
           "label_scale": perception.label_scale,
           "miou": mean_iou(conf), "pixel_accuracy": float(np.trace(conf) / conf.sum()),
           "label_precision": float(np.trace(conf[1:, 1:]) / labelled) if labelled else float("nan"),
           "per_category": iou_table(conf), "confusion": conf,
           "by_distance": _by_distance_table(*per_band)}
    if stop_rule is not None:
        out["stop"] = {"fired": fired, "right": right, "chances": chances,
                       "precision": right / fired if fired else None, "recall": right / chances if chances else None}
        out["wrong_stops"] = dict(sorted(wrong.items(), key=lambda kv: (-kv[1], kv[0])))
    return out


def _by_distance_table(truth, found, labelled, right) -> dict:
    from beyond.sim.categories import CATEGORY_NAMES

    def share(a, b):
        return [None if d == 0 else round(float(n / d), 4) for n, d in zip(a, b)]

    return {"bands": [list(b) for b in zip(DISTANCE_BANDS[:-1], DISTANCE_BANDS[1:])],
            "recall": {name: share(found[k], truth[k]) for k, name in enumerate(CATEGORY_NAMES)},
            "precision": {name: share(right[k], labelled[k]) for k, name in enumerate(CATEGORY_NAMES)},
            "pixels": {name: truth[k].tolist() for k, name in enumerate(CATEGORY_NAMES)},
            "all": {"recall": share(found.sum(0), truth.sum(0)), "precision": share(right.sum(0), labelled.sum(0))}}


def top_confusions(conf: np.ndarray, k: int = 2, labelled: bool = False) -> dict[str, list[tuple[str, float]]]:
    """Per category present in the truth: the ``k`` labels (another category or "none") its pixels
    get most often besides its own, with the share of its pixels each takes. ``labelled``: per
    category the network labels, what the pixels it labels so really are (the columns: its false
    positives), with their share of its labels."""
    from beyond.sim.categories import CATEGORY_NAMES

    names = ["none", *CATEGORY_NAMES]
    m = np.asarray(conf).T if labelled else np.asarray(conf)
    out = {}
    for c in range(1, m.shape[0]):
        total = m[c].sum()
        if total == 0:
            continue
        others = [(names[j], float(m[c, j] / total)) for j in np.argsort(-m[c], kind="stable") if j != c]
        out[names[c]] = others[:k]
    return out


def render_seg_table(result: dict) -> None:
    from rich.table import Table

    from beyond.console import print_table

    t = Table(title=f"segmentation: {result['frames']} frames at {result['resolution'][0]}x{result['resolution'][1]}, "
                    f"threshold {result['threshold']:.2f}")
    t.add_column("category")
    t.add_column("IoU", justify="right")
    t.add_column("pixels %", justify="right")
    t.add_column("its pixels labelled (share)")
    t.add_column("its labels on (share)")
    missed = top_confusions(result["confusion"])
    false = top_confusions(result["confusion"], labelled=True)
    for row in result["per_category"]:
        name = row["category"]
        t.add_row(name, "-" if row["iou"] is None else f"{row['iou']:.3f}", f"{100 * row['pixels']:.2f}",
                  *(", ".join(f"{n} {share:.2f}" for n, share in table.get(name, [])) for table in (missed, false)))
    t.add_section()
    t.add_row("mIoU", f"{result['miou']:.3f}", "")
    t.add_row("pixel accuracy", f"{result['pixel_accuracy']:.3f}", "")
    t.add_row("label precision", f"{result['label_precision']:.3f}", "")
    print_table(t)
    d = result.get("by_distance")
    if d:
        bands = [f"{lo:g}-{hi:g} m" for lo, hi in d["bands"]]
        t = Table(title="recall (and precision) of the labels by distance (z-depth)")
        t.add_column("category")
        for b in bands:
            t.add_column(b, justify="right")

        def cell(r, p):
            return "-" if r is None else f"{r:.2f}" + ("" if p is None else f" ({p:.2f})")

        for name, recall in d["recall"].items():
            if any(n for n in d["pixels"][name]):
                t.add_row(name, *(cell(r, p) for r, p in zip(recall, d["precision"][name])))
        t.add_section()
        t.add_row("all categories", *(cell(r, p) for r, p in zip(d["all"]["recall"], d["all"]["precision"])))
        print_table(t)
    stop = result.get("stop")
    if stop:
        p = "-" if stop["precision"] is None else f"{stop['precision']:.3f}"
        r = "-" if stop["recall"] is None else f"{stop['recall']:.3f}"
        print(f"stop decision per frame: precision {p} ({stop['right']} of {stop['fired']} fired), "
              f"recall {r} (of {stop['chances']} chances)")
        for (target, true), count in result["wrong_stops"].items():
            print(f"  fired for {target} on {true}: {count}")
