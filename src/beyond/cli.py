"""The ``beyond`` command line: scenes, episode datasets, demos, the oracle check, evaluation and benchmarks."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
import sys
from pathlib import Path

from beyond.config import ConfigError, load_config

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "objectnav.yaml"


def _env_config(args):
    from beyond.sim.config import EnvConfig

    return load_config(EnvConfig, _config_path(args), [o for o in args.set or [] if not o.startswith("agent.")])


def _config_path(args, default: Path = DEFAULT_CONFIG):
    """``--config``, else ``default`` if it exists (a fresh checkout has them), else None."""
    return args.config if args.config else (default if default.is_file() else None)


def _agent_config(args):
    """The config's ``agent:`` section with its ``--set agent.*`` overrides, then the flags
    ``--perception`` / ``--local-planner`` where the command has them."""
    from beyond.agents.factory import AgentConfig

    config = load_config(AgentConfig, _config_path(args), [o for o in args.set or [] if o.startswith("agent.")])
    return config.with_kinds(getattr(args, "perception", None), getattr(args, "local_planner", None))


def _add_config_args(p):
    p.add_argument("--config", help="YAML config (default: configs/objectnav.yaml)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config value, e.g. --set sensor.width=256 (repeatable)")


# ---- beyond scene ------------------------------------------------------------------------------
def cmd_scene(args) -> int:
    from beyond.sim.apartment import generate_apartment
    from beyond.sim.splits import split_of_seed, split_seeds

    if args.seed is None:
        seed = split_seeds(args.split, 1, args.index)[0]
    else:
        seed = args.seed
    scene = generate_apartment(seed, split_of_seed(seed) or "", preset=args.preset)
    out = Path(args.out)
    if args.format == "glb":
        from beyond.sim.mesh_export import export_scene

        out = export_scene(scene, out, scene.scene_id)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        scene.to_json(out)
    summary = {"scene_id": scene.scene_id, "seed": seed, "split": scene.split, "rooms": len(scene.rooms),
               "objects": len(scene.objects), "boxes": sum(len(o.boxes) for o in scene.objects),
               "area_m2": scene.metadata.get("area_m2"), "categories": scene.goal_categories_present(),
               "out": str(out)}
    if args.png:
        import imageio.v3 as iio

        from beyond.sim.topdown import topdown_image

        iio.imwrite(args.png, topdown_image(scene))
        summary["png"] = args.png
    print(json.dumps(summary))
    return 0


# ---- beyond generate ---------------------------------------------------------------------------
def cmd_generate(args) -> int:
    from beyond.sim.episodes import generate_dataset, generate_mesh_dataset, mesh_names_summary, mesh_scene_ids
    from beyond.sim.splits import parse_seed_range

    mesh_dir = args.scenes if isinstance(args.scenes, Path) else None
    if mesh_dir is not None:
        args.scenes = None
    for flag, value in (("--scenes", args.scenes), ("--episodes-per-scene", args.episodes_per_scene)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if args.first_scene is not None and args.first_scene < 0:
        raise ValueError(f"--first-scene must be >= 0, got {args.first_scene}")
    cfg = _env_config(args).episodes
    cfg = replace(cfg, split=args.split,
                  num_scenes=args.scenes if args.scenes is not None else cfg.num_scenes,
                  first_scene=args.first_scene if args.first_scene is not None else cfg.first_scene,
                  episodes_per_scene=(args.episodes_per_scene if args.episodes_per_scene is not None
                                      else cfg.episodes_per_scene),
                  preset=args.preset if args.preset is not None else cfg.preset,
                  category_set=args.category_set if args.category_set is not None else cfg.category_set)
    seeds = parse_seed_range(args.seeds) if args.seeds else None
    path = Path(args.out) / f"{cfg.split}.json.gz"
    if args.task == "pointnav":
        from beyond.sim.pointnav_dataset import generate_pointnav_dataset

        lo, hi = _geodesic_range(args.geodesic) if args.geodesic else (cfg.min_geodesic, cfg.max_geodesic)
        ds = generate_pointnav_dataset(cfg.split, cfg.num_scenes, first_scene=cfg.first_scene,
                                       episodes_per_scene=cfg.episodes_per_scene, min_geodesic=lo, max_geodesic=hi,
                                       seed=cfg.seed, seeds=seeds, progress=not args.quiet, preset=cfg.preset,
                                       scene_dir=None if mesh_dir is None else str(mesh_dir),
                                       scene_ids=None if mesh_dir is None else mesh_scene_ids(mesh_dir))
        ds.save(path)
        print(json.dumps({"out": str(path), "task": "pointnav", "episodes": len(ds.episodes),
                          "scenes": len(ds.scene_ids()), "geodesic": [lo, hi]}))
        return 0
    if args.geodesic:
        lo, hi = _geodesic_range(args.geodesic)
        cfg = replace(cfg, min_geodesic=lo, max_geodesic=hi)
    names: dict = {}
    if mesh_dir is not None:
        ds = generate_mesh_dataset(cfg, mesh_dir, progress=not args.quiet, names=names)
    else:
        ds = generate_dataset(cfg, seeds=seeds, progress=not args.quiet)
    ds.save(path)
    summary = {"out": str(path), "task": "objectnav", "episodes": len(ds.episodes), "scenes": len(ds.scene_ids()),
               "goal_sets": len(ds.goals_by_category), "category_set": ds.category_set}
    if mesh_dir is not None:  # what the category mapping made of the scenes' raw names
        summary.update(mesh_names_summary(names))
    print(json.dumps(summary))
    return 0


def _scenes_arg(text: str) -> int | Path:
    """``--scenes``: a count of procedural scenes, or (anything that is not an integer) a folder."""
    try:
        return int(text)
    except ValueError:
        path = Path(text)
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is neither a number of scenes nor a folder of mesh scenes")
        return path


def _geodesic_range(text: str) -> tuple[float, float]:
    """'A:B' metres -> (A, B) with 0 <= A < B."""
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--geodesic must be A:B in metres, e.g. 0.5:5, got {text!r}") from None
    if not 0 <= a < b or b == float("inf"):
        raise ValueError(f"--geodesic {text}: need 0 <= A < B (finite)")
    return a, b


# ---- beyond demo -------------------------------------------------------------------------------
def cmd_demo(args) -> int:
    from beyond.eval.demo import write_demo

    print(json.dumps(write_demo(_env_config(args), args.dataset, args.out, args.episode, args.episodes, args.fps,
                                progress=not args.quiet)))
    return 0


# ---- beyond oracle -----------------------------------------------------------------------------
def cmd_oracle(args) -> int:
    from beyond.sim.env import ObjectNavEnv
    from beyond.sim.oracle_rollout import run_oracle, summarize

    cfg = _env_config(args)
    # The oracle reads ground truth, not pixels: a tiny frame keeps the check fast.
    cfg = replace(cfg, sensor=replace(cfg.sensor, width=args.width, height=args.height))
    if args.episodes is not None and args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    env = ObjectNavEnv(cfg, dataset=args.dataset)
    n = len(env.dataset.episodes) if args.episodes is None else min(args.episodes, len(env.dataset.episodes))
    if args.episodes is not None and n < args.episodes:
        print(f"beyond oracle: the dataset holds {n} episodes, fewer than --episodes {args.episodes}: running all {n}",
              file=sys.stderr)
    results = run_oracle(env, range(n), progress=not args.json)
    summary = summarize(results)
    if args.json:
        print(json.dumps(summary))
    else:
        from rich.table import Table

        from beyond.console import print_table

        t = Table(title=f"Greedy oracle on {args.dataset or 'generated episodes'}")
        for k in summary:
            t.add_column(k)
        t.add_row(*(f"{v:.3f}" if isinstance(v, float) else str(v) for v in summary.values()))
        print_table(t)
    return 0


# ---- beyond eval --------------------------------------------------------------------------------
def cmd_eval(args) -> int:
    import time

    from beyond.agents.factory import agent_label, build_agent
    from beyond.console import print_table
    from beyond.eval.results import render_table, results_json, summarize
    from beyond.eval.runner import eval_dataset, evaluate, parse_shard

    agent_config = _agent_config(args)
    labels = {agent_label(name, agent_config): name for name in args.agent}
    if len(labels) != len(args.agent):
        raise ValueError(f"an agent is named twice in --agent {' --agent '.join(args.agent)} (with this config "
                         f"they are {', '.join(agent_label(n, agent_config) for n in args.agent)})")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.video_episodes is not None and args.video is None:
        raise ValueError("--video-episodes needs --video DIR")
    shard = parse_shard(args.shard)
    cfg = _env_config(args)
    for name in labels.values():
        build_agent(name, args.seed, cfg, agent_config)  # unknown names, bad weights: exit 2, before any work
    dataset, indices, identity = eval_dataset(cfg, args.split, args.episodes, args.dataset)
    if args.episodes is not None and len(indices) < args.episodes:
        print(f"beyond eval: the dataset holds {len(indices)} episodes, fewer than --episodes {args.episodes}: "
              f"evaluating all {len(indices)}", file=sys.stderr)
    out_dir = Path(args.out)
    suffix = f".shard-{shard[0]}-of-{shard[1]}" if shard else ""
    summaries = {}
    for label, name in labels.items():
        path = out_dir / f"{label}{suffix}.jsonl"
        t0 = time.perf_counter()
        res = evaluate(name, dataset, cfg, path, indices=indices, identity=identity, shard=shard,
                       workers=args.workers, seed=args.seed, video_dir=args.video, progress=not args.quiet,
                       agent_config=agent_config, video_episodes=args.video_episodes)
        s = summarize(res.records, agent=label)
        s.update(results=str(path), evaluated=len(res.evaluated), skipped=res.skipped, replayed=len(res.replayed),
                 wall_s=round(time.perf_counter() - t0, 3),
                 mean_episode_s=(sum(r["time_s"] for r in res.records) / len(res.records)) if res.records else None)
        summaries[label] = s
    source = args.dataset or f"generated {identity['split']} episodes"
    if args.json:
        print(json.dumps(results_json(summaries, dataset=source, episodes=len(indices),
                                      shard=list(shard) if shard else None)))
    else:
        print_table(render_table(summaries, title=f"ObjectNav on {source}"
                                 + (f", shard {shard[0]}/{shard[1]}" if shard else "")))
        for name, s in summaries.items():
            replayed = f", {s['replayed']} replayed for their videos" if s["replayed"] else ""
            print(f"{name}: {s['results']} ({s['evaluated']} evaluated, {s['skipped']} resumed{replayed})")
    return 0


# ---- beyond compare -----------------------------------------------------------------------------
def cmd_compare(args) -> int:
    from beyond.console import print_table
    from beyond.eval.results import compare, render_comparison
    from beyond.eval.runner import read_results

    named, envs = {}, {}
    for entry in args.results:
        records, agents, env_settings = [], [], []
        for path in entry.split(","):  # one agent's files on several datasets, pooled
            header, recs = read_results(path)
            if header is None:
                raise ValueError(f"{path} holds no results")
            agents.append(str(header.get("agent", Path(path).stem)))
            if args.twins:  # the same episodes in other scene files: pair by id and category alone
                recs = [{**r, "episode_key": f"{r['episode_id']}|{r['object_category']}"} for r in recs]
            records += recs
            env_settings.append(header.get("env"))
        if any(e != env_settings[0] for e in env_settings):
            raise ValueError(f"{entry}: its files were evaluated with different sensor or task settings")
        if len(set(agents)) > 1:
            raise ValueError(f"{entry} pools the results of different agents ({', '.join(sorted(set(agents)))})")
        if len({r["episode_key"] for r in records if "episode_key" in r}) < len(records):
            raise ValueError(f"{entry} holds an episode twice")
        name = agents[0] if agents[0] not in named else f"{agents[0]} ({entry})"
        named[name] = records
        envs[name] = env_settings[0]
    comparison = compare(named)
    if len({json.dumps(e, sort_keys=True) for e in envs.values()}) > 1:
        comparison["note"] = "the files were evaluated with different sensor or task settings"
    if args.json:
        print(json.dumps(comparison))
    else:
        print_table(render_comparison(comparison, title="ObjectNav, paired on shared episodes"))
        if "note" in comparison:
            print(f"note: {comparison['note']}")
    return 0


# ---- beyond failures ----------------------------------------------------------------------------
def cmd_failures(args) -> int:
    from rich.table import Table

    from beyond.console import print_table
    from beyond.eval.results import summarize_failures
    from beyond.eval.runner import read_results

    header, records = read_results(args.results)
    if header is None:
        raise ValueError(f"{args.results} holds no results")
    s = summarize_failures(records)
    written = []
    if args.frames:
        written = _wrong_stop_frames(header, records, Path(args.frames), args.dataset)
    if args.json:
        print(json.dumps({**s, "wrong_stops": [{"target": t, "true": c, "episodes": n}
                                               for (t, c), n in s["wrong_stops"].items()], "frames": written}))
        return 0
    n, failed = s["episodes"], s["episodes"] - s["successes"]
    t = Table(title=f"Why {header.get('agent')} failed: {failed} of {n} episodes", caption=str(args.results))
    t.add_column("failure")
    t.add_column("detail")
    t.add_column("episodes", justify="right")
    for (target, true), count in s["wrong_stops"].items():
        at = "no stop-rule evidence (the agent's own STOP)" if true == "?" else f"stopped at {true}"
        t.add_row("wrong STOP", f"looking for {target}, {at}", str(count))
    for mode, count in sorted(s["timeouts"].items()):
        t.add_row("time-out", f"{mode} ({s['timeout_collisions'][mode]:.1f} collisions in the last 100 steps)",
                  str(count))
    sight = {"never in view": "of these: the target never in view (ground truth: >= 0.5 % of a frame)",
             "in view, never labelled": "of these: the target in view, never labelled by the agent (perception missed it)",
             "labelled": "of these: the target in view and labelled by the agent, never stopped at",
             "in view": "of these: the target in view (the agent has no labels)"}
    for kind, text in sight.items():
        if kind in s["timeout_sight"]:
            t.add_row("time-out", text, str(s["timeout_sight"][kind]))
    if s["unrecorded"]:
        t.add_row("unrecorded", "results written before failures were recorded", str(s["unrecorded"]))
    stop = s["stop"]
    t.add_section()
    if stop["stops"]:
        t.add_row("STOP precision", f"{stop['precision']:.3f} of {stop['stops']} STOPs right", "")
    if stop["chances"]:
        t.add_row("STOP recall", f"{stop['recall']:.3f} of {stop['chances']} episodes with the target within reach "
                                 f"and in view ({stop['missed']} missed)", "")
    if stop["vetoed"]:
        t.add_row("stop check", f"turned STOPs down in {stop['vetoed']} episodes ({stop['vetoed_successes']} of them "
                                f"succeeded)", "")
    if stop["unconfirmed"]:
        t.add_row("second view", f"did not confirm a STOP in {stop['unconfirmed']} episodes "
                                 f"({stop['unconfirmed_successes']} of them succeeded)", "")
    what = {"last_step": "a mapped target within reach on the last step"}
    for mode, (called, right) in stop["end_of_episode"].items():
        t.add_row("end of episode", f"{what.get(mode, mode)}: {called} STOPs, {right} right", "")
    print_table(t)
    if written:
        print(f"frames of the wrong STOPs: {', '.join(written)}")
    return 0


def _wrong_stop_frames(header: dict, records: list, out: Path, dataset_path: str | None) -> list[str]:
    """The last frame of each wrong STOP (the one that fired it: STOP moves nothing), replayed with
    its agent, without the end-of-episode banner (it would hide the camera row)."""
    import imageio.v3 as iio

    from beyond.eval.runner import dataset_from_header, replay_episode
    from beyond.eval.video import EpisodeFrames

    dataset, _ = dataset_from_header(header, dataset_path)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for rec in records:
        if (rec.get("failure") or {}).get("kind") != "wrong_stop":
            continue
        last = {}

        def keep(t, obs, debug_state, info, env):
            last["frames"] = last.get("frames") or EpisodeFrames(env)
            if t == len(rec["actions"]):
                last["image"] = last["frames"].frame(obs, debug_state, info)

        replay_episode(header, rec, dataset, keep)
        path = out / f"wrong_stop_{rec['episode_id']}.png"
        iio.imwrite(path, last["image"])
        written.append(path.name)
    return written


# ---- beyond show --------------------------------------------------------------------------------
def cmd_show(args) -> int:
    import math

    import imageio.v3 as iio

    from beyond.eval.runner import dataset_from_header, env_config_from_header, read_results, replay_episode
    from beyond.eval.video import EpisodeFrames
    from beyond.sim.env import ObjectNavEnv

    if args.every < 1:
        raise ValueError(f"--every must be >= 1, got {args.every}")
    header, records = read_results(args.results)
    if header is None:
        raise ValueError(f"{args.results} holds no results")
    matches = [r for r in records if str(r["episode_id"]) == str(args.episode)]
    if not matches:
        ids = ", ".join(sorted({str(r["episode_id"]) for r in records})[:20])
        raise ValueError(f"{args.results} has no episode {args.episode!r} (episodes: {ids})")
    rec = matches[0]
    dataset, _ = dataset_from_header(header, args.dataset)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written, last = [], len(rec["actions"])
    state = {}

    def on_step(t, obs, debug_state, info, env):
        if "frames" not in state:
            state["frames"] = EpisodeFrames(env)
        frames = state["frames"]
        if t % args.every == 0 or t == last:
            path = out / f"frame_{t:04d}.png"
            iio.imwrite(path, frames.frame(obs, debug_state, info))
            written.append(path.name)
        else:
            s = env.task.agent_state
            frames.canvas.draw(s.position[0], s.position[2], s.yaw)  # keep the trail complete

    if "agent_config" in header:
        # The agent itself, rebuilt from the header: its own map, path and the policy's decisions.
        info = replay_episode(header, rec, dataset, on_step)
    else:  # a results file of an older format: the recorded actions on the floor plan
        env = ObjectNavEnv(env_config_from_header(header, semantic_category=True), dataset=dataset)
        obs, info = env.reset(options={"episode_index": int(rec["episode_index"])})
        if info["episode_id"] != rec["episode_id"]:
            raise ValueError(f"episode index {rec['episode_index']} is {info['episode_id']!r} in the dataset, "
                             f"not {rec['episode_id']!r}")
        on_step(0, obs, None, info, env)
        done = False
        for t, a in enumerate(rec["actions"], 1):
            if done:
                raise ValueError(f"replay of episode {rec['episode_id']} ended after {t - 1} of {last} actions "
                                 f"(non-deterministic simulation or a different config)")
            obs, _, term, trunc, info = env.step(int(a))
            done = term or trunc
            on_step(t, obs, None, info, env)
        if not done:
            raise ValueError(f"replay of episode {rec['episode_id']} did not end with the recorded actions")
    traj = state["frames"].trajectory_image()
    k = max(1, 480 // max(traj.shape[:2]))  # integer upscaling: at least ~480 px on the long side
    iio.imwrite(out / "trajectory.png", traj.repeat(k, axis=0).repeat(k, axis=1))
    metrics = {k: info[k] for k in ("success", "spl", "softspl", "distance_to_goal", "num_steps", "num_collisions")}
    diffs = [f"{k}: recorded {rec[k]!r}, replayed {v!r}" for k, v in metrics.items()
             if not math.isclose(float(v), float(rec[k]), rel_tol=1e-9, abs_tol=1e-9)]
    if diffs:
        raise ValueError(f"replay of episode {rec['episode_id']} differs from the record (non-determinism?): "
                         + "; ".join(diffs))
    print(json.dumps({"out": str(out), "episode_id": rec["episode_id"], "agent": header.get("agent"),
                      "replayed": "agent" if "agent_config" in header else "actions",
                      "frames": written, "trajectory": "trajectory.png", "metrics": metrics}))
    return 0


# ---- beyond seg-data / train-seg / eval-seg ----------------------------------------------------
def cmd_seg_data(args) -> int:
    import math

    from beyond.perception.seg_data import SegDataConfig, generate_seg_data

    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    per_scene = min(args.frames_per_scene, args.frames)
    cfg = SegDataConfig(split=args.split, num_scenes=math.ceil(args.frames / per_scene), first_scene=args.first_scene,
                        frames_per_scene=per_scene, scenes_per_shard=args.scenes_per_shard, scale=args.scale,
                        pose_mix=tuple(args.pose_mix), object_distance=tuple(args.object_distance), seed=args.seed,
                        sensor=_env_config(args).sensor, scenes_dir=args.scenes or "")
    out = generate_seg_data(cfg, args.out, progress=not args.quiet, workers=args.workers)
    print(f"{cfg.num_scenes * cfg.frames_per_scene} frames of {cfg.num_scenes} {cfg.split} scenes "
          f"({cfg.frame_shape[1]}x{cfg.frame_shape[0]}) in {out}")
    return 0


def cmd_hard_frames(args) -> int:
    from beyond.perception.rollout_frames import RolloutFramesConfig, collect_rollout_frames

    cfg = RolloutFramesConfig(agent=args.agent, scale=args.scale, max_per_episode=args.max_per_episode,
                              min_gap=args.min_gap, seed=args.seed)
    counts = collect_rollout_frames(args.dataset, args.out, cfg, episodes=args.episodes, progress=not args.quiet,
                                    agent_config=_agent_config(args), env_config=_env_config(args),
                                    workers=args.workers)
    print(f"{sum(counts.values())} hard frames ({', '.join(f'{v} {k}' for k, v in counts.items())}) in {args.out}")
    return 0


def cmd_stop_check_data(args) -> int:
    from beyond.perception.seg_data import SegDataConfig
    from beyond.perception.stop_check import generate_check_samples

    cfg = SegDataConfig(split=args.split, num_scenes=args.num_scenes, first_scene=args.first_scene,
                        frames_per_scene=args.frames_per_scene, scenes_per_shard=args.scenes_per_shard, scale=1,
                        pose_mix=tuple(args.pose_mix), seed=args.seed, sensor=_env_config(args).sensor)
    n = generate_check_samples(cfg, args.out, seg_weights=args.weights, workers=args.workers, progress=not args.quiet)
    print(f"{n} stop-check samples of {cfg.num_scenes} {cfg.split} scenes in {args.out}")
    return 0


def cmd_train_stop_check(args) -> int:
    from beyond.perception.stop_check import (TrainCheckConfig, check_figures, load_check_samples,
                                              save_check_weights, train_stop_check)

    train, val = load_check_samples(args.train), load_check_samples(args.val)
    cfg = TrainCheckConfig(epochs=args.epochs, batch_size=args.batch_size, keep_rate=args.keep_rate, seed=args.seed)
    model, history = train_stop_check(train, val, cfg, progress=not args.quiet)
    figures = check_figures(model, val, keep_rate=cfg.keep_rate)
    card = {"threshold": figures["threshold"], "val": figures, "history": history, "train_samples": len(train["labels"]),
            "train": str(args.train), "val_data": str(args.val), "epochs": cfg.epochs, "seed": cfg.seed,
            "keep_rate": cfg.keep_rate}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_check_weights(model, args.out, card)
    print(json.dumps({"out": str(args.out), **figures}))
    return 0


DEFAULT_SEG_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "segmentation.yaml"


def _train_seg_config(args):
    from beyond.perception.train_seg import TrainSegConfig

    path = args.config if args.config else (DEFAULT_SEG_CONFIG if DEFAULT_SEG_CONFIG.is_file() else None)
    overrides = list(args.set or [])
    for key in ("train_data", "val_data", "steps", "seed"):
        value = getattr(args, key, None)
        if value is not None:
            overrides.append(f"{key}={value}")
    return load_config(TrainSegConfig, path, overrides)


def cmd_train_seg(args) -> int:
    from beyond.perception.train_seg import train_segmentation

    cfg = _train_seg_config(args)
    result = train_segmentation(cfg, args.out, device=args.device, progress=not args.quiet)
    if result["finished"]:
        print(f"done: {args.out}/model.pt (step {result['step']}, val mIoU {result.get('miou', float('nan')):.3f})")
    else:
        print(f"stopped at step {result['step']}; rerun the same command to resume")
    return 0


def cmd_eval_seg(args) -> int:
    from beyond.perception.seg_eval import evaluate_segmentation, render_seg_table

    stop_rule = truth_rule = None
    if args.stop:
        from beyond.agents.factory import LEARNED_STOP_MIN_PIXELS
        from beyond.agents.stop_rule import StopRule, StopRuleConfig
        from beyond.perception.seg_data import read_meta
        from beyond.sim.config import SensorConfig

        sensor = SensorConfig(**read_meta(args.data)["config"]["sensor"])  # the camera the frames were taken with
        stop_rule = StopRule(StopRuleConfig(min_pixels=LEARNED_STOP_MIN_PIXELS), sensor)
        truth_rule = StopRule(StopRuleConfig(), sensor)
    result = evaluate_segmentation(args.data, weights=args.weights, threshold=args.threshold,
                                   max_frames=args.frames, progress=not args.quiet, label_scale=args.label_scale,
                                   stop_rule=stop_rule, truth_rule=truth_rule)
    if args.json:
        out = {k: v for k, v in result.items() if k not in ("confusion", "wrong_stops")}
        out["confusion"] = result["confusion"].tolist()
        if "wrong_stops" in result:
            out["wrong_stops"] = [{"target": t, "true": c, "frames": n} for (t, c), n in result["wrong_stops"].items()]
        print(json.dumps(out))
    else:
        render_seg_table(result)
    return 0


# ---- beyond bench ------------------------------------------------------------------------------
DEFAULT_PLANNER_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "planner.yaml"


DEFAULT_DDPPO_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "ddppo_objectnav.yaml"
DEFAULT_POLICY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "policy.yaml"


def _without_option(argv: list[str], name: str) -> list[str]:
    """``argv`` without ``name VALUE`` / ``name=VALUE``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == name:
            skip = True
        elif not a.startswith(name + "="):
            out.append(a)
    return out


def _launch_ranks(args, what: str) -> int:
    """Runs this same command under torchrun (minus --nproc): one process per rank."""
    import os
    import subprocess

    argv = list(sys.argv[1:])
    if "--nproc" in argv:
        i = argv.index("--nproc")
        del argv[i:i + 2]
    argv = [a for a in argv if not a.startswith("--nproc=")]
    argv = _without_option(argv, "--max-restarts")
    # A rank that dies restarts every rank (torchrun's elastic agent), and the run resumes from its
    # last checkpoint: no person needed.
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={args.nproc}",
           f"--max-restarts={args.max_restarts}", "-m", "beyond.cli", *argv]
    print(f"beyond {what}: launching {args.nproc} ranks: {' '.join(cmd[1:])}", file=sys.stderr)
    return subprocess.call(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"})


def _train_navigator(args, what: str, config_cls, default_config: Path, train_fn) -> int:
    import os

    from beyond.rl.distributed import launched_by_torchrun

    if args.nproc < 1:
        raise ValueError(f"--nproc must be >= 1, got {args.nproc}")
    # a bad config fails here, before any launch
    cfg = load_config(config_cls, _config_path(args, default_config), args.set or [])
    if args.nproc > 1 and not launched_by_torchrun():
        return _launch_ranks(args, what)
    result = train_fn(cfg, args.out, device=args.device, progress=not args.quiet, stop_after=args.stop_after)
    if os.environ.get("RANK", "0") == "0":
        state = "done" if result["finished"] else "stopped; rerun the same command to resume"
        print(json.dumps({"out": args.out, "state": state, **result}))
    return 0


def cmd_train_planner(args) -> int:
    from beyond.rl.train_planner import PlannerTrainConfig, train_planner

    return _train_navigator(args, "train-planner", PlannerTrainConfig, DEFAULT_PLANNER_CONFIG, train_planner)


def cmd_train_ddppo(args) -> int:
    from beyond.rl.train_ddppo import DDPPOTrainConfig, train_ddppo

    return _train_navigator(args, "train-ddppo", DDPPOTrainConfig, DEFAULT_DDPPO_CONFIG, train_ddppo)


def cmd_train_policy(args) -> int:
    from beyond.rl.train_policy import PolicyTrainConfig, train_policy

    if args.decoding is not None:
        args.set = [*(args.set or []), f"train.decoding={args.decoding}"]
    if args.out is None:
        config = load_config(PolicyTrainConfig, _config_path(args, DEFAULT_POLICY_CONFIG), args.set)
        args.out = f"runs/policy_{config.decoding}"
    return _train_navigator(args, "train-policy", PolicyTrainConfig, DEFAULT_POLICY_CONFIG, train_policy)


def cmd_train_policy_head(args) -> int:
    from beyond.rl.goal_head import HeadTrainConfig, train_goal_head

    overrides = list(args.set or [])
    if args.decoding is not None:
        overrides.append(f"train.decoding={args.decoding}")
    config = load_config(HeadTrainConfig, args.config, overrides)
    out = args.out or f"runs/policy_head_{config.decoding}"
    print(json.dumps({"out": out, **train_goal_head(config, out, progress=not args.quiet)}))
    return 0


def cmd_eval_planner(args) -> int:
    import math

    from beyond.policies.planner_weights import SHIPPED_PLANNER, load_planner
    from beyond.rl.train_planner import REGIMES, evaluate_planner
    from beyond.sim.pointnav_dataset import generate_pointnav_dataset

    if args.episodes < 1 or args.scenes < 1:
        raise ValueError("--episodes and --scenes must be >= 1")
    lo, hi = REGIMES[args.regime]
    per_scene = math.ceil(args.episodes / args.scenes)
    dataset = generate_pointnav_dataset(args.split, args.scenes, first_scene=args.first_scene,
                                        episodes_per_scene=per_scene, min_geodesic=lo, max_geodesic=hi,
                                        seed=args.seed, progress=False)
    from beyond.agents.factory import file_or_default

    weights = args.weights or file_or_default(_agent_config(args).local_planner.weights)
    model, card = load_planner(weights or SHIPPED_PLANNER)
    env_cfg = _env_config(args)
    from beyond.sim.pointnav import PointNavConfig

    pointnav = PointNavConfig(waypoint_lookahead=args.waypoint)
    result = evaluate_planner(model, dataset, env_cfg, args.episodes, progress=not args.quiet, pointnav=pointnav)
    result.update(regime=args.regime, waypoint=args.waypoint, split=args.split,
                  scenes=[args.first_scene, args.first_scene + args.scenes - 1],
                  resolution=[env_cfg.sensor.width, env_cfg.sensor.height], weights=str(weights or "shipped"))
    print(json.dumps(result))
    return 0


def cmd_plot_training(args) -> int:
    from beyond.eval.plot import plot_runs

    runs = {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        runs[label if sep else Path(item).name] = path if sep else item
    keys = [k for k in args.keys.split(",") if k]
    out = plot_runs(runs, keys, args.out, title=args.title or "", x=args.x)
    print(json.dumps({"out": str(out), "runs": list(runs), "keys": keys}))
    return 0


def cmd_bench(args) -> int:
    from beyond.agents.factory import file_or_default as weights
    from beyond.console import cpu_model

    config = _agent_config(args)
    if args.target == "sim":
        from beyond.sim.bench import bench_sim

        if args.scene is None:
            result = bench_sim(frames=args.frames, quick=args.quick)
        else:
            from beyond.sim.bench_mesh import bench_mesh_builtin, bench_mesh_file

            frames, repeats = (10, 1) if args.quick else (min(args.frames, 100), 5)
            result = (bench_mesh_builtin(frames, repeats) if args.scene == "builtin"
                      else bench_mesh_file(args.scene, frames, repeats))
    elif args.target == "map":
        from beyond.mapping.bench import bench_map

        result = bench_map(frames=10, repeats=1) if args.quick else bench_map()
    elif args.target == "seg":
        from beyond.perception.bench import bench_seg

        result = bench_seg(repeats=10 if args.quick else 50, weights=weights(config.perception.weights))
    elif args.target == "plan":
        from beyond.planning.bench import bench_plan

        result = bench_plan(repeats=2) if args.quick else bench_plan()
    elif args.target == "planner":
        from beyond.policies.bench import bench_planner

        result = bench_planner(repeats=20 if args.quick else 200, weights=weights(config.local_planner.weights))
    elif args.target == "agent":
        from beyond.agents.bench import bench_agent

        result = bench_agent(steps=40 if args.quick else 300, decoding=args.decoding,
                             config=config.with_kinds(args.perception or "learned", args.local_planner))
    elif args.target == "policy":
        from beyond.policies.bench import bench_policy

        result = bench_policy(repeats=20 if args.quick else 200, decoding=args.decoding,
                              weights=weights(config.global_policy.weights))
    else:  # pragma: no cover - argparse restricts choices
        raise ValueError(args.target)
    result["cpu"] = cpu_model()
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


def _add_pose_mix(s, default: list[float], note: str) -> None:
    s.add_argument("--pose-mix", dest="pose_mix", type=float, nargs=4, default=default,
                   metavar=("RANDOM", "VIEW_POINT", "NEAR_OBJECT", "NEAR_CLUTTER"),
                   help=f"shares of the four pose kinds ({note})")


def build_parser() -> argparse.ArgumentParser:
    from beyond.sim.apartment import PRESETS

    p = argparse.ArgumentParser(prog="beyond", description="BEyond ObjectNav: simulator, agents and tools")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scene", help="export a procedural apartment (scene JSON, or HM3D-layout glb for habitat-sim)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--seed", type=int, help="scene seed (any non-negative integer)")
    s.add_argument("--split", default="val", help="split to take the scene from when no --seed (default val)")
    s.add_argument("--index", type=int, default=0, help="index of the scene within the split")
    s.add_argument("--out", required=True, help="output scene.json (json), or the folder to export into (glb)")
    s.add_argument("--format", choices=["json", "glb"], default="json",
                   help="json: the box scene; glb: <out>/<id>/<id>.glb, .semantic.glb, .semantic.txt, stage config, "
                        "and <out>/beyond.scene_dataset_config.json, category_mapping.tsv (docs/scenes.md)")
    s.add_argument("--preset", default="standard", choices=list(PRESETS),
                   help="the homes: standard (3-10 rooms, 30-250 m2) or large (8-20 rooms, 150-400 m2)")
    s.add_argument("--png", help="also write a top-down picture")
    s.set_defaults(func=cmd_scene)

    s = sub.add_parser("generate", help="generate an episode dataset (ObjectNav-v1 or PointNav-v1 json.gz)")
    s.add_argument("--split", required=True, choices=["train", "val", "test"])
    s.add_argument("--task", choices=["objectnav", "pointnav"], default="objectnav")
    s.add_argument("--geodesic", help="geodesic start-to-goal range A:B in metres (PointNav: local 0.5:5, "
                                      "standard 1:30; default the config's 1:30)")
    s.add_argument("--scenes", type=_scenes_arg,
                   help="number of scenes (the split's first ones), or a folder of mesh scenes (.glb; docs/scenes.md)")
    s.add_argument("--first-scene", type=int, help="index of the first scene within the split")
    s.add_argument("--seeds", help="explicit scene seeds instead: 'A:B', 'N' or 'A,B,C'")
    s.add_argument("--episodes-per-scene", type=int)
    s.add_argument("--preset", choices=list(PRESETS),
                   help="the homes (default: the config's, standard): standard or large (8-20 rooms, 150-400 m2, "
                        "a long corridor, more clutter)")
    s.add_argument("--category-set", choices=["mp3d", "hm3d"],
                   help="ObjectNav goal categories (default: the config's, mp3d): mp3d, the 21 MP3D ones; hm3d, "
                        "HM3D's 6, the file carrying HM3D's task ids for habitat-lab")
    s.add_argument("--out", required=True, help="output directory; writes <split>.json.gz")
    s.add_argument("--quiet", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_generate)

    s = sub.add_parser("demo", help="render an MP4 of the oracle in an episode: RGB, depth, labels, map")
    s.add_argument("--dataset", help="episode dataset json.gz (default: generated from the config)")
    s.add_argument("--episode", type=int, default=0, help="index of the first episode")
    s.add_argument("--episodes", type=int, default=1)
    s.add_argument("--fps", type=int, default=8)
    s.add_argument("--out", required=True, help="output .mp4 (or .gif)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_args(s)
    s.set_defaults(func=cmd_demo)

    s = sub.add_parser("oracle", help="run the greedy ground-truth oracle on a dataset: success and SPL")
    s.add_argument("--dataset", help="episode dataset json.gz (default: generated from the config)")
    s.add_argument("--episodes", type=int, help="only the first N episodes")
    s.add_argument("--width", type=int, default=32)
    s.add_argument("--height", type=int, default=24)
    s.add_argument("--json", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_oracle)

    s = sub.add_parser("seg-data", help="render RGB-D frames with ground-truth category masks (segmentation data)")
    s.add_argument("--split", required=True, choices=["train", "val", "test"])
    s.add_argument("--frames", type=int, required=True, help="number of frames (rounded up to whole scenes)")
    s.add_argument("--frames-per-scene", type=int, default=100)
    s.add_argument("--first-scene", type=int, default=0, help="index of the first scene within the split")
    s.add_argument("--scenes", help="a folder of mesh scenes to render instead of the split's apartments (their "
                                    "semantic.glb gives the labels; docs/scenes.md)")
    s.add_argument("--scenes-per-shard", type=int, default=5)
    s.add_argument("--scale", type=int, default=1,
                   help="store frames downsampled by this factor (default 1: the challenge's resolution)")
    _add_pose_mix(s, [0.4, 0.3, 0.3, 0.0], "default 0.4 0.3 0.3 0; beyond.perception.seg_data")
    s.add_argument("--object-distance", dest="object_distance", type=float, nargs=2, default=[1.0, 4.0],
                   metavar=("MIN", "MAX"), help="metres from the object of the near_object poses (default 1 4)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--workers", type=int, default=1, help="rendering processes")
    s.add_argument("--out", required=True, help="output directory (a rerun completes it)")
    s.add_argument("--quiet", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_seg_data)

    s = sub.add_parser("hard-frames", help="frames of an agent's false and missed stops on an episode dataset "
                       "(train scenes), with ground-truth labels, for train-seg's hard_data")
    s.add_argument("--dataset", required=True, help="episode dataset (beyond generate --split train ...)")
    s.add_argument("--out", required=True, help="output directory (a rerun completes it)")
    s.add_argument("--agent", default="frontier+learned", help="the agent whose rollouts are mined (default "
                   "frontier+learned)")
    s.add_argument("--episodes", type=int, help="only the first N episodes")
    s.add_argument("--scale", type=int, default=4, help="store frames downsampled by this factor (default 4)")
    s.add_argument("--max-per-episode", dest="max_per_episode", type=int, default=4,
                   help="frames of each kind kept per episode (default 4)")
    s.add_argument("--min-gap", dest="min_gap", type=int, default=5, help="steps between two kept frames of one "
                   "kind (default 5)")
    s.add_argument("--workers", type=int, default=1, help="processes (the frames do not depend on it)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_hard_frames)

    s = sub.add_parser("stop-check-data", help="samples for the stop check: the regions the segmentation's stop "
                       "labels form on rendered frames, with the true category under them")
    s.add_argument("--split", required=True, choices=["train", "val", "test"])
    s.add_argument("--scenes", dest="num_scenes", type=int, required=True, help="number of scenes")
    s.add_argument("--first-scene", type=int, default=0, help="index of the first scene within the split")
    s.add_argument("--frames-per-scene", type=int, default=20)
    s.add_argument("--scenes-per-shard", type=int, default=10)
    _add_pose_mix(s, [0.2, 0.4, 0.2, 0.2], "default 0.2 0.4 0.2 0.2: mostly the close views of stops")
    s.add_argument("--weights", help="segmentation weights whose stop labels form the regions (default: shipped)")
    s.add_argument("--seed", type=int, default=11)
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--out", required=True, help="output directory (a rerun completes it)")
    s.add_argument("--quiet", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_stop_check_data)

    s = sub.add_parser("train-stop-check", help="train the stop check on stop-check-data samples; its threshold "
                       "keeps --keep-rate of the right val regions")
    s.add_argument("--train", required=True, help="samples of train scenes (beyond stop-check-data --split train)")
    s.add_argument("--val", required=True, help="samples of val scenes (the threshold is chosen on them)")
    s.add_argument("--out", required=True, help="weights file to write")
    s.add_argument("--epochs", type=int, default=12)
    s.add_argument("--batch-size", dest="batch_size", type=int, default=128)
    s.add_argument("--keep-rate", dest="keep_rate", type=float, default=0.98)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_stop_check)

    s = sub.add_parser("train-seg", help="train the segmentation network (seeded, resumable, TensorBoard)")
    s.add_argument("--config", help="YAML config (default: configs/segmentation.yaml)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value (repeatable)")
    s.add_argument("--train-data", dest="train_data", help="data set from 'beyond seg-data --split train'")
    s.add_argument("--val-data", dest="val_data", help="data set from 'beyond seg-data --split val'")
    s.add_argument("--steps", type=int)
    s.add_argument("--seed", type=int)
    s.add_argument("--device", default="auto", help="cpu, cuda or auto (default: cuda if available)")
    s.add_argument("--out", default="runs/seg", help="run directory (a rerun resumes it; default runs/seg)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_seg)

    s = sub.add_parser("eval-seg", help="segmentation figures on a data set: mIoU and per-category IoU")
    s.add_argument("--data", required=True, help="data set from 'beyond seg-data --split val'")
    s.add_argument("--weights", help="weights file (default: the shipped model)")
    s.add_argument("--threshold", type=float, default=0.55, help="confidence below which pixels are unlabelled")
    s.add_argument("--frames", type=int, help="only the first N frames")
    s.add_argument("--label-scale", type=int, dest="label_scale",
                   help="threshold at frame size / this (default: the perception's)")
    s.add_argument("--stop", action="store_true",
                   help="also score the learned agent's stop decision per frame (precision, recall, wrong STOPs)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_eval_seg)

    for name, what, config, out, func in (
            ("train-planner", "the local planner (PointNav on RGB-D) with DD-PPO", "planner.yaml", "runs/planner",
             cmd_train_planner),
            ("train-ddppo", "the end-to-end RGB-D DD-PPO ObjectNav baseline", "ddppo_objectnav.yaml", "runs/ddppo",
             cmd_train_ddppo),
            ("train-policy", "the BEyond global policy with PPO on the paper's reward", "policy.yaml",
             None, cmd_train_policy)):
        s = sub.add_parser(name, help=f"train {what} (resumable)")
        s.add_argument("--config", help=f"YAML config (default: configs/{config})")
        s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value (repeatable)")
        s.add_argument("--nproc", type=int, default=1, help="DD-PPO ranks on this machine (launches torchrun; default 1)")
        s.add_argument("--max-restarts", type=int, default=3, dest="max_restarts",
                       help="with --nproc > 1: times torchrun restarts the ranks after one dies; the run resumes "
                            "from its last checkpoint (default 3)")
        s.add_argument("--device", default="cpu", help="cpu (gloo across ranks) or cuda / cuda:K (NCCL across ranks, one GPU per rank; default cpu)")
        s.add_argument("--out", default=out, help=f"run directory (a rerun resumes it; default "
                                                  f"{out or 'runs/policy_<decoding>'})")
        if name == "train-policy":
            s.add_argument("--decoding", choices=["cartesian", "polar"],
                           help="the policy's output: a cell of the crop, or (rho, phi) (default: the config's)")
        s.add_argument("--stop-after", type=int, dest="stop_after", help="stop after N updates (checkpointed)")
        s.add_argument("--quiet", action="store_true")
        s.set_defaults(func=func)

    s = sub.add_parser("train-policy-head", help="train the global policy's spatial head on ground-truth goal "
                                                 "distances (supervised, DAgger rounds; beyond.rl.goal_head)")
    s.add_argument("--config", help="YAML file with a train: section of HeadTrainConfig keys (default: none)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value (repeatable)")
    s.add_argument("--decoding", choices=["cartesian", "polar"])
    s.add_argument("--out", help="run directory (default runs/policy_head_<decoding>)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_policy_head)

    s = sub.add_parser("eval-planner", help="PointNav figures of the local planner (success, SPL) on generated episodes")
    s.add_argument("--weights", help="planner weights, e.g. runs/planner/best.pt (default: the config's "
                                     "agent.local_planner.weights, the shipped ones)")
    s.add_argument("--regime", choices=["local", "standard"], default="local",
                   help="geodesic range: local 0.5-5 m (what A* hands the planner) or standard 1-30 m")
    s.add_argument("--split", choices=["train", "val", "test"], default="val")
    s.add_argument("--first-scene", type=int, default=20, dest="first_scene",
                   help="first scene of the split (default 20: val 0-19 are for tuning)")
    s.add_argument("--scenes", type=int, default=10)
    s.add_argument("--episodes", type=int, default=100)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--waypoint", type=float, default=0.0, metavar="METRES",
                   help="moving goals: the pointgoal reads the point this far along the path, as the agent's "
                        "local goal (default 0: the goal itself)")
    s.add_argument("--quiet", action="store_true")
    _add_config_args(s)
    s.set_defaults(func=cmd_eval_planner)

    s = sub.add_parser("plot-training", help="training curves of runs (metrics.jsonl) against frames, as PNG")
    s.add_argument("runs", nargs="+", help="run directories, optionally LABEL=DIR")
    s.add_argument("--keys", default="val/success,val/spl", help="comma-separated metrics (default val/success,val/spl)")
    s.add_argument("--title")
    s.add_argument("--x", choices=["frames", "sim_steps"], default="frames",
                   help="the x axis: frames (default) or simulator steps (the global policy's frames are decisions)")
    s.add_argument("--out", required=True, help="output .png")
    s.set_defaults(func=cmd_plot_training)

    s = sub.add_parser("bench", help="benchmarks, printed as JSON")
    s.add_argument("target", choices=["sim", "map", "plan", "seg", "planner", "policy", "agent"])
    s.add_argument("--json", action="store_true", help="one JSON object on one line")
    s.add_argument("--frames", type=int, default=300, help="frames per measurement (sim)")
    s.add_argument("--scene", help="sim: the mesh rasteriser on a .glb scene file, or 'builtin' (an exported apartment "
                                   "beside the box renderer, and its 200 k-triangle tessellation)")
    s.add_argument("--quick", action="store_true", help="fewer repeats (for tests)")
    s.add_argument("--decoding", choices=["cartesian", "polar"], default="cartesian",
                   help="the global policy's decoding (policy, agent; default cartesian)")
    s.add_argument("--perception", choices=["gt", "learned"],
                   help="agent: agent.perception.kind (default learned, the deployed agent's)")
    s.add_argument("--local-planner", choices=["greedy", "learned"], dest="local_planner",
                   help="agent: agent.local_planner.kind (default: the config's, the learned planner)")
    _add_config_args(s)  # weights: --set agent.global_policy.weights=FILE (policy, agent), agent.perception.weights
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("eval", help="evaluate agents on episodes (resumable, parallel): success, SPL, SoftSPL, DTG")
    s.add_argument("--agent", action="append", required=True,
                   help="agent to evaluate: random, oracle, frontier, ddppo, beyond or beyond-polar, with optional "
                        "suffixes for config keys (+learned, +planner, +greedy, +k<N>, +nohandover, +direct, "
                        "+sample; repeatable; all on the same episodes). Its options and weights are the config's "
                        "agent: section (--set agent.global_policy.weights=runs/policy_polar/best.pt); results go to "
                        "<out>/<label>.jsonl, the label naming the suffixes and any weights that are not the "
                        "shipped ones (beyond-polar+learned@policy-1a2b3c4d)")
    s.add_argument("--perception", choices=["gt", "learned"],
                   help="agent.perception.kind: segmentation of the agents that map categories, the simulator's "
                        "ground truth (gt) or the network of agent.perception.weights (learned)")
    s.add_argument("--local-planner", choices=["greedy", "learned"], dest="local_planner",
                   help="agent.local_planner.kind: the greedy turn-then-step controller or the learned planner "
                        "of agent.local_planner.weights (default 'default': greedy for frontier, learned for beyond)")
    s.add_argument("--split", choices=["train", "val", "test"],
                   help="split of the generated episodes (default: the config's); with --dataset, a check")
    s.add_argument("--episodes", type=int, help="only the first N episodes")
    s.add_argument("--dataset", help="episode dataset json.gz (default: generated from the config)")
    s.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    s.add_argument("--shard", help="i/n: only the episodes k with k %% n == i")
    s.add_argument("--out", default="runs/eval", help="directory of the results, <agent>.jsonl (default runs/eval)")
    s.add_argument("--video", metavar="DIR", help="also write one MP4 per episode to DIR/<agent>/<episode_id>.mp4")
    s.add_argument("--video-episodes", type=int, dest="video_episodes", metavar="K",
                   help="with --video: videos of the first K episodes only (default: every episode)")
    s.add_argument("--seed", type=int, default=0, help="base seed of the agents' random numbers (default 0)")
    s.add_argument("--json", action="store_true", help="print one JSON object: summaries and ranking")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_args(s)
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("compare", help="results files side by side on their shared episodes, with paired "
                                       "differences against the first")
    s.add_argument("results", nargs="+", help="results files written by beyond eval (<agent>.jsonl); the first is "
                                              "the baseline; A.jsonl,B.jsonl pools one agent's files of several "
                                              "datasets")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--twins", action="store_true",
                   help="the files hold the same episodes in other scene files (a procedural dataset and its "
                        "mesh twin, scripts/mesh_twin_dataset.py): pair episodes by id and category")
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser("failures", help="why the episodes of a results file failed: wrong STOPs by target and "
                                        "true category, time-outs by kind")
    s.add_argument("results", help="results file written by beyond eval (<agent>.jsonl)")
    s.add_argument("--frames", metavar="DIR", help="also write the frame that fired each wrong STOP (replayed)")
    s.add_argument("--dataset", help="the episode dataset, if it moved since the evaluation")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_failures)

    s = sub.add_parser("show", help="replay one recorded episode with its agent: PNG frames (the agent's map, the "
                                    "policy's goals) and its trajectory")
    s.add_argument("results", help="results file written by beyond eval (<agent>.jsonl)")
    s.add_argument("--episode", required=True, help="episode id")
    s.add_argument("--out", required=True, help="output directory for frame_NNNN.png and trajectory.png")
    s.add_argument("--every", type=int, default=1, help="write every K-th frame (the first and last always)")
    s.add_argument("--dataset", help="the episode dataset, if it moved since the evaluation")
    s.set_defaults(func=cmd_show)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from beyond.console import announce_compilation

    announce_compilation()
    try:
        return args.func(args)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        print(f"beyond {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
