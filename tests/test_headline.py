"""The README's headline tables are the studies' own figures (qnav/eval/headline.py): regenerated, not typed, and
every `x ± y` of the headline and of docs/results' index is one a study holds."""

import shutil
from pathlib import Path

import pandas as pd
import pytest

from qnav.eval import headline

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def repo(tmp_path):
    """A copy of what the headline is made from: the README, docs/results' index, the spec and the studies."""
    (tmp_path / "docs/results").mkdir(parents=True)
    shutil.copy(ROOT / "README.md", tmp_path)
    for name in ("README.md", "headline.yaml"):
        shutil.copy(ROOT / "docs/results" / name, tmp_path / "docs/results")
    shutil.copytree(ROOT / "docs/results/studies", tmp_path / "docs/results/studies")
    return tmp_path


def test_the_committed_headline_is_what_the_studies_say(capsys):
    assert headline.main(["--root", str(ROOT), "--check"]) == 0, capsys.readouterr().out


def test_a_typed_cell_or_an_unsourced_figure_fails_the_check(repo, capsys):
    readme = repo / "README.md"
    text = readme.read_text()
    row = "| tuned potential field | 0.0176 ± 0.0009 |"
    typed = text.replace(row, row.replace("0.0176", "0.0150"), 1)
    assert typed != text
    readme.write_text(typed)
    assert headline.main(["--root", str(repo), "--check"]) == 1
    assert "README.md: table dynamic differs" in capsys.readouterr().out
    headline.main(["--root", str(repo)])  # regenerating puts the study's figure back
    assert readme.read_text() == text
    readme.write_text(headline.block("dynamic").sub(r"\1\3", text))  # an empty block (a new table) is filled
    headline.main(["--root", str(repo)])
    assert readme.read_text() == text
    readme.write_text(text.replace("## Headline\n", "## Headline\n\nThe DQN earns 0.0999 ± 0.0001 per step.\n"))
    assert headline.main(["--root", str(repo), "--check"]) == 1
    assert "a figure no study holds: 0.0999 ± 0.0001" in capsys.readouterr().out


def test_cells_bold_on_the_paired_verdict_and_differences_keep_their_sign():
    summary = pd.DataFrame(
        [
            {"scenario": "s", "method": m, "reward_per_step": v, "reward_per_step_ci95": 0.001, "reward_per_step_n": 3}
            for m, v in (("dqn", 0.03), ("pf", 0.02), ("old", 0.031))
        ]
    )
    comparisons = pd.DataFrame(
        [
            {"scenario": "s", "metric": "reward_per_step", "a": "dqn", "b": "pf", "difference": 0.01,
             "difference_ci95": 0.002, "n": 3, "verdict": "dqn beats pf"},
            {"scenario": "s", "metric": "reward_per_step", "a": "old", "b": "dqn", "difference": 0.001,
             "difference_ci95": 0.003, "n": 3, "verdict": "no difference shown"},
        ]
    )  # fmt: skip
    study = headline.Study("x", summary, comparisons, "abc1234", "qnav study study=x")
    spec = {
        "study": "x",
        "scenario": "s",
        "metric": "reward_per_step",
        "title": "method",
        "bold_against": "pf",
        "columns": [{"label": "reward"}, {"label": "vs dqn", "vs": "dqn"}],
        "rows": [{"method": "dqn", "label": "dqn"}, {"method": "old", "label": "old"}, {"method": "pf", "label": "pf"}],
    }
    lines = headline.render(spec, {"x": study}).splitlines()
    assert lines[2] == "| dqn | **0.0300 ± 0.0010** |  |"  # beats pf; no difference with itself
    assert lines[3] == "| old | 0.0310 ± 0.0010 | +0.0010 ± 0.0030 |"  # no verdict against pf: not bold
    assert lines[4] == "| pf | 0.0200 ± 0.0010 | **-0.0100 ± 0.0020** |"  # stored as dqn - pf: sign turned
    assert lines[-1].startswith("From `qnav study study=x` at commit abc1234")
