"""Shell completion through the `qnav <command>` dispatch: the command names, then Hydra's own completion of
that command's config (`eval "$(qnav -sc install=bash)"`; zsh too)."""

from __future__ import annotations

import importlib
import os
import sys

from hydra._internal.core_plugins.bash_completion import BashCompletion
from hydra._internal.core_plugins.zsh_completion import ZshCompletion

SHELLS = ("bash", "zsh")  # Hydra's completion plugins that read the line from $COMP_LINE


def plugin(shell: str):
    """Hydra's completion plugin for `shell`."""
    return {"bash": BashCompletion, "zsh": ZshCompletion}[shell](config_loader=None)


def complete(request: str, commands: dict[str, tuple[str, str]]) -> None:
    """`install=<shell>`: print the script that makes the shell complete `qnav`; `query=<shell>`: the
    completions of $COMP_LINE, the command names first, then what Hydra offers for that command's config."""
    action, _, shell = request.partition("=")
    if shell not in SHELLS or action not in ("install", "uninstall", "query"):
        print(f"qnav: -sc takes install=SHELL, uninstall=SHELL or query=SHELL, SHELL one of {SHELLS}", file=sys.stderr)
        raise SystemExit(2)
    if action != "query":
        sys.argv[0] = "qnav"  # the program the shell's rule completes
        getattr(plugin(shell), action)()
        return
    line = os.environ.get("COMP_LINE", "")
    words = line.split()
    if len(words) < 2 or (len(words) == 2 and not line.endswith(" ")):  # the command itself
        typed = words[1] if len(words) == 2 else ""
        print(" ".join(name for name in commands if name.startswith(typed)))
        return
    if words[1] not in commands:
        return
    os.environ["COMP_LINE"] = line.split(None, 1)[1]  # Hydra drops the first word as the app's name: the command
    sys.argv = [f"qnav {words[1]}", "-sc", request]
    importlib.import_module(commands[words[1]][0]).main()
