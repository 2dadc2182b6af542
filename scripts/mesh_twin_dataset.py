"""The mesh twin of a procedural ObjectNav dataset: every apartment of DATASET exported in HM3D's
layout under OUT (``beyond scene --format glb``), and OUT/val.json.gz, the same episodes and goals
with their scene ids pointing at the exported files, so that an agent can be evaluated through the
mesh path and the box path on the same episodes:

    python scripts/mesh_twin_dataset.py data/objectnav_hidden/val.json.gz runs/mesh_twin
    beyond eval --agent oracle --dataset data/objectnav_hidden/val.json.gz --out runs/eval_box
    beyond eval --agent oracle --dataset runs/mesh_twin/val.json.gz --set env.scenes_dir=runs/mesh_twin \\
        --out runs/eval_mesh
    beyond compare runs/eval_box/oracle.jsonl runs/eval_mesh/oracle.jsonl
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from beyond.sim.apartment import generate_apartment
from beyond.sim.dataset import ObjectNavDataset, goals_key, scene_basename, scene_preset, scene_seed
from beyond.sim.mesh_export import export_scene
from beyond.sim.splits import split_of_seed


def main(dataset_path: str, out: str) -> None:
    ds = ObjectNavDataset.load(dataset_path)
    out_dir = Path(out)
    ids = {}
    for scene_id in ds.scene_ids():
        seed = scene_seed(scene_id)
        scene = generate_apartment(seed, split_of_seed(seed) or "", preset=scene_preset(scene_id))
        name = scene_basename(scene_id)
        export_scene(scene, out_dir, name)
        ids[scene_id] = f"{name}/{name}.glb"
    episodes = [replace(e, scene_id=ids[e.scene_id]) for e in ds.episodes]
    goals = {}
    for e, twin in zip(ds.episodes, episodes):
        goals[goals_key(twin.scene_id, twin.object_category)] = ds.goals_by_category[e.goals_key]
    ObjectNavDataset(episodes, goals).save(out_dir / "val.json.gz")
    print(f"{len(ids)} scenes exported, {len(episodes)} episodes: {out_dir / 'val.json.gz'}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
