"""The import layers of pyproject.toml hold: the same check as CI's ``lint-imports``, seen from pytest."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_lint_imports_passes() -> None:
    pytest.importorskip("importlinter", reason="import-linter is not installed (it is in the test extra)")
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    if not Path(exe).exists():
        pytest.skip("the lint-imports command is not on PATH")
    env = dict(os.environ)  # lint this checkout's package, not whichever one is installed
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    out = subprocess.run(
        [exe, str(ROOT / "pyproject.toml"), "--no-cache"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    broken = out.stdout[out.stdout.find("Broken contracts"):] if "Broken contracts" in out.stdout else out.stdout
    assert out.returncode == 0, f"lint-imports failed:\n{broken}\n{out.stderr}"
