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
