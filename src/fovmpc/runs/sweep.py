"""Sweeps: a base scenario, a grid (or list) of overrides by dotted path, many runs per cell, on the engine.

A sweep spec (``sweeps/*.toml``)::

    name = "tuning"
    scenario = "fig2_montecarlo.toml"   # relative to the spec file, else a scenario shipped with fovmpc
    runs = 200                          # runs per cell (> 0)
    seed = 7                            # base seed: run i of every cell uses run_seed(seed, i)
    chunk = 20                          # runs per task (optional)

    [set]                               # overrides applied to every cell
    duration = 20.0

    [grid]                              # the cartesian product of these lists, one cell per combination
    controller.mpc.mu_x = [1, 3, 10, 30]
    "controller.mpc.Q[0,3,6]" = [0.3, 1, 3]   # entries of a vector field (of a matrix's diagonal)
    arm = ["paper_restart", "feasible_restart"]  # a Monte Carlo arm (line search, restart, recovery)

    [[cells]]                           # and/or an explicit list of override sets (crossed with the grid)
    "disturbance.uniform_accel" = 2.0

Every key is a dotted path into the scenario (``duration``, ``disturbance.uniform_accel``,
``controller.mpc.horizon`` …) or ``arm``; each cell is built and validated before any work starts, so an
unknown path or a bad value is a one-line error naming the spec, the cell and the field.

Output folder::

    sweep.json            the resolved spec, its fingerprint and the cells
    runs/*.parquet        one file per task (a chunk of runs of one cell), one row per run; written to a
                          temporary name and renamed, so a file exists only when its task is complete
    cells.parquet/.csv    per-cell aggregates with 95 % intervals (:func:`aggregate`)
    rates.png, tradeoff.png

``resume=True`` skips the tasks whose file exists (a killed sweep loses only its tasks in flight).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..checks import positive_int
from ..checks import seed as check_seed
from ..io import atomic_write_bytes
from ..lazy import optional_import
from .engine import Engine
from .montecarlo import CHUNK_RUNS, Chunk, RunStats, chunks_for, run_cells, stats_row
from .scenario import ARMS, SCENARIO_DIR, Scenario, ScenarioError, load_scenario
from .scenario import merge_tables  # the scenario files' own deep merge of override tables
from .stats import bootstrap_mean, wilson

__all__ = [
    "sweep_from_mapping",
    "SweepError",
    "SweepSpec",
    "SweepResult",
    "plan_note",
    "load_sweep",
    "run_sweep",
    "read_rows",
    "aggregate",
    "RATES",
    "MEANS",
]

#: Rates per cell (Wilson 95 % intervals): column → (label, RunStats predicate).
RATES: dict[str, tuple[str, Callable[[RunStats], bool]]] = {
    "chain_rate": ("runs ending in a chain of failures", lambda s: s.chain),
    "outside_rate": ("runs ever outside the field of view", lambda s: s.violation_steps > 0),
    "failure_run_rate": ("runs with a failed solve", lambda s: s.failed_solves > 0),
}
#: Means per cell (seeded bootstrap 95 % intervals over runs): column → (label, RunStats → number).
MEANS: dict[str, tuple[str, Callable[[RunStats], float]]] = {
    "failed_solve_fraction": ("failed-solve fraction", lambda s: s.failed_solves / s.steps),
    "outside_fraction": ("fraction of steps outside the field of view", lambda s: s.violation_steps / s.steps),
    "min_margin_m": ("smallest margin to the boundary, m", lambda s: s.min_margin_m),
    "tracking_rms_m": ("RMS distance from the reference, m", lambda s: s.tracking_rms_m),
}
_TOP = {"name", "description", "scenario", "runs", "seed", "chunk", "set", "grid", "cells"}
_INDEXED = re.compile(r"^(?P<path>[A-Za-z_][\w.]*)\[(?P<idx>\s*\d+\s*(?:,\s*\d+\s*)*)\]$")


class SweepError(ValueError):
    """A bad sweep spec or output folder: one line naming the spec, the field and the value."""


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: cells (scenarios) × runs, seeded. Build with :func:`load_sweep`.

    Attributes
    ----------
    name, description : str
    source : Path
        The spec file.
    scenario_file : Path
        The base scenario.
    runs : int
        Runs per cell.
    seed : int
        Base seed of the runs.
    chunk : int
        Runs per task.
    axes : tuple of str
        The override keys that vary between cells (dotted paths, or ``arm``), in spec order.
    params : tuple of dict
        Per cell: axis → value.
    cells : tuple of Scenario
        Per cell: the validated scenario.
    """

    name: str
    description: str
    source: Path
    scenario_file: Path
    runs: int
    seed: int
    chunk: int
    axes: tuple[str, ...]
    params: tuple[dict[str, Any], ...]
    cells: tuple[Scenario, ...]

    def chunks(self) -> list[Chunk]:
        """Every task of the sweep."""
        return chunks_for(self.cells, self.runs, self.seed, self.chunk)

    def fingerprint(self) -> str:
        """Hash of everything the rows depend on (scenario text, fixed overrides, cells, runs, seed, chunk)."""
        raw = json.dumps(
            {
                "scenario": self.scenario_file.read_text(),
                "spec": tomllib.loads(self.source.read_text()) if self.source.exists() else None,
                "runs": self.runs,
                "seed": self.seed,
                "chunk": self.chunk,
                "params": [{k: _jsonable(v) for k, v in p.items()} for p in self.params],
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(raw.encode()).hexdigest()[:16]


def _jsonable(v: Any) -> Any:
    return v.tolist() if isinstance(v, np.ndarray) else v


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables → dotted keys (``{"a": {"b": 1}}`` → ``{"a.b": 1}``)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _nest(path: str, value: Any) -> dict[str, Any]:
    head, *rest = path.split(".")
    return {head: _nest(".".join(rest), value) if rest else value}


def _attr(sc: Scenario, path: str) -> Any:
    obj: Any = sc
    for part in path.split("."):
        if not hasattr(obj, part):
            raise KeyError(part)
        obj = getattr(obj, part)
    return obj


def _resolve_scenario(spec_path: Path, name: str) -> Path:
    for cand in (spec_path.parent / name, SCENARIO_DIR / name):
        if cand.is_file():
            return cand
    raise SweepError(f"{spec_path}: scenario {name!r} not found beside the spec nor in the shipped scenarios")


def _overrides(base: Scenario, assignment: Mapping[str, Any]) -> tuple[dict[str, Any], str | None]:
    """Nested overrides for ``load_scenario`` and the arm, from dotted-path assignments."""
    nested: dict[str, Any] = {}
    arm = None
    for key, value in assignment.items():
        if key == "arm":
            if value not in ARMS:
                raise ValueError(f"arm: unknown arm {value!r}; known: {', '.join(ARMS)}")
            arm = value
            continue
        m = _INDEXED.match(key)
        if m:
            path = m.group("path")
            try:
                current = np.array(_attr(base, path), dtype=float)
            except KeyError as exc:
                raise ValueError(f"{path}: unknown field {exc.args[0]!r}") from None
            except (TypeError, ValueError):
                raise ValueError(f"{path}: not a numeric vector or matrix, cannot index it") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{key} must be a number, got {value!r}")
            idx = [int(i) for i in m.group("idx").split(",")]
            size = current.shape[0] if current.ndim else 0
            bad = [i for i in idx if not 0 <= i < size]
            if current.ndim not in (1, 2) or bad:
                raise ValueError(f"{key}: index {bad or idx} out of range for {path} of shape {current.shape}")
            for i in idx:
                if current.ndim == 1:
                    current[i] = value
                else:
                    current[i, i] = value
            value = current.tolist()
            key = path
        nested = merge_tables(nested, _nest(key, value))
    return nested, arm


def load_sweep(path: str | Path, runs: int | None = None, seed: int | None = None) -> SweepSpec:
    """Read and validate a sweep spec; every cell's scenario is built here (no work runs).

    Parameters
    ----------
    path : str or Path
        The spec (TOML).
    runs, seed : int, optional
        Replace the spec's runs per cell and base seed.

    Raises
    ------
    SweepError
        One line: ``SPEC: where: problem, got value``.
    """
    p = Path(path)
    if not p.is_file():
        raise SweepError(f"{p}: no such sweep spec")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{p}: not valid TOML: {exc}") from None
    return sweep_from_mapping(data, p, runs, seed)


def sweep_from_mapping(data: Mapping[str, Any], source: str | Path, runs: int | None = None,
                       seed: int | None = None) -> SweepSpec:
    """:func:`load_sweep` of a spec already read (the tables of a spec file as a mapping); a relative
    ``scenario`` is resolved against ``source``'s folder, else among the packaged scenarios.

    Raises
    ------
    SweepError
        One line: ``SOURCE: where: problem, got value``.
    """
    p = Path(source)
    bad = sorted(set(data) - _TOP)
    if bad:
        raise SweepError(f"{p}: unknown key(s) {', '.join(map(repr, bad))}; known: {', '.join(sorted(_TOP))}")
    if "scenario" not in data or not isinstance(data["scenario"], str):
        raise SweepError(f"{p}: scenario must name the base scenario file, got {data.get('scenario')!r}")
    scen_file = _resolve_scenario(p, data["scenario"])
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"{p}: name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{p}: description must be a string, got {description!r}")
    try:
        runs = positive_int("runs", data.get("runs") if runs is None else runs)
        chunk = positive_int("chunk", data.get("chunk", min(CHUNK_RUNS, runs)))
    except ValueError as exc:
        raise SweepError(f"{p}: {exc}") from None
    for key in ("set", "grid"):
        if not isinstance(data.get(key, {}), Mapping):
            raise SweepError(f"{p}: {key} must be a table, got {data[key]!r}")
    fixed = _flatten(data.get("set", {}))
    grid = _flatten(data.get("grid", {}))
    listed = data.get("cells", [])
    if not isinstance(listed, list) or not all(isinstance(c, Mapping) for c in listed):
        raise SweepError(f"{p}: cells must be an array of tables ([[cells]]), got {listed!r}")
    listed = [_flatten(c) for c in listed]
    if not grid and not listed:
        raise SweepError(f"{p}: the grid is empty: give [grid] lists or [[cells]] tables of overrides")
    for k, v in grid.items():
        if not isinstance(v, list):
            raise SweepError(f"{p}: grid.{k} must be a list of values, got {v!r}")
        if not v:
            raise SweepError(f"{p}: grid.{k} is empty: give at least one value")
    for k, c in enumerate(listed):
        if not c:
            raise SweepError(f"{p}: cells[{k}] is empty: give at least one override")
        clash = sorted(set(c) & set(grid))
        if clash:
            raise SweepError(f"{p}: cells[{k}] sets {', '.join(clash)}, which the grid varies")
    axes = tuple(dict.fromkeys([*(k for c in listed for k in c), *grid]))
    clash = sorted(set(fixed) & set(axes))
    if clash:
        raise SweepError(f"{p}: set fixes {', '.join(clash)}, which the cells vary")

    base_seed = data.get("seed", None) if seed is None else seed
    try:
        fixed_nested, fixed_arm = _overrides(load_scenario(scen_file), fixed)
        base = load_scenario(scen_file, fixed_nested or None)
    except (ScenarioError, ValueError, TypeError) as exc:
        raise SweepError(f"{p}: set: {_strip_file(exc, scen_file)}") from None
    if base_seed is None:
        base_seed = base.seed
    try:
        base_seed = check_seed("seed", base_seed)
    except ValueError as exc:
        raise SweepError(f"{p}: {exc}") from None

    params: list[dict[str, Any]] = []
    cells: list[Scenario] = []
    for c in listed or [{}]:
        for combo in itertools.product(*grid.values()):
            assign = {**c, **dict(zip(grid, combo))}
            label = ", ".join(f"{k} = {v!r}" for k, v in assign.items())
            try:
                nested, arm = _overrides(base, assign)
                sc = load_scenario(scen_file, merge_tables(fixed_nested, nested) or None)
                if (arm or fixed_arm) is not None:
                    sc = sc.with_arm(arm or fixed_arm)
            except (ScenarioError, ValueError, TypeError) as exc:
                raise SweepError(f"{p}: cell {label}: {_strip_file(exc, scen_file)}") from None
            params.append(assign)
            cells.append(dataclasses.replace(sc, name=f"{name}:{len(cells)}", seed=base_seed))
    return SweepSpec(name, description, p, scen_file, runs, base_seed, chunk, axes, tuple(params), tuple(cells))


def _strip_file(exc: Exception, scen_file: Path) -> str:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return re.sub(rf"^{re.escape(str(scen_file))}(?::\d+)?: ", "", msg)


# ---------------------------------------------------------------- rows on disk


def _param_value(v: Any) -> Any:
    """A cell parameter as a Parquet scalar (vectors as JSON text)."""
    if isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(_jsonable(v))


def _schema(spec: SweepSpec) -> Any:
    pa = optional_import("pyarrow", "sweep", "a sweep's Parquet rows")
    fields = [pa.field("cell", pa.int64())]
    for ax in spec.axes:
        vals = [_param_value(p.get(ax)) for p in spec.params if ax in p]
        if all(isinstance(v, bool) for v in vals):
            t = pa.bool_()
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            t = pa.int64()
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            t = pa.float64()
        else:
            t = pa.string()
        fields.append(pa.field(ax, t))
    types = {"int": pa.int64(), "bool": pa.bool_(), "float": pa.float64(), "float | None": pa.float64()}
    for f in dataclasses.fields(RunStats):
        fields.append(pa.field(f.name, types[str(f.type)]))
    return pa.schema(fields)


def _cell_value(spec: SweepSpec, schema: Any, cell: int, ax: str) -> Any:
    v = spec.params[cell].get(ax)
    v = _param_value(v) if v is not None else None
    if v is not None and str(schema.field(ax).type) == "double":
        v = float(v)
    return v


def _rows(spec: SweepSpec, schema: Any, cell: int, stats: Sequence[RunStats]) -> list[dict[str, Any]]:
    head = {"cell": cell, **{ax: _cell_value(spec, schema, cell, ax) for ax in spec.axes}}
    return [{**head, **stats_row(s)} for s in stats]


def _task_file(out: Path, chunk: Chunk) -> Path:
    return out / "runs" / f"cell{chunk.cell:05d}-run{chunk.first:07d}.parquet"


def _write_table(path: Path, table: Any, fmt: str = "parquet") -> None:
    """Write ``table`` to ``path`` as Parquet or CSV, atomically (:func:`fovmpc.io.atomic_write_bytes`)."""
    pa = optional_import("pyarrow", "sweep", "a sweep's Parquet rows")
    sink = pa.BufferOutputStream()
    if fmt == "csv":
        pcsv = optional_import("pyarrow.csv", "sweep", "a sweep's Parquet rows")
        pcsv.write_csv(table, sink)
    else:
        pq = optional_import("pyarrow.parquet", "sweep", "a sweep's Parquet rows")
        pq.write_table(table, sink)
    atomic_write_bytes(path, sink.getvalue().to_pybytes())


def read_rows(out: str | Path) -> Any:
    """Every run row of a sweep folder as a :class:`pyarrow.Table`, sorted by cell and run."""
    ds = optional_import("pyarrow.dataset", "sweep", "a sweep's Parquet rows")
    d = ds.dataset(str(Path(out) / "runs"), format="parquet", exclude_invalid_files=False,
                   ignore_prefixes=["."])
    return d.to_table().sort_by([("cell", "ascending"), ("run", "ascending")])


def _stats_from_table(table: Any) -> dict[int, list[RunStats]]:
    names = [f.name for f in dataclasses.fields(RunStats)]
    cols = table.select(["cell", *names]).to_pylist()
    out: dict[int, list[RunStats]] = {}
    for r in cols:
        out.setdefault(r.pop("cell"), []).append(RunStats(**r))
    return out


def aggregate(spec: SweepSpec, by_cell: Mapping[int, Sequence[RunStats]]) -> list[dict[str, Any]]:
    """Per-cell aggregates: for each rate in :data:`RATES` the value and its Wilson 95 % interval
    (``<rate>``, ``<rate>_lo``, ``<rate>_hi``), for each mean in :data:`MEANS` the mean and a bootstrap
    95 % interval over the runs (seed ``SeedSequence([spec.seed, cell, k])``)."""
    rows = []
    for cell, params in enumerate(spec.params):
        st = list(by_cell.get(cell, ()))
        row: dict[str, Any] = {"cell": cell, **{ax: _param_value(params[ax]) if ax in params else None for ax in spec.axes}}
        row["runs"] = len(st)
        for col, (_, pred) in RATES.items():
            iv = wilson(sum(bool(pred(s)) for s in st), len(st))
            row[col], row[f"{col}_lo"], row[f"{col}_hi"] = iv.value, iv.lo, iv.hi
        for k, (col, (_, fn)) in enumerate(MEANS.items()):
            seed = int(np.random.SeedSequence([spec.seed, cell, k]).generate_state(1)[0])
            iv = bootstrap_mean([fn(s) for s in st], seed)
            row[col], row[f"{col}_lo"], row[f"{col}_hi"] = iv.value, iv.lo, iv.hi
        rows.append(row)
    return rows


# ---------------------------------------------------------------- running


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did: tasks run now, tasks found done, the per-cell aggregates."""

    tasks_run: int
    tasks_skipped: int
    cells: list[dict[str, Any]]


def _check_out(spec: SweepSpec, out: Path, resume: bool) -> None:
    meta = out / "sweep.json"
    runs_dir = out / "runs"
    has_rows = runs_dir.is_dir() and any(runs_dir.glob("*.parquet"))
    if meta.exists():
        try:
            old = json.loads(meta.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            old = None
        if old != spec.fingerprint():
            raise SweepError(f"{out}: holds another sweep (fingerprint {old}, this spec {spec.fingerprint()}); "
                             "use another --out")
    if has_rows and not resume:
        raise SweepError(f"{out}: already holds rows of this sweep; pass --resume to finish it, or use another --out")


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    engine: Engine,
    resume: bool = False,
    progress: Callable[[int, int], Any] | None = None,
    on_start: Callable[[int, int, int], Any] | None = None,
    figures: bool = True,
) -> SweepResult:
    """Run the missing tasks of ``spec`` on ``engine``, write each task's rows, then the aggregates.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        Output folder (see the module docstring).
    engine : Engine
        A started engine.
    resume : bool
        Skip tasks already written; without it an output folder with rows is an error.
    progress : callable, optional
        ``progress(runs_in_task, cells_complete)`` after each task.
    on_start : callable, optional
        ``on_start(tasks_to_run, runs_to_run, tasks_done)`` before the first task is submitted.
    figures : bool
        Draw ``rates.png`` and ``tradeoff.png``.

    Raises
    ------
    SweepError
        When ``out`` holds another sweep, or rows without ``resume``.
    """
    pa = optional_import("pyarrow", "sweep", "a sweep's Parquet rows")
    out = Path(out)
    _check_out(spec, out, resume)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for tmp in (out / "runs").glob(".*.tmp"):  # left by a client killed while writing
        tmp.unlink()
    meta = {
        "name": spec.name,
        "description": spec.description,
        "fingerprint": spec.fingerprint(),
        "scenario": spec.scenario_file.name,
        "runs": spec.runs,
        "seed": spec.seed,
        "chunk": spec.chunk,
        "axes": list(spec.axes),
        "cells": [{k: _jsonable(v) for k, v in p.items()} for p in spec.params],
    }
    (out / "sweep.json").write_text(json.dumps(meta, indent=2) + "\n")
    schema = _schema(spec)
    chunks = spec.chunks()
    todo = [c for c in chunks if not _task_file(out, c).exists()]
    if on_start is not None:
        on_start(len(todo), sum(c.count for c in todo), len(chunks) - len(todo))
    left = {cell: 0 for cell in range(len(spec.cells))}
    for c in todo:
        left[c.cell] += 1
    complete = sum(1 for v in left.values() if v == 0)

    def write(chunk: Chunk, stats: list[RunStats]) -> None:
        nonlocal complete
        table = pa.Table.from_pylist(_rows(spec, schema, chunk.cell, stats), schema=schema)
        _write_table(_task_file(out, chunk), table)
        left[chunk.cell] -= 1
        complete += left[chunk.cell] == 0
        if progress is not None:
            progress(len(stats), complete)

    fp = spec.fingerprint()
    keys = [f"fovmpc-{fp}-c{c.cell}-r{c.first}" for c in todo]
    if todo:
        run_cells(engine, todo, write, keys=keys)
    table = read_rows(out)
    by_cell = _stats_from_table(table)
    cells = aggregate(spec, by_cell)
    ctable = pa.Table.from_pylist(cells)
    _write_table(out / "cells.parquet", ctable)
    _write_table(out / "cells.csv", ctable, "csv")
    if figures:
        from .. import plots

        metrics = [(k, lab) for k, (lab, _) in RATES.items()] + [(k, lab) for k, (lab, _) in MEANS.items()]
        plots.sweep_intervals(spec.name, spec.axes, cells, metrics, out / "rates.png")
        plots.sweep_tradeoff(spec.name, spec.axes, cells, out / "tradeoff.png")
    return SweepResult(len(todo), len(chunks) - len(todo), cells)


def plan_note(spec: SweepSpec) -> str:
    """Runs and tasks of a sweep, one line."""
    return f"{len(spec.cells)} cells × {spec.runs} runs = {len(spec.cells) * spec.runs} runs in " \
           f"{len(spec.chunks())} tasks of ≤ {spec.chunk} runs"
