"""The published tables (the README's headline, docs/results' index), made from the studies' own CSVs
(docs/results/studies/<study>/), never typed.

`docs/results/headline.yaml` says what each table shows and in which file (`file:`, README.md by default); the file
holds it between `<!-- headline:<id> -->` and `<!-- /headline:<id> -->`. `python -m qnav.eval.headline` rewrites
those blocks (the last step of `make results`); `--check` only says which differ, and also lists every `x ± y`
figure of the README's headline and of docs/results/README.md's regenerated part that no study's summary or paired
comparison holds.

A cell is one (scenario, method, metric): each of the three comes from the table, its row or its column, so a table
is either methods x figures on one scenario or scenarios x (method, figure). A cell is bold where the study's paired
test says the cell's method beats the table's `bold_against` on that figure; a `vs` column shows the paired
difference of the row's method against another.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import yaml

DIGITS = {"reward_per_step": 4, "targets_per_1k": 1, "contacts_per_1k": 2, "safety_rate": 3}
KEYS = ("scenario", "method", "metric")
INDEX = "docs/results/README.md"
FIGURE = re.compile(r"([+-]?\d+(?:\.\d+)?) ± (\d+(?:\.\d+)?)")


@dataclass
class Study:
    name: str
    summary: pd.DataFrame
    comparisons: pd.DataFrame
    commit: str
    command: str

    @classmethod
    def load(cls, folder: Path) -> Study:
        made = re.search(r"Made by `([^`]+)` at commit (\w+)", (folder / "report.md").read_text())
        if made is None:
            raise ValueError(f"{folder / 'report.md'}: no 'Made by `...` at commit ...' line")
        return cls(
            folder.name,
            pd.read_csv(folder / "summary.csv"),
            pd.read_csv(folder / "comparisons.csv"),
            made.group(2)[:7],
            made.group(1),
        )

    def value(self, scenario: str, method: str, metric: str) -> tuple[float, float, int]:
        rows = self.summary[(self.summary.scenario == scenario) & (self.summary.method == method)]
        if rows.empty:
            raise KeyError(f"study {self.name}: no {method} on {scenario}")
        row = rows.iloc[0]
        return float(row[metric]), float(row[f"{metric}_ci95"]), int(row[f"{metric}_n"])

    def paired(self, scenario: str, a: str, b: str, metric: str) -> tuple[float, float, int, str] | None:
        """a - b with its interval, n and verdict, whichever way round the study compared them."""
        table = self.comparisons[(self.comparisons.scenario == scenario) & (self.comparisons.metric == metric)]
        for x, y, sign in ((a, b, 1.0), (b, a, -1.0)):
            rows = table[(table.a == x) & (table.b == y)]
            if not rows.empty:
                row = rows.iloc[0]
                return sign * float(row.difference), float(row.difference_ci95), int(row.n), str(row.verdict)
        return None


def figure(value: float, half: float, digits: int, sign: bool = False) -> str:
    text = f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"
    return text if not math.isfinite(half) else f"{text} ± {half:.{digits}f}"


def render(spec: dict, studies: dict[str, Study]) -> str:
    """One table's Markdown, with the line under it that names the study, command and commit."""
    study = studies[spec["study"]]
    against = spec.get("bold_against")
    header = [spec["title"]] + [column["label"] for column in spec["columns"]]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * len(spec["columns"])]
    for row in spec["rows"]:
        cells = [f"**{row['label']}**" if row.get("bold") else row["label"]]
        for column in spec["columns"]:
            key = {k: column.get(k, row.get(k, spec.get(k))) for k in KEYS}
            digits = column.get("digits", DIGITS.get(key["metric"], 3))
            if "vs" in column:
                if key["method"] == column["vs"]:
                    cells.append("")
                    continue
                paired = study.paired(key["scenario"], key["method"], column["vs"], key["metric"])
                if paired is None:
                    raise KeyError(f"study {study.name}: {key['method']} and {column['vs']} not compared on {key}")
                value, half, _, verdict = paired
                text = figure(value, half, digits, sign=True)
                bold = verdict != "no difference shown"
            else:
                value, half, _ = study.value(key["scenario"], key["method"], key["metric"])
                text = figure(value, half, digits)
                paired = (
                    against
                    and key["method"] != against
                    and study.paired(key["scenario"], key["method"], against, key["metric"])
                )
                bold = bool(paired) and paired[3] == f"{key['method']} beats {against}"
            cells.append(f"**{text}**" if bold else f"*{text}*" if row.get("italic") else text)
        lines.append("| " + " | ".join(cells) + " |")
    where = f"docs/results/studies/{study.name}/report.md"
    note = f"From `{study.command}` at commit {study.commit} ([report]({where}))."
    if spec.get("note"):
        note += " " + spec["note"].strip()
    return "\n".join(lines) + "\n\n" + note


def block(name: str) -> re.Pattern:
    """A table's block: its opening line, its body (empty, or lines each ending in a newline) and its closing line."""
    return re.compile(rf"(<!-- headline:{name} -->\n)((?:.*?\n)?)(<!-- /headline:{name} -->)", re.S)


def update(text: str, tables: list[dict], studies: dict[str, Study], name: str = "README.md") -> tuple[str, list[str]]:
    """`text` (the file `name`) with each of `tables`' blocks regenerated, and the ids whose block changed."""
    changed = []
    for table in tables:
        pattern = block(table["id"])
        found = pattern.search(text)
        if found is None:
            raise ValueError(f"{name} has no <!-- headline:{table['id']} --> block")
        made = render(table, studies) + "\n"
        if found.group(2) != made:
            changed.append(table["id"])
            text = text[: found.start(2)] + made + text[found.end(2) :]
    return text, changed


def known_figures(studies: dict[str, Study]) -> list[tuple[float, float]]:
    """Every (value, half-width) pair a study holds: summaries and paired differences."""
    pairs = []
    for study in studies.values():
        for metric in {c[: -len("_ci95")] for c in study.summary.columns if c.endswith("_ci95")}:
            pairs += list(zip(study.summary[metric], study.summary[f"{metric}_ci95"], strict=True))
        pairs += list(zip(study.comparisons.difference, study.comparisons.difference_ci95, strict=True))
    return [(float(v), float(h)) for v, h in pairs if math.isfinite(v) and math.isfinite(h)]


def unsourced(text: str, studies: dict[str, Study]) -> list[str]:
    """The `x ± y` figures of `text` that match no study's figure at the digits printed (sign aside)."""
    known = known_figures(studies)
    missing = []
    for match in FIGURE.finditer(text):
        value, half = match.groups()
        tolerance = [0.5 * 10.0 ** -len(s.partition(".")[2]) + 1e-12 for s in (value, half)]
        if not any(
            abs(abs(v) - abs(float(value))) <= tolerance[0] and abs(h - float(half)) <= tolerance[1] for v, h in known
        ):
            missing.append(match.group(0))
    return missing


def section(text: str, heading: str) -> str:
    """From the `## <heading>...` line to the next `## ` heading."""
    start = text.index(f"\n## {heading}")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else len(text)]


def load(root: Path) -> tuple[dict, dict[str, Study]]:
    spec = yaml.safe_load((root / "docs/results/headline.yaml").read_text())
    folders = sorted((root / "docs/results/studies").iterdir())
    return spec, {folder.name: Study.load(folder) for folder in folders if (folder / "summary.csv").exists()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m qnav.eval.headline", description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=Path("."), help="the repository (default: here)")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a table or figure is off")
    args = parser.parse_args(argv)
    spec, studies = load(args.root)
    files: dict[str, list[dict]] = {}
    for table in spec["tables"]:
        files.setdefault(table.get("file", "README.md"), []).append(table)
    texts, problems = {}, []
    for name, tables in files.items():
        texts[name], changed = update((args.root / name).read_text(), tables, studies, name)
        if not args.check:
            (args.root / name).write_text(texts[name])
            print(f"{name}: {len(changed)} table(s) regenerated: {', '.join(changed) or 'none changed'}")
        problems += [f"{name}: table {t} differs from its study (python -m qnav.eval.headline)" for t in changed]
    if not args.check:
        return 0
    index = texts.get(INDEX) or (args.root / INDEX).read_text()
    figures = section(texts["README.md"], "Headline") + section(index, "Regenerated")
    problems += [f"a figure no study holds: {item}" for item in unsourced(figures, studies)]
    for problem in problems:
        print(problem)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
