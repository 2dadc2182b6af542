"""The mesh twin of a procedural ObjectNav dataset: every apartment of DATASET exported in HM3D's
layout under OUT (``beyond.sim.mesh_export.mesh_twin``), and OUT/val.json.gz, the same episodes
with their scene ids pointing at the exported files, so that an agent can be evaluated through the
mesh path and the box path on the same episodes:

    python scripts/mesh_twin_dataset.py data/objectnav_hidden3m/val.json.gz data/mesh_twin_hidden3m
    beyond eval --agent oracle --dataset data/objectnav_hidden3m/val.json.gz --out runs/eval_mesh_twin/box
    beyond eval --agent oracle --dataset data/mesh_twin_hidden3m/val.json.gz \
        --set env.scenes_dir=data/mesh_twin_hidden3m --out runs/eval_mesh_twin/mesh
    beyond compare --twins runs/eval_mesh_twin/box/oracle.jsonl runs/eval_mesh_twin/mesh/oracle.jsonl
"""

import sys
from pathlib import Path

from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.mesh_export import mesh_twin

if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    source = ObjectNavDataset.load(sys.argv[1])
    twin = mesh_twin(source, sys.argv[2])
    path = twin.save(Path(sys.argv[2]) / "val.json.gz")
    print(f"{len(twin.scene_ids())} scenes exported, {len(twin.episodes)} episodes: {path}")
