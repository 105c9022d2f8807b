import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # models/ -> import e2enav_train

import torch  # noqa: E402

torch.set_num_threads(2)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    from e2enav_train.synthetic import generate
    root = tmp_path_factory.mktemp("synthetic")
    generate(root, frames=160, seed=3, eval_frames=60)
    return root


@pytest.fixture
def train_pair(tmp_path, synth_root):
    """Train a small model on the synthetic data twice, without and with `flags`: (the plain run's
    log, the flagged run's log, the flagged run's best.pt summary). The trainer tests' A/B shape."""
    import json
    from e2enav_train import train

    def run(model: str, flags: list[str], epochs: int = 1):
        base = ["--model", model, "--data", str(synth_root), "--epochs", str(epochs), "--batch", "16", "--chunk", "8",
                "--max-frames", "50", "--no-progress"]
        train.main(base + ["--out", str(tmp_path / "plain")])
        train.main(base + ["--out", str(tmp_path / "flagged"), *flags])
        logs = [json.loads((tmp_path / d / "log.json").read_text()) for d in ("plain", "flagged")]
        summary = torch.load(tmp_path / "flagged" / "best.pt", weights_only=False)["summary"]
        return logs[0], logs[1], summary
    return run
