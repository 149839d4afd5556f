# A SLURM cluster through submitit: `qnav train -m +sweep=<name> hydra/launcher=slurm hydra.launcher.partition=<p>`.
# Each job is one sbatch task; the MLflow store must be reachable from the nodes (a shared filesystem for the
# default sqlite:///outputs/mlflow.db, or MLFLOW_TRACKING_URI=http://<server>:5000, which SLURM passes on).
defaults:
  - submitit_slurm

_target_: hydra_plugins.qnav_launcher.SlurmLauncher  # the plugin's launcher, made to wait for every job

timeout_min: 120
nodes: 1
tasks_per_node: 1
cpus_per_task: 2
gpus_per_node: 0  # 1 with collector.device=cuda
mem_gb: 8
partition: null
array_parallelism: 32  # jobs of one sweep running at once
