"""Bad input over train, evaluate, compare and tune: one line naming the field, exit code 2, nothing created.

Each case runs the command in this process (a few tenths of a second each): the config is composed and
checked before any run dir, MLflow store or run exists, so nothing the command would write may appear.
"""

import contextlib
import dataclasses
import io
import os
import pickle
import re
import tempfile
import types
import typing
from collections.abc import Iterator
from enum import Enum
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import qnav.cli
from qnav.agents.brain import save_brain
from qnav.agents.config import NetworkConfig
from qnav.agents.networks import QNetwork
from qnav.cli import app, schema
from qnav.cli.app import to_object
from qnav.sim import make_scenario

NAN_REWARD = "scenario.reward.target=nan"
GOAL = "scenario=office_goal_static"
GOAL_INPUTS = [GOAL, "scenario.sensor.goal_inputs=true"]
CASES = [
    # train: collector, threads, devices, non-finite floats, replay vs batch, tracking, counts
    ("train", ["collector.num_envs=0"], "collector.num_envs: must be > 0"),
    ("train", ["collector.frames_per_batch=0"], "collector.frames_per_batch: must be > 0"),
    ("train", ["collector.workers=-1"], "collector.workers: must be >= 0"),
    ("train", ["collector.device=cuda"], "collector.device: CUDA is not available on this machine"),
    ("train", ["collector.device=tpu9"], "collector.device: not a device: 'tpu9'"),
    ("train", ["threads=0"], "threads: must be > 0"),
    ("train", [NAN_REWARD], "scenario.reward.target: must be a finite number, got nan"),
    ("train", ["algo.lr=inf"], "algo.lr: must be a finite number, got inf"),
    ("train", ["algo.replay_capacity=10"], "algo.replay_capacity: must hold at least one minibatch"),
    ("train", ["shaping.safety_scale=-1"], "shaping.safety_scale: must be >= 0"),
    ("train", ["algo.n_step=0"], "algo.n_step: must be > 0"),
    ("train", ["algo.lr=-1"], "algo.lr: must be > 0"),
    ("train", ["epsilon.frames=0"], "epsilon.frames: must be > 0"),
    ("train", ["scenario.n_obstacles=-4"], "n_obstacles: must be >= 0"),
    ("train", ["eval.seeds=[]"], "eval.seeds: the final evaluation needs at least one seed"),
    ("train", ["eval.steps=0"], "eval.steps: must be > 0"),
    ("train", ["tracking.log_every=0"], "tracking.log_every: must be > 0"),
    ("train", ["tracking.tracking_uri=bogus://x"], "tracking.tracking_uri: 'bogus://x' is not an MLflow tracking URI"),
    ("train", ["scenario.sensor.goal_inputs=true"], "sensor.goal_inputs: needs task: goal"),
    ("train", [*GOAL_INPUTS, "eval.scenarios=[dynamic]"], "eval.scenarios: 'dynamic' is a chase task"),
    # the optional levers: prioritised replay, the lr schedule, the weights' moving average
    ("train", ["algo.priority_alpha=1.5"], "algo.priority_alpha: must be in [0, 1], got 1.5"),
    ("train", ["algo.priority_beta=-0.1"], "algo.priority_beta: must be in [0, 1], got -0.1"),
    ("train", ["algo.priority_beta_end=2"], "algo.priority_beta_end: must be in [0, 1], got 2"),
    ("train", ["algo.priority_eps=0"], "algo.priority_eps: must be > 0, got 0"),
    ("train", ["algo.lr_end=1.5"], "algo.lr_end: must be in [0, 1], got 1.5"),
    ("train", ["algo.lr_schedule=cosin"], "algo.lr_schedule: unknown lr_schedule 'cosin' (choose from constant,"),
    ("train", ["algo.ema_decay=1"], "algo.ema_decay: must be in [0, 1), got 1"),
    ("train", ["algo.lrr=0.1"], "lrr"),  # Hydra's own messages for names and types
    ("train", ["network=papper"], "papper"),
    ("train", ["algo.batch_size=many"], "many"),
    # evaluate: counts, seeds, epsilon, device, policy, brains
    ("evaluate", ["policy=random", "steps=0"], "steps: must be > 0"),
    ("evaluate", ["policy=random", "num_envs=-1"], "num_envs: must be > 0"),
    ("evaluate", ["policy=random", "seeds=[]"], "seeds: an evaluation needs at least one seed"),
    ("evaluate", ["policy=random", "burn_in=-5"], "burn_in: must be >= 0 or null"),
    ("evaluate", ["policy=random", "device=cuda"], "device: CUDA is not available on this machine"),
    ("evaluate", ["policy=random", "threads=0"], "threads: must be > 0"),
    ("evaluate", ["policy=random", "scenario.reward.obstacle=-inf"], "scenario.reward.obstacle: must be a finite"),
    ("evaluate", ["brain=x", "explore=2"], "explore: must be in [0, 1]"),
    ("evaluate", ["policy=nosuch"], "policy: unknown policy 'nosuch'"),
    ("evaluate", ["brain=BRAINS/none"], "no brain at"),
    ("evaluate", ["brain=BRAINS/fieldless"], "brain.json: missing network"),
    ("evaluate", ["brain=BRAINS/not_json"], "brain.json: not JSON"),
    ("evaluate", ["brain=BRAINS/bad_width"], "brain.json: network: network.hidden[0]: must be > 0"),
    ("evaluate", ["brain=BRAINS/pickled"], "not a safetensors file"),
    (
        "evaluate",
        ["brain=BRAINS/goal_inputs", "scenario=office_goal_static"],
        "trained with scenario.sensor.goal_inputs",
    ),
    ("evaluate", ["brain=BRAINS/laser_only", *GOAL_INPUTS], "extras: brain [] vs scenario ['beacon_cos'"),
    # choice fields (enums): a typo is one line listing the choices, also inside a sweep
    ("evaluate", ["policy=potentail_field"], "policy: unknown policy 'potentail_field' (choose from brain, tabular_q,"),
    ("evaluate", ["-m", "policy=random,potentail_field"], "policy: unknown policy 'potentail_field'"),
    ("evaluate", ["policy=random", "planner.mode=folow"], "planner.mode: unknown mode 'folow'"),
    ("train", ["eval.scenarios=[dynamc]"], "eval.scenarios: unknown preset 'dynamc' (choose from"),
    # the local planners' settings (planner.dwa.*, planner.oracle.*)
    ("evaluate", [GOAL, "planner.mode=dwa", "planner.dwa.horizon=0"], "planner.dwa.horizon: must be > 0"),
    ("evaluate", [GOAL, "planner.mode=dwa", "planner.dwa.margin=-1"], "planner.dwa.margin: must be >= 0"),
    ("evaluate", [GOAL, "planner.mode=dwa", "planner.dwa.commit=50"], "planner.dwa.commit: must be <= planner.dwa"),
    ("evaluate", [GOAL, "planner.mode=dwa", "planner.dwa.max_speed=1.5"], "planner.dwa.max_speed: must be <= 1"),
    ("evaluate", [GOAL, "planner.mode=oracle", "planner.oracle.samples=0"], "planner.oracle.samples: must be > 0"),
    ("evaluate", [GOAL, "planner.mode=oracle", "planner.oracle.clearance=-1"], "planner.oracle.clearance: must be"),
    ("evaluate", ["planner.mode=dwa"], "planner: path planning needs a goal scenario, 'dynamic' is a chase task"),
    ("evaluate", [GOAL, "planner.mode=dwa", "policy=potential_field"], "planner.mode: dwa chooses every action"),
    ("evaluate", [GOAL, "planner.mode=oracle", "brain=pretrained:dynamic"], "planner.mode: oracle chooses every"),
    ("train", ["algo.kind=tabular"], "algo.kind: unknown kind 'tabular' (choose from dqn, tabular_q)"),
    ("train", ["network.activation=relux"], "network.activation: unknown activation 'relux'"),
    ("train", ["tracking.sweep_goal=max"], "tracking.sweep_goal: unknown sweep_goal 'max' (choose from maximize,"),
    # compare and tune
    ("compare", ["tracking.tracking_uri=bogus://x"], "tracking.tracking_uri: 'bogus://x' is not an MLflow"),
    ("compare", ["tracking_uri=bogus://x"], "tracking_uri: 'bogus://x' is not an MLflow tracking URI"),  # the alias
    ("ui", ["tracking_uri=sqlite:///a.db", "tracking.tracking_uri=sqlite:///b.db"], "tracking_uri: the deprecated"),
    ("report", ["baselines=[random,potentail_field]"], "baselines: unknown baselines 'potentail_field' (choose from"),
    ("tune", ["space=dqn_dynamic", "n_trials=0"], "n_trials: must be > 0"),
    ("tune", ["space=dqn_dynamic", "eval_seeds=[1000,1]"], "eval_seeds: [1000] are report seeds"),
    ("tune", ["space=dqn_dynamic", "interim_every=-1"], "interim_every: must be >= 0"),
    ("tune", ["space=dqn_dynamic", "tracking.tracking_uri=bogus:x"], "tracking.tracking_uri"),
    ("tune", ["space=dqn_dynamic", "pruner.kind=mediam"], "pruner.kind: unknown kind 'mediam' (choose from median,"),
    ("tune", ["space=dqn_dynamic", "n_trials=-1"], "n_trials: must be > 0, got -1"),
    # counts and sizes a user mistypes, and settings that contradict each other
    ("train", ["network.hidden=[]"], "network.hidden: needs at least one hidden layer"),
    ("train", ["eval.num_envs=0"], "eval.num_envs: must be > 0, got 0"),
    ("train", ["eval.interim_every=-1"], "eval.interim_every: must be >= 0, got -1"),
    ("train", ["algo.alpha=2"], "algo.alpha: must be in (0, 1], got 2.0"),
    ("train", ["scenario.max_steps=0"], "max_steps: must be > 0 or null, got 0"),
    ("train", ["scenario.sensor.n_rays=0"], "sensor.n_rays: must be > 0, got 0"),
    ("train", ["scenario.width=-5"], "width: must be > 0, got -5.0"),
    (
        "train",
        ["collector.workers=3", "collector.frames_per_batch=1000"],
        "collector.frames_per_batch: must split evenly over collector.workers=3, got 1000",
    ),
    ("evaluate", ["policy=random", "record_steps=-1"], "record_steps: must be > 0, got -1"),
    ("evaluate", ["policy=random", "gif_every=0"], "gif_every: must be > 0, got 0"),
    ("evaluate", ["policy=random", "min_ticks=-1"], "min_ticks: must be > 0, got -1"),
    # resume: what is neither a run dir nor a run id is refused before any store is opened
    ("train", ["resume=no/such/run"], "resume='no/such/run' is neither a qnav train run dir (with config.yaml) nor"),
    # damaged brain files: one line naming the file
    ("evaluate", ["brain=BRAINS/truncated"], "brain.safetensors: not a safetensors file"),
    ("evaluate", ["brain=BRAINS/binary_json"], "brain.json: not JSON"),
]
# Integers where the field is a float: accepted as that float (a user types `algo.lr=1`, not `algo.lr=1.0`).
INTEGERS_FOR_FLOATS = [
    ("train", "algo.lr=1"),
    ("train", "algo.gamma=0"),
    ("train", "algo.grad_clip=5"),
    ("train", "epsilon.start=1"),
    ("train", "epsilon.end=0"),
    ("train", "shaping.safety_scale=2"),
    ("train", "scenario.object_speed=3"),
    ("train", "scenario.reward.target=2"),
    ("evaluate", "explore=1"),
    ("evaluate", "scenario.width=800"),
]


@pytest.fixture(scope="module")
def brains(tmp_path_factory):
    """Brain folders that are each wrong in one way."""
    root = tmp_path_factory.mktemp("brains")
    actions = '"actions": ["left", "right", "forward", "backward"]'
    valid = '{"network": {"hidden": [8]}, "observation": {"obs_dim": 152}, ' + actions + "}"
    files = {
        "fieldless": {"brain.json": '{"observation": {"obs_dim": 152}}', "brain.safetensors": b""},
        "not_json": {"brain.json": "{network:", "brain.safetensors": b""},
        "bad_width": {"brain.json": valid.replace("[8]", "[0]"), "brain.safetensors": b""},
        "pickled": {"brain.json": valid, "brain.safetensors": pickle.dumps({"weights": [1, 2, 3]})},
    }
    for name, content in files.items():
        (root / name).mkdir()
        for file, data in content.items():
            path = root / name / file
            path.write_bytes(data) if isinstance(data, bytes) else path.write_text(data)
    sound = save_brain(root / "truncated", QNetwork(NetworkConfig(hidden=[8]), 152), make_scenario("dynamic"))
    weights = sound / "brain.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])  # a copy cut short
    (root / "binary_json").mkdir()
    (root / "binary_json" / "brain.json").write_bytes(bytes(range(256)))
    (root / "binary_json" / "brain.safetensors").write_bytes(b"")
    goal = make_scenario("office_goal_static", sensor={"goal_inputs": True})  # sound brains, of another layout
    save_brain(root / "goal_inputs", QNetwork(NetworkConfig(hidden=[8]), goal.sensor.obs_dim), goal)
    save_brain(root / "laser_only", QNetwork(NetworkConfig(hidden=[8]), 152), make_scenario("office_goal_static"))
    return root


def tiered(cases: list[tuple[str, list[str], str]]) -> Iterator[Any]:
    """The first case of each command in the fast tier, the others `heavy`: each case runs the command (a few
    tenths of a second of Hydra), and all of them together took half of `make test-fast`."""
    seen = set()
    for command, overrides, message in cases:
        yield pytest.param(command, overrides, message, marks=pytest.mark.heavy if command in seen else ())
        seen.add(command)


@pytest.mark.parametrize(
    ("command", "overrides", "message"), tiered(CASES), ids=lambda v: " ".join(v) if isinstance(v, list) else None
)
def test_bad_input_ends_in_one_line_and_creates_nothing(
    command, overrides, message, brains, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    overrides = [o.replace("BRAINS", str(brains)) for o in overrides]
    with pytest.raises(SystemExit) as end:
        qnav.cli.main([command, *overrides])
    err = capsys.readouterr().err
    assert end.value.code == 2, err
    assert message in err, err
    if not any(o.split("=")[0] in ("algo.lrr", "network", "algo.batch_size") for o in overrides):
        assert len(err.strip().splitlines()) == 1 and err.startswith("qnav: "), err  # qnav's own checks: one line
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == [], "bad input left files behind"


@pytest.mark.parametrize(("command", "override"), INTEGERS_FOR_FLOATS, ids=lambda v: v)
def test_an_integer_where_a_float_is_expected_is_accepted_as_that_float(command, override):
    schema.register(command)
    if command == "evaluate":
        override = [override, "policy=random"]
    else:
        override = [override]
    with initialize_config_dir(config_dir=schema.CONF_DIR, version_base="1.3"):
        typed = to_object(compose(command, overrides=override))
    key, _, value = override[0].partition("=")
    field = typed
    for part in key.split("."):
        field = getattr(field, part)
    assert isinstance(field, float) and field == int(value)


# ---- fuzzing: type-valid values for every field of every command's structured config

BASE = {"tune": ["space=dqn_dynamic"], "evaluate": ["policy=random"]}  # what each command needs to compose at all
FIELD = r"[A-Za-z_][\w.]*(?:\[\d+\])*"
FIELD_MESSAGE = re.compile(rf"^qnav: (?:invalid config: )?(?P<fields>{FIELD}(?: \+ {FIELD})*): ")  # `a + b: ...` too


class Started(BaseException):
    """Raised where a command would begin its work: its config passed every check."""


def leaves(node_type: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted key, type) for every plain field under a config dataclass."""
    for name, hint in typing.get_type_hints(node_type).items():
        if name.startswith("_"):
            continue
        key = f"{prefix}{name}"
        if dataclasses.is_dataclass(hint):
            yield from leaves(hint, f"{key}.")
        else:
            yield key, hint


def values(hint: Any) -> st.SearchStrategy | None:
    """Type-valid values of a field, as override text: counts, ranges, choices, lists, nulls; None: not fuzzed."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        inner = values(args[0]) if len(args) == 1 else None
        return None if inner is None else st.one_of(st.just("null"), inner)
    if typing.get_origin(hint) is list:
        inner = values(args[0])
        return None if inner is None else st.lists(inner, max_size=3).map(lambda items: f"[{','.join(items)}]")
    if hint is bool:
        return st.sampled_from(["true", "false"])
    if hint is int:
        return st.one_of(st.integers(-3, 3), st.integers(-(10**9), 10**9)).map(str)
    if hint is float:
        return st.one_of(st.sampled_from([0.0, 1.0, -1.0, 0.5]), st.floats(-1e6, 1e6)).map(repr)
    if isinstance(hint, type) and issubclass(hint, Enum):
        return st.sampled_from([member.value for member in hint])
    return None  # strings, paths, dicts: the bad-input corpus above covers them


def fuzzed_fields(command: str) -> list[tuple[str, st.SearchStrategy]]:
    return [(key, strategy) for key, hint in leaves(schema.SCHEMAS[command]) if (strategy := values(hint)) is not None]


def field_names(command: str) -> set[str]:
    return {part for key, _ in leaves(schema.SCHEMAS[command]) for part in key.split(".")}


@pytest.mark.heavy
@pytest.mark.parametrize("command", sorted(schema.SCHEMAS))
def test_every_fuzzed_config_starts_or_ends_in_one_line_naming_a_field(command, monkeypatch):
    """Up to three fields at a time, each a value of its type: the command either passes its checks (stopped there,
    as if it began its work) or ends with exit code 2 and one `qnav:` line naming a field; never a traceback, and a
    command that did not start leaves nothing behind."""
    fields = fuzzed_fields(command)
    assert fields, command
    real_to_object = app.to_object

    def stop_once_checked(cfg):
        real_to_object(cfg)
        raise Started

    monkeypatch.setattr(app, "to_object", stop_once_checked)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    drawn_overrides = st.lists(st.sampled_from(fields), min_size=1, max_size=3, unique_by=lambda f: f[0]).flatmap(
        lambda chosen: st.tuples(*(s.map(lambda v, k=k: f"{k}={v}") for k, s in chosen))
    )

    @settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
    @given(overrides=drawn_overrides)
    def check(overrides):
        with tempfile.TemporaryDirectory() as folder, contextlib.chdir(folder):
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    qnav.cli.main([command, *BASE.get(command, []), *overrides])
                    started = False
                except Started:
                    started = True
                except SystemExit as end:
                    started = False
                    assert end.code == 2, (overrides, err.getvalue())
            text = err.getvalue()
            assert "Traceback" not in text, (overrides, text)
            if started:
                return
            own = [line for line in text.splitlines() if line.startswith("qnav: ")]
            assert len(own) == 1, (overrides, text)
            named = FIELD_MESSAGE.match(own[0])
            assert named, (overrides, own[0])
            for field in named["fields"].split(" + "):
                assert re.sub(r"\[\d+\]", "", field).split(".")[-1] in field_names(command), (overrides, own[0])
            assert os.listdir(folder) == [], (overrides, "left behind", os.listdir(folder))

    check()
