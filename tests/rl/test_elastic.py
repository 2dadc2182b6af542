"""Fault tolerance: a rank killed mid-run under torchrun comes back without a person (torchrun's
elastic restart, ``--max-restarts``) and the run ends where an uninterrupted one does."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

WORKER = Path(__file__).with_name("elastic_worker.py")


def _torchrun(out: Path, kill_at: int, max_restarts: int) -> subprocess.CompletedProcess:
    env = os.environ | {"BEYOND_DIST_TIMEOUT_S": "30", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
           f"--max-restarts={max_restarts}", "--monitor-interval=0.5", str(WORKER), str(out), str(kill_at)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed unavailable")
def test_a_rank_killed_mid_run_is_restarted_and_the_run_ends_as_an_uninterrupted_one(tmp_path):
    straight = _torchrun(tmp_path / "straight", kill_at=0, max_restarts=0)
    assert straight.returncode == 0, straight.stderr[-2000:]
    # rank 1 dies at its 14th env step: inside update 4 of 6 (4 steps an update), after 3 checkpoints
    killed = _torchrun(tmp_path / "killed", kill_at=14, max_restarts=1)
    assert killed.returncode == 0, killed.stderr[-2000:]
    # it did die (rank 0 may abort on the broken connection before torchrun sees rank 1 exit, so
    # which rank torchrun names as failed is a race; the crash marker is not) ...
    assert (tmp_path / "killed" / "rank1_crashed").read_text() == "14"
    assert "failed (exitcode: " in killed.stderr
    assert "rank 0 attempt 1: frames 96" in killed.stdout and "rank 1 attempt 1: frames 96" in killed.stdout  # ... and came back
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "killed" / "checkpoint.pt", weights_only=True)
    assert a["update"] == b["update"] == 6 and a["frames"] == b["frames"] == 96
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    # without a restart allowed, the same crash ends the run with an error
    failed = _torchrun(tmp_path / "failed", kill_at=14, max_restarts=0)
    assert failed.returncode != 0
