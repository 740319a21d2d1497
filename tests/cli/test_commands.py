"""The command table: each command's module is imported only when selected, and the imports are ones
import-linter sees."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fovmpc.cli import COMMANDS, command_module


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_command_module_is_the_tables(name: str) -> None:
    mod = command_module(name)
    assert mod.__name__ == COMMANDS[name][0]
    assert callable(mod.add_arguments) and callable(mod.run)


def test_unknown_command_is_a_key_error() -> None:
    with pytest.raises(KeyError, match="no such command: 'nope'"):
        command_module("nope")


def test_import_and_help_load_no_command() -> None:
    code = (
        "import json, sys, fovmpc.cli as c; p = c.build_parser(); "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('fovmpc.cli.'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(out.stdout) == []


def test_import_linter_sees_every_command() -> None:
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("fovmpc", cache_dir=None)
    seen = graph.find_modules_directly_imported_by("fovmpc.cli")
    assert {module for module, _ in COMMANDS.values()} <= seen
