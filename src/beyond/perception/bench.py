"""``beyond bench seg``: learned segmentation latency per 640x480 frame on one core."""

from __future__ import annotations

import time

import numpy as np
import torch

from beyond.perception.learned import LearnedPerception, network_input
from beyond.perception.seg_data import normalised_depth
from beyond.perception.seg_model import SegmentationNet
from beyond.perception.seg_weights import SHIPPED_WEIGHTS, load_weights
from beyond.sim.assets import load_assets, scene_id_for
from beyond.sim.config import SensorConfig
from beyond.sim.splits import split_seeds


def _median_ms(fn, repeats: int) -> float:
    fn()
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def bench_seg(repeats: int = 50, width: int = 640, height: int = 480, threads: int = 1,
              weights: str | None = None) -> dict:
    """Median milliseconds of ``LearnedPerception.labels`` (area-average, network, threshold,
    upsample) on a rendered val frame, of ``segment`` (what the agent pays every step: map and
    stop labels, one pass), of ``segment`` with the mirror's ``second_opinion`` (the steps on which
    the stop labels alone would fire the stop rule) and of the network alone (traced and frozen,
    as ``segment`` runs it), with ``threads`` torch threads."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        if weights is not None:
            model, _ = load_weights(weights)
        elif SHIPPED_WEIGHTS.is_file():
            model, _ = load_weights()
            weights = "shipped"
        else:
            model, weights = SegmentationNet(), "random-init (no shipped weights)"
        perception = LearnedPerception(model=model)
        assets = load_assets(scene_id_for(split_seeds("val", 1)[0]))
        i, j = np.argwhere(assets.navgrid.navigable)[0]
        x, z = assets.navgrid.cell_to_world(i, j)
        sensor = SensorConfig(width=width, height=height)
        frame = assets.renderer(width, height, sensor.hfov).render(
            np.array([x, sensor.sensor_height, z]), 0.3, 0.0)
        depth = normalised_depth(frame.depth, sensor)[..., None]
        obs = {"rgb": frame.rgb, "depth": depth}
        x_in = network_input(frame.rgb, depth[..., 0], model.config.input_scale, model.config.in_channels)
        x_in = x_in.contiguous(memory_format=torch.channels_last)

        def network_only():
            with torch.inference_mode():
                perception._forward(x_in)

        def with_second_opinion():
            perception.segment(obs)
            perception.second_opinion(0)

        return {"benchmark": "seg", "weights": weights, "threads": threads, "resolution": [width, height],
                "network_input": list(x_in.shape[-2:][::-1]), "repeats": repeats,
                "labels_ms_median": round(_median_ms(lambda: perception.labels(obs), repeats), 2),
                # what the modular agent pays per step: map labels and stop labels
                "segment_ms_median": round(_median_ms(lambda: perception.segment(obs), repeats), 2),
                "segment_second_opinion_ms_median": round(_median_ms(with_second_opinion, repeats), 2),
                "network_ms_median": round(_median_ms(network_only, repeats), 2),
                "parameters": int(sum(p.numel() for p in model.parameters())), "target_ms": 40.0}
    finally:
        torch.set_num_threads(previous)
