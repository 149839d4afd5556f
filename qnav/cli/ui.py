"""`qnav ui`: the MLflow UI on 127.0.0.1 over the project's store, opened at the runs table of an experiment.

MLflow 3's UI opens an experiment on a GenAI overview page; the runs table (where a sweep's jobs fold under
their parent run and runs are compared) is `#/experiments/<id>/runs`, and that is the URL printed. With an
http(s) tracking URI (a running `mlflow server`) nothing is started: the URL on that server is printed.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import mlflow

from qnav import tracking
from qnav.cli.app import hydra_app
from qnav.cli.schema import UIConfig


def runs_url(base: str, experiment_id: str | None) -> str:
    """The runs table in the classic (model training) layout, which the sidebar's "Model training" switch opens."""
    runs = f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning"
    return runs if experiment_id else base


def pick_experiment(name: str | None) -> str | None:
    """The named experiment's id, else the qnav experiment updated last (None when the store has none)."""
    if name:
        found = mlflow.get_experiment_by_name(name)
        if found is None:
            known = [e.name for e in mlflow.search_experiments()]
            raise SystemExit(f"qnav ui: no experiment named {name!r}; the store has {known}")
        return found.experiment_id
    latest = mlflow.search_experiments(filter_string="name LIKE 'qnav%'", order_by=["last_update_time DESC"])
    return latest[0].experiment_id if latest else None


def port_free(host: str, port: int) -> bool:
    with socket.socket() as probe:
        return probe.connect_ex((host, port)) != 0


def wait_until_up(url: str, server: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"qnav ui: the MLflow server exited with code {server.returncode}")
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2):
                return
        except (urllib.error.URLError, OSError):
            time.sleep(0.3)
    server.terminate()
    raise SystemExit(f"qnav ui: the MLflow server did not answer on {url} within {timeout:.0f} s")


@hydra_app("ui")
def main(cfg: UIConfig) -> None:
    uri = cfg.tracking.tracking_uri or tracking.default_tracking_uri()
    mlflow.set_tracking_uri(uri)
    experiment_id = pick_experiment(cfg.experiment)
    if uri.startswith(("http://", "https://")):
        print(f"MLflow UI (already served): {runs_url(uri, experiment_id)}")
        return
    if not port_free(cfg.host, cfg.port):
        raise SystemExit(f"qnav ui: port {cfg.port} on {cfg.host} is in use; pass port=<another>")
    base = f"http://{cfg.host}:{cfg.port}"
    command = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri]
    command += ["--host", cfg.host, "--port", str(cfg.port), "--workers", "1"]
    server = subprocess.Popen(command)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # a plain `kill` also stops the server
    try:
        wait_until_up(base, server, cfg.startup_timeout)
        print(f"MLflow UI: {runs_url(base, experiment_id)}   (Ctrl-C stops it)", flush=True)
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        if server.poll() is None:
            server.terminate()
            server.wait(timeout=10)
