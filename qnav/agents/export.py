"""A brain as a file a robot runs without qnav: ONNX (onnxruntime, TensorRT, ...) or TorchScript (libtorch).

Both take `observation` (batch, obs_dim) float32, the 152 values of docs/world.md (155 with the goal inputs), and
return `q_values` (batch, 4) float32 and the greedy `action` (batch,) int64: 0 left, 1 right, 2 forward,
3 backward. The observation layout, the action names and where the brain came from travel inside the file: ONNX
metadata_props, TorchScript's extra file `qnav.json`, both under the key `qnav`.
"""

from __future__ import annotations

import json
import warnings
from enum import StrEnum
from pathlib import Path
from typing import Any

import torch

from qnav.agents.brain import Brain

METADATA_KEY = "qnav"  # the ONNX metadata_props key, and TorchScript's extra file qnav.json
INPUT, OUTPUTS = "observation", ("q_values", "action")


class ExportFormat(StrEnum):
    onnx = "onnx"  # brain.onnx: onnxruntime, TensorRT, OpenVINO, ...
    torchscript = "torchscript"  # brain.pt: libtorch's torch::jit::load (TorchScript is deprecated in torch 2.13)


SUFFIX = {ExportFormat.onnx: ".onnx", ExportFormat.torchscript: ".pt"}


class DeployedBrain(torch.nn.Module):
    """observation (batch, obs_dim) -> (Q-values (batch, n_actions), greedy action (batch,)): what a robot asks."""

    def __init__(self, network: torch.nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q_values = self.network(observation)
        return q_values, q_values.argmax(dim=-1)


def deployment_metadata(brain: Brain) -> dict[str, Any]:
    """What a robot needs to feed the model and read its answer: the input and output layouts, from brain.json."""
    spec = brain.spec
    return {
        "format": "qnav-deployed-brain/1",
        "inputs": {INPUT: {"shape": ["batch", spec["observation"]["obs_dim"]], "dtype": "float32"}},
        "outputs": {
            OUTPUTS[0]: {"shape": ["batch", len(spec["actions"])], "dtype": "float32"},
            OUTPUTS[1]: {"shape": ["batch"], "dtype": "int64", "values": spec["actions"]},
        },
        "observation": spec["observation"],
        "actions": spec["actions"],
        "network": spec["network"],
        "scenario": spec.get("scenario", {}).get("name"),
        "planner": spec.get("planner"),
        "qnav_version": spec.get("qnav_version"),
        "provenance": spec.get("provenance"),
    }


def export_brain(brain: Brain, path: str | Path, format: ExportFormat = ExportFormat.onnx) -> Path:
    """Write `brain` to `path` as `format`, with `deployment_metadata` inside; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = DeployedBrain(brain.network.cpu()).eval()
    metadata = json.dumps(deployment_metadata(brain), default=str)
    if format is ExportFormat.onnx:
        _export_onnx(model, brain.spec["observation"]["obs_dim"], path, metadata)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # deprecated, and still what libtorch loads
            scripted = torch.jit.script(model)
        torch.jit.save(scripted, str(path), _extra_files={f"{METADATA_KEY}.json": metadata})
    return path


def _export_onnx(model: DeployedBrain, obs_dim: int, path: Path, metadata: str) -> None:
    import onnx  # qnav[export]

    example = torch.zeros(2, obs_dim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # torch's exporter uses its own deprecated pytree API
        program = torch.onnx.export(
            model,
            (example,),
            input_names=[INPUT],
            output_names=list(OUTPUTS),
            dynamic_shapes=({0: torch.export.Dim("batch")},),
            dynamo=True,
            verbose=False,
        )
    proto = program.model_proto
    onnx.helper.set_model_props(proto, {METADATA_KEY: metadata})
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The `deployment_metadata` inside an exported brain (ONNX or TorchScript)."""
    path = Path(path)
    if path.suffix == SUFFIX[ExportFormat.onnx]:
        import onnx

        props = {prop.key: prop.value for prop in onnx.load(str(path), load_external_data=False).metadata_props}
        return json.loads(props[METADATA_KEY])
    extra = {f"{METADATA_KEY}.json": ""}
    torch.jit.load(str(path), _extra_files=extra)
    return json.loads(extra[f"{METADATA_KEY}.json"])
