"""``fovmpc sweep``: specs validated before any work, rows equal to a serial run's, atomic per-task files,
--resume, and a real external cluster (``dask scheduler`` + two ``dask worker``) that loses a worker and a
client mid-sweep."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fovmpc.runs.montecarlo import run_chunk
from fovmpc.threads import single_thread_env
from fovmpc.runs.sweep import SweepError, _stats_from_table, load_sweep, read_rows, run_sweep
from tests.cli.test_simulate import _fovmpc

SRC = Path(__file__).resolve().parents[2] / "src"

SPEC = """
name = "mini"
scenario = "fig2_montecarlo.toml"
runs = {runs}
seed = 3
chunk = {chunk}
[set]
duration = {duration}
[grid]
arm = ["paper_no_restart", "feasible_restart"]
disturbance.uniform_accel = [1.0, 5.0]
"""


def _spec(tmp_path: Path, runs: int = 3, chunk: int = 2, duration: float = 3.0, text: str | None = None) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text if text is not None else SPEC.format(runs=runs, chunk=chunk, duration=duration))
    return p


_SERIAL: dict[str, dict] = {}


def _serial(spec):
    """The spec's runs in this process, one after another (cached per spec fingerprint)."""
    key = spec.fingerprint()
    if key not in _SERIAL:
        out: dict = {}
        for c in spec.chunks():
            out.setdefault(c.cell, []).extend(run_chunk(c))
        _SERIAL[key] = out
    return _SERIAL[key]


def _check_rows(spec, out: Path) -> None:
    """Every run of every cell once, equal to a serial run's numbers bit for bit."""
    table = read_rows(out)
    assert table.num_rows == len(spec.cells) * spec.runs
    keys = list(zip(table.column("cell").to_pylist(), table.column("run").to_pylist()))
    assert len(set(keys)) == len(keys)
    assert _stats_from_table(table) == _serial(spec)
    arms = table.column("arm").to_pylist()
    assert arms == [spec.params[c]["arm"] for c, _ in keys]


# ------------------------------------------------------------------ bad specs


BAD = [
    ("controller.mpc.mux = [1, 2]", "cell controller.mpc.mux = 1: controller.mpc: unknown key(s) 'mux'"),
    ("nonsense.field = [1]", "unknown key(s) 'nonsense'"),
    ("disturbance.uniform_accel = [1.0, 'strong']", "disturbance.uniform_accel must be a number, got 'strong'"),
    ("controller.mpc.horizon = [10, 2.5]", "horizon must be a positive integer, got 2.5"),
    ("disturbance.uniform_accel = []", "grid.disturbance.uniform_accel is empty"),
    ("arm = ['fast']", "arm: unknown arm 'fast'"),
    ("'controller.mpc.Q[0,30]' = [2.0]", "index [30] out of range"),
]


@pytest.mark.parametrize("grid, message", BAD)
def test_bad_grid_is_a_one_line_error(tmp_path, grid, message):
    spec = _spec(tmp_path, text=f'scenario = "fig2_montecarlo.toml"\nruns = 2\n[grid]\n{grid}\n')
    with pytest.raises(SweepError) as exc:
        load_sweep(spec)
    assert message in str(exc.value) and str(exc.value).startswith(str(spec))
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ('scenario = "fig2_montecarlo.toml"\nruns = 2\n[grid]\n', "the grid is empty"),
        ('scenario = "fig2_montecarlo.toml"\nruns = 0\n[grid]\narm = ["paper_restart"]\n', "runs must be a positive integer, got 0"),
        ('scenario = "fig2_montecarlo.toml"\nruns = -3\n[grid]\narm = ["paper_restart"]\n', "runs must be a positive integer, got -3"),
        ('scenario = "nope.toml"\nruns = 2\n[grid]\narm = ["paper_restart"]\n', "scenario 'nope.toml' not found"),
        ('scenario = "fig2_montecarlo.toml"\nrun = 2\n[grid]\narm = ["paper_restart"]\n', "unknown key(s) 'run'"),
    ],
)
def test_bad_spec_is_a_one_line_error(tmp_path, text, message):
    with pytest.raises(SweepError, match=re.escape(message)):
        load_sweep(_spec(tmp_path, text=text))


def test_cli_rejects_bad_specs_and_unreachable_schedulers_before_any_work(tmp_path):
    bad = _spec(tmp_path, text='scenario = "fig2_montecarlo.toml"\nruns = 2\n[grid]\ncontroller.mpc.mux = [1]\n')
    out = tmp_path / "out"
    proc = _fovmpc("sweep", str(bad), "--out", str(out), "--workers", "1")
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0
    assert "unknown key(s) 'mux'" in proc.stderr
    good = _spec(tmp_path)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _fovmpc("sweep", str(good), "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{port}")
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert f"scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered" in proc.stderr
    assert not out.exists()


def test_overrides_reach_the_cells(tmp_path):
    text = ('scenario = "fig2_montecarlo.toml"\nruns = 2\nseed = 11\n[set]\narm = "paper_restart"\n'
            '[grid]\ncontroller.mpc.mu_x = [3, 30]\n"controller.mpc.Q[0,3,6]" = [0.5]\n')
    spec = load_sweep(_spec(tmp_path, text=text))
    assert spec.axes == ("controller.mpc.mu_x", "controller.mpc.Q[0,3,6]")
    assert [c.mpc.mu_x for c in spec.cells] == [3.0, 30.0]
    q = spec.cells[0].mpc.Q.diagonal()
    assert list(q[[0, 3, 6]]) == [0.5] * 3 and list(q[[1, 2]]) == [1.0, 0.1]
    assert all(c.mpc.line_search == "paper" and c.mpc.restart and c.seed == 11 for c in spec.cells)


def test_shipped_sweeps_load():
    root = Path(__file__).resolve().parents[2] / "sweeps"
    fig2, tuning = load_sweep(root / "fig2.toml"), load_sweep(root / "tuning.toml")
    assert len(fig2.cells) == 20 and fig2.runs == 1000
    assert len(tuning.cells) == 25
    envelope = load_sweep(root / "envelope.toml")
    assert len(envelope.cells) == 72 and envelope.runs == 50
    preds = {c.controller.prediction.predictor for c in envelope.cells}
    assert preds == {"static", "odometry", "plan"}
    assert {c.robot.path_params["speed"] for c in envelope.cells} == {1.0, 2.0, 4.0, 6.0, 8.0, 10.0}


# ------------------------------------------------------------------ running on the LocalCluster


def test_sweep_rows_cells_and_resume(tmp_path, engine2):
    spec = load_sweep(_spec(tmp_path, runs=3, chunk=2))
    out = tmp_path / "out"
    res = run_sweep(spec, out, engine2, figures=True)
    assert (res.tasks_run, res.tasks_skipped) == (8, 0)
    _check_rows(spec, out)
    for name in ("cells.parquet", "cells.csv", "rates.png", "tradeoff.png", "sweep.json"):
        assert (out / name).stat().st_size > 0
    assert not list((out / "runs").glob(".*"))  # no temporary file left behind
    for row in res.cells:
        assert row["runs"] == 3
        for k in ("chain_rate", "outside_rate", "min_margin_m", "tracking_rms_m"):
            assert row[f"{k}_lo"] <= row[k] <= row[f"{k}_hi"]
    # the same folder again: refused without --resume, nothing to do with it
    with pytest.raises(SweepError, match="pass --resume"):
        run_sweep(spec, out, engine2)
    # lose two tasks' files: --resume runs exactly those
    files = sorted((out / "runs").glob("*.parquet"))
    for f in files[1:3]:
        f.unlink()
    res = run_sweep(spec, out, engine2, resume=True, figures=False)
    assert (res.tasks_run, res.tasks_skipped) == (2, 6)
    _check_rows(spec, out)
    # another spec into the same folder is refused
    other = load_sweep(_spec(tmp_path, runs=4, chunk=2))
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(other, out, engine2, resume=True)


# ------------------------------------------------------------------ an external cluster


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict[str, str]:
    env = single_thread_env()
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), str(SRC.parent), env.get("PYTHONPATH", "")])
    return env


def _start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], stdout=log.open("w"), stderr=subprocess.STDOUT, env=_env(),
                            start_new_session=True)


def _sweep_cmd(spec: Path, out: Path, addr: str, *extra: str) -> list[str]:
    return ["-c", "import sys; from fovmpc.cli import main; sys.exit(main())", "sweep", str(spec), "--out", str(out),
            "--scheduler", addr, "--no-figures", *extra]


def _wait_files(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        k = len(list((out / "runs").glob("*.parquet"))) if (out / "runs").is_dir() else 0
        if k >= n or proc.poll() is not None:
            return k
        time.sleep(0.05)
    raise TimeoutError(f"fewer than {n} task files after {timeout} s")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)


@pytest.mark.slow
def test_external_cluster_survives_a_lost_worker_and_a_killed_client(tmp_path):
    port = _port()
    addr = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    try:
        procs.append(_start(["-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard"], tmp_path / "scheduler.log"))
        for k in range(2):
            procs.append(_start(["-m", "distributed.cli.dask_worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard", "--name", f"w{k}"], tmp_path / f"worker{k}.log"))
        # runs long enough (600 model steps each) that the sweep is still going when 3 of its 32 files exist
        spec_path = _spec(tmp_path, runs=8, chunk=1, duration=60.0)
        spec = load_sweep(spec_path)
        tasks = len(spec.chunks())

        # 1. a worker dies mid-sweep (by PID): the sweep completes, no row lost or duplicated
        out1 = tmp_path / "out1"
        client = _start(_sweep_cmd(spec_path, out1, addr), tmp_path / "client1.log")
        procs.append(client)
        done = _wait_files(out1, 3, client)
        assert done < tasks, "the sweep ended before the worker could be killed"
        os.kill(procs[1].pid, signal.SIGKILL)
        procs[1].wait(10)
        assert client.wait(240) == 0, (tmp_path / "client1.log").read_text()
        _check_rows(spec, out1)

        # 2. the client dies mid-sweep: --resume runs only the missing tasks
        out2 = tmp_path / "out2"
        client = _start(_sweep_cmd(spec_path, out2, addr), tmp_path / "client2.log")
        procs.append(client)
        _wait_files(out2, 3, client)
        os.kill(client.pid, signal.SIGKILL)
        client.wait(10)
        written = len(list((out2 / "runs").glob("*.parquet")))
        assert 0 < written < tasks
        client = _start(_sweep_cmd(spec_path, out2, addr, "--resume"), tmp_path / "client3.log")
        procs.append(client)
        assert client.wait(240) == 0, (tmp_path / "client3.log").read_text()
        log = (tmp_path / "client3.log").read_text()
        assert f"{tasks - written} tasks ({tasks - written} runs) to run, {written} already done" in log
        _check_rows(spec, out2)
    finally:
        for p in reversed(procs):
            _stop(p)
