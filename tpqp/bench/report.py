"""The Markdown report and PNG plots of a ``tpqp bench`` output directory.

:func:`load_results` reads ``results.csv`` and ``results.json`` back (schema in
:mod:`tpqp.bench.schema`); :func:`write_report` writes ``report.md`` and
``plots/*.png`` next to them.

Aggregation over seeds
----------------------
The rows of one (scenario, backend, profile) are aggregated over their seeds,
using the completed runs only (a run with status ``error`` is listed with its
message instead):

- times (warm median, p95, cold median, build median): the median over the
  runs that solved at least one step (``solved_rate > 0``), NaN ignored;
- the ratio column: a backend's aggregated warm median over the smallest
  aggregated warm median of the scenario (the fastest backend reads 1.00);
  a ratio of medians, so every backend is compared on the same seeds;
- quality: the worst over the seeds: the smallest success rate, the largest
  certificate gap, safety violation and velocity jumps, the latest
  convergence ("no" when a seed did not converge); certificates are summed
  (passed / samples over all seeds).

The report depends only on the files it reads (no date, no random choice):
the same directory gives the same ``report.md``.

Plots are drawn on :class:`matplotlib.figure.Figure` objects through
``FigureCanvasAgg``, never through ``pyplot``: the Agg canvas is used
directly, so a user's pyplot state and backend are left alone. Without
matplotlib the report is written without plots and says so.
"""

from __future__ import annotations

import csv
import json
import math
import re
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import TpqpError
from .schema import LEGACY_COLUMNS, RESULT_COLUMNS, trace_name

__all__ = ["GAP_FLOOR", "MAX_TRACE_BACKENDS", "backend_styles", "load_results", "write_report"]

#: zeros (and values below it) are drawn at this value on log axes
GAP_FLOOR = 1e-12

#: backends drawn in the trace plots, at most (the priority ones first)
MAX_TRACE_BACKENDS = 6

#: backends always drawn in the trace plots when present
TRACE_PRIORITY = ("tp", "icat", "hqp-daqp", "hqp")

_INT_COLUMNS = frozenset(
    {"seed", "steps", "failures", "saturated_steps", "cert_samples", "cert_passed"}
)
_BOOL_COLUMNS = frozenset({"converged"})
_STR_COLUMNS = frozenset(
    {"scenario", "backend", "profile", "status", "message", "worst_margin_task", "baseline",
     "qp_level_share", "options", "host", "cpu"}
)  # fmt: skip
_SCALING_INT_COLUMNS = frozenset({"n", "n_levels", "rows", "seed", "solves", "failures"})
_SCALING_STR_COLUMNS = frozenset({"sweep", "backend", "baseline", "failure"})

_MEASUREMENT = (
    "Each backend ran the same closed-loop scenario from the same seed; every control "
    "step's solve was timed with `time.perf_counter_ns` on one reusable solver (warm), "
    "warm-up steps excluded, and the backends were interleaved in lockstep (one step of "
    "each in rotating order) so that a drift of the machine affects them alike. BLAS "
    "thread pools were pinned (see `blas_num_threads` below). Cold times are a fresh "
    "`tpqp.solve` on sampled steps, build times the tasks-to-levels step. Backends are "
    "compared by ratio of times measured in the same run, never across runs. On sampled "
    "steps every solution was checked by `tpqp.certify`; a certificate passes when its "
    "worst per-level gap is within the profile's tolerance."
)

_AGGREGATION = (
    "Rows aggregate the completed runs of all seeds: times are the median over the seeds "
    "(runs that solved no step excluded), the ratio is a backend's warm median over the "
    "fastest one's (1.00), success rate, certificate gap, convergence, safety violation and "
    "jumps are the worst over the seeds, and certificates are summed over the seeds. Rows "
    "are sorted by warm median. Failed runs (status `error`) are listed below the table."
)


# --- reading -----------------------------------------------------------------


def _convert(value: str, column: str, ints: frozenset, bools: frozenset, strs: frozenset,
             where: str) -> Any:  # fmt: skip
    if column in strs:
        return value
    text = value.strip()
    if column in bools:
        if text in ("True", "False"):
            return text == "True"
        if text in ("", "nan", "None"):
            return None
        raise TpqpError(f"{where}: column {column!r}: expected True or False, got {value!r}")
    if text in ("", "nan", "NaN"):
        return math.nan
    try:
        if column in ints:
            return int(text)
        return float(text)
    except ValueError:
        kind = "an integer" if column in ints else "a number"
        raise TpqpError(f"{where}: column {column!r}: expected {kind}, got {value!r}") from None


def _check_header(header: Sequence[str], expected: Sequence[str], path: Path) -> None:
    header = list(header)
    if header == list(expected):
        return
    for i, (got, want) in enumerate(zip(header, expected, strict=False)):
        if got != want:
            raise TpqpError(
                f"{path}: header column {i + 1} is {got!r}, expected {want!r} "
                f"(the columns of tpqp.bench.schema)"
            )
    if len(header) < len(expected):
        raise TpqpError(f"{path}: header lacks column {expected[len(header)]!r}")
    raise TpqpError(f"{path}: header has an unexpected extra column {header[len(expected)]!r}")


def _read_csv(path: Path, columns: Sequence[str], ints: frozenset, bools: frozenset,
              strs: frozenset, legacy: Sequence[Sequence[str]] = ()
              ) -> list[dict[str, Any]]:  # fmt: skip
    every = list(columns)
    try:
        with path.open(newline="", encoding="utf-8") as stream:
            reader = csv.reader(stream)
            header = next(reader, None)
            if header is None:
                raise TpqpError(f"{path}: empty file, expected the header {', '.join(columns)}")
            for old in legacy:
                if list(header) == list(old):
                    columns = old  # an older schema: the newer columns stay empty
            _check_header(header, columns, path)
            rows = []
            for line, record in enumerate(reader, start=2):
                if not record:
                    continue
                if len(record) != len(columns):
                    raise TpqpError(
                        f"{path}: line {line} has {len(record)} fields, expected {len(columns)}"
                    )
                where = f"{path}: line {line}"
                typed = {c: "" if c in strs else math.nan for c in every}
                typed.update(
                    (c, _convert(v, c, ints, bools, strs, where))
                    for c, v in zip(columns, record, strict=True)
                )
                rows.append(typed)
    except OSError as error:
        raise TpqpError(f"cannot read {path}: {error}") from error
    return rows


def load_results(directory: str | Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows of ``results.csv`` and the environment of ``results.json``.

    Args:
        directory: an output directory of ``tpqp bench``.

    Returns:
        ``(rows, environment)``: one dict per row, keys
        :data:`~tpqp.bench.schema.RESULT_COLUMNS`, values typed (``int`` for
        counts and seeds, ``float`` for the rest of the numbers, NaN included,
        ``bool`` for ``converged`` (None when empty), ``str`` otherwise); the
        environment dict of ``results.json``, empty when that file is missing.

    Raises:
        TpqpError: ``results.csv`` is missing or unreadable, its header differs
            from the schema (the message names the column), a value does not
            parse, or ``results.json`` is not valid JSON.
    """
    directory = Path(directory)
    path = directory / "results.csv"
    if not path.is_file():
        raise TpqpError(f"{path}: no such file (is {directory} an output of `tpqp bench`?)")
    rows = _read_csv(path, RESULT_COLUMNS, _INT_COLUMNS, _BOOL_COLUMNS, _STR_COLUMNS,
                     LEGACY_COLUMNS)  # fmt: skip
    environment: dict[str, Any] = {}
    json_path = directory / "results.json"
    if json_path.is_file():
        try:
            data = json.loads(json_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise TpqpError(f"{json_path}: cannot read it as JSON: {error}") from error
        found = data.get("environment", {}) if isinstance(data, dict) else {}
        environment = dict(found) if isinstance(found, dict) else {}
    return rows, environment


def _load_scaling(path: Path) -> list[dict[str, Any]]:
    from .scaling import SCALING_COLUMNS

    return _read_csv(
        path, SCALING_COLUMNS, _SCALING_INT_COLUMNS, frozenset(), _SCALING_STR_COLUMNS
    )


# --- aggregation -------------------------------------------------------------


def _finite(values: Iterable[Any]) -> list[float]:
    out = []
    for v in values:
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def _median(values: Iterable[Any]) -> float:
    v = _finite(values)
    return float(np.median(v)) if v else math.nan


def _worst(values: Iterable[Any], pick: Callable[[list[float]], float] = max) -> float:
    v = _finite(values)
    return float(pick(v)) if v else math.nan


class _Group:
    """The runs of one (scenario, backend, profile), aggregated over seeds."""

    def __init__(self, backend: str, profile: str, rows: list[dict[str, Any]]) -> None:
        self.backend = backend
        self.profile = profile
        self.rows = rows
        self.label = backend
        done = [r for r in rows if r["status"] != "error"]
        self.completed = done
        self.errors = [r for r in rows if r["status"] == "error"]
        timed = [r for r in done if _finite([r["solved_rate"]]) and r["solved_rate"] > 0]
        self.warm = _median(r["warm_median_s"] for r in timed)
        self.p95 = _median(r["warm_p95_s"] for r in timed)
        self.cold = _median(r["cold_median_s"] for r in timed)
        self.build = _median(r["build_median_s"] for r in timed)
        self.solved_rate = _worst((r["solved_rate"] for r in done), min)
        self.cert_samples = sum(int(v) for v in _finite(r["cert_samples"] for r in done))
        self.cert_passed = sum(int(v) for v in _finite(r["cert_passed"] for r in done))
        self.cert_gap = _worst(r["cert_worst_gap"] for r in done)
        self.all_converged = bool(done) and all(r["converged"] is True for r in done)
        self.converged_runs = sum(r["converged"] is True for r in done)
        self.converge_time = _worst(r["time_to_converge_s"] for r in done)
        self.safety = _worst(r["safety_violation"] for r in done)
        self.jump = _worst(r["max_jump"] for r in done)
        self.jump_action = _worst(r["max_jump_action"] for r in done)
        self.jump_activation = _worst(r["max_jump_activation"] for r in done)

    @property
    def timed(self) -> bool:
        return math.isfinite(self.warm) and self.warm > 0


def _groups(rows: list[dict[str, Any]]) -> list[_Group]:
    keyed: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        keyed.setdefault((row["backend"], row["profile"]), []).append(row)
    groups = [_Group(b, p, sorted(rs, key=lambda r: _seed_key(r["seed"]))) for (b, p), rs
              in keyed.items()]  # fmt: skip
    profiles: dict[str, set[str]] = {}
    for g in groups:
        profiles.setdefault(g.backend, set()).add(g.profile)
    for g in groups:
        if len(profiles[g.backend]) > 1:
            g.label = f"{g.backend} ({g.profile})"
    groups.sort(key=lambda g: (not g.timed, g.warm if g.timed else 0.0, g.label))
    return groups


def _seed_key(seed: Any) -> float:
    return float(seed) if _finite([seed]) else math.inf


def _fastest(groups: Sequence[_Group]) -> float:
    warm = [g.warm for g in groups if g.timed]
    return min(warm) if warm else math.nan


# --- formatting --------------------------------------------------------------


def _cell(text: Any) -> str:
    """Text for a Markdown table cell or list item: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _us(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "—"
    us = seconds * 1e6
    if us >= 100:
        return f"{us:.0f}"
    if us >= 10:
        return f"{us:.1f}"
    return f"{us:.2f}"


def _num(value: float, spec: str = ".3g") -> str:
    return format(value, spec) if math.isfinite(value) else "—"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.") or "scenario"


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines.extend("| " + " | ".join(_cell(c) for c in row) + " |" for row in rows)
    return lines


HEADLINE_COLUMNS = (
    "backend", "family", "profile", "runs", "warm median [µs]", "95 % CI [µs]",
    "ratio to fastest", "QP [µs]", "QPs/step", "overhead [%]", "p95 [µs]",
    "cold median [µs]", "build median [µs]", "success", "solved", "certificates", "worst gap",
    "converged [s]", "safety violation", "max jump [× limit]", "max jump [m/s, rad/s]",
    "jump at switch [m/s, rad/s]", "jump at activation [m/s, rad/s]",
)  # fmt: skip

_COLUMN_NOTES = (
    "Columns: *warm median* is the median over the seeds of each run's median solve time, "
    "with the 95 % percentile-bootstrap interval of that median over the seeds; *QP* the "
    "median time inside QP solver calls (`Solution.qp_time`; — when no QP was called or "
    "the solver layer did not report it), *QPs/step* the median QPs solved per step "
    "(0: closed forms only), *overhead* the share of the step outside the QP solver; "
    "*success* is solved **and** certified (the worst seed's solved rate times the "
    "fraction of sampled certificates passed), *solved* the raw solved rate (worst seed); "
    "*max jump [× limit]* is the largest change of one velocity entry between two steps "
    "divided by the plant's limit on that entry (dimensionless; 1 = a full-range jump), "
    "the three other jump columns are `||ydot(t + dt) - ydot(t)||` over all entries, "
    "which mixes m/s (vehicle linear) and rad/s (vehicle angular, joints); the safety "
    "violation is in the unit of the violated objective [m or rad]."
)


def _rowed(rows: Sequence[Mapping[str, Any]], column: str) -> list[float]:
    return _finite(r.get(column) for r in rows)


def _headline_row(g: _Group, fastest: float, record: Any) -> list[str]:
    ratio = f"{g.warm / fastest:.2f}" if g.timed and math.isfinite(fastest) else "—"
    if not g.completed:
        converged = "—"
    elif g.all_converged:
        converged = _num(g.converge_time, ".2f")
    elif g.converged_runs:
        converged = f"no ({g.converged_runs}/{len(g.completed)})"
    else:
        converged = "no"
    solved = f"{100 * g.solved_rate:.1f} %" if math.isfinite(g.solved_rate) else "—"
    success = f"{100 * record.success:.1f} %" if record is not None and g.completed else "—"
    certificates = f"{g.cert_passed}/{g.cert_samples}" if g.completed else "—"
    timed = [r for r in g.completed if _finite([r["solved_rate"]]) and r["solved_rate"] > 0]
    qp = _median(r.get("qp_median_s") for r in timed)
    calls = _median(r.get("qp_calls_median") for r in timed)
    share = _median(r.get("overhead_share") for r in timed)
    shares = _qp_levels(g)
    if math.isfinite(calls) and calls == 0 and shares and "a QP on" in shares:
        calls = math.nan  # paths say QPs ran: the solver layer did not count them
    interval = "—"
    if record is not None and len(record.times) > 1:
        _, low, high = record.speed()
        interval = f"{_us(low)}–{_us(high)}"
    return [
        g.backend, record.family if record is not None else "—", g.profile,
        f"{len(g.completed)}/{len(g.rows)}", _us(g.warm), interval, ratio,
        _us(qp) if math.isfinite(qp) and qp > 0 else "—", _num(calls, ".2g"),
        f"{100 * share:.0f}" if math.isfinite(share) else "—", _us(g.p95), _us(g.cold),
        _us(g.build), success, solved, certificates, _num(g.cert_gap, ".1e"), converged,
        _num(g.safety), _num(_worst(_rowed(g.completed, "max_jump_rel"))), _num(g.jump),
        _num(g.jump_action), _num(g.jump_activation),
    ]  # fmt: skip


def _qp_levels(g: _Group) -> str | None:
    """Which levels solved a QP on what share of the steps (median over the seeds)."""
    shares: list[list[float]] = []
    for r in g.completed:
        text = str(r.get("qp_level_share") or "")
        if not text or text == "nan":
            continue
        try:
            shares.append([float(v) for v in text.split(";")])
        except ValueError:
            continue
    if not shares:
        return None
    width = max(len(s) for s in shares)
    median = [_median(s[k] for s in shares if k < len(s)) for k in range(width)]
    qp = [f"{k} ({100 * m:.0f} %)" for k, m in enumerate(median) if m > 0]
    closed = [str(k) for k, m in enumerate(median) if m == 0]
    parts = []
    if qp:
        parts.append(f"a QP on levels {', '.join(qp)} of the steps")
    if closed:
        kinds = "closed form, separable, satisfied or empty"
        parts.append(f"no QP on levels {', '.join(closed)} ({kinds})")
    return "; ".join(parts)


# --- plots -------------------------------------------------------------------

#: the palette of backends: 20 colours, then markers and line styles vary
_PALETTE = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
    "#bcbd22", "#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
    "#f7b6d2", "#c7c7c7", "#dbdb8d", "#9edae5",
)  # fmt: skip
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h")
_LINESTYLES = {"strict": "-", "regularized": "--", "soft": ":"}


def backend_styles(backends: Iterable[str]) -> dict[str, dict[str, Any]]:
    """One fixed colour, marker and line style per backend, for every plot of a report.

    The backends are sorted by name and given the palette's colours and the
    markers in that order, so a backend keeps its style in every plot of a
    report (and in two reports over the same backends); the line style is
    the family's (solid strict, dashed regularized, dotted soft).

    Args:
        backends: backend names or labels (``"name (profile)"``).

    Returns:
        label -> ``{"color", "marker", "linestyle"}`` (matplotlib keywords).
    """
    from ..recommend import family

    names = sorted(set(backends))
    return {
        name: {
            "color": _PALETTE[i % len(_PALETTE)],
            "marker": _MARKERS[i % len(_MARKERS)],
            "linestyle": _LINESTYLES[family(name.split(" (")[0])],
        }
        for i, name in enumerate(names)
    }


def _matplotlib() -> tuple[Any, Any] | None:
    """``(Figure, FigureCanvasAgg)``, or None when matplotlib is not installed."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return None
    return Figure, FigureCanvasAgg


class _Plotter:
    """Draws figures to ``plots/`` with the Agg canvas, no pyplot state."""

    def __init__(self, directory: Path, mpl: tuple[Any, Any],
                 styles: dict[str, dict[str, Any]] | None = None) -> None:  # fmt: skip
        self.directory = directory
        self.Figure, self.Canvas = mpl
        self.styles = styles or {}
        #: plot file -> {label: colour} as drawn (tests read it)
        self.drawn: dict[str, dict[str, str]] = {}

    def style(self, label: str) -> dict[str, Any]:
        if label not in self.styles:
            self.styles.update(backend_styles([*self.styles, label]))
        return self.styles[label]

    def figure(self, width: float = 7.0, height: float = 4.0) -> Any:
        fig = self.Figure(figsize=(width, height), dpi=100)
        self.Canvas(fig)
        return fig

    def save(self, fig: Any, name: str, labels: Iterable[str] = ()) -> str:
        self.directory.mkdir(parents=True, exist_ok=True)
        self.drawn[name] = {label: self.style(label)["color"] for label in labels}
        # "tight" grows the canvas to fit long rotated labels, at half tight_layout's cost
        fig.savefig(
            self.directory / name, format="png", bbox_inches="tight", metadata={"Software": None}
        )
        return f"plots/{name}"


def _box_plot(plotter: _Plotter, groups: list[_Group], title: str, name: str) -> str:
    """Warm median per seed, one box per backend (log scale), fastest first."""
    fig = plotter.figure(max(5.0, 0.55 * len(groups) + 2.0), 4.2)
    ax = fig.add_subplot()
    data, labels = [], []
    for g in groups:
        values = [r["warm_median_s"] * 1e6 for r in g.completed if _finite([r["warm_median_s"]])]
        if values:
            data.append(values)
            labels.append(g.label)
    positions = np.arange(1, len(data) + 1)
    parts = ax.boxplot(data, positions=positions, widths=0.6, patch_artist=True,
                       showfliers=False)  # fmt: skip
    for patch, label in zip(parts["boxes"], labels, strict=True):
        patch.set_facecolor(plotter.style(label)["color"])
        patch.set_alpha(0.6)
    for x, values, label in zip(positions, data, labels, strict=True):
        style = plotter.style(label)
        ax.plot(np.full(len(values), x), values, linestyle="none", marker=style["marker"],
                color=style["color"], markeredgecolor="black", markersize=4)  # fmt: skip
    ax.set_yscale("log")
    ax.set_xticks(positions)
    ax.set_xticklabels(labels, rotation=35, ha="right")
    ax.set_ylabel("warm median per step [µs] (one point per seed)")
    ax.set_title(title)
    ax.grid(axis="y", which="both", alpha=0.3)
    return plotter.save(fig, name, labels)


def _gap_plot(plotter: _Plotter, groups: list[_Group], tol: float | None, title: str,
              name: str) -> str:  # fmt: skip
    """Worst certificate gap per backend (bars), with the certificate tolerance."""
    fig = plotter.figure(max(5.0, 0.55 * len(groups) + 2.0), 4.0)
    ax = fig.add_subplot()
    labels = [g.label for g in groups]
    x = np.arange(len(groups))
    values = [g.cert_gap for g in groups]
    floor = min([v for v in values if v > 0] + [tol or 1.0]) / 10.0
    colors = [plotter.style(label)["color"] for label in labels]
    bars = ax.bar(x, [max(v, floor) for v in values], color=colors)
    for bar, value in zip(bars, values, strict=True):
        text = "0" if value <= 0 else f"{value:.0e}"
        ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                    ha="center", va="bottom", fontsize=7)  # fmt: skip
    if tol is not None:
        ax.axhline(tol, color="black", linestyle="--", linewidth=1.0,
                   label=f"certificate tolerance {tol:g}")  # fmt: skip
        ax.legend(fontsize=8, loc="upper left")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=35, ha="right")
    ax.set_ylabel("worst certificate gap [task units]")
    ax.set_title(title)
    ax.margins(y=0.15)
    return plotter.save(fig, name, labels)


def _load_trace(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            trace = {key: np.asarray(data[key], dtype=float) for key in data.files}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    if "t" not in trace or "jump" not in trace:
        return None
    return trace


def _trace_choice(groups: Sequence[_Group], have: Mapping[str, Any], verdict: Any
                  ) -> tuple[list[_Group], str]:  # fmt: skip
    """At most MAX_TRACE_BACKENDS groups with a trace, and why these."""
    candidates = {g.label: g for g in groups if g.label in have}
    picks: list[tuple[str, str]] = []
    if verdict is not None:
        for category in ("strict", "regularized/soft"):
            best = verdict.best.get(category)
            if best:
                picks.append((best, f"fastest {category}"))
        if verdict.smoothest[0]:
            picks.append((verdict.smoothest[0], "smoothest"))
    picks += [(b, "reference") for b in TRACE_PRIORITY]
    chosen: dict[str, list[str]] = {}
    for label, why in picks:
        if label in candidates and (label in chosen or len(chosen) < MAX_TRACE_BACKENDS):
            chosen.setdefault(label, [])
            if why not in chosen[label]:
                chosen[label].append(why)
    order = [g for g in groups if g.label in chosen]
    text = ", ".join(f"`{g.label}` ({', '.join(chosen[g.label])})" for g in order)
    rest = len(candidates) - len(order)
    note = f"Shown: {text}." + (f" {rest} other backends are in the tables only." if rest
                                 else "")  # fmt: skip
    return order, note


def _line(ax: Any, plotter: _Plotter, label: str, t: np.ndarray, values: np.ndarray,
          index: int) -> None:  # fmt: skip
    style = plotter.style(label)
    shown = np.where(values > 0, values, np.nan)  # log axes: zeros are gaps, not combs
    every = max(1, t.size // 12)
    ax.plot(t, shown, label=label, linewidth=1.2, color=style["color"],
            linestyle=style["linestyle"], marker=style["marker"], markersize=4,
            markevery=(index * max(1, every // 6) % every, every), alpha=0.9)  # fmt: skip


def _jump_plot(plotter: _Plotter, chosen: list[_Group], traces: Mapping[str, dict],
               title: str, name: str) -> str:  # fmt: skip
    fig = plotter.figure(7.5, 4.0)
    ax = fig.add_subplot()
    switches: set[float] = set()
    for i, g in enumerate(chosen):
        trace = traces[g.label]
        jump = trace["jump"]
        _line(ax, plotter, g.label, trace["t"][1 : 1 + jump.size], jump, i)
        switches.update(float(s) for s in np.atleast_1d(trace.get("switch_t", np.empty(0))))
    for s in sorted(switches):
        ax.axvline(s, color="grey", linestyle="--", linewidth=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||ydot(t) - ydot(t - dt)|| [m/s, rad/s]")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return plotter.save(fig, name, [g.label for g in chosen])


def _error_plot(plotter: _Plotter, chosen: list[_Group], traces: Mapping[str, dict],
                title: str, name: str) -> str | None:  # fmt: skip
    errors = list(
        dict.fromkeys(k for g in chosen for k in traces[g.label] if k.startswith("error:"))
    )
    if not errors:
        return None
    fig = plotter.figure(4.0 * len(errors) + 2.0, 4.0)
    for i, key in enumerate(errors):
        ax = fig.add_subplot(1, len(errors), i + 1)
        for j, g in enumerate(chosen):
            trace = traces[g.label]
            if key in trace:
                values = np.abs(trace[key])
                _line(ax, plotter, g.label, trace["t"][: values.size], values, j)
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        label = key.removeprefix("error:")
        unit = "[rad]" if "orientation" in label or "heading" in label else "[m]"
        ax.set_title(label)
        ax.set_ylabel(f"{label} error {unit}")
        if i == len(errors) - 1:
            ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle(title)
    fig.subplots_adjust(top=0.84, wspace=0.35)  # room for the title above the axes'
    return plotter.save(fig, name, [g.label for g in chosen])


def _scaling_plot(plotter: _Plotter, rows: list[dict[str, Any]], size: str, title: str,
                  name: str) -> str:  # fmt: skip
    """One facet per family, so no facet holds more than a readable number of lines."""
    from ..recommend import family

    backends = list(dict.fromkeys(r["backend"] for r in rows))

    def facet_of(backend: str) -> str:
        return "strict" if family(backend) == "strict" else "regularized/soft"

    facets = [f for f in ("strict", "regularized/soft") if any(facet_of(b) == f for b in backends)]
    fig = plotter.figure(5.5 * len(facets) + 1.0, 4.2)
    axes = [fig.add_subplot(1, len(facets), i + 1) for i in range(len(facets))]
    for ax, facet in zip(axes, facets, strict=True):
        members = [b for b in backends if facet_of(b) == facet]
        for backend in members:
            sizes = sorted({r[size] for r in rows if r["backend"] == backend})
            medians = np.array([_median(r["median_s"] for r in rows if r["backend"] == backend
                                        and r[size] == s) for s in sizes])  # fmt: skip
            style = plotter.style(backend)
            ax.plot(sizes, medians * 1e6, label=backend, markersize=4, **style)
        ax.set_yscale("log")
        ax.set_xlabel({"n": "variables n", "n_levels": "levels"}.get(size, size))
        ax.set_title(f"{facet} ({len(members)})")
        ax.grid(which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.18), ncol=2)
    axes[0].set_ylabel("median time per solve [µs]")
    fig.suptitle(title, y=1.03)
    return plotter.save(fig, name, backends)


# --- the report --------------------------------------------------------------


def _verdict_lines(verdict: Any) -> list[str]:
    lines = [f"**Verdict.** {verdict.headline()}", ""]
    if verdict.why:
        lines += ["Why the families differ here: " + " ".join(verdict.why), ""]
    if verdict.excluded:
        reasons = "; ".join(f"`{_cell(b)}`: {_cell(r)}" for b, r in verdict.excluded.items())
        lines += [f"Not ranked (speed): {reasons}.", ""]
    if verdict.flags:
        lines += ["Red flags:", ""]
        lines += [f"- `{_cell(b)}`: {_cell('; '.join(f))}" for b, f in verdict.flags.items()]
        lines.append("")
    return lines


def _scenario_section(scenario: str, rows: list[dict[str, Any]], directory: Path,
                      plotter: _Plotter | None, stem: str, verdict: Any = None,
                      tol: float | None = None, host: str | None = None
                      ) -> list[str]:  # fmt: skip
    groups = _groups(rows)
    fastest = _fastest(groups)
    shown = [g for g in groups if g.completed]
    where = "" if host is None else f" on host `{host or 'unrecorded'}`"
    lines = [f"## Scenario `{scenario}`{where}", ""]
    steps = sorted({int(v) for v in _finite(r["steps"] for r in rows)})
    dts = sorted(set(_finite(r["dt"] for r in rows)))
    seeds = sorted({r["seed"] for r in rows}, key=_seed_key)
    facts = [f"{len(seeds)} seeds ({', '.join(str(s) for s in seeds)})"]
    if steps:
        facts.append(f"{'/'.join(str(s) for s in steps)} steps")
    if dts:
        facts.append(f"dt {'/'.join(format(d, 'g') for d in dts)} s")
    options = sorted({(r["backend"], r.get("options")) for r in rows if r.get("options")
                      and r.get("options") != "nan"})  # fmt: skip
    if options:
        facts.append("options " + ", ".join(f"{b}: {o}" for b, o in options))
    lines += ["; ".join(facts) + ".", ""]
    records = verdict.records if verdict is not None else {}
    if verdict is not None:
        lines += _verdict_lines(verdict)
    if shown:
        lines += _table(HEADLINE_COLUMNS, (_headline_row(g, fastest, records.get(g.label))
                                           for g in shown))  # fmt: skip
        lines.append("")
        paths = [(g.label, _qp_levels(g)) for g in shown]
        paths = [(b, p) for b, p in paths if p]
        if paths:
            lines += ["Levels solved by a QP (median share of the steps over the seeds):", ""]
            lines += [f"- `{_cell(b)}`: {_cell(p)}" for b, p in paths]
            lines.append("")
    else:
        lines += ["No run of this scenario completed.", ""]
    failed = [r for g in groups for r in g.errors]
    if failed:
        lines += ["Failed runs:", ""]
        lines += [
            f"- `{_cell(r['backend'])}` (profile {_cell(r['profile'])}, seed {r['seed']}): "
            f"{_cell(r['message']) or 'no message'}"
            for r in failed
        ]
        lines.append("")
    if plotter is None:
        return lines

    link: str | None
    timed = [g for g in shown if g.timed]
    if timed:
        link = _box_plot(plotter, timed, f"{scenario}: warm median per step across seeds",
                         f"{stem}-timing.png")  # fmt: skip
        lines += [f"![{scenario}: timing]({link})", "",
                  "Boxes: quartiles over the seeds; points: one seed each.", ""]  # fmt: skip
    gapped = [g for g in shown if math.isfinite(g.cert_gap)]
    if gapped:
        link = _gap_plot(plotter, gapped, tol, f"{scenario}: worst certificate gap",
                         f"{stem}-certificates.png")  # fmt: skip
        lines += [
            f"![{scenario}: certificate gaps]({link})",
            "",
            "Bars above the dashed line failed a certificate; a gap of 0 is drawn as a short "
            "bar labelled 0. Regularized and soft backends trade priorities by design.",
            "",
        ]

    seed = seeds[0] if seeds else 0
    traces: dict[str, dict[str, np.ndarray]] = {}
    missing = []
    for g in shown:
        run = next((r for r in g.completed if r["seed"] == seed), None)
        if run is None:
            continue
        path = directory / "traces" / trace_name(scenario, g.backend, g.profile, seed)
        trace = _load_trace(path) if path.is_file() else None
        if trace is None:
            missing.append(f"`traces/{path.name}`")
        else:
            traces[g.label] = trace
    chosen, note = _trace_choice(shown, traces, verdict)
    if chosen:
        link = _jump_plot(plotter, chosen, traces, f"{scenario}: velocity jumps, seed {seed}",
                          f"{stem}-jumps.png")  # fmt: skip
        lines += [
            f"![{scenario}: velocity jumps]({link})",
            "",
            f"Velocity jump per step, seed {seed}; dashed lines: action switches; steps with "
            f"no jump are gaps in the line. {note}",
            "",
        ]
        link = _error_plot(plotter, chosen, traces, f"{scenario}: task errors, seed {seed}",
                           f"{stem}-errors.png")  # fmt: skip
        if link is not None:
            lines += [f"![{scenario}: task errors]({link})", "", note, ""]
    else:
        lines += [f"No trace file for seed {seed}: trace plots skipped.", ""]
    if missing:
        lines += [f"Missing or unreadable traces (not plotted): {', '.join(missing)}.", ""]
    return lines


def _scaling_section(rows: list[dict[str, Any]], plotter: _Plotter | None) -> list[str]:
    lines = [
        "## Scaling",
        "",
        "Median over seeds of each backend's median time per solve [µs] on random stacks "
        "(`tpqp.bench.scaling`); failed solves in parentheses; — when every solve failed. "
        "The plots have one panel for the strict backends, one for the regularized and soft ones.",
        "",
    ]
    sweeps = {"variables": ("n", "cost per solve vs number of variables"),
              "levels": ("n_levels", "cost per solve vs number of levels")}  # fmt: skip
    present = list(dict.fromkeys(r["sweep"] for r in rows))
    for sweep in present:
        size, title = sweeps.get(sweep, ("n", sweep))
        part = [r for r in rows if r["sweep"] == sweep]
        backends = list(dict.fromkeys(r["backend"] for r in part))
        sizes = sorted({r[size] for r in part})
        table = []
        for s in sizes:
            cells = [str(s)]
            for b in backends:
                runs = [r for r in part if r["backend"] == b and r[size] == s]
                text = _us(_median(r["median_s"] for r in runs)) if runs else ""
                failures = sum(int(v) for v in _finite(r["failures"] for r in runs))
                cells.append(f"{text} ({failures})" if failures else text)
            table.append(cells)
        lines += [f"### Sweep `{sweep}`", ""]
        lines += _table([size, *backends], table)
        lines.append("")
        if plotter is not None:
            link = _scaling_plot(plotter, part, size, title, f"scaling-{_safe(sweep)}.png")
            lines += [f"![scaling: {sweep}]({link})", ""]
    return lines


def _summary_section(recommendation: Any) -> list[str]:
    lines = ["## Verdicts", "", _RULES, ""]
    overall = recommendation.overall
    if overall is not None:
        lines += [f"**Across scenarios.** {overall.headline()}", ""]
        if overall.why:
            lines += [*overall.why, ""]
        if overall.excluded:
            reasons = "; ".join(f"`{_cell(b)}`: {_cell(r)}" for b, r in overall.excluded.items())
            lines += [f"Not ranked across scenarios: {reasons}.", ""]
    table = []
    for scenario, verdict in recommendation.verdicts.items():
        flagged = ", ".join(sorted(verdict.flags)) or "none"
        table.append([
            f"`{scenario}`", verdict.best.get("strict") or "none",
            ", ".join(verdict.tied.get("strict", [])) or "—",
            verdict.best.get("regularized/soft") or "none",
            verdict.smoothest[0] or "none", flagged,
        ])  # fmt: skip
    lines += _table(("scenario", "fastest strict, certified", "tied (CIs overlap)",
                     "fastest regularized/soft, converged", "smoothest converged",
                     "red flags"), table)  # fmt: skip
    lines.append("")
    return lines


_RULES = (
    "Computed by `tpqp.recommend` from the rows below. *Fastest strict*: among `tp`, `hqp*` "
    "and `daqp-hier`, the smallest median warm time over the seeds among those that "
    "completed and converged on every seed, had no solver failure and no safety violation, "
    "and passed every sampled certificate. *Fastest regularized/soft*: the same among "
    "`icat` and `weighted-*`, certificates not required (they trade priorities by design). "
    "Backends whose 95 % bootstrap intervals (over the seeds) overlap the best one's are "
    "*tied* with it, not ranked below it. *Smoothest*: the smallest median largest velocity "
    "jump among the backends that converged on every seed."
)


def write_report(directory: str | Path, *, plots: bool = True) -> Path:
    """Write ``report.md`` (and ``plots/*.png``) for a ``tpqp bench`` output directory.

    Args:
        directory: holds ``results.csv`` and optionally ``results.json``,
            ``traces/`` and ``scaling.csv`` (:mod:`tpqp.bench.schema`), or
            only ``scaling.csv`` (``tpqp bench --scaling``).
        plots: draw the PNG plots (needs matplotlib; without it the report
            says so in one line and nothing is raised).

    Returns:
        The path of ``report.md``.

    Raises:
        TpqpError: from :func:`load_results` (missing file, wrong header), or
            a ``scaling.csv`` whose header differs from
            :data:`~tpqp.bench.scaling.SCALING_COLUMNS`.
    """
    from ..recommend import recommend

    directory = Path(directory)
    scaling_path = directory / "scaling.csv"
    scaling = _load_scaling(scaling_path) if scaling_path.is_file() else None
    if scaling is not None and not (directory / "results.csv").is_file():
        rows: list[dict[str, Any]] = []
        environment = _scaling_environment(directory)
    else:
        rows, environment = load_results(directory)

    labels = {r["backend"] for r in rows} | {r["backend"] for r in scaling or []}
    plotter = None
    if plots:
        mpl = _matplotlib()
        plot_note = (
            "Plots: not drawn, matplotlib is not installed (pip install 'tpqp[bench]')."
            if mpl is None
            else None
        )
        if mpl is not None:
            plotter = _Plotter(directory / "plots", mpl, backend_styles(labels))
    else:
        plot_note = "Plots: not drawn (plots=False)."

    lines = ["# tpqp benchmark report", "", _MEASUREMENT, ""]
    if plot_note:
        lines += [plot_note, ""]
    recommendation = recommend(rows) if rows else None
    if recommendation is not None:
        lines += _summary_section(recommendation)
    lines += ["## Environment", ""]
    if environment:
        lines += _table(("key", "value"), ([str(k), str(v)] for k, v in environment.items()))
    else:
        lines.append("No environment record (results.json missing or without one).")
    if rows:
        lines += ["", "## Results", "", _AGGREGATION, "", _COLUMN_NOTES, ""]
    tol = _certify_tol(rows)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    if not scenarios and scaling is None:
        lines += ["", "results.csv holds no rows.", ""]
    stems: set[str] = set()
    for scenario in scenarios:
        stem = _safe(scenario)
        base, k = stem, 2
        while stem in stems:  # two names with the same safe form
            stem, k = f"{base}-{k}", k + 1
        stems.add(stem)
        part = [r for r in rows if r["scenario"] == scenario]
        verdict = recommendation.verdicts.get(scenario) if recommendation else None
        hosts = sorted({str(r.get("host", "")) for r in part})
        if len(hosts) < 2:
            lines += _scenario_section(scenario, part, directory, plotter, stem, verdict, tol)
            continue
        # rows from a cluster: one section per host, no time ratio across hosts
        lines += [f"Rows of `{scenario}` were measured on {len(hosts)} hosts "
                  f"({', '.join(h or 'unrecorded' for h in hosts)}): each host's rows have "
                  "their own section, and no time ratio is taken across hosts.", ""]  # fmt: skip
        for host in hosts:
            mine = [r for r in part if str(r.get("host", "")) == host]
            lines += _scenario_section(scenario, mine, directory, plotter,
                                       f"{stem}-{_safe(host or 'unrecorded')}", None, tol,
                                       host)  # fmt: skip
    if scaling is not None:
        lines += ["", *_scaling_section(scaling, plotter)]

    path = directory / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path


def _certify_tol(rows: Sequence[Mapping[str, Any]]) -> float | None:
    """The certificate tolerance of the rows' profile (None for mixed or unknown profiles)."""
    from ..profiles import PROFILES

    names = {str(r["profile"]) for r in rows if str(r["profile"]) in PROFILES}
    return PROFILES[names.pop()].certify_tol if len(names) == 1 else None


def _scaling_environment(directory: Path) -> dict[str, Any]:
    path = directory / "scaling.json"
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise TpqpError(f"{path}: cannot read it as JSON: {error}") from error
    found = data.get("environment", {}) if isinstance(data, dict) else {}
    return dict(found) if isinstance(found, dict) else {}
