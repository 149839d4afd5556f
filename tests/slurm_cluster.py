"""A real single-node SLURM cluster and an MLflow tracking server, started from scratch for the cluster tests.

munge (its own socket), slurmctld and slurmd (a scratch slurm.conf on free ports) and `mlflow server` on
127.0.0.1 all live in one scratch folder; `stop()` ends every process it started, by pid. Needs root and
Debian's `slurm-wlm` and `munge` (`make test-cluster` installs them).
"""

from __future__ import annotations

import contextlib
import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

SBIN = ("/usr/sbin", "/sbin")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def which(name: str) -> str | None:
    return shutil.which(name, path=os.pathsep.join([os.environ.get("PATH", ""), *SBIN]))


def missing() -> str | None:
    """Why this machine cannot start the cluster (None: it can)."""
    if os.geteuid() != 0:
        return "the cluster tests start slurmctld, slurmd and munged as root"
    absent = [name for name in ("munged", "slurmctld", "slurmd", "sbatch", "squeue") if which(name) is None]
    return f"not installed: {', '.join(absent)} (`make test-cluster` installs slurm-wlm and munge)" if absent else None


def wait_for(check, what: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(Exception):
            if check():
                return
        time.sleep(0.5)
    raise TimeoutError(f"{what} did not come up within {timeout:.0f} s")


class Cluster:
    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="qnav-cluster-"))
        self.root.chmod(0o755)  # munged runs as the munge user and must reach its folder
        self.pids: dict[str, int] = {}
        self.server: subprocess.Popen | None = None
        self.conf = self.root / "slurm.conf"
        self.host = socket.gethostname().split(".")[0]
        self.uri = f"http://127.0.0.1:{free_port()}"
        self.env = {**os.environ, "SLURM_CONF": str(self.conf), "MLFLOW_TRACKING_URI": self.uri}

    def start(self) -> Cluster:
        try:
            self._munge()
            self._slurm()
            self._mlflow()
        except BaseException:
            self.stop()
            raise
        return self

    def _munge(self) -> None:
        folder = self.root / "munge"
        folder.mkdir()
        munge = pwd.getpwnam("munge")
        os.chown(folder, munge.pw_uid, munge.pw_gid)
        self.socket = folder / "munge.socket"
        daemon = [which("munged"), f"--socket={self.socket}", f"--pid-file={folder / 'munged.pid'}"]
        daemon += [f"--log-file={folder / 'munged.log'}", f"--seed-file={folder / 'munged.seed'}"]
        subprocess.run(["su", "-s", "/bin/sh", "munge", "-c", " ".join(map(str, daemon))], check=True, timeout=30)
        wait_for(lambda: (folder / "munged.pid").read_text().strip(), "munged")
        self.pids["munged"] = int((folder / "munged.pid").read_text())

    def _slurm(self) -> None:
        for name in ("state", "spool", "log"):
            (self.root / name).mkdir()
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2**20
        settings = {
            "ClusterName": "qnavtest",
            "SlurmctldHost": self.host,
            "SlurmUser": "root",
            "AuthType": "auth/munge",
            "AuthInfo": f"socket={self.socket}",
            "CredType": "cred/munge",
            "SlurmctldPort": free_port(),
            "SlurmdPort": free_port(),
            "StateSaveLocation": self.root / "state",
            "SlurmdSpoolDir": self.root / "spool",
            "SlurmctldPidFile": self.root / "slurmctld.pid",
            "SlurmdPidFile": self.root / "slurmd.pid",
            "SlurmctldLogFile": self.root / "log" / "slurmctld.log",
            "SlurmdLogFile": self.root / "log" / "slurmd.log",
            "ProctrackType": "proctrack/linuxproc",
            "TaskPlugin": "task/none",
            "JobAcctGatherType": "jobacct_gather/none",
            "SelectType": "select/cons_tres",
            "SelectTypeParameters": "CR_Core",
            "ReturnToService": 2,
            "MpiDefault": "none",
            "MinJobAge": 600,  # finished jobs stay visible to squeue for 10 minutes
            "KillWait": 10,  # scancel: SIGTERM, then SIGKILL 10 s later
        }
        lines = [f"{key}={value}" for key, value in settings.items()]
        lines.append(f"NodeName={self.host} CPUs={os.cpu_count()} RealMemory={int(memory * 0.8)} State=UNKNOWN")
        lines.append(f"PartitionName=debug Nodes={self.host} Default=YES MaxTime=INFINITE State=UP")
        self.conf.write_text("\n".join(lines) + "\n")
        for daemon in ("slurmctld", "slurmd"):
            subprocess.run([which(daemon), "-f", str(self.conf)], check=True, env=self.env, timeout=60)
            pid_file = self.root / f"{daemon}.pid"
            wait_for(lambda pid_file=pid_file: pid_file.read_text().strip(), daemon)
            self.pids[daemon] = int(pid_file.read_text())
        idle = lambda: "idle" in self.slurm("sinfo", "-h", "-o", "%T").stdout
        wait_for(idle, "the SLURM node")

    def _mlflow(self) -> None:
        store = self.root / "mlflow"
        store.mkdir()
        command = [sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port", self.uri.rsplit(":")[-1]]
        command += ["--backend-store-uri", f"sqlite:///{store / 'mlflow.db'}", "--workers", "1"]
        command += ["--artifacts-destination", str(store / "artifacts")]
        log = (store / "server.log").open("w")
        self.server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.pids["mlflow"] = self.server.pid
        wait_for(lambda: urllib.request.urlopen(f"{self.uri}/health", timeout=2).status == 200, "mlflow server")

    def slurm(self, *command: str) -> subprocess.CompletedProcess:
        return subprocess.run(command, capture_output=True, text=True, env=self.env, timeout=60)

    def qnav(self, *args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "qnav.cli", *args]
        return subprocess.run(command, capture_output=True, text=True, env=self.env, cwd=cwd, timeout=timeout)

    def api(self, endpoint: str, **query) -> dict:
        """GET the MLflow server's REST API (`runs/search` etc. are POST: see `search_runs`)."""
        url = f"{self.uri}/api/2.0/mlflow/{endpoint}?{urllib.parse.urlencode(query)}"
        with urllib.request.urlopen(url, timeout=30) as response:
            return json.load(response)

    def search_runs(self, experiment_ids: list[str], filter_string: str = "") -> list[dict]:
        body = json.dumps({"experiment_ids": experiment_ids, "filter": filter_string, "max_results": 1000}).encode()
        request = urllib.request.Request(
            f"{self.uri}/api/2.0/mlflow/runs/search", body, {"Content-Type": "application/json"}
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.load(response).get("runs", [])

    def stop(self) -> None:
        """Cancel what is queued, then end every process this cluster started, by pid."""
        if "slurmctld" in self.pids:
            with contextlib.suppress(Exception):
                self.slurm("scancel", "--full", "--user=root")
                time.sleep(1)
        for name in ("mlflow", "slurmd", "slurmctld", "munged"):
            pid = self.pids.pop(name, None)
            if pid is None:
                continue
            target = (
                (lambda sig, pid=pid: os.killpg(pid, sig))
                if name == "mlflow"
                else (lambda sig, pid=pid: os.kill(pid, sig))
            )
            with contextlib.suppress(ProcessLookupError):
                target(signal.SIGTERM)
                deadline = time.monotonic() + 15
                while time.monotonic() < deadline and alive(pid):
                    time.sleep(0.2)
                if alive(pid):
                    target(signal.SIGKILL)
        if self.server is not None:
            with contextlib.suppress(Exception):
                self.server.wait(timeout=10)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with contextlib.suppress(OSError):  # a zombie child of ours counts as gone
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    return True
