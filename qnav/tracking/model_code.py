"""What the brain's MLflow model carries so that it installs where qnav is on no package index.

`mlflow.pyfunc.log_model(..., **portable_model_arguments(obs_dim, folder))`: qnav's own code rides inside the
model (`code_paths`; MLflow puts it on `sys.path` when it loads the model), its requirements are packages that
PyPI has (torch, numpy, gymnasium, safetensors, at the versions that logged it), and an input example shows
what `predict` takes. `pip_requirements=["qnav==0.1.0"]` would instead need qnav on an index.
"""

from __future__ import annotations

import shutil
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

import qnav

REQUIREMENTS = ("torch", "numpy", "gymnasium", "safetensors")  # what loading a brain and predicting imports


def pinned(name: str) -> str:
    """`name==<installed version>`, without a local build tag (torch's `+cpu` is no PyPI version)."""
    return f"{name}=={metadata.version(name).split('+')[0]}"


def portable_model_arguments(obs_dim: int, folder: str | Path) -> dict[str, Any]:
    """`log_model` keyword arguments: a copy of qnav's code (no caches, no shipped weights) made in `folder`,
    the pinned requirements, an input example of two observations."""
    code = Path(folder) / "qnav"
    shutil.copytree(
        Path(qnav.__file__).parent, code, ignore=shutil.ignore_patterns("__pycache__", "*.safetensors", "*.pt2")
    )
    return {
        "code_paths": [str(code)],
        "pip_requirements": [pinned(name) for name in REQUIREMENTS],
        "input_example": np.zeros((2, obs_dim), dtype=np.float32),
    }
