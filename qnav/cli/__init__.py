"""The `qnav` command: `qnav <subcommand> [hydra overrides]`, each subcommand a Hydra app over conf/."""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "demo": ("qnav.cli.demo", "step a few worlds with a random policy and write a picture and a GIF"),
    "train": ("qnav.cli.train", "train a DQN brain (TorchRL collector + DQNLoss), tracked in MLflow"),
    "evaluate": ("qnav.cli.evaluate", "evaluate a brain or a baseline: collision index, safety, targets; MLflow"),
    "report": ("qnav.cli.report", "the paper's experiments: brains vs baselines per scenario, table and Fig. 5"),
    "compare": ("qnav.cli.compare", "compare MLflow runs: a table (CSV, Markdown) and a chart of chosen metrics"),
    "tune": ("qnav.cli.tune", "an Optuna study over a search space of sweeps/tune/, each trial a training run"),
    "study": ("qnav.cli.study", "a question answered on report seeds: arms x training seeds vs baselines, paired"),
    "ui": ("qnav.cli.ui", "the MLflow UI on 127.0.0.1 over the project's store; prints the runs table's URL"),
    "bench-train": ("qnav.cli.bench_train", "training frames/s: the real pipeline beside its bare update's bound"),
    "bench": ("qnav.cli.bench", "env-steps per second of the simulator and the TorchRL env"),
    "export": ("qnav.cli.export", "a brain as an ONNX or TorchScript file for a robot, its observation layout inside"),
}

# the commands' imports that the light core (`pip install qnav`) lacks, and the extra that brings each
PLATFORM = ("hydra", "omegaconf", "mlflow", "torchrl", "tensordict", "pandas", "optuna", "matplotlib", "scipy", "tqdm")
EXTRA_OF = {name: "platform" for name in (*PLATFORM, "safetensors", "pyarrow", "submitit", "tabulate")}
EXTRA_OF |= {name: "export" for name in ("onnx", "onnxruntime", "onnxscript")}

USAGE = (
    "usage: qnav <command> [hydra overrides ...]   (qnav <command> --help for its config; qnav --version)\n\n"
    "commands:\n"
)


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE + "\n".join(f"  {name:<10} {doc}" for name, (_, doc) in COMMANDS.items()))
        raise SystemExit(0 if args else 2)
    if args[0] in ("-sc", "--shell-completion") and len(args) == 2:  # Hydra's completion, through the command
        _load("qnav.cli.completion", args[0]).complete(args[1], COMMANDS)
        raise SystemExit(0)
    if args[0] in ("-V", "--version"):
        from qnav import __version__

        print(f"qnav {__version__}")
        raise SystemExit(0)
    command = args[0]
    if command not in COMMANDS:
        print(f"qnav: unknown command {command!r}\n\n" + USAGE + "\n".join(f"  {n}" for n in COMMANDS), file=sys.stderr)
        raise SystemExit(2)
    if any(a in ("--help", "-h") for a in args[1:]):  # ours: with each field's comment (Hydra's: --hydra-help)
        _load(COMMANDS[command][0], command)  # a command may register its own schema
        show = _load("qnav.cli.help", command).show
        print(show(command, COMMANDS[command][1], [a for a in args[1:] if a not in ("--help", "-h")]))
        raise SystemExit(0)
    sys.argv = [f"qnav {command}", *args[1:]]  # Hydra reads sys.argv
    _load(COMMANDS[command][0], command).main()


def _load(module: str, command: str):
    """The command's module; where the installed extras lack one of its imports, one line naming the extra."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as error:
        extra = EXTRA_OF.get((error.name or "").split(".")[0])
        if extra is None:
            raise
        if command == "export":  # a command (platform) that writes ONNX (export)
            extra = "platform,export"
        print(f"qnav {command} needs {error.name}: pip install 'qnav[{extra}]'", file=sys.stderr)
        raise SystemExit(2) from None
