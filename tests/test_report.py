"""`qnav report`: brains and baselines per scenario into a results table and the paper's Fig. 5."""

import pandas as pd
import pytest

from qnav.agents.brain import save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.baselines.tabular import TabularQ
from qnav.cli import main
from qnav.sim import make_scenario


@pytest.mark.heavy
def test_report_writes_table_and_pictures(tmp_path):
    save_brain(tmp_path / "brain", QNetwork(NetworkConfig(), 152), make_scenario("dynamic"))
    out = tmp_path / "results"
    TabularQ(make_scenario("dynamic")).save(tmp_path / "table")
    main(
        [
            "report",
            f"+brains.dqn={tmp_path / 'brain'}",
            f"+tables.tabular_q={tmp_path / 'table'}",
            "baselines=[random,greedy]",
            "num_envs=4",
            "steps=100",
            "seeds=[0,1]",
            "+overrides.max_steps=150",  # whole episodes: the run-on past the window lasts at most 150 ticks
            "gif_every=25",
            f"output={out}",
            f"tracking.tracking_uri=sqlite:///{tmp_path / 'db.sqlite'}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ]
    )
    table = pd.read_csv(out / "results.csv")
    assert sorted(set(table["policy"])) == ["dqn", "greedy", "random", "tabular_q"]
    assert sorted(set(table["scenario"])) == ["dynamic", "stationary"]
    assert {"collision_index_mean", "collision_index_mean_ci95", "targets_per_1k", "safety_rate"} <= set(table.columns)
    for scenario in ("stationary", "dynamic"):
        assert (out / f"fig5_clearance_{scenario}_dqn.png").exists() and (
            out / f"trajectory_{scenario}_dqn.png"
        ).exists()
    assert "qnav report" in (out / "results.md").read_text()
    seeds = pd.read_csv(out / "seeds.csv")  # the per-seed figures behind each row's interval
    assert len(seeds) == 2 * len(table) and set(seeds["seed"]) == {0, 1}
    row = table[(table["policy"] == "random") & (table["scenario"] == "dynamic")].iloc[0]
    per_seed = seeds[(seeds["policy"] == "random") & (seeds["scenario"] == "dynamic")]
    assert row["targets_per_1k"] == per_seed["targets_per_1k"].mean()
    assert row["min_clearance"] == per_seed["min_clearance"].min()
