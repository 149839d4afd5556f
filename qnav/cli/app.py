"""What every subcommand shares: a Hydra entry point over conf/, typed and validated before any work."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from qnav.cli import schema
from qnav.sim import ConfigError

log = logging.getLogger("qnav")


def to_object(cfg: DictConfig) -> Any:
    """The composed config as its dataclasses, running their value checks."""
    return OmegaConf.to_object(cfg)


def run_dir() -> Path:
    """The Hydra run (or sweep job) directory of this job."""
    return Path(HydraConfig.get().runtime.output_dir)


def hydra_app(config_name: str) -> Callable[[Callable[[Any], Any]], Callable[[], Any]]:
    """Wrap `fn(cfg_object)` as the Hydra app of `conf/<config_name>.yaml`.

    A value that no world can have (`ConfigError`) ends the command with its message and exit code 2,
    before any run is created.
    """

    def decorate(fn: Callable[[Any], Any]) -> Callable[[], Any]:
        @functools.wraps(fn)
        def job(cfg: DictConfig) -> Any:
            try:
                typed = to_object(cfg)
            except ConfigError as error:
                print(f"qnav: invalid config: {error}", file=sys.stderr)
                raise SystemExit(2) from None
            return fn(typed)

        def main() -> Any:
            schema.register(config_name)
            return hydra.main(version_base="1.3", config_path=schema.CONF_DIR, config_name=config_name)(job)()

        return main

    return decorate
