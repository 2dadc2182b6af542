"""A second look before STOP: a small classifier of the image region a stop would rest on.

A wrong STOP ends an episode, and the segmentation network's errors that cause one are confident
and shared by the mirrored frame (a chest of drawers called a plant from every view). The stop
check looks at the candidate again as one object rather than as pixels: the frame's stop labels
of the target near the camera (``candidate_region``) are cropped at the frame's full resolution
(the network sees a quarter of it), with their depth and mask, and a small network classifies the
crop, given the region's size in metres, as background or one of the 21 goal categories. The agent
stops only if the check gives the target at least ``threshold``.

Training data (``check_samples``) are the regions the shipped segmentation's stop labels form on
frames of train scenes, labelled by the ground truth under most of their pixels, so that the
check learns the network's own confusions.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from beyond.perception.seg_model import NUM_CLASSES

CHECK_FORMAT = "beyond-stopcheck-weights-v1"
NUM_FEATURES = 5


@dataclass(frozen=True)
class StopCheckConfig:
    crop: int = 64  # crop side in pixels (the network's input)
    widths: tuple[int, ...] = (24, 48, 64, 96)
    reach: float = 1.5  # metres: target pixels this far (horizontally) from the camera form the region
    min_height: float = 0.1  # metres above the floor (the stop rule's: floor pixels are no evidence)
    min_pixels: int = 300  # at 640x480 (scaled by the frame's area): smaller regions are not checked

    def __post_init__(self):
        if self.crop < 16 or self.crop % 16:
            raise ValueError(f"crop must be a multiple of 16 and >= 16, got {self.crop}")
        if len(self.widths) != 4 or any(w < 1 for w in self.widths):
            raise ValueError(f"widths must be four positive integers, got {self.widths}")
        if self.reach <= 0 or self.min_pixels < 1:
            raise ValueError(f"reach must be > 0 and min_pixels >= 1, got {self.reach}, {self.min_pixels}")


def candidate_region(metres: np.ndarray, stop_labels: np.ndarray, target: int, pitch: float, sensor,
                     config: StopCheckConfig) -> np.ndarray | None:
    """(H, W) bool: the stop labels of ``target`` within ``config.reach`` of the camera and at
    least ``config.min_height`` above the floor, or None when fewer than ``min_pixels`` (scaled)."""
    from beyond.agents.stop_rule import point_heights, target_horizontal_distances

    mask = stop_labels == target
    needed = max(3, int(round(config.min_pixels * mask.size / (640 * 480))))
    if np.count_nonzero(mask) < needed:
        return None
    keep = target_horizontal_distances(metres, mask, sensor.hfov, pitch) <= config.reach
    keep &= point_heights(metres, mask, sensor.hfov, sensor.sensor_height, pitch) >= config.min_height
    if np.count_nonzero(keep) < needed:
        return None
    v, u = np.nonzero(mask)
    out = np.zeros_like(mask)
    out[v[keep], u[keep]] = True
    return out


def region_features(metres: np.ndarray, region: np.ndarray, sensor, pitch: float) -> np.ndarray:
    """(NUM_FEATURES,) float32: the region's size and place in metres (5 % and 95 % heights above
    the floor, median horizontal distance, horizontal width across the view, share of the frame)."""
    from beyond.agents.stop_rule import point_heights, target_horizontal_distances
    from beyond.mapping.semantic_map import camera_rays

    heights = point_heights(metres, region, sensor.hfov, sensor.sensor_height, pitch)
    dist = target_horizontal_distances(metres, region, sensor.hfov, pitch)
    v, u = np.nonzero(region)
    _, right = camera_rays(v, u, metres.shape, sensor.hfov, pitch)
    side = metres[v, u] * right
    lo, hi = np.percentile(heights, [5, 95])
    s_lo, s_hi = np.percentile(side, [5, 95])
    return np.array([lo, hi, np.median(dist), s_hi - s_lo, region.mean()], dtype=np.float32)


def region_crop(rgb: np.ndarray, depth: np.ndarray, region: np.ndarray, size: int) -> np.ndarray:
    """(5, size, size) uint8: RGB, normalised depth and the region's mask inside the square around
    the region's bounding box (1.25x its larger side), area-averaged to ``size``; outside the frame 0."""
    v, u = np.nonzero(region)
    v0, v1, u0, u1 = v.min(), v.max() + 1, u.min(), u.max() + 1
    side = int(math.ceil(1.25 * max(v1 - v0, u1 - u0)))
    side = max(side, size)
    cv, cu = (v0 + v1) // 2, (u0 + u1) // 2
    top, left = cv - side // 2, cu - side // 2
    h, w = region.shape
    canvas = np.zeros((5, side, side), np.float32)
    r0, r1, c0, c1 = max(top, 0), min(top + side, h), max(left, 0), min(left + side, w)
    canvas[:3, r0 - top:r1 - top, c0 - left:c1 - left] = np.moveaxis(rgb[r0:r1, c0:c1], 2, 0)
    canvas[3, r0 - top:r1 - top, c0 - left:c1 - left] = depth[r0:r1, c0:c1] * 255.0
    canvas[4, r0 - top:r1 - top, c0 - left:c1 - left] = region[r0:r1, c0:c1] * 255.0
    small = F.adaptive_avg_pool2d(torch.from_numpy(canvas)[None], size)[0].numpy()
    return np.clip(np.rint(small), 0, 255).astype(np.uint8)


class StopCheckNet(nn.Module):
    """Crop (5 channels) -> four stride-2 conv stages -> pooled, with the region's features ->
    ``NUM_CLASSES`` logits (class 0 background, class k+1 task id k)."""

    def __init__(self, config: StopCheckConfig = StopCheckConfig()):
        super().__init__()
        self.config = config
        layers, c_in = [], 5
        for i, c in enumerate(config.widths):
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            if i > 0:  # a second convolution at 1/4 and below (the first stage is the costly one)
                layers += [nn.Conv2d(c, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.body = nn.Sequential(*layers)
        self.features = nn.Sequential(nn.Linear(NUM_FEATURES, 32), nn.ReLU(inplace=True))
        self.head = nn.Sequential(nn.Linear(c_in + 32, 128), nn.ReLU(inplace=True), nn.Linear(128, NUM_CLASSES))

    def forward(self, crops: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """``crops``: (B, 5, crop, crop) uint8 or float in [0, 255]; ``features``: (B, NUM_FEATURES)."""
        x = self.body(crops.float() * (1.0 / 255.0)).mean(dim=(2, 3))
        return self.head(torch.cat([x, self.features(features.float())], 1))


def save_check_weights(model: StopCheckNet, path: str | Path, card: dict) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    config = asdict(model.config)
    config["widths"] = list(config["widths"])
    torch.save({"format": CHECK_FORMAT, "config": config,
                "state_dict": {k: v.half() if v.is_floating_point() else v for k, v in model.state_dict().items()},
                "card": card}, tmp)
    tmp.replace(path)


def load_check_weights(path: str | Path) -> tuple[StopCheckNet, dict]:
    """The check network of a weights file (strictly loaded) and its card; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"stop-check weights {path} do not exist")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same error to the user
        raise ValueError(f"{path}: not a readable weights file (corrupt or not torch): {e}") from None
    if not isinstance(blob, dict) or blob.get("format") != CHECK_FORMAT:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise ValueError(f"{path}: format {found!r}, expected {CHECK_FORMAT!r}")
    config = dict(blob["config"])
    config["widths"] = tuple(config["widths"])
    model = StopCheckNet(StopCheckConfig(**config))
    state = {k: v.float() if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"{path}: the weights do not match the stop-check network: {e}") from None
    return model.eval(), blob.get("card", {})


class StopCheck:
    """The check at inference: ``probability(rgb, depth, stop_labels, target, pitch)`` of one frame."""

    def __init__(self, model: StopCheckNet, sensor, threshold: float):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"the stop check's threshold must be in [0, 1], got {threshold}")
        self.model, self.sensor, self.threshold = model.eval(), sensor, float(threshold)

    def probability(self, rgb, depth, stop_labels, target: int, pitch: float) -> float | None:
        """The check's probability that the frame's candidate region of ``target`` is one (None:
        no region to check)."""
        d = np.asarray(depth, dtype=np.float32)
        d = d[..., 0] if d.ndim == 3 else d
        metres = self.sensor.depth_as_metres(d)
        region = candidate_region(metres, stop_labels, target, pitch, self.sensor, self.model.config)
        if region is None:
            return None
        crop = region_crop(np.asarray(rgb), d, region, self.model.config.crop)
        feats = region_features(metres, region, self.sensor, pitch)
        with torch.inference_mode():
            logits = self.model(torch.from_numpy(crop)[None], torch.from_numpy(feats)[None])
        return float(torch.softmax(logits[0], 0)[target + 1])

    def agrees(self, rgb, depth, stop_labels, target: int, pitch: float) -> bool:
        p = self.probability(rgb, depth, stop_labels, target, pitch)
        return p is None or p >= self.threshold


# ---- training data ---------------------------------------------------------------------------------
def check_samples(frames: dict, perception, sensor, config: StopCheckConfig = StopCheckConfig()) -> dict:
    """The candidate regions of every category in the stop labels of ``frames`` (render_scene_frames'
    dict at full resolution) under ``perception``: ``crops`` (N, 5, crop, crop) uint8, ``features``
    (N, NUM_FEATURES), ``labels`` (N,) the true class under most of the region (0: background),
    ``targets`` (N,) the class the stop labels gave it."""
    crops, feats, labels, targets = [], [], [], []
    for i in range(len(frames["labels"])):
        rgb = frames["rgb"][i]
        depth = frames["depth"][i].astype(np.float32)
        truth = frames["labels"][i].astype(np.int16)
        pitch = float(frames["poses"][i, 4])
        _, stop = perception.segment({"rgb": rgb, "depth": depth[..., None]})
        metres = sensor.depth_as_metres(depth)
        for c in np.unique(stop):
            if c < 0:
                continue
            region = candidate_region(metres, stop, int(c), pitch, sensor, config)
            if region is None:
                continue
            ids, counts = np.unique(truth[region], return_counts=True)
            crops.append(region_crop(rgb, depth, region, config.crop))
            feats.append(region_features(metres, region, sensor, pitch))
            labels.append(int(ids[np.argmax(counts)]) + 1)
            targets.append(int(c) + 1)
    n = len(labels)
    return {"crops": np.stack(crops) if n else np.zeros((0, 5, config.crop, config.crop), np.uint8),
            "features": np.stack(feats) if n else np.zeros((0, NUM_FEATURES), np.float32),
            "labels": np.asarray(labels, np.int64), "targets": np.asarray(targets, np.int64)}


# ---- training ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainCheckConfig:
    epochs: int = 12
    batch_size: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    keep_rate: float = 0.98  # the threshold is chosen to keep this share of the right val regions
    seed: int = 0

    def __post_init__(self):
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError(f"epochs and batch_size must be >= 1 and lr > 0, got {self.epochs}, {self.batch_size}, {self.lr}")
        if not 0.0 < self.keep_rate <= 1.0:
            raise ValueError(f"keep_rate must be in (0, 1], got {self.keep_rate}")


def load_check_samples(directory: str | Path) -> dict:
    """Every ``*.npz`` sample file of a folder (sorted), concatenated."""
    files = sorted(Path(directory).glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no stop-check sample files (*.npz) in {directory}")
    parts = [dict(np.load(f)) for f in files]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def target_probabilities(model: StopCheckNet, data: dict, batch: int = 512) -> np.ndarray:
    """(N,) the check's probability of each sample's ``targets`` class."""
    out = []
    model.eval()
    with torch.inference_mode():
        for i in range(0, len(data["labels"]), batch):
            logits = model(torch.from_numpy(data["crops"][i:i + batch]), torch.from_numpy(data["features"][i:i + batch]))
            p = torch.softmax(logits, 1)
            out.append(p.gather(1, torch.from_numpy(data["targets"][i:i + batch])[:, None])[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def check_figures(model: StopCheckNet, data: dict, threshold: float | None = None, keep_rate: float = 0.98) -> dict:
    """On samples of regions the stop labels formed: the share of right regions (truth = the stop
    labels' class) the check keeps and of wrong ones it vetoes at ``threshold`` (default: the
    highest that keeps ``keep_rate`` of the right ones), and the check's accuracy."""
    p = target_probabilities(model, data)
    right = data["labels"] == data["targets"]
    if threshold is None:
        threshold = float(np.quantile(p[right], 1.0 - keep_rate)) if right.any() else 0.5
    with torch.inference_mode():
        logits = model(torch.from_numpy(data["crops"]), torch.from_numpy(data["features"]))
    accuracy = float((logits.argmax(1).numpy() == data["labels"]).mean())
    return {"samples": int(len(p)), "right": int(right.sum()), "wrong": int((~right).sum()), "threshold": threshold,
            "kept_right": float((p[right] >= threshold).mean()) if right.any() else float("nan"),
            "vetoed_wrong": float((p[~right] < threshold).mean()) if (~right).any() else float("nan"),
            "accuracy": accuracy}


def train_stop_check(train: dict, val: dict, config: TrainCheckConfig = TrainCheckConfig(),
                     model_config: StopCheckConfig = StopCheckConfig(), progress: bool = True):
    """Trains a check network on ``train`` samples (``check_samples``' dicts), with horizontal
    flips; returns (model, figures on ``val`` per epoch)."""
    from tqdm import tqdm

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = StopCheckNet(model_config)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    n = len(train["labels"])
    steps = config.epochs * max(1, n // config.batch_size)
    warmup = max(1, steps // 20)  # linear warm-up, then cosine to 0
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda t: (t + 1) / warmup if t < warmup else 0.5 * (1 + math.cos(math.pi * (t - warmup) / max(1, steps - warmup))))
    crops, feats, labels = (torch.from_numpy(train[k]) for k in ("crops", "features", "labels"))
    history = []
    bar = tqdm(total=steps, desc="train-stop-check", unit="step", disable=not progress)
    for epoch in range(config.epochs):
        model.train()
        order = rng.permutation(n)
        for i in range(0, n - config.batch_size + 1, config.batch_size):
            idx = torch.from_numpy(order[i:i + config.batch_size])
            x = crops[idx]
            flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
            x = torch.where(flip[:, None, None, None], x.flip(-1), x)
            loss = F.cross_entropy(model(x, feats[idx]), labels[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3f}")
        history.append({"epoch": epoch + 1, **check_figures(model, val, keep_rate=config.keep_rate)})
    bar.close()
    return model.eval(), history


# ---- data sets ---------------------------------------------------------------------------------------
SAMPLES_FORMAT = "beyond-stopcheck-samples-v1"


def _sample_shard(args) -> int:
    """One shard of samples, written atomically (runs in the workers)."""
    from beyond.perception.learned import LearnedPerception
    from beyond.perception.seg_data import render_scene_frames, write_shard

    out, gi, group, seg_config, seg_weights, config = args
    torch.set_num_threads(1)
    perception = LearnedPerception(seg_weights)
    return write_shard(out, gi, [check_samples(render_scene_frames(seed, seg_config), perception, seg_config.sensor,
                                               config) for seed in group], compressed=False)


def generate_check_samples(seg_config, out: str | Path, seg_weights: str | None = None,
                           config: StopCheckConfig = StopCheckConfig(), workers: int = 1, progress: bool = True) -> int:
    """Writes (or completes) a folder of stop-check samples: the frames of ``seg_config`` (a
    ``SegDataConfig`` at full resolution), segmented by the network of ``seg_weights`` (None: the
    shipped one), one ``shard_XXXXX.npz`` per ``scenes_per_shard`` scenes and a ``meta.json``.
    Returns the number of samples."""
    import json

    from tqdm import tqdm

    from beyond.perception.seg_data import _config_dict, run_shards, shard_name, write_meta
    from beyond.perception.seg_weights import SHIPPED_WEIGHTS

    if seg_config.scale != 1:
        raise ValueError(f"stop-check samples are cut from full-resolution frames: scale must be 1, got {seg_config.scale}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    weights = str(Path(seg_weights if seg_weights is not None else SHIPPED_WEIGHTS).resolve())
    from beyond.agents.factory import file_sha256

    config_dict = {"frames": _config_dict(seg_config), "check": {**asdict(config), "widths": list(config.widths)},
                   "seg_weights_sha256": file_sha256(weights)}
    meta_path = out / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {"format": SAMPLES_FORMAT,
                                                                          "config": config_dict, "shards": {}}
    if meta.get("config") != config_dict:
        raise ValueError(f"{out} holds stop-check samples made with another config; choose another directory")
    seeds = seg_config.seeds
    per = seg_config.scenes_per_shard
    groups = [seeds[i:i + per] for i in range(0, len(seeds), per)]
    todo = [gi for gi in range(len(groups)) if not (shard_name(gi) in meta["shards"] and (out / shard_name(gi)).exists())]
    bar = tqdm(total=len(groups), initial=len(groups) - len(todo), desc="stop-check samples", unit="shard",
               disable=not progress)
    jobs = [(out, gi, groups[gi], seg_config, weights, config) for gi in todo]
    for gi, n in zip(todo, run_shards(_sample_shard, jobs, workers)):
        meta["shards"][shard_name(gi)] = {"samples": int(n), "scenes": [int(s) for s in groups[gi]]}
        write_meta(meta, out)
        bar.update(1)
    bar.close()
    return sum(s["samples"] for s in meta["shards"].values())
