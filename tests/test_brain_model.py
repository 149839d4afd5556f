"""The brain's MLflow model installs where qnav is on no index: qnav's code rides inside it, and a process that
cannot import qnav loads it and predicts the brain's actions."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from qnav.agents import load_brain
from qnav.brains import resolve
from qnav.tracking.model_code import portable_model_arguments

WITHOUT_QNAV = """
import sys
sys.meta_path[:] = [finder for finder in sys.meta_path if "editable" not in repr(finder)]  # the dev install's
sys.path[:] = [p for p in sys.path if p not in ("", {repo!r})]
try:
    import qnav
    raise SystemExit("qnav is importable here")
except ModuleNotFoundError:
    pass
import numpy as np, mlflow
model = mlflow.pyfunc.load_model({uri!r})
np.save({out!r}, model.predict(np.load({obs!r})))
"""


def test_the_model_arguments_copy_qnavs_code_without_weights_and_pin_only_indexed_packages(tmp_path):
    arguments = portable_model_arguments(152, tmp_path / "code")
    assert not list((tmp_path / "code").rglob("*.safetensors")) and (tmp_path / "code" / "qnav" / "sim").is_dir()
    assert not any(r.startswith("qnav") for r in arguments["pip_requirements"])
    assert arguments["input_example"].shape == (2, 152)


@pytest.mark.slow  # MLflow logs a model, then a second process loads it: about 40 s
def test_the_mlflow_model_loads_and_predicts_where_qnav_cannot_be_imported(tmp_path):
    import mlflow

    from qnav import tracking

    mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
    experiment = mlflow.create_experiment("portable", artifact_location=str(tmp_path / "artifacts"))
    shutil.copytree(resolve("pretrained:dynamic"), tmp_path / "brain")
    with mlflow.start_run(experiment_id=experiment):  # as `qnav train` logs it
        uri = tracking.log_brain_model(tmp_path / "brain", 152, register_as="qnav-portable")
    assert mlflow.models.get_model_info(uri).saved_input_example_info is not None
    mlflow.MlflowClient().set_registered_model_alias("qnav-portable", "champion", "1")  # as the README says
    observations = torch.rand(64, 152, generator=torch.Generator().manual_seed(0))
    np.save(tmp_path / "obs.npy", observations.numpy())
    script = WITHOUT_QNAV.format(
        repo=str(resolve("pretrained:dynamic").parents[2]),
        uri="models:/qnav-portable@champion",
        out=str(tmp_path / "actions.npy"),
        obs=str(tmp_path / "obs.npy"),
    )
    env = {"MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path}/mlflow.db", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    loaded = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert loaded.returncode == 0, loaded.stderr[-3000:]
    expected = load_brain("pretrained:dynamic").act(observations).numpy()
    assert (np.load(tmp_path / "actions.npy") == expected).all()
