"""The Dask engine: settings validated up front, a real two-worker LocalCluster, unreachable schedulers."""

import os
import socket

import pytest

from fovmpc.runs.engine import ENV_SCHEDULER, Engine, EngineConfig, EngineError, PhaseClock


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"workers": 0}, "workers"),
        ({"workers": 1.5}, "workers"),
        ({"scheduler": "127.0.0.1:8786"}, "scheduler"),
        ({"scheduler": "tcp://127.0.0.1:8786", "workers": 2}, "workers"),
        ({"connect_timeout_s": 0}, "connect_timeout_s"),
        ({"in_process": True, "workers": 2}, "in_process"),
    ],
)
def test_bad_settings_are_one_line_errors(kw, field):
    with pytest.raises(EngineError, match=rf"^{field}") as exc:
        EngineConfig(**kw)
    assert "\n" not in str(exc.value)


def test_scheduler_from_environment(monkeypatch):
    monkeypatch.setenv(ENV_SCHEDULER, "tcp://127.0.0.1:9")
    assert EngineConfig.from_env().scheduler == "tcp://127.0.0.1:9"
    assert EngineConfig.from_env(workers=2).scheduler is None  # explicit workers: embedded
    monkeypatch.delenv(ENV_SCHEDULER)
    assert EngineConfig.from_env().scheduler is None
    assert EngineConfig.from_env(workers=1).in_process  # one worker: no cluster
    assert not EngineConfig.from_env(workers=2).in_process


def test_in_process_engine_runs_the_same_tasks_here():
    with Engine(EngineConfig(in_process=True)) as eng:
        assert eng.map(_square, [1, 2, 3]) == [1, 4, 9]
        assert eng.n_workers == 1 and eng.dashboard_link is None
        assert "this process" in eng.describe()


def test_unreachable_scheduler_is_a_one_line_error():
    addr = f"tcp://127.0.0.1:{_free_port()}"
    eng = Engine(EngineConfig(scheduler=addr, connect_timeout_s=1.0))
    with pytest.raises(EngineError, match=f"^scheduler {addr}: no Dask scheduler answered") as exc:
        eng.start()
    assert "\n" not in str(exc.value)


def _env(_: int) -> tuple[str | None, str | None]:
    return os.environ.get("OPENBLAS_NUM_THREADS"), os.environ.get("OMP_NUM_THREADS")


def _square(x: int) -> int:
    return x * x


def test_local_cluster_maps_in_order_on_two_single_threaded_workers(engine2):
    assert engine2.n_workers == 2
    info = engine2.client.scheduler_info(n_workers=-1)["workers"]
    assert all(w["nthreads"] == 1 for w in info.values())
    assert engine2.map(_square, list(range(25))) == [i * i for i in range(25)]
    assert set(engine2.map(_env, [0, 1, 2, 3])) == {("1", "1")}
    done = dict(engine2.as_completed(_square, [3, 4, 5], keys=["a", "b", "c"]))
    assert done == {0: 9, 1: 16, 2: 25}
    assert "embedded cluster, 2 worker(s)" in engine2.describe()


def _spin(seconds: float) -> float:
    """Busy for ``seconds`` of this process's CPU time; returns it."""
    import time

    t0 = time.process_time()
    x = 0
    while time.process_time() - t0 < seconds:
        x += 1
    return time.process_time() - t0


def test_phase_clock_counts_the_workers_cpu(engine2):
    """The CPU seconds of a phase include what its tasks burnt on the workers, not only this process's."""
    clock = PhaseClock(engine2)
    with clock.phase("spin"):
        spent = sum(engine2.map(_spin, [0.3, 0.3]))
    with clock.phase("idle"):
        pass
    with clock.phase("spin"):  # a phase entered twice adds up
        spent += sum(engine2.map(_spin, [0.1]))
    block = clock.block()
    assert set(block["wall"]) == set(block["cpu"]) == {"spin", "idle", "total"}
    assert block["cpu"]["spin"] >= spent - 1e-3 and spent >= 0.7 - 1e-3
    assert block["cpu"]["idle"] < block["cpu"]["spin"]
    for kind in ("wall", "cpu"):
        assert all(v >= 0 for v in block[kind].values())
        assert block[kind]["spin"] + block[kind]["idle"] <= block[kind]["total"] + 1e-3


def test_phase_clock_in_process_is_this_process_cpu():
    with Engine(EngineConfig(in_process=True)) as eng:
        clock = PhaseClock(eng)
        with clock.phase("spin"):
            spent = _spin(0.2)
        block = clock.block()
    assert block["cpu"]["spin"] >= spent - 1e-3 and block["wall"]["spin"] > 0
    assert block["run_cpu"] == {}
