"""Training the segmentation network (``beyond train-seg``), top to bottom in one loop.

Every step draws ``batch_size`` frames with a seeded numpy generator (and a horizontal flip for
half of them), takes one AdamW step on the class-weighted cross-entropy and sets the learning
rate from the step number alone (linear warm-up, then cosine to zero). Everything the next step
depends on (weights, optimizer moments, generator state, step) is in the checkpoint, written
atomically every ``checkpoint_every`` steps, so a resumed run continues exactly where it stopped
(same weights as an uninterrupted run, bit for bit on the same machine and thread count).

The run directory holds ``checkpoint.pt`` (resume), ``model.pt`` (the final weights, in the
shipped format), ``metrics.jsonl`` (one line per evaluation) and TensorBoard event files.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from beyond.checkpoint import atomic_torch_save, read_torch_file
from beyond.perception.seg_data import load_seg_data, read_meta
from beyond.perception.seg_metrics import DEFAULT_THRESHOLD, confusion_matrix, mean_iou
from beyond.perception.seg_model import SegmentationNet, SegModelConfig
from beyond.perception.seg_weights import load_weights, model_from_state, save_weights

CHECKPOINT_FORMAT = "beyond-seg-train-v1"


@dataclass(frozen=True)
class TrainSegConfig:
    train_data: str = "data/seg/train"
    val_data: str = "data/seg/val"
    steps: int = 6000
    batch_size: int = 16
    lr: float = 3e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    class_weight_power: float = 0.3  # class weights (f_background / f_class) ** power, capped
    max_class_weight: float = 5.0
    flip: bool = True
    eval_every: int = 500
    checkpoint_every: int = 200
    val_frames: int = 300  # frames of the val set scored during training (0 = none)
    max_train_frames: int = 0  # 0 = all
    threshold: float = DEFAULT_THRESHOLD
    seed: int = 0
    init_weights: str = ""  # start from these weights (a weights file) instead of a random init
    # hard frames (beyond hard-frames: the agent's false and missed stops on train scenes) and the
    # share of each batch drawn from them; "" = none
    hard_data: str = ""
    hard_fraction: float = 0.25
    # the loss weight of goal-category pixels at z-depth >= far_depth metres, times their class
    # weight: far pixels are a few % of the labelled ones, and an exploring agent must recognise
    # its target from afar to head for it (eval-seg's by_distance); 1 = no extra weight
    far_weight: float = 1.0
    far_depth: float = 3.0
    model: SegModelConfig = field(default_factory=SegModelConfig)

    def __post_init__(self):
        for name in ("steps", "batch_size", "eval_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.warmup_steps >= 0):
            raise ValueError("lr must be > 0, weight_decay and warmup_steps >= 0")
        if self.val_frames < 0 or self.max_train_frames < 0 or self.class_weight_power < 0:
            raise ValueError("val_frames, max_train_frames and class_weight_power must be >= 0")
        if not 0.0 <= self.hard_fraction < 1.0:
            raise ValueError(f"hard_fraction must be in [0, 1), got {self.hard_fraction}")
        if not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")
        if not (self.far_weight >= 1.0 and self.far_depth > 0):
            raise ValueError(f"far_weight must be >= 1 and far_depth > 0, got {self.far_weight}, {self.far_depth}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d


def lr_at(step: int, config: TrainSegConfig) -> float:
    """Learning rate of ``step`` (0-based): linear warm-up, then cosine decay to zero."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    span = max(config.steps - config.warmup_steps, 1)
    return 0.5 * config.lr * (1.0 + math.cos(math.pi * min(step - config.warmup_steps, span) / span))


def segmentation_loss(logits, y, class_weight, depth=None, far_cut: float = 0.0, far_weight: float = 1.0):
    """Class-weighted cross-entropy (the weighted mean over pixels, as ``F.cross_entropy``); with
    ``depth`` (the input's normalised depth, (B, H, W)) the goal-category pixels (label > 0) at
    depth >= ``far_cut`` weigh ``far_weight`` times more."""
    if depth is None:
        return F.cross_entropy(logits, y, weight=class_weight)
    w = class_weight[y] * torch.where((depth >= far_cut) & (y > 0), far_weight, 1.0)
    return (F.cross_entropy(logits, y, reduction="none") * w).sum() / w.sum()


def class_weights(labels: np.ndarray, num_classes: int, power: float, cap: float) -> np.ndarray:
    """(num_classes,) float32 loss weights: (f_background / f_c) ** power, capped at ``cap``,
    background 1, classes absent from the data 1."""
    counts = np.bincount(labels.ravel().astype(np.int64) + 1, minlength=num_classes).astype(np.float64)
    freq = counts / max(counts.sum(), 1)
    w = np.ones(num_classes)
    present = freq > 0
    w[present] = np.minimum((freq[0] / freq[present]) ** power, cap) if freq[0] > 0 else 1.0
    w[0] = 1.0
    return w.astype(np.float32)


def network_data(directory: str, scale: int, max_frames: int | None = None) -> dict[str, np.ndarray]:
    """A data set at the network's input resolution (frames stored at a finer scale are
    area-averaged on loading)."""
    meta = read_meta(directory)
    stored = int(meta["config"]["scale"])
    if scale % stored:
        raise ValueError(f"{directory} is stored at scale {stored}; the network needs scale {scale}")
    return load_seg_data(directory, scale=scale // stored, max_frames=max_frames)


def make_batch(data: dict, idx: np.ndarray, flip: np.ndarray, in_channels: int, device) -> tuple:
    rgb = torch.from_numpy(data["rgb"][idx]).permute(0, 3, 1, 2).float().div_(255.0)
    parts = [rgb]
    if in_channels == 4:
        parts.append(torch.from_numpy(data["depth"][idx].astype(np.float32))[:, None])
    x = torch.cat(parts, 1)
    y = torch.from_numpy(data["labels"][idx].astype(np.int64) + 1)
    if flip.any():
        f = torch.from_numpy(flip)
        x[f] = x[f].flip(-1)
        y[f] = y[f].flip(-1)
    return (x.to(device).contiguous(memory_format=torch.channels_last), y.to(device))


@torch.no_grad()
def evaluate_network(model: SegmentationNet, data: dict, threshold: float, device, batch_size: int = 32) -> dict:
    """Confusion matrix (thresholded predictions, as the agent uses them) at the network's
    resolution, with mIoU over the categories present and the pixel accuracy."""
    model.eval()
    n_cls = model.config.num_classes
    conf = np.zeros((n_cls, n_cls), np.int64)
    n = len(data["labels"])
    for i in range(0, n, batch_size):
        idx = np.arange(i, min(i + batch_size, n))
        x, y = make_batch(data, idx, np.zeros(len(idx), bool), model.config.in_channels, device)
        probs = torch.softmax(model(x).float(), dim=1)
        best_p, best = probs.max(dim=1)
        best[best_p < threshold] = 0
        conf += confusion_matrix(best.cpu().numpy(), y.cpu().numpy(), n_cls)
    return {"miou": mean_iou(conf), "pixel_accuracy": float(np.trace(conf) / conf.sum()), "confusion": conf}


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("--device cuda asked for, but no CUDA device is available")
    return torch.device(name)


def _checkpoint(model, optimizer, rng, step, config, weights) -> dict:
    return {"format": CHECKPOINT_FORMAT, "config": config.to_dict(), "step": step,
            "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "optimizer": optimizer.state_dict(), "rng": json.dumps(rng.bit_generator.state),
            "class_weights": torch.from_numpy(weights)}


def train_segmentation(config: TrainSegConfig, out: str | Path, device: str = "auto", progress: bool = True,
                       stop_after: int | None = None) -> dict:
    """Trains (or resumes, if ``out/checkpoint.pt`` exists) and returns the final figures.
    ``stop_after`` ends the run after that many steps of this call (a checkpoint is written),
    as if it had been interrupted."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dev = pick_device(device)
    mc = config.model
    train = network_data(config.train_data, mc.input_scale, config.max_train_frames or None)
    hard = network_data(config.hard_data, mc.input_scale) if config.hard_data else None
    if hard is not None and len(hard["labels"]) == 0:
        raise ValueError(f"hard_data {config.hard_data} holds no frame")
    hard_per_batch = 0 if hard is None else int(round(config.batch_size * config.hard_fraction))
    val = (network_data(config.val_data, mc.input_scale, config.val_frames)
           if config.val_frames else None)
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists():
        ck = read_torch_file(ckpt_path, "training checkpoint")
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{ckpt_path}: format {ck.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
        if ck.get("config") != config.to_dict():
            raise ValueError(f"{ckpt_path} was made with another config; use the same config to resume "
                             "or another --out to start afresh")
        model = model_from_state(ck["config"]["model"], ck["model"], str(ckpt_path)).to(dev)
        weights = ck["class_weights"].numpy()
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = json.loads(ck["rng"])
        start = int(ck["step"])
    else:
        torch.manual_seed(config.seed)
        model = SegmentationNet(mc)
        if config.init_weights:
            init, _ = load_weights(config.init_weights)
            if init.config != mc:
                raise ValueError(f"init_weights {config.init_weights} has model config {init.config.to_dict()}, "
                                 f"this run needs {mc.to_dict()}")
            model.load_state_dict(init.state_dict(), strict=True)
        model = model.to(dev)
        weights = class_weights(train["labels"], mc.num_classes, config.class_weight_power, config.max_class_weight)
        rng = np.random.Generator(np.random.PCG64(config.seed))
        start = 0
        ck = None
    model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    if ck is not None:
        optimizer.load_state_dict(ck["optimizer"])
    weight_t = torch.from_numpy(weights).to(dev)
    far_cut = 0.0  # far_depth as the input's normalised depth
    if config.far_weight != 1.0:
        if mc.in_channels != 4:
            raise ValueError("far_weight needs the depth input (model.in_channels 4)")
        from beyond.perception.seg_data import read_meta
        from beyond.sim.config import SensorConfig

        sensor = SensorConfig(**read_meta(config.train_data)["config"]["sensor"])
        far_cut = (config.far_depth - sensor.min_depth) / (sensor.max_depth - sensor.min_depth)

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tb"), purge_step=start)
    n = len(train["labels"])
    end = config.steps if stop_after is None else min(config.steps, start + stop_after)
    bar = tqdm(total=config.steps, initial=start, desc="train-seg", unit="step", disable=not progress)
    t0, frames, losses, last = time.perf_counter(), 0, [], {}
    step = start
    try:
        for step in range(start, end):
            model.train()
            idx = rng.integers(n, size=config.batch_size - hard_per_batch)
            flip = rng.random(config.batch_size) < 0.5 if config.flip else np.zeros(config.batch_size, bool)
            x, y = make_batch(train, idx, flip[:len(idx)], mc.in_channels, dev)
            if hard_per_batch:
                hard_idx = rng.integers(len(hard["labels"]), size=hard_per_batch)
                xh, yh = make_batch(hard, hard_idx, flip[len(idx):], mc.in_channels, dev)
                x, y = torch.cat([x, xh]).contiguous(memory_format=torch.channels_last), torch.cat([y, yh])
            lr = lr_at(step, config)
            for g in optimizer.param_groups:
                g["lr"] = lr
            loss = segmentation_loss(model(x), y, weight_t, x[:, 3] if config.far_weight != 1.0 else None,
                                     far_cut, config.far_weight)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"training loss became {loss.item()} at step {step}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
            frames += config.batch_size
            bar.update(1)
            done = step + 1
            if done % 20 == 0 or done == end:
                rate = frames / (time.perf_counter() - t0)
                writer.add_scalar("train/loss", float(np.mean(losses)), done)
                writer.add_scalar("train/lr", lr, done)
                writer.add_scalar("train/frames_per_s", rate, done)
                bar.set_postfix(loss=f"{np.mean(losses):.3f}", fps=f"{rate:.0f}")
                last["loss"] = float(np.mean(losses))
                losses = []
            if val is not None and (done % config.eval_every == 0 or done == config.steps):
                ev = evaluate_network(model, val, config.threshold, dev)
                writer.add_scalar("val/miou", ev["miou"], done)
                writer.add_scalar("val/pixel_accuracy", ev["pixel_accuracy"], done)
                last.update(miou=ev["miou"], pixel_accuracy=ev["pixel_accuracy"])
                with open(out / "metrics.jsonl", "a") as f:
                    f.write(json.dumps({"step": done, "loss": last.get("loss"), "miou": ev["miou"],
                                        "pixel_accuracy": ev["pixel_accuracy"]}) + "\n")
            if done % config.checkpoint_every == 0 or done == end:
                atomic_torch_save(_checkpoint(model, optimizer, rng, done, config, weights), ckpt_path)
    finally:
        bar.close()
        writer.close()
    finished = step + 1 >= config.steps or start >= config.steps
    if finished:
        save_weights(model, out / "model.pt", card={"steps": config.steps, "train_frames": n,
                                                    "hard_frames": 0 if hard is None else len(hard["labels"]), **{
            k: v for k, v in last.items() if k != "confusion"}})
    return {"step": min(end, config.steps), "finished": finished, "train_frames": n, **last}

