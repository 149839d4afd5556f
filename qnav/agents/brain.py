"""The robot's brain: a trained Q-network saved as `brain.safetensors` + `brain.json`, never pickled."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

import qnav
from qnav import brains
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.sim import ACTION_NAMES, VALUES_PER_RAY, ConfigError, ScenarioConfig

WEIGHTS, SPEC = "brain.safetensors", "brain.json"
MLFLOW_URIS = ("runs:/", "models:/", "mlflow-artifacts:")  # brains read from the store mlflow points at


class BrainError(ValueError):
    """A brain that cannot be used: its files are malformed, or it does not fit the scenario."""


class BrainMismatchError(BrainError):
    """A brain loaded into a scenario whose observation means something else."""


class BrainFormatError(BrainError):
    """brain.json or brain.safetensors is not what `save_brain` writes."""


def observation_layout(scenario: ScenarioConfig) -> dict[str, Any]:
    """What each input of the network means: the sensor settings that shape the observation, and the extras after
    the laser's values (with the goal inputs, the length their distance is divided by)."""
    sensor = scenario.sensor
    layout = {
        "obs_dim": sensor.obs_dim,
        "n_rays": sensor.n_rays,
        "ray_angles": [round(a, 6) for a in sensor.ray_angles()],
        "direction": str(sensor.direction),
        "max_range": sensor.max_range,
        "circle_range": str(sensor.circle_range),
        "normalize_velocity": sensor.normalize_velocity,
        "values_per_ray": list(VALUES_PER_RAY),
        "own": ["vx", "vy"],
        "extras": list(sensor.extras),
    }
    if sensor.goal_inputs:
        layout["distance_scale"] = sensor.goal_range
    return layout


def recorded_layout(observation: dict[str, Any]) -> dict[str, Any]:
    """A saved layout with the fields that brains (and Q-tables) saved before them lack filled in: no extras."""
    return {"extras": [], **observation}


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


@dataclass
class Brain:
    network: QNetwork
    spec: dict[str, Any]

    def check_compatible(self, scenario: ScenarioConfig) -> None:
        """Raise `BrainMismatchError` naming every observation setting that differs from the brain's."""
        mine, theirs = recorded_layout(self.spec["observation"]), observation_layout(scenario)
        diffs = {k: f"{k}: brain {mine.get(k)!r} vs scenario {theirs[k]!r}" for k in theirs if mine.get(k) != theirs[k]}
        if "extras" in diffs:  # name the setting the brain needs; the distance's scale goes with it
            diffs.pop("distance_scale", None)
            diffs["extras"] += f" (trained with scenario.sensor.goal_inputs={str(bool(mine['extras'])).lower()})"
        elif "distance_scale" in diffs and mine.get("distance_scale") is not None:  # the goal inputs' length
            diffs["distance_scale"] += f" (trained with scenario.sensor.goal_range={mine['distance_scale']})"
        if diffs:
            trained = self.spec.get("scenario", {}).get("name", "?")
            raise BrainMismatchError(
                f"brain trained on {trained!r} does not match scenario {scenario.name!r}: " + "; ".join(diffs.values())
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


def annotate_brain(directory: str | Path, **fields: Any) -> None:
    """Add top-level fields to a saved brain's brain.json (e.g. its provenance once it has been evaluated)."""
    path = Path(directory) / SPEC
    spec = json.loads(path.read_text()) | _jsonable(fields)
    _atomic(path, lambda tmp: Path(tmp).write_text(json.dumps(spec, indent=2)))


def _atomic(target: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a plain open() would make it (mkstemp's files are private)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_brain(location: str | Path, device: str | torch.device = "cpu") -> Brain:
    """A brain from a folder holding brain.json + brain.safetensors, from MLflow (`runs:/<run id>/brain`), or
    one that qnav ships (`pretrained:dynamic`, `pretrained:stationary`, `pretrained:waterworld`)."""
    location = str(location)
    if location.startswith(brains.PREFIX):
        location = str(brains.resolve(location))
    if location.startswith(MLFLOW_URIS):
        import mlflow

        location = mlflow.artifacts.download_artifacts(artifact_uri=location)
    folder = Path(location)
    if folder.is_file():
        folder = folder.parent
    if (folder / "artifacts" / "brain" / SPEC).exists():  # an MLflow model of a brain (qnav.tracking.brain_model)
        folder = folder / "artifacts" / "brain"
    if not (folder / SPEC).exists() or not (folder / WEIGHTS).exists():
        raise FileNotFoundError(f"no brain at {location}: expected {SPEC} and {WEIGHTS} there")
    spec = read_spec(folder / SPEC)
    network = QNetwork(NetworkConfig(**spec["network"]), spec["observation"]["obs_dim"], len(spec["actions"]))
    try:  # safetensors only: a tensor file is never unpickled
        weights = load_file(folder / WEIGHTS, device=str(device))
        network.load_state_dict(weights)
    except (SafetensorError, OSError) as error:
        raise BrainFormatError(f"{folder / WEIGHTS}: not a safetensors file ({error})") from None
    except RuntimeError as error:  # missing, unexpected or misshapen tensors
        detail = str(error).splitlines()[1:2] or [str(error)]
        raise BrainFormatError(
            f"{folder / WEIGHTS}: weights do not fit brain.json's network: {detail[0].strip()}"
        ) from None
    return Brain(network.to(device).eval(), spec)


def read_spec(path: Path) -> dict[str, Any]:
    """brain.json, checked field by field: `BrainFormatError` names the first thing missing or wrong."""
    try:
        spec = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise BrainFormatError(f"{path}: not JSON ({error})") from None

    def need(mapping: Any, key: str, kind: type, where: str) -> Any:
        if not isinstance(mapping, dict) or key not in mapping:
            raise BrainFormatError(f"{path}: missing {where}")
        value = mapping[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise BrainFormatError(f"{path}: {where} must be {kind.__name__}, got {value!r}")
        return value

    network = need(spec, "network", dict, "network")
    need(need(spec, "observation", dict, "observation"), "obs_dim", int, "observation.obs_dim")
    actions = need(spec, "actions", list, "actions")
    if actions != list(ACTION_NAMES):
        raise BrainFormatError(f"{path}: actions must be {list(ACTION_NAMES)}, got {actions!r}")
    if spec["observation"]["obs_dim"] <= 0:
        raise BrainFormatError(f"{path}: observation.obs_dim must be > 0, got {spec['observation']['obs_dim']}")
    try:  # an unknown field is a TypeError naming it
        NetworkConfig(**network)
    except (ConfigError, ValueError, TypeError) as error:
        raise BrainFormatError(f"{path}: network: {error}") from None
    return spec
