import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("MLFLOW_TRACKING_URI", "")  # tests choose their own store


@pytest.fixture
def rng():
    return torch.Generator().manual_seed(1234)
