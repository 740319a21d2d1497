"""Package rules: the import layers of pyproject.toml hold (CI's ``lint-imports``, seen from pytest), and no
``assert`` stands in for an input check."""

from __future__ import annotations

import ast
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


#: Files allowed an ``assert`` on an internal invariant that no caller can break, and why.
INTERNAL_INVARIANTS = {
    "bench/loop.py": "run_model's optional outputs are always filled when it is given an mpc (type narrowing)",
}


def test_no_assert_in_the_package() -> None:
    """User input is checked with explicit errors (``assert`` vanishes under ``python -O``)."""
    src = ROOT / "src" / "fovmpc"
    found = [
        f"{path.relative_to(src)}:{node.lineno}"
        for path in sorted(src.rglob("*.py"))
        if "fovmpc_lcm" not in path.parts and path.relative_to(src).as_posix() not in INTERNAL_INVARIANTS
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if isinstance(node, ast.Assert)
    ]
    assert not found, f"assert statements in the package: {found}"
