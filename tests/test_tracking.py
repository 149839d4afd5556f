"""The tags that say which code made a run name qnav's own checkout, wherever the command was started."""

import subprocess
from pathlib import Path

from qnav import tracking

REPO = Path(__file__).resolve().parents[1]


def test_code_tags_read_qnavs_checkout_from_any_directory(tmp_path, monkeypatch):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)  # another repository as the working directory
    monkeypatch.chdir(tmp_path)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    status = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO, capture_output=True, text=True
    ).stdout
    assert tracking.code_tags() == {
        "mlflow.source.git.commit": head,
        "qnav.git_dirty": "true" if status.strip() else "false",
    }
