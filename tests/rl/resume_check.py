"""The exact-resume check the trainers share: train straight through; train, stop, resume; the
final checkpoints must hold the same update and bit-identical parameters."""

import torch


def check_exact_resume(train_fn, config, tmp_path, datasets, stop_after: int, updates: int):
    """Runs ``train_fn`` (``train_planner`` / ``train_policy``) both ways under ``tmp_path`` and
    asserts the resumed run ends where the straight one did; returns (straight, resumed) results."""
    straight = train_fn(config, tmp_path / "straight", progress=False, datasets=datasets)
    assert straight["finished"] and straight["frames"] == config.total_frames
    part = train_fn(config, tmp_path / "resumed", progress=False, datasets=datasets, stop_after=stop_after)
    assert not part["finished"] and part["update"] == stop_after
    rest = train_fn(config, tmp_path / "resumed", progress=False, datasets=datasets)
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)
    assert a["update"] == b["update"] == updates
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    return straight, rest
