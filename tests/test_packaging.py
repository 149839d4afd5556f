"""The wheel: built from the repository and installed (not editable), qnav trains, sweeps and evaluates from an
unrelated directory with the conf/, sweeps/ and brains the build ships."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "algo.total_frames=1024",
    "algo.warmup_frames=256",
    "algo.batch_size=32",
    "algo.updates_per_batch=1",
    "collector.num_envs=4",
    "collector.frames_per_batch=256",
    "collector.compile_sim=false",
    "collector.workers=0",
    "eval.steps=20",
    "eval.num_envs=2",
    "eval.seeds=[0]",
    "scenario.max_steps=40",
    "progress=false",
]


@pytest.mark.slow  # a wheel build and three commands from it: about a minute
def test_an_installed_wheel_has_its_configs_sweeps_and_brains(tmp_path):
    wheels, site, elsewhere = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    pip = [sys.executable, "-m", "pip"]
    build = [*pip, "wheel", str(REPO), "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)]
    subprocess.run(build, check=True, capture_output=True, timeout=300)
    (wheel,) = wheels.glob("qnav-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "qnav/_data/conf/train.yaml" in names and "qnav/_data/sweeps/gamma_x_lr.yaml" in names
    assert "qnav/_data/sweeps/tune/dqn_dynamic.yaml" in names
    subprocess.run([*pip, "install", "-q", "--no-deps", "--target", str(site), str(wheel)], check=True, timeout=300)
    elsewhere.mkdir()
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}

    def qnav(*args):
        command = [sys.executable, "-m", "qnav.cli", *args]
        return subprocess.run(command, cwd=elsewhere, env=env, capture_output=True, text=True, timeout=600)

    where = [sys.executable, "-c", "import qnav.cli.schema as s; print(s.CONF_DIR)"]
    located = subprocess.run(where, cwd=elsewhere, env=env, capture_output=True, text=True)
    assert located.stdout.strip() == str(site / "qnav" / "_data" / "conf"), located.stderr[-500:]
    trained = qnav("train", *TINY, "hydra.run.dir=run")
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert (elsewhere / "run" / "brain" / "brain.json").exists() and (elsewhere / "outputs" / "mlflow.db").exists()
    swept = qnav("train", "-m", "+sweep=gamma_x_lr", *TINY, "algo.gamma=0.9", "algo.lr=0.001,0.002")
    assert swept.returncode == 0 and "sweep" in swept.stdout, swept.stderr[-2000:]
    for brain in ("run/brain", "pretrained:dynamic"):  # its own, and the one the wheel ships
        evaluated = qnav("evaluate", f"brain={brain}", "num_envs=2", "steps=20", "seeds=[0]", "scenario.max_steps=40")
        assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    assert "qnav/brains/dynamic/brain.safetensors" in names
