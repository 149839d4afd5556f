"""The brains qnav ships: the default recipe trained on each preset (`brain=pretrained:<name>`).

Each folder holds what `save_brain` writes, with its provenance in brain.json (`provenance`: the training
config, commit, wall time, frames and the final evaluation's figures). `make brains` retrains and replaces them.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

PREFIX = "pretrained:"


def available() -> list[str]:
    """Names of the shipped brains."""
    root = files(__name__)
    return sorted(entry.name for entry in root.iterdir() if entry.is_dir() and (entry / "brain.json").is_file())


def resolve(location: str) -> Path:
    """The folder of `pretrained:<name>`, wherever qnav is installed."""
    name = location.removeprefix(PREFIX)
    if name not in available():
        raise FileNotFoundError(f"no pretrained brain {name!r} (shipped: {', '.join(available()) or 'none'})")
    return Path(str(files(__name__) / name))
