"""The single-thread environment: one constant, a copy for children, a scoped change of os.environ."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from fovmpc.threads import SINGLE_THREAD_ENV, is_single_threaded, single_thread_env, single_threaded_environ


def test_the_constant_names_each_library_once_and_is_read_only() -> None:
    assert set(SINGLE_THREAD_ENV) == {"OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"}
    assert set(SINGLE_THREAD_ENV.values()) == {"1"}
    with pytest.raises(TypeError):
        SINGLE_THREAD_ENV["OMP_NUM_THREADS"] = "4"  # type: ignore[index]


def test_single_thread_env_copies_and_overrides() -> None:
    base = {"PATH": "/bin", "OMP_NUM_THREADS": "8"}
    env = single_thread_env(base)
    assert base == {"PATH": "/bin", "OMP_NUM_THREADS": "8"}  # not modified
    assert env["PATH"] == "/bin" and is_single_threaded(env) and not is_single_threaded(base)


def test_a_child_started_with_it_sees_one_thread() -> None:
    code = "import os, json; print(json.dumps({k: os.environ.get(k) for k in %r}))" % sorted(SINGLE_THREAD_ENV)
    out = subprocess.run([sys.executable, "-c", code], env=single_thread_env(), capture_output=True, text=True,
                         check=True, timeout=60)
    assert set(json.loads(out.stdout).values()) == {"1"}


def test_scoped_environ_restores_set_and_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with single_threaded_environ():
        assert is_single_threaded()
    assert os.environ["OMP_NUM_THREADS"] == "3" and "MKL_NUM_THREADS" not in os.environ
    with pytest.raises(RuntimeError), single_threaded_environ():
        raise RuntimeError("restored on error too")
    assert os.environ["OMP_NUM_THREADS"] == "3"
