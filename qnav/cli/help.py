"""`qnav <command> --help`: what the command does, its config groups, examples, and every field with its value
and the comment the schema gives it (read from the dataclasses' source)."""

from __future__ import annotations

import dataclasses
import inspect
import re
from functools import cache
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

EXAMPLES = {
    "train": [
        "qnav train                                         # the defaults: dynamic preset, DQN, MLflow run",
        "qnav train scenario=stationary algo.n_step=1 seed=2",
        "qnav train experiment=paper_dynamic                # the paper's literal settings",
        "qnav train -m +sweep=gamma_x_lr                     # a sweep: one MLflow parent run, a child per job",
        "qnav train 'eval.scenarios=[stationary,dynamic]'    # quote lists and dicts for the shell",
    ],
    "evaluate": [
        "qnav evaluate brain=pretrained:dynamic",
        "qnav evaluate brain=outputs/train/<run>/brain scenario=stationary compile_sim=true",
        "qnav evaluate policy=potential_field 'seeds=[0,1,2]'",
    ],
    "report": ["qnav report +brains.mine=outputs/train/<run>/brain compile_sim=true"],
    "compare": ["qnav compare experiments=[qnav-dynamic] '+tags={qnav.command: evaluate}'"],
    "tune": ["qnav tune space=dqn_dynamic n_trials=20"],
    "study": [
        "qnav study study=two_recipes",
        "qnav study study=two_recipes \"study.arms.b=['algo.lr=2.5e-4']\" study.name=lr_low",
        'qnav study study=dynamic launcher=joblib "launcher_overrides=[hydra.launcher.n_jobs=2]"',
    ],
    "demo": ["qnav demo brain=pretrained:dynamic steps=500"],
    "bench": ["qnav bench scenarios=[dynamic] batch_sizes=[1,1024]"],
    "bench-train": ["qnav bench-train collector.workers=1"],
    "ui": ["qnav ui experiment=qnav-dynamic"],
    "export": [
        "qnav export brain=pretrained:dynamic output=robot/brain.onnx   # onnxruntime, TensorRT, ...",
        "qnav export brain=models:/qnav-dynamic@champion format=torchscript output=brain.pt   # libtorch",
    ],
}
CONFIG_NAMES = {"bench-train": "train"}


@cache
def field_comments(cls: type) -> dict[str, str]:
    """`name: type = default  # comment` lines of a dataclass's source -> {name: comment}."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    return dict(re.findall(r"^\s+(\w+): [^#\n]*#\s*(.+)$", source, re.M))


def fields_of(node: DictConfig, prefix: str = "") -> list[tuple[str, str, str]]:
    """(dotted name, value, comment) for every leaf of a composed config, nested dataclasses expanded."""
    kind = OmegaConf.get_type(node)
    comments = field_comments(kind) if dataclasses.is_dataclass(kind) else {}
    rows = []
    for key in node:
        value = node._get_node(key)
        name = f"{prefix}{key}"
        if isinstance(value, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(value)):
            rows += fields_of(value, f"{name}.")
        else:
            shown = OmegaConf.to_container(value) if isinstance(value, DictConfig | ListConfig) else value._value()
            rows.append((name, str(shown), comments.get(str(key), "")))
    return rows


def group_options(loader: Any, group: str) -> list[str]:
    """A config group's options, from conf/ and the ConfigStore alike (the scenario presets are qnav.sim's), those of
    its subgroups as `sub/option`; the dataclasses' `schema` entries are no option."""
    options = [option for option in loader.get_group_options(group) if option != "schema"]
    for sub in loader.list_groups(group):
        options += [f"{sub}/{option}" for option in group_options(loader, f"{group}/{sub}")]
    return sorted(options)


def show(command: str, doc: str, overrides: list[str]) -> str:
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from qnav.cli import schema

    config_name = CONFIG_NAMES.get(command, command)
    schema.register(config_name)
    groups, conf = [], Path(schema.CONF_DIR)
    defaults = OmegaConf.to_container(OmegaConf.load(conf / f"{config_name}.yaml").defaults)
    listed = {key.removeprefix("optional ") for entry in defaults if isinstance(entry, dict) for key in entry}
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        cfg = compose(config_name, overrides=overrides)
        loader = GlobalHydra.instance().config_loader()
        for group in sorted(set(loader.list_groups("")) & listed - {"hydra"}):  # reward, experiment: null first
            groups.append(f"  {group}: {', '.join(group_options(loader, group))}")
    rows = fields_of(cfg)
    width = min(max(len(f"{n} = {v}") for n, v, _ in rows), 56)
    lines = [f"qnav {command}: {doc}", ""]
    if groups:
        lines += ["Config groups (group=option):", *groups, ""]
    if command in ("train", "evaluate"):
        sweeps = ", ".join(sorted(p.stem for p in schema.SWEEPS_DIR.glob("*.yaml")))
        lines += [f"Sweeps (-m +sweep=<name>): {sweeps}", ""]
    lines += ["Examples:", *(f"  {e}" for e in EXAMPLES.get(command, [])), ""]
    lines += ["Fields (key=value; lists 'key=[a,b]', new dict keys '+key.sub=value'; Hydra: --hydra-help):"]
    for name, value, comment in rows:
        entry = f"{name} = {value}"
        lines.append(f"  {entry:<{width}}  # {comment}" if comment else f"  {entry}")
    return "\n".join(lines)
