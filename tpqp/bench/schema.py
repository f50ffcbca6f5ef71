"""The files ``tpqp bench`` writes, and their fixed column schema.

An output directory holds:

- ``results.csv``: long format, one row per (scenario, backend, profile,
  seed), columns :data:`RESULT_COLUMNS` in that order. Times in seconds,
  NaN written as ``nan``; booleans as ``True``/``False``.
- ``results.json``: ``{"schema": SCHEMA_VERSION, "environment": {...},
  "threads": {...}, "rows": [...]}``, the same rows with the environment
  record of :func:`tpqp.bench.environment.environment` (the latest run's).
- ``traces/<scenario>__<backend>__<profile>__seed<k>.npz``: the series the
  report plots, per run: ``t`` (N + 1 state times), ``speed`` (N,
  ``||ydot||``), ``jump`` (N - 1, ``||ydot(t_k) - ydot(t_{k-1})||`` at
  ``t[1:N]``), ``switch_t`` (action switch times), and ``error:<name>``
  (N + 1) for every error of the scenario.
- ``scaling.csv`` (``--scaling``): :data:`tpqp.bench.scaling.SCALING_COLUMNS`.
- ``report.md`` and ``plots/*.png``: written by :func:`tpqp.bench.report.write_report`.

Columns of ``results.csv``:

============================  ====================================================
scenario, backend,            what ran (``profile`` is the tolerance profile given
profile, seed                 to the QP backends; ``-`` for the analytic ones)
steps, dt                     control steps run, period [s]
status                        ``completed`` or ``error`` (the run raised)
message                       the error, or the first solver failure, or empty
solved_rate                   fraction of steps the solver solved
failures                      steps the solver failed
converged                     every scenario error below its threshold to the end
time_to_converge_s            [s], NaN when not converged
final_error_1, _2             the scenario's first and second errors at the end
                              (tool or vehicle position [m]; orientation [rad])
safety_violation              worst crossing of a safety objective beyond its
                              tolerance (0: none)
worst_margin_task,            the inequality task with the smallest margin, and it
worst_margin
max_speed                     max ``||ydot||`` commanded
saturated_steps               steps the plant's velocity limits scaled down
max_jump                      max ``||ydot(t + dt) - ydot(t)||``
max_jump_action               the same around action switches (NaN: none)
max_jump_activation           the same around activation on/off transitions
warm_median_s, warm_p95_s,    per-step solve with the reusable Solver (warm-up
warm_max_s                    steps excluded)
cold_median_s, cold_p95_s     a fresh ``tpqp.solve`` on the sampled steps
build_median_s                tasks -> levels, per step
ratio_to_baseline             warm median / the baseline backend's, same run
baseline                      the baseline backend
cert_samples                  sampled steps certified (:func:`tpqp.certify`)
cert_passed                   of which within the profile's certificate tolerance
cert_worst_gap                largest per-level gap over the samples
wall_s                        wall time of the run (simulation, cold solves and
                              certificates)
qp_median_s                   median per-step time inside QP solver calls
                              (``Solution.qp_time``; 0: no QP called)
qp_calls_median               median QPs solved per step (``Solution.qp_calls``)
overhead_share                1 - qp_median_s / warm_median_s: tpqp's share
qp_level_share                per level, the fraction of steps on which it solved
                              a QP (``extras["paths"]``), ``;``-separated; empty
                              when the backend does not record paths
max_jump_rel                  max over steps and entries of
                              ``|ydot_i(t + dt) - ydot_i(t)| / limit_i``, the jump
                              as a fraction of the plant's velocity limit
                              (dimensionless; max_jump mixes m/s and rad/s)
options                       backend options given on top of the defaults
                              (``--option`` and ``--sweep``), ``key=value;...``
host, cpu                     ``socket.gethostname()`` and the CPU model of the
                              process that ran the row (a Dask worker's on a
                              cluster); times are compared only within a host
============================  ====================================================

A swept backend's rows carry the variant label as ``backend``, e.g.
``icat[reg_threshold=0.01]`` (the swept options, sorted; see
:func:`tpqp.bench.runner.variant_label`).
"""

from __future__ import annotations

__all__ = [
    "KEY_COLUMNS", "LEGACY_COLUMNS", "RESULT_COLUMNS", "RESULT_COLUMNS_V1", "RESULT_COLUMNS_V2",
    "SCHEMA_VERSION", "trace_name",
]  # fmt: skip

#: 2.1 added ``host`` and ``cpu`` (files of 2 and 1 are read with them empty)
SCHEMA_VERSION = "2.1"

#: the columns schema 1 had (a schema-1 ``results.csv`` is read with the new
#: columns empty)
RESULT_COLUMNS_V1 = (
    "scenario", "backend", "profile", "seed",
    "steps", "dt", "status", "message", "solved_rate", "failures", "converged",
    "time_to_converge_s", "final_error_1", "final_error_2", "safety_violation",
    "worst_margin_task", "worst_margin", "max_speed", "saturated_steps", "max_jump",
    "max_jump_action", "max_jump_activation", "warm_median_s", "warm_p95_s", "warm_max_s",
    "cold_median_s", "cold_p95_s", "build_median_s", "ratio_to_baseline", "baseline",
    "cert_samples", "cert_passed", "cert_worst_gap", "wall_s",
)  # fmt: skip

#: the columns that identify a row (resumption skips rows with these)
KEY_COLUMNS = ("scenario", "backend", "profile", "seed")

#: the columns of schema 2 (before ``host`` and ``cpu``)
RESULT_COLUMNS_V2 = (
    *KEY_COLUMNS,
    "steps", "dt", "status", "message", "solved_rate", "failures", "converged",
    "time_to_converge_s", "final_error_1", "final_error_2", "safety_violation",
    "worst_margin_task", "worst_margin", "max_speed", "saturated_steps", "max_jump",
    "max_jump_action", "max_jump_activation", "warm_median_s", "warm_p95_s", "warm_max_s",
    "cold_median_s", "cold_p95_s", "build_median_s", "ratio_to_baseline", "baseline",
    "cert_samples", "cert_passed", "cert_worst_gap", "wall_s", "qp_median_s",
    "qp_calls_median", "overhead_share", "qp_level_share", "max_jump_rel", "options",
)  # fmt: skip

RESULT_COLUMNS = (*RESULT_COLUMNS_V2, "host", "cpu")

#: older headers :func:`tpqp.bench.report.load_results` still reads
LEGACY_COLUMNS = (RESULT_COLUMNS_V1, RESULT_COLUMNS_V2)


def trace_name(scenario: str, backend: str, profile: str, seed: int) -> str:
    """File name of a run's trace, inside ``traces/``."""
    return f"{scenario}__{backend}__{profile}__seed{int(seed)}.npz"
