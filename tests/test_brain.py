"""The brain file: weights and spec round-trip without pickle; a mismatched scenario is refused."""

import json

import pytest
import torch

from qnav.agents.brain import BrainFormatError, BrainMismatchError, annotate_brain, load_brain, save_brain
from qnav.agents.config import Head, NetworkConfig, Output
from qnav.agents.networks import QNetwork
from qnav.sim import make_scenario


@pytest.mark.parametrize(
    "spec",
    [
        NetworkConfig(),
        NetworkConfig(name="paper", output=Output.sigmoid),
        NetworkConfig(name="dueling", hidden=[32, 16], activation="relu", head=Head.dueling),
    ],
)
def test_round_trip_gives_the_same_actions(tmp_path, spec):
    network = QNetwork(spec, 152)
    save_brain(tmp_path, network, make_scenario("dynamic"))
    spec_json = json.loads((tmp_path / "brain.json").read_text())
    assert spec_json["observation"]["obs_dim"] == 152 and spec_json["actions"] == [
        "left",
        "right",
        "forward",
        "backward",
    ]
    brain = load_brain(tmp_path)
    obs = torch.randn(64, 152)
    assert torch.equal(brain.act(obs), network(obs).argmax(-1))
    brain.check_compatible(make_scenario("stationary"))  # same sensor: fine


def test_paper_output_is_bounded():
    q = QNetwork(NetworkConfig(output=Output.sigmoid), 152)(torch.randn(100, 152) * 10)
    assert torch.all((q > 0) & (q < 1))


def test_mismatched_observation_is_a_clear_error(tmp_path):
    save_brain(tmp_path, QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    brain = load_brain(tmp_path)
    with pytest.raises(BrainMismatchError, match="n_rays: brain 30 vs scenario 16"):
        brain.check_compatible(make_scenario("dynamic", sensor={"n_rays": 16}))
    with pytest.raises(BrainMismatchError, match="circle_range"):
        brain.check_compatible(make_scenario("waterworld"))


def test_missing_brain_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no brain at"):
        load_brain(tmp_path)


def test_brain_policy_drives_a_matching_torchrl_env(tmp_path):
    import qnav

    save_brain(tmp_path, QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    brain = load_brain(tmp_path)
    env = qnav.make_env("dynamic", num_envs=3, seed=0)
    td = env.rollout(5, brain.policy(env), break_when_any_done=False)
    assert torch.equal(td["action"], brain.act(td["observation"]))
    with pytest.raises(BrainMismatchError):
        brain.policy(qnav.make_env("dynamic", num_envs=1, sensor={"max_range": 200.0}))


def test_an_unknown_pretrained_brain_names_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="no pretrained brain 'nosuch'"):
        load_brain("pretrained:nosuch")


def test_annotated_provenance_is_kept_and_the_weights_load(tmp_path):
    network = QNetwork(NetworkConfig(hidden=[8]), 152)
    folder = save_brain(tmp_path / "brain", network, make_scenario("dynamic"))
    annotate_brain(folder, provenance={"commit": "abc", "figures": {"dynamic": {"reward_per_step": 0.02}}})
    brain = load_brain(folder)
    assert brain.spec["provenance"]["figures"]["dynamic"]["reward_per_step"] == 0.02
    assert brain.spec["network"]["hidden"] == [8]
    obs = torch.randn(5, 152)
    assert torch.equal(brain.act(obs), network(obs).argmax(-1))


def test_weights_that_do_not_fit_brain_json_are_a_clear_error(tmp_path):
    folder = save_brain(tmp_path / "brain", QNetwork(NetworkConfig(hidden=[8]), 152), make_scenario("dynamic"))
    spec = json.loads((folder / "brain.json").read_text())
    spec["network"]["hidden"] = [16]
    (folder / "brain.json").write_text(json.dumps(spec))
    with pytest.raises(BrainFormatError, match=r"weights do not fit brain\.json's network"):
        load_brain(folder)


@pytest.mark.parametrize("name", ["dynamic", "stationary", "waterworld"])
def test_shipped_brains_load_with_their_provenance_and_fit_their_preset(name):
    brain = load_brain(f"pretrained:{name}")
    provenance = brain.spec["provenance"]
    assert provenance["config"]["scenario"]["name"] == name and len(provenance["commit"]) == 40
    assert provenance["train_seconds"] > 0 and provenance["frames"] >= provenance["config"]["algo"]["total_frames"]
    assert provenance["figures"][name]["reward_per_step"] > 0  # it learned: random scores about 0 or below
    brain.check_compatible(make_scenario(name))
    assert brain.act(torch.zeros(3, brain.network.obs_dim)).shape == (3,)
