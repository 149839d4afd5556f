"""qnav's SLURM launcher in Hydra's plugin namespace (Hydra instantiates launchers only from `hydra_plugins`).

`hydra/launcher=slurm` (conf/hydra/launcher/slurm.yaml) names it; the work is `qnav.cli.slurm.launch`.
"""

from collections.abc import Sequence

from hydra.core.utils import JobReturn
from hydra_plugins.hydra_submitit_launcher import submitit_launcher


class SlurmLauncher(submitit_launcher.SlurmLauncher):
    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from qnav.cli.slurm import launch

        return launch(self, job_overrides, initial_job_idx)
