"""``tpqp bench``: scenarios x backends in closed loop, timed, certified, written to disk.

For every (scenario, seed) the backends run in **lockstep**: control step
``k`` of every backend's run, in an order rotated by ``k``, before step
``k + 1`` of any (:class:`tpqp.sim.Run`), so slow drifts of the machine hit
every backend alike. Each run keeps one reusable :class:`tpqp.Solver`
(warm); per-step solve times are the wall time of its ``solve`` call
(``perf_counter_ns``), the first :data:`WARMUP` steps excluded. On every
``sample``-th step, outside the timed region, the same levels are solved
again by a fresh ``tpqp.solve`` (cold) and the warm answer is certified with
:func:`tpqp.certify` at the profile's certificate tolerance. Every backend's
warm median is divided by the baseline's of the same (scenario, seed).

Results go to ``results.csv`` / ``results.json`` with the schema of
:mod:`tpqp.bench.schema`; rows already there are skipped unless ``rerun``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..backends import get_spec
from ..exceptions import TpqpError
from ..profiles import get_profile
from ..solution import Status
from .schema import RESULT_COLUMNS, SCHEMA_VERSION, trace_name

__all__ = [
    "DEFAULT_SCENARIOS",
    "FULL_SCENARIOS",
    "QUICK_SCENARIOS",
    "WARMUP",
    "bench_plan",
    "run_bench",
    "write_rows",
]

#: the embedded default (with the default backends of ``tpqp bench``)
DEFAULT_SCENARIOS = (
    "uvms-reach", "uvms-navigate-grasp", "uvms-singular", "uvms4-reach", "uvms-random",
    "uvms-joint-limits",
)  # fmt: skip
#: ``--full``: every UVMS scenario, 7- and 4-joint arms
FULL_SCENARIOS = tuple(
    f"{arm}-{task}" for task in ("reach", "navigate", "navigate-grasp", "singular",
                                 "joint-limits", "random") for arm in ("uvms", "uvms4")
)  # fmt: skip
#: ``--quick``: these, shortened to :data:`QUICK_STEPS`
QUICK_SCENARIOS = ("uvms-reach", "uvms-navigate-grasp")
QUICK_STEPS = 300  # navigate-grasp switches near step 190; its ramp ends by 240
#: steps excluded from the timing statistics of each run
WARMUP = 5
#: certify (and time a cold solve) every this many steps
SAMPLE_EVERY = 20
#: preferred baselines, the first one benchmarked is used
BASELINES = ("hqp-daqp", "hqp", "icat", "tp")


def _takes_profile(backend: str) -> bool:
    return "profile" in getattr(get_spec(backend).factory, "defaults", {})


def bench_plan(
    scenarios: Sequence[str], backends: Sequence[str], profile: str, seeds: Iterable[int]
) -> list[tuple[str, int, list[tuple[str, str]]]]:
    """``(scenario, seed, [(backend, profile label), ...])`` groups, in run order."""
    pairs = [(b, profile if _takes_profile(b) else "-") for b in backends]
    return [(scenario, int(seed), pairs) for scenario in scenarios for seed in seeds]


def _with_profile(backend: str, profile: str, extra: Mapping[str, Any]) -> dict[str, Any]:
    given = {"profile": profile} if _takes_profile(backend) else {}
    given.update(extra)
    return given


def options_text(options: Mapping[str, Any] | None) -> str:
    """The ``options`` column: ``key=value`` pairs sorted by key, ``;``-separated."""
    options = options or {}
    return ";".join(f"{k}={options[k]!r}" for k in sorted(options))


def run_conditions(plant: str | None, coordination: bool) -> dict[str, Any]:
    """The run conditions a row records beside its backend options (``options`` column).

    Only what differs from a plain run is written (``plant=...`` when a plant
    is asked for, ``coordination=True``), so rows of plain runs keep their
    text, and a directory resumed with other conditions runs those rows again.
    """
    conditions: dict[str, Any] = {}
    if plant is not None:
        conditions["plant"] = plant
    if coordination:
        conditions["coordination"] = True
    return conditions


def _key(row: dict[str, Any]) -> tuple[str, str, str, int]:
    return (str(row["scenario"]), str(row["backend"]), str(row["profile"]), int(row["seed"]))


def _existing_rows(directory: Path) -> dict[tuple[str, str, str, int], dict[str, Any]]:
    """The typed rows of ``results.csv`` by key (none when there is no file).

    Raises:
        TpqpError: a ``results.csv`` that is not of this schema.
    """
    from .report import load_results

    if not (directory / "results.csv").exists():
        return {}
    return {_key(row): row for row in load_results(directory)[0]}


def write_rows(
    directory: str | Path, rows: list[dict[str, Any]], environment: dict[str, Any],
    threads: dict[str, Any],
) -> None:  # fmt: skip
    """Write ``results.csv`` and ``results.json`` (sorted by key, atomically)."""
    directory = Path(directory)
    rows = sorted(rows, key=_key)
    tmp = directory / "results.csv.tmp"
    with tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=RESULT_COLUMNS)
        writer.writeheader()
        writer.writerows({c: row.get(c, "") for c in RESULT_COLUMNS} for row in rows)
    tmp.replace(directory / "results.csv")

    def plain(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None if math.isnan(value) else str(value)
        return value

    payload = {
        "schema": SCHEMA_VERSION,
        "columns": list(RESULT_COLUMNS),
        "environment": environment,
        "threads": threads,
        "rows": [{c: plain(row.get(c, "")) for c in RESULT_COLUMNS} for row in rows],
    }
    tmp = directory / "results.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1, sort_keys=False) + "\n")
    tmp.replace(directory / "results.json")


class _Sampler:
    """The per-step hook of one run: cold solves and certificates on sampled steps."""

    def __init__(self, backend: str, options: dict[str, Any], tol: float, every: int):
        self.backend, self.options, self.tol, self.every = backend, options, tol, every
        self.cold: list[int] = []
        self.gaps: list[float] = []
        self.passed = 0
        self.qp_time: list[float] = []
        self.qp_calls: list[int] = []
        self.qp_levels: list[int] = []  # per level, steps whose level solved a QP
        self.path_steps = 0

    def record(self, solution: Any) -> None:
        """Every step: QP time, QP calls and which levels solved a QP (``extras["paths"]``)."""
        if solution is None:
            return
        self.qp_time.append(float(getattr(solution, "qp_time", 0.0) or 0.0))
        self.qp_calls.append(int(getattr(solution, "qp_calls", 0) or 0))
        paths = (getattr(solution, "extras", None) or {}).get("paths")
        if isinstance(paths, (list, tuple)):
            if len(self.qp_levels) < len(paths):
                self.qp_levels += [0] * (len(paths) - len(self.qp_levels))
            for i, path in enumerate(paths):
                self.qp_levels[i] += str(path).startswith("qp")
            self.path_steps += 1

    def __call__(self, k: int, problem: Any, solution: Any) -> None:
        self.record(solution)
        if k % self.every != self.every - 1:
            return
        import tpqp

        start = time.perf_counter_ns()
        tpqp.solve(problem.levels, self.backend, on_failure="return", **self.options)
        self.cold.append(time.perf_counter_ns() - start)
        if solution is None or solution.status is not Status.SOLVED:
            return
        try:
            certificate = tpqp.certify(problem.levels, solution.ydot, self.tol)
        except TpqpError:
            return
        gaps = np.asarray(certificate.gaps, dtype=float)
        finite = gaps[np.isfinite(gaps)]
        self.gaps.append(float(finite.max()) if finite.size else math.nan)
        self.passed += bool(certificate.ok)


def _row(
    scenario: str, backend: str, profile: str, seed: int, run: Any, sampler: _Sampler,
    wall: float, warmup: int, limits: np.ndarray | None = None, options_text: str = "",
) -> dict[str, Any]:  # fmt: skip
    result = run.result()
    metrics = result.metrics()
    steps = result.steps
    solved = np.array([s is Status.SOLVED for s in result.status], dtype=bool)
    skip = warmup if steps > warmup else 0
    solved_times = result.step_time[skip:][solved[skip:]]
    errors = list(metrics.final_errors.values()) + [math.nan, math.nan]
    worst_task, worst = "", math.nan
    if metrics.margins:
        worst_task = min(metrics.margins, key=metrics.margins.get)
        worst = metrics.margins[worst_task]
    cold = np.asarray(sampler.cold, dtype=float) * 1e-9
    gaps = [g for g in sampler.gaps if not math.isnan(g)]

    def stat(values: np.ndarray, fn: Callable[[np.ndarray], float]) -> float:
        return float(fn(values)) if values.size else math.nan

    qp_time = np.asarray(sampler.qp_time, dtype=float)
    qp_calls = np.asarray(sampler.qp_calls, dtype=float)
    if qp_time.size == steps:
        qp_time, qp_calls = qp_time[skip:][solved[skip:]], qp_calls[skip:][solved[skip:]]
    qp_median = stat(qp_time, np.median)
    warm_median = stat(solved_times, np.median)
    # no QP called, or QP time not reported by the solver layer: no share
    overhead = (
        1.0 - qp_median / warm_median
        if math.isfinite(qp_median) and qp_median > 0 and math.isfinite(warm_median)
        and warm_median > 0
        else math.nan
    )  # fmt: skip
    shares = ";".join(f"{c / sampler.path_steps:.3g}" for c in sampler.qp_levels) if (
        sampler.path_steps) else ""  # fmt: skip
    jump_rel = math.nan
    if result.ydot.shape[0] > 1 and limits is not None:
        scaled = np.abs(np.diff(result.ydot, axis=0)) / limits
        jump_rel = float(np.max(scaled))

    return {
        "scenario": scenario, "backend": backend, "profile": profile, "seed": seed,
        "steps": steps, "dt": result.dt, "status": "completed",
        "message": result.messages[0][1] if result.messages else "",
        "solved_rate": float(solved.mean()) if steps else 0.0,
        "failures": result.failures, "converged": metrics.converged,
        "time_to_converge_s": metrics.time_to_converge,
        "final_error_1": errors[0], "final_error_2": errors[1],
        "safety_violation": metrics.safety_violation,
        "worst_margin_task": worst_task, "worst_margin": worst,
        "max_speed": metrics.max_speed, "saturated_steps": metrics.saturated_steps,
        "max_jump": metrics.max_jump, "max_jump_action": metrics.max_jump_action,
        "max_jump_activation": metrics.max_jump_activation,
        "warm_median_s": stat(solved_times, np.median),
        "warm_p95_s": stat(solved_times, lambda v: np.percentile(v, 95)),
        "warm_max_s": stat(solved_times, np.max),
        "cold_median_s": stat(cold, np.median),
        "cold_p95_s": stat(cold, lambda v: np.percentile(v, 95)),
        "build_median_s": metrics.build_median,
        "ratio_to_baseline": math.nan, "baseline": "",
        "cert_samples": len(sampler.gaps), "cert_passed": sampler.passed,
        "cert_worst_gap": max(gaps) if gaps else math.nan, "wall_s": wall,
        "qp_median_s": qp_median, "qp_calls_median": stat(qp_calls, np.median),
        "overhead_share": overhead, "qp_level_share": shares, "max_jump_rel": jump_rel,
        "options": options_text,
    }  # fmt: skip


def error_row(scenario: str, backend: str, profile: str, seed: int, message: str) -> dict:
    """The result row of a run that raised ``message`` before producing a result."""
    row: dict[str, Any] = {c: math.nan for c in RESULT_COLUMNS}
    row.update(
        scenario=scenario, backend=backend, profile=profile, seed=seed, steps=0, status="error",
        message=message, solved_rate=0.0, failures=0, converged=False, worst_margin_task="",
        saturated_steps=0, baseline="", cert_samples=0, cert_passed=0, qp_level_share="",
        options="",
    )  # fmt: skip
    return row


def _trace_arrays(result: Any) -> dict[str, np.ndarray]:
    """The series of one run's trace file (see :mod:`tpqp.bench.schema`)."""
    speed = np.linalg.norm(result.ydot, axis=1)
    jump = np.linalg.norm(np.diff(result.ydot, axis=0), axis=1)
    arrays = {"t": result.t, "speed": speed, "jump": jump}
    arrays["switch_t"] = np.array([t for _, t, _ in result.switches], dtype=float)
    for error, series in result.errors.items():
        arrays[f"error:{error}"] = series
    return arrays


def variant_label(backend: str, swept: Mapping[str, Any]) -> str:
    """The row's backend label of a sweep point: ``icat[reg_threshold=0.01]``.

    ``swept`` holds only the swept options (sorted by key); without any the
    label is the backend's name.
    """
    if not swept:
        return backend
    return f"{backend}[{','.join(f'{k}={swept[k]!r}' for k in sorted(swept))}]"


def option_sets(
    backends: Sequence[str],
    options: Mapping[str, Mapping[str, Any]] | None = None,
    sweep: Mapping[str, Mapping[str, Sequence[Any]]] | None = None,
) -> list[list[tuple[str, str, dict[str, Any]]]]:
    """The option sets of a campaign: the cartesian product of every sweep.

    Args:
        backends: backend names.
        options: backend -> fixed options (``--option``).
        sweep: backend -> option -> values (``--sweep``); the product runs over
            every (backend, option) pair, in the given order.

    Returns:
        One list per point of the product (one point without sweeps), of
        ``(label, backend, options)`` for each backend, ``label`` from
        :func:`variant_label`. A backend that is not swept appears in the
        first point only, so each label (the row key) is run once.
    """
    options = options or {}
    axes = [(b, key, list(values)) for b, given in (sweep or {}).items()
            for key, values in given.items()]  # fmt: skip
    import itertools

    points = []
    seen: set[str] = set()
    for combo in itertools.product(*(values for _, _, values in axes)):
        point = []
        for backend in backends:
            swept = {key: v for (b, key, _), v in zip(axes, combo, strict=True) if b == backend}
            label = variant_label(backend, swept)
            if label in seen:
                continue
            seen.add(label)
            point.append((label, backend, {**options.get(backend, {}), **swept}))
        if point:
            points.append(point)
    return points


def host_fields() -> dict[str, str]:
    """``host`` (``socket.gethostname()``) and ``cpu`` (CPU model) of this process."""
    import socket

    from .environment import cpu_model

    return {"host": socket.gethostname(), "cpu": cpu_model()}


def run_unit(
    scenario: str,
    seed: int,
    wanted: Sequence[tuple[str, str, str, Mapping[str, Any]]],
    *,
    profile: str = "default",
    steps: int | None = None,
    sample_every: int = SAMPLE_EVERY,
    warmup: int = WARMUP,
    step_done: Callable[[], None] | None = None,
    plant: str | None = None,
    coordination: bool = False,
) -> tuple[dict[tuple[str, str, str, int], dict[str, Any]], dict[str, dict[str, np.ndarray]]]:
    """One unit of a campaign: a (scenario, seed, option set), every backend in lockstep.

    The same function runs in the driver's process (the default) and on Dask
    workers (``--workers``/``--scheduler``), so the timing protocol is the same.

    Args:
        scenario: scenario name.
        seed: scenario seed.
        wanted: ``(label, profile label, backend, options)`` per run: the row's
            backend label, ``"-"`` or the profile, the registry name and its
            options on top of the profile.
        profile: tolerance profile of the QP backends.
        steps: steps per run (default the scenario's horizon).
        sample_every: certify and time a cold solve every this many steps.
        warmup: steps excluded from the timing statistics.
        step_done: called after every lockstep step.
        plant: plant model of every run (None: the scenario's own), see
            :func:`tpqp.sim.make_plant`.
        coordination: the arm-vehicle coordination scheme (a second solve
            for the arm with the measured vehicle velocity).

    Returns:
        ``(rows, traces)``: rows by key ``(scenario, label, profile, seed)``
        with ``ratio_to_baseline`` still NaN (the driver sets it), and trace
        arrays by trace file name (completed runs only).
    """
    from .. import sim
    from ..sim.simulation import velocity_limits

    tol = get_profile(profile).certify_tol
    where = host_fields()
    runs: list[tuple[str, str, str, Any, _Sampler]] = []
    new_rows: dict[tuple[str, str, str, int], dict[str, Any]] = {}
    conditions = run_conditions(plant, coordination)
    texts = {label: options_text({**extra, **conditions}) for label, _, _, extra in wanted}
    for label, plabel, backend, extra in wanted:
        given = _with_profile(backend, profile, extra)
        sampler = _Sampler(backend, given, tol, int(sample_every))
        try:
            run = sim.Run(
                scenario, backend, seed=seed, steps=steps, on_failure="continue",
                hook=sampler, plant=plant, coordination=coordination, **given,
            )  # fmt: skip
        except Exception as exc:  # a backend that cannot even be built is recorded
            row = error_row(scenario, label, plabel, seed, f"{type(exc).__name__}: {exc}")
            new_rows[(scenario, label, plabel, seed)] = {**row, **where, "options": texts[label]}
            continue
        runs.append((label, plabel, backend, run, sampler))
    walls = {label: 0.0 for label, *_ in runs}
    errors: dict[str, str] = {}
    k = 0
    length = max((run.total for _, _, _, run, _ in runs), default=0)
    while k < length:
        order = runs[k % len(runs) :] + runs[: k % len(runs)] if runs else []
        for label, _, _, run, _ in order:
            if run.done or label in errors:
                continue
            start = time.perf_counter()
            try:
                run.step()
            except Exception as exc:  # a backend bug must not end the benchmark
                errors[label] = f"step {run.k}: {type(exc).__name__}: {exc}"
            walls[label] += time.perf_counter() - start
        k += 1
        if step_done is not None:
            step_done()
    traces: dict[str, dict[str, np.ndarray]] = {}
    for label, plabel, _, run, sampler in runs:
        key = (scenario, label, plabel, seed)
        if label in errors:
            row = error_row(scenario, label, plabel, seed, errors[label])
            new_rows[key] = {**row, **where, "options": texts[label]}
            continue
        new_rows[key] = _row(
            scenario, label, plabel, seed, run, sampler, walls[label], int(warmup),
            velocity_limits(run.scenario.robot), texts[label],
        )  # fmt: skip
        new_rows[key].update(where)
        traces[trace_name(scenario, label, plabel, seed)] = _trace_arrays(run.result())
    return new_rows, traces


def merge_unit(
    existing: dict[tuple[str, str, str, int], dict[str, Any]],
    new_rows: Mapping[tuple[str, str, str, int], dict[str, Any]],
) -> None:
    """Put a unit's rows into ``existing`` and set their ratio to the baseline.

    The baseline is the first of :data:`BASELINES` among the completed rows
    of the same (scenario, seed) measured on the **same host** (else the
    fastest of them): a time ratio is never taken across hosts. Rows already
    there are re-based only if they were run again.
    """
    for key, row in new_rows.items():
        scenario, seed, host = key[0], key[3], row.get("host", "")
        group = {
            k2: v
            for k2, v in existing.items()
            if k2[0] == scenario and k2[3] == seed and v.get("host", "") == host
        }
        group.update({k2: v for k2, v in new_rows.items() if v.get("host", "") == host})
        medians = {
            k2[1]: v["warm_median_s"]
            for k2, v in group.items()
            if v["status"] == "completed" and math.isfinite(v["warm_median_s"])
        }  # fmt: skip
        baseline = next((b for b in BASELINES if b in medians), None)
        if baseline is None and medians:
            baseline = min(medians, key=medians.__getitem__)
        median = medians.get(key[1])
        if baseline is not None and median is not None:
            row["ratio_to_baseline"] = median / medians[baseline]
            row["baseline"] = baseline
    existing.update(new_rows)


def save_traces(directory: Path, traces: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    """Write each trace as ``directory/traces/<name>`` (``np.savez_compressed``)."""
    for name, arrays in traces.items():
        # Any: no trace field is called allow_pickle (savez_compressed's keyword)
        np.savez_compressed(directory / "traces" / name, **cast(Mapping[str, Any], arrays))


def run_bench(
    scenarios: Sequence[str],
    backends: Sequence[str],
    *,
    out: str | Path,
    profile: str = "default",
    seeds: Iterable[int] = (0,),
    steps: int | None = None,
    rerun: bool = False,
    sample_every: int = SAMPLE_EVERY,
    warmup: int = WARMUP,
    progress: Callable[[int, int, str], None] | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    notify: Callable[[str], None] | None = None,
    sweep: Mapping[str, Mapping[str, Sequence[Any]]] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    timeout: float = 10.0,
    plant: str | None = None,
    coordination: bool = False,
) -> list[dict[str, Any]]:
    """Benchmark ``backends`` on ``scenarios`` and write the results to ``out``.

    Args:
        scenarios: scenario names (see :func:`tpqp.sim.available_scenarios`).
        backends: backend names.
        out: output directory (created).
        profile: tolerance profile of the QP backends.
        seeds: scenario seeds.
        steps: steps per run (default each scenario's horizon).
        rerun: run again the (scenario, backend, profile, seed) rows already in
            ``out`` instead of skipping them.
        sample_every: certify and time a cold solve every this many steps.
        warmup: steps excluded from the timing statistics.
        progress: ``progress(done, total, label)`` after every lockstep step
            (in-process) or every finished unit (on Dask).
        options: backend -> extra backend options (``--option``), recorded in
            the ``options`` column; a row already in ``out`` with other
            options is run again.
        notify: ``notify(text)`` for what the runner decides (rows skipped).
        sweep: backend -> option -> values (``--sweep``): every point of the
            cartesian product is an option set whose rows carry the backend
            label :func:`variant_label` (e.g. ``icat[reg_threshold=0.01]``).
        workers: run the units on a local Dask cluster of this many worker
            processes (one thread each); None runs them in this process.
        scheduler: address of a running Dask scheduler to run the units on.
        timeout: seconds to wait for the scheduler and a first worker.
        plant: plant model of every run (``"ideal"``, ``"vehicle-lag"``; None:
            each scenario's own), recorded in the ``options`` column.
        coordination: run every backend with the arm-vehicle coordination
            scheme, recorded in the ``options`` column.

    Returns:
        Every row of ``out/results.csv`` after the run (old and new), typed.

    Raises:
        TpqpError: unknown scenario, backend or profile, bad ``steps``, an
            output directory that cannot be written, or no Dask scheduler.
    """
    from .. import sim
    from .environment import environment, pin_blas_threads

    for name in scenarios:
        if name not in sim.scenario_names():
            sim.make_scenario(name)  # raises ScenarioNotFound with the list
    for name in backends:
        get_spec(name)
    get_profile(profile)
    if plant is not None and plant not in sim.PLANTS:
        raise TpqpError(f"unknown plant {plant!r}; known: {', '.join(sim.PLANTS)}")
    if not isinstance(coordination, (bool, np.bool_)):
        raise TpqpError(f"coordination must be True or False, got {coordination!r}")
    conditions = run_conditions(plant, bool(coordination))
    if steps is not None and (isinstance(steps, bool) or int(steps) != steps or steps < 1):
        raise TpqpError(f"steps must be a positive integer, got {steps!r}")
    if int(sample_every) < 1 or int(warmup) < 0:
        raise TpqpError("sample_every must be >= 1 and warmup >= 0")
    out = Path(out)
    try:
        (out / "traces").mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise TpqpError(f"cannot write to the output directory {str(out)!r}: {exc}") from None
    options = {str(b): dict(o) for b, o in (options or {}).items()}
    for name in {**options, **(sweep or {})}:
        if name not in backends:
            raise TpqpError(f"options given for backend {name!r}, which is not benchmarked")
    points = option_sets(backends, options, sweep)
    for point in points:
        for _, name, extra in point:
            get_spec(name).create(**_with_profile(name, profile, extra))  # checks the options
    threads = pin_blas_threads(1, backends=backends)
    env = environment()
    existing = _existing_rows(out)
    todo = []
    skipped = 0
    for scenario in scenarios:
        for seed in seeds:
            seed = int(seed)
            for point in points:
                wanted = []
                for label, backend, extra in point:
                    plabel = profile if _takes_profile(backend) else "-"
                    old = existing.get((scenario, label, plabel, seed))
                    text = options_text({**extra, **conditions})
                    if rerun or old is None or old.get("options", "") != text:
                        wanted.append((label, plabel, backend, extra))
                    else:
                        skipped += 1
                if wanted:
                    todo.append((scenario, seed, wanted))
    if skipped and notify is not None:
        notify(f"{skipped} runs already in {out}/results.csv skipped (--rerun runs them again)")
    settings: dict[str, Any] = {
        "profile": profile, "steps": steps, "sample_every": int(sample_every),
        "warmup": int(warmup), "plant": plant, "coordination": bool(coordination),
    }  # fmt: skip
    if workers is not None or scheduler is not None:
        from .distributed import run_units

        run_units(
            todo, settings, out=out, existing=existing, environment=env, threads=threads,
            workers=workers, scheduler=scheduler, timeout=timeout, progress=progress,
            backends=backends,
        )  # fmt: skip
        return sorted(existing.values(), key=_key)
    total = 0
    for scenario, seed, _ in todo:
        total += steps or sim.make_scenario(scenario, seed).steps
    done = [0]
    for scenario, seed, wanted in todo:

        def step_done(label: str = f"{scenario} seed {seed}") -> None:
            done[0] += 1
            if progress is not None:
                progress(done[0], total, label)

        new_rows, traces = run_unit(scenario, seed, wanted, step_done=step_done, **settings)
        save_traces(out, traces)
        merge_unit(existing, new_rows)
        write_rows(out, list(existing.values()), env, threads)
    return sorted(existing.values(), key=_key)
