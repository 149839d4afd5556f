"""The wheel: built from the repository and installed (not editable), qnav trains, sweeps and evaluates from an
unrelated directory with the conf/, sweeps/ and brains the build ships. The light core: `import qnav` and the
Gymnasium envs need none of the platform's libraries."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PLATFORM = ("torchrl", "tensordict", "mlflow", "hydra", "omegaconf", "pandas", "optuna", "scipy", "safetensors")
LIGHT_USE = """
import sys, gymnasium as gym, qnav
env = gym.make("qnav/Navigation-v0")  # the default, with no package built (an empty cache directory)
env.reset(seed=0)
env.step(0)
envs = gym.make_vec("qnav/Navigation-v0", num_envs=64)
envs.reset(seed=0)
envs.step([0] * 64)
inductor = {"inductor" for name in sys.modules if name.startswith("torch._inductor")}
print(" ".join(sorted({name.split(".")[0] for name in sys.modules} | inductor)))
"""
TINY = ["debug=tiny", "collector.workers=0"]  # conf/debug/tiny.yaml, the wheel's own copy; the learner alone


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
    # a sweep's file comes after debug=tiny in the defaults list: its budget (1M frames) is overridden here
    tiny_sweep = [*TINY, "algo.total_frames=3072", "algo.gamma=0.9", "algo.lr=0.001,0.002"]
    swept = qnav("train", "-m", "+sweep=gamma_x_lr", *tiny_sweep)
    assert swept.returncode == 0 and "sweep" in swept.stdout, swept.stderr[-2000:]
    for brain in ("run/brain", "pretrained:dynamic"):  # its own, and the one the wheel ships
        evaluated = qnav("evaluate", f"brain={brain}", "num_envs=2", "steps=20", "seeds=[0]", "scenario.max_steps=40")
        assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    assert "qnav/brains/dynamic/brain.safetensors" in names


@pytest.mark.subprocess  # a probe process: a fresh interpreter's imports
def test_import_qnav_and_gym_make_import_none_of_the_platform(tmp_path):
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(tmp_path)}
    used = subprocess.run([sys.executable, "-c", LIGHT_USE], capture_output=True, text=True, timeout=300, env=env)
    assert used.returncode == 0, used.stderr[-2000:]
    imported = set(used.stdout.split())
    assert "torch" in imported and "gymnasium" in imported
    assert not imported & set(PLATFORM), imported & set(PLATFORM)
    assert "inductor" not in imported  # seconds to import: the uncompiled envs start without it


def test_the_core_requires_torch_numpy_and_gymnasium_only():
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    names = {requirement.split(">")[0].split("=")[0].split("<")[0] for requirement in project["dependencies"]}
    assert names == {"torch", "numpy", "gymnasium"}
    assert {"torchrl", "platform", "sb3", "export", "dev"} <= set(project["optional-dependencies"])
    assert project["license"] == "MIT" and (REPO / "LICENSE").read_text().startswith("MIT License")


@pytest.mark.subprocess  # fresh interpreters: what a user without the extras meets
def test_version_and_a_command_whose_extra_is_missing():
    version = subprocess.run([sys.executable, "-m", "qnav.cli", "--version"], capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.strip() == "qnav 0.1.0"
    without_hydra = "import sys; sys.modules['hydra'] = None; import qnav.cli; qnav.cli.main(['train'])"
    refused = subprocess.run([sys.executable, "-c", without_hydra], capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2, refused.stderr[-2000:]
    assert refused.stderr.strip().splitlines()[-1] == "qnav train needs hydra: pip install 'qnav[platform]'"


@pytest.mark.subprocess
def test_the_simulator_imports_with_torch_alone():
    bare = "import sys; sys.modules['gymnasium'] = None; from qnav.sim import World, make_scenario; "
    bare += "print(World(make_scenario('dynamic'), 2, seed=0).step(__import__('torch').zeros(2, dtype=int)).obs.shape)"
    stepped = subprocess.run([sys.executable, "-c", bare], capture_output=True, text=True, timeout=120)
    assert stepped.returncode == 0, stepped.stderr[-2000:]
    assert stepped.stdout.strip() == "torch.Size([2, 152])"
