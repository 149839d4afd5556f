"""An exported brain acts as the brain does: ONNX in onnxruntime and TorchScript find the same actions as torch on
observations recorded from the simulator, and carry the observation layout."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from qnav.agents import load_brain
from qnav.agents.export import ExportFormat, export_brain, read_metadata
from qnav.sim import World, make_scenario

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def recorded():
    """The shipped dynamic brain and 256 observations from its own greedy rollout in 8 worlds."""
    brain = load_brain("pretrained:dynamic")
    world = World(make_scenario("dynamic"), 8, seed=3)
    observations = []
    for _ in range(32):
        observations.append(world.obs.clone())
        out = world.step(brain.act(world.obs))
        done = out.terminated | out.truncated
        if bool(done.any()):
            world.reset(done)
    return brain, torch.cat(observations)


@pytest.mark.heavy
def test_onnx_brain_in_onnxruntime_finds_the_same_actions(recorded, tmp_path):
    import onnxruntime

    brain, observations = recorded
    path = export_brain(brain, tmp_path / "brain.onnx", ExportFormat.onnx)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["observation"]
    q_values, actions = session.run(["q_values", "action"], {"observation": observations.numpy()})
    with torch.no_grad():
        expected_q = brain.network(observations).numpy()
    np.testing.assert_allclose(q_values, expected_q, atol=1e-5)
    assert (actions == brain.act(observations).numpy()).all()
    assert len(np.unique(actions)) > 1  # the recording exercises more than one action
    single, _ = session.run(None, {"observation": observations[:1].numpy()})  # any batch size
    assert single.shape == (1, 4)
    metadata = read_metadata(path)
    assert metadata["observation"] == brain.spec["observation"] and metadata["observation"]["obs_dim"] == 152
    assert metadata["outputs"]["action"]["values"] == ["left", "right", "forward", "backward"]


def test_torchscript_brain_finds_the_same_actions(recorded, tmp_path):
    brain, observations = recorded
    path = export_brain(brain, tmp_path / "brain.pt", ExportFormat.torchscript)
    scripted = torch.jit.load(str(path))
    q_values, actions = scripted(observations)
    assert torch.equal(actions, brain.act(observations))
    assert read_metadata(path)["observation"]["values_per_ray"] == brain.spec["observation"]["values_per_ray"]


@pytest.mark.slow  # a qnav process: about 15 s
def test_qnav_export_writes_the_file_and_refuses_a_wrong_suffix(tmp_path):
    from qnav.cli.export import ExportConfig
    from qnav.sim import ConfigError

    command = [sys.executable, "-m", "qnav.cli", "export", "brain=pretrained:stationary", "format=torchscript"]
    wrote = subprocess.run(
        [*command, f"output={tmp_path}/robot/brain.pt", f"hydra.run.dir={tmp_path}/run"], capture_output=True, text=True
    )
    assert wrote.returncode == 0, wrote.stderr[-2000:]
    assert read_metadata(tmp_path / "robot" / "brain.pt")["scenario"] == "stationary"
    with pytest.raises(ConfigError, match=r"output: format=onnx writes a \.onnx file, got 'brain\.pt'"):
        ExportConfig(output="brain.pt")  # the command prints it as one line, exit code 2, before any run dir
