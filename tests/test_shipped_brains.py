"""Each shipped brain (`brain=pretrained:<name>`) still scores, to the last bit, what its brain.json recorded when
it was trained (a change to the simulator, the sensor or the brain's loading that alters what it does shows up
here), and was trained at a clean commit of this history with today's recipe."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from qnav.agents.brain import load_brain
from qnav.cli import schema
from qnav.cli.study import as_dict, recipe
from qnav.cpu import mkl_shim_loaded
from qnav.eval import evaluate
from qnav.sim import ScenarioConfig

# how `make brains` trains each shipped brain: `qnav train` with these overrides (seed 0 of the preset's study)
RECIPES = {"dynamic": [], "stationary": ["scenario=stationary"], "waterworld": ["experiment=waterworld"]}
REPO = Path(__file__).resolve().parents[1]

FIGURES = ("reward_per_step", "targets_per_1k", "contacts_per_1k", "safety_rate", "collision_index_mean")


def shipped_figures(name: str) -> tuple[dict, dict]:
    """The figures `pretrained:<name>` recorded on its training run's final evaluation, and those it scores now on
    the same seeds, worlds and ticks, on the compiled world as it ran there."""
    brain = load_brain(f"pretrained:{name}")
    provenance = brain.spec["provenance"]
    recorded, ev = provenance["figures"][name], provenance["config"]["eval"]
    scenario = OmegaConf.to_object(
        OmegaConf.merge(OmegaConf.structured(ScenarioConfig), provenance["config"]["scenario"])
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(provenance["config"]["threads"])  # the training run's: a sum's order follows it
    try:
        seeds = tuple(ev["seeds"])
        window = {"burn_in": ev["burn_in"], "min_ticks": ev["min_ticks"]}
        result = evaluate(scenario, brain.act, ev["num_envs"], ev["steps"], seeds, compile=True, **window)
    finally:
        torch.set_num_threads(threads)
    return {m: recorded[m] for m in FIGURES}, {m: result.figures[m] for m in FIGURES}


@pytest.mark.heavy
@pytest.mark.parametrize(
    "name",
    ["dynamic", "stationary", pytest.param("waterworld", marks=pytest.mark.slow)],  # 500k ticks at steady state
)
def test_a_shipped_brain_scores_exactly_what_it_recorded_on_its_own_evaluation(name):
    """The world and the brain are deterministic, so every figure comes back (to float rounding in a mean). The
    eager world is no substitute: its float operations differ in the last bit, which over thousands of ticks
    turns some action, and the moving worlds drift apart (dynamic: 0.0330 against 0.0328). So do the matrix
    kernels': the evaluation runs in a process with those of the brain's run (`provenance.mkl_shim`, qnav/cpu.py;
    absent, MKL's own, the only ones before the shim) where they are not this process's."""
    shim = load_brain(f"pretrained:{name}").spec["provenance"].get("mkl_shim", False)
    if shim == mkl_shim_loaded():
        recorded, measured = shipped_figures(name)
    else:
        code = (
            f"import qnav, json, sys; sys.path.insert(0, {str(REPO / 'tests')!r}); "
            f"from test_shipped_brains import shipped_figures; print(json.dumps(shipped_figures({name!r})))"
        )
        env = {**os.environ, "QNAV_MKL_SHIM": "1" if shim else "0"}
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        recorded, measured = json.loads(done.stdout.splitlines()[-1])
    for metric in FIGURES:
        assert measured[metric] == pytest.approx(recorded[metric], rel=1e-6), metric


def differences(recorded: dict, now: dict, prefix: str = "") -> list[str]:
    """Every field the brain recorded whose value today's recipe changed. A field added since (absent from the
    brain's config) is no difference: new fields default to the behaviour before them, which the score check
    above holds them to."""
    out = []
    for key, then in recorded.items():
        if key not in now:
            out.append(f"{prefix}{key}: {then!r} in the brain, gone now")
        elif isinstance(then, dict) and isinstance(now[key], dict):
            out += differences(then, now[key], f"{prefix}{key}.")
        elif then != now[key]:
            out.append(f"{prefix}{key}: {then!r} in the brain, {now[key]!r} now")
    return out


@pytest.mark.parametrize("name", list(RECIPES))
def test_a_shipped_brain_was_trained_at_a_clean_commit_of_this_history_with_todays_recipe(name):
    """A published brain is reproducible: `make brains` at a clean commit made it, and today's defaults would
    train it again. A change to a preset's recipe or to a training default fails here until `make brains` runs."""
    provenance = load_brain(f"pretrained:{name}").spec["provenance"]
    assert provenance.get("dirty") is False, f"{name}: trained from a tree with uncommitted changes (or unrecorded)"
    ancestor = subprocess.run(["git", "merge-base", "--is-ancestor", provenance["commit"], "HEAD"], cwd=REPO)
    assert ancestor.returncode == 0, f"{name}: commit {provenance['commit']} is not in this checkout's history"
    schema.register("train")
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        today = as_dict(OmegaConf.to_object(compose("train", overrides=RECIPES[name])))
    assert not (changed := differences(recipe(provenance["config"]), today)), "; ".join(changed)
