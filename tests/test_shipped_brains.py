"""Each shipped brain (`brain=pretrained:<name>`) still scores, on report seeds, what its brain.json recorded
when it was trained: a change to the simulator, the sensor or the brain's loading that alters what it does
shows up here."""

import math
import subprocess
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from scipy import stats

from qnav.agents.brain import load_brain
from qnav.cli import schema
from qnav.cli.study import as_dict, recipe
from qnav.eval import evaluate
from qnav.sim import ScenarioConfig

# how `make brains` trains each shipped brain: `qnav train` with these overrides (seed 0 of the preset's study)
RECIPES = {"dynamic": [], "stationary": ["scenario=stationary"], "waterworld": ["experiment=waterworld"]}
REPO = Path(__file__).resolve().parents[1]

REPORT = (1000, 1001, 1002)
FIGURES = ("reward_per_step", "contacts_per_1k")


def consistent(recorded: dict, metric: str, values: list[float], level: float = 0.99) -> tuple[bool, str]:
    """Whether a Welch interval of (new mean - recorded mean) holds 0: the recorded figure is a mean over its
    own evaluation seeds with a 95% t half-width, the new one a mean over `values`."""
    n1, mean1, half1 = int(recorded[f"{metric}_n"]), recorded[metric], recorded[f"{metric}_ci95"]
    sd1 = half1 * math.sqrt(n1) / stats.t.ppf(0.975, n1 - 1)
    n2, mean2 = len(values), sum(values) / len(values)
    sd2 = stats.tstd(values)
    v1, v2 = sd1**2 / n1, sd2**2 / n2
    df = (v1 + v2) ** 2 / (v1**2 / (n1 - 1) + v2**2 / (n2 - 1))
    half = stats.t.ppf(0.5 + level / 2, df) * math.sqrt(v1 + v2)
    return abs(mean2 - mean1) <= half, f"{metric}: recorded {mean1:.4g} ± {half1:.2g}, now {mean2:.4g} (± {half:.2g})"


@pytest.mark.parametrize(
    "name",
    ["dynamic", "stationary", pytest.param("waterworld", marks=pytest.mark.slow)],  # 500k ticks at steady state
)
def test_a_shipped_brain_scores_on_report_seeds_what_it_recorded(name):
    brain = load_brain(f"pretrained:{name}")
    provenance = brain.spec["provenance"]
    recorded, ev = provenance["figures"][name], provenance["config"]["eval"]
    scenario = OmegaConf.to_object(
        OmegaConf.merge(OmegaConf.structured(ScenarioConfig), provenance["config"]["scenario"])
    )
    # a quarter of its worlds per seed: the check takes the new seeds' own spread, so fewer worlds only widen it
    result = evaluate(scenario, brain.act, ev["num_envs"] // 4, ev["steps"], REPORT, burn_in=ev["burn_in"])
    for metric in FIGURES:
        ok, message = consistent(recorded, metric, [seed[metric] for seed in result.per_seed])
        assert ok, message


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
