"""Training curves as PNG pictures (Pillow only): ``beyond plot-training RUN --out curve.png``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14)]


def read_metrics(run_dir: str | Path) -> list[dict]:
    """The records of a run's ``metrics.jsonl`` (one per update), last record per update kept."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (not a training run directory?)")
    by_update: dict[int, dict] = {}
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: line {i} is not JSON ({e})") from None
        by_update[int(rec["update"])] = rec  # a resumed run may repeat an update: keep the last
    return [by_update[k] for k in sorted(by_update)]


def line_plot(series: dict[str, tuple[list[float], list[float]]], path: str | Path, title: str = "",
              xlabel: str = "", ylabel: str = "", ylim: tuple[float, float] | None = None,
              size: tuple[int, int] = (800, 480)) -> Path:
    """A line chart of ``series`` (name -> (xs, ys)) with axes, ticks and a legend, as PNG."""
    from PIL import Image, ImageDraw, ImageFont

    w, h = size
    im = Image.new("RGB", size, (255, 255, 255))
    d = ImageDraw.Draw(im)
    font = ImageFont.load_default(size=14)
    left, right, top, bottom = 70, 50, 40, 50
    xs_all = [x for xs, _ in series.values() for x in xs]
    ys_all = [y for _, ys in series.values() for y in ys if np.isfinite(y)]
    if not xs_all or not ys_all:
        raise ValueError("nothing to plot: the series are empty")
    x0, x1 = min(xs_all), max(xs_all) if max(xs_all) > min(xs_all) else min(xs_all) + 1
    y0, y1 = ylim if ylim else (min(ys_all), max(ys_all) if max(ys_all) > min(ys_all) else min(ys_all) + 1)

    def px(x, y):
        return (left + (x - x0) / (x1 - x0) * (w - left - right), top + (1 - (y - y0) / (y1 - y0)) * (h - top - bottom))

    d.rectangle([left, top, w - right, h - bottom], outline=(0, 0, 0))
    for k in range(6):
        yv = y0 + k * (y1 - y0) / 5
        _, yy = px(x0, yv)
        d.line([left, yy, w - right, yy], fill=(230, 230, 230))
        d.text((left - 8, yy), f"{yv:.2f}", font=font, fill=(0, 0, 0), anchor="rm")
        xv = x0 + k * (x1 - x0) / 5
        xx, _ = px(xv, y0)
        d.text((xx, h - bottom + 8), f"{xv:,.0f}", font=font, fill=(0, 0, 0), anchor="mt")
    d.text((w / 2, 12), title, font=font, fill=(0, 0, 0), anchor="mt")
    d.text((w / 2, h - 18), xlabel, font=font, fill=(0, 0, 0), anchor="mt")
    d.text((12, top - 22), ylabel, font=font, fill=(0, 0, 0))
    for i, (name, (xs, ys)) in enumerate(series.items()):
        colour = COLOURS[i % len(COLOURS)]
        pts = [px(x, y) for x, y in zip(xs, ys) if np.isfinite(y)]
        if len(pts) > 1:
            d.line(pts, fill=colour, width=2)
        for p in pts:
            d.ellipse([p[0] - 2, p[1] - 2, p[0] + 2, p[1] + 2], fill=colour)
        ly = h - bottom - 15 - 20 * (len(series) - 1 - i)  # legend in the lower right corner
        d.rectangle([w - right - 178, ly - 9, w - right - 4, ly + 9], fill=(255, 255, 255))
        d.line([w - right - 170, ly, w - right - 150, ly], fill=colour, width=3)
        d.text((w - right - 145, ly), name, font=font, fill=(0, 0, 0), anchor="lm")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    im.save(path)
    return path


def plot_runs(runs: dict[str, str | Path], keys: list[str], path: str | Path, title: str = "",
              x: str = "frames") -> Path:
    """``keys`` of each run's metrics against ``x`` ("frames", or "sim_steps": the simulator steps
    of a run whose frames are global decisions), one line per (run, key)."""
    series = {}
    for label, run in runs.items():
        recs = read_metrics(run)
        for key in keys:
            rows = [r for r in recs if key in r]
            if not rows:
                raise ValueError(f"{run}: no {key!r} in its metrics")
            if not all(x in r for r in rows):
                raise ValueError(f"{run}: its records of {key!r} have no {x!r}")
            pts = [(r[x], r[key]) for r in rows]
            series[f"{label} {key}" if len(runs) > 1 else key] = ([p[0] for p in pts], [p[1] for p in pts])
    return line_plot(series, path, title=title, xlabel=x.replace("_", " "), ylabel=", ".join(keys), ylim=(0.0, 1.0))
