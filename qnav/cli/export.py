"""`qnav export`: a brain as one file a robot runs without qnav (ONNX or TorchScript), its layout inside."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from qnav import tracking
from qnav.agents.brain import BrainError, load_brain
from qnav.agents.export import SUFFIX, ExportFormat, export_brain
from qnav.cli import schema
from qnav.cli.app import fail, hydra_app, run_dir
from qnav.sim import ConfigError


@dataclass
class ExportConfig:
    brain: str = "pretrained:dynamic"  # a brain folder, runs:/<id>/brain, models:/<name>@<alias> or pretrained:<name>
    format: ExportFormat = ExportFormat.onnx  # onnx (onnxruntime, TensorRT, ...) or torchscript (libtorch)
    output: str | None = None  # the file to write; null: brain.onnx (brain.pt) in the run dir
    tracking_uri: str | None = None  # the store of runs:/ and models:/ brains; null: $MLFLOW_TRACKING_URI or outputs/

    def __post_init__(self) -> None:
        suffix = SUFFIX[self.format]
        if self.output is not None and Path(self.output).suffix != suffix:
            raise ConfigError(f"output: format={self.format} writes a {suffix} file, got {self.output!r}")


schema.SCHEMAS["export"] = ExportConfig  # the command's schema lives beside it


@hydra_app("export")
def main(cfg: ExportConfig) -> None:
    tracking.point_at_store(cfg.tracking_uri, cfg.brain)
    try:
        brain = load_brain(cfg.brain)
    except (FileNotFoundError, BrainError) as error:
        fail(str(error))
    path = Path(cfg.output) if cfg.output is not None else run_dir() / f"brain{SUFFIX[cfg.format]}"
    export_brain(brain, path, cfg.format)
    actions = ", ".join(brain.spec["actions"])
    print(f"wrote {path}: observation ({brain.spec['observation']['obs_dim']} values) -> q_values, action ({actions})")
