"""The robot's brain: a trained Q-network saved as `brain.safetensors` + `brain.json`, never pickled."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

import qnav
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.sim import ACTION_NAMES, VALUES_PER_RAY, ScenarioConfig

WEIGHTS, SPEC = "brain.safetensors", "brain.json"


class BrainMismatchError(ValueError):
    """A brain loaded into a scenario whose observation means something else."""


def observation_layout(scenario: ScenarioConfig) -> dict[str, Any]:
    """What each input of the network means: the sensor settings that shape the observation."""
    sensor = scenario.sensor
    return {
        "obs_dim": sensor.obs_dim,
        "n_rays": sensor.n_rays,
        "ray_angles": [round(a, 6) for a in sensor.ray_angles()],
        "direction": str(sensor.direction),
        "max_range": sensor.max_range,
        "circle_range": str(sensor.circle_range),
        "normalize_velocity": sensor.normalize_velocity,
        "values_per_ray": list(VALUES_PER_RAY),
        "own": ["vx", "vy"],
    }


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


@dataclass
class Brain:
    network: QNetwork
    spec: dict[str, Any]

    def check_compatible(self, scenario: ScenarioConfig) -> None:
        """Raise `BrainMismatchError` naming every observation setting that differs from the brain's."""
        mine, theirs = self.spec["observation"], observation_layout(scenario)
        diffs = [f"{k}: brain {mine.get(k)!r} vs scenario {theirs[k]!r}" for k in theirs if mine.get(k) != theirs[k]]
        if diffs:
            trained = self.spec.get("scenario", {}).get("name", "?")
            raise BrainMismatchError(
                f"brain trained on {trained!r} does not match scenario {scenario.name!r}: " + "; ".join(diffs)
            )

    @torch.no_grad()
    def act(self, observation: torch.Tensor) -> torch.Tensor:
        """Greedy actions (B,) for observations (B, obs_dim)."""
        return self.network(observation).argmax(dim=-1)

    def policy(self, env) -> torch.nn.Module:
        """A greedy TorchRL policy (observation -> action) for `env`, after checking it matches the brain."""
        from torchrl.modules import QValueActor

        self.check_compatible(env.scenario)
        return QValueActor(self.network, in_keys=["observation"], spec=env.action_spec_unbatched)


def save_brain(directory: str | Path, network: QNetwork, scenario: ScenarioConfig, extra: dict | None = None) -> Path:
    """Write brain.safetensors and brain.json into `directory` (each via a temporary file and a rename)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    spec = {
        "format": "qnav-brain/1",
        "qnav_version": qnav.__version__,
        "network": _jsonable(asdict(network.spec)),
        "observation": observation_layout(scenario),
        "actions": list(ACTION_NAMES),
        "scenario": _jsonable(asdict(scenario)),
        **(extra or {}),
    }
    weights = {k: v.detach().cpu().contiguous() for k, v in network.state_dict().items()}
    _atomic(directory / WEIGHTS, lambda path: save_file(weights, path))
    _atomic(directory / SPEC, lambda path: Path(path).write_text(json.dumps(spec, indent=2)))
    return directory


def _atomic(target: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_brain(location: str | Path, device: str | torch.device = "cpu") -> Brain:
    """A brain from a folder holding brain.json + brain.safetensors, or from MLflow: `runs:/<run id>/brain`."""
    location = str(location)
    if location.startswith(("runs:/", "models:/", "mlflow-artifacts:")):
        import mlflow

        location = mlflow.artifacts.download_artifacts(artifact_uri=location)
    folder = Path(location)
    if folder.is_file():
        folder = folder.parent
    if not (folder / SPEC).exists() or not (folder / WEIGHTS).exists():
        raise FileNotFoundError(f"no brain at {location}: expected {SPEC} and {WEIGHTS} there")
    spec = json.loads((folder / SPEC).read_text())
    network_spec = NetworkConfig(**spec["network"])
    network = QNetwork(network_spec, spec["observation"]["obs_dim"], len(spec["actions"]))
    network.load_state_dict(load_file(folder / WEIGHTS, device=str(device)))
    return Brain(network.to(device).eval(), spec)
