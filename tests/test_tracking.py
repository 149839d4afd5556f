"""The tags that say which code made a run name qnav's own checkout, wherever the command was started; a run's
metric rows reach its store in batches."""

import subprocess
from pathlib import Path

from qnav import tracking
from qnav.cpu import mkl_shim_loaded

REPO = Path(__file__).resolve().parents[1]


def test_code_tags_read_qnavs_checkout_from_any_directory(tmp_path, monkeypatch):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)  # another repository as the working directory
    monkeypatch.chdir(tmp_path)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    status = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no", "--", *tracking.CODE_PATHS],
        cwd=REPO,
        capture_output=True,
        text=True,
    ).stdout
    assert tracking.code_tags() == {
        "mlflow.source.git.commit": head,
        "qnav.git_dirty": "true" if status.strip() else "false",
        "qnav.mkl_shim": str(mkl_shim_loaded()).lower(),
    }


def test_only_code_makes_a_checkout_dirty_and_a_docs_commit_keeps_the_code_version(tmp_path, monkeypatch):
    """A study's reports copied into docs/ leave the code clean; a commit of them keeps its trained runs."""
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--depth", "1", f"file://{REPO}", str(clone)], check=True)
    git = lambda *args: subprocess.run(["git", "-C", str(clone), *args], check=True, capture_output=True)
    monkeypatch.setattr(tracking, "__file__", str(clone / "qnav/tracking/__init__.py"))
    version = tracking.code_version()
    assert not tracking.git_dirty() and len(version) == 12
    (clone / "README.md").write_text("reports\n")
    assert not tracking.git_dirty()
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "docs")
    assert tracking.code_version() == version
    (clone / "conf/train.yaml").write_text((clone / "conf/train.yaml").read_text() + "\n# changed\n")
    assert tracking.git_dirty()
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "conf")
    assert tracking.code_version() != version


def test_metric_rows_reach_the_run_in_batches_each_at_its_step(tmp_path, request):
    import mlflow

    previous = mlflow.get_tracking_uri()
    request.addfinalizer(lambda: mlflow.set_tracking_uri(previous))
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
    experiment = mlflow.create_experiment("rows", artifact_location=str(tmp_path / "artifacts"))
    run_id = mlflow.MlflowClient().create_run(experiment).info.run_id
    history = lambda: [(m.step, m.value) for m in mlflow.MlflowClient().get_metric_history(run_id, "train.loss")]

    rows = tracking.MetricRows(run_id, "train.", every_s=3600.0)
    for step in (2048, 4096):
        rows.add(step, {"loss": step / 1000, "epsilon": 0.5})
    mlflow.flush_async_logging()
    assert history() == []  # held until the interval has passed, or the flush
    rows.flush()
    mlflow.flush_async_logging()
    assert history() == [(2048, 2.048), (4096, 4.096)]

    rows.every_s = 0.0  # every row is due at once
    rows.add(6144, {"loss": 6.144, "epsilon": 0.5})
    mlflow.flush_async_logging()
    assert history()[-1] == (6144, 6.144) and not rows.pending
    tracking.MetricRows(None, "train.").add(0, {"loss": 1.0})  # no run: nothing sent, nothing raised
