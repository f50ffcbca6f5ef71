"""Soak test: thousands of fuzzed stacks per backend, every answer classified.

The stacks are ``tpqp.problems.fuzz_case(kind, n, seed)`` (the one generator
the fuzz tests use too): random, degenerate (rank-deficient levels, repeated
rows, zero rows with non-zero targets, zero and fractional activations),
conflicting (more rows than variables, contradictory targets across levels,
sometimes a contradictory hard level), badly scaled (rows times 10^U(-6, 6)),
extreme (whole levels times 10^U(100, 160)), hard-box (a hard, sometimes
narrow velocity box anywhere in the list, hard dampers, sometimes an
infeasible hard row) and mixed equality/inequality stacks, ``n`` uniform in
1..``--n-max`` (40). Stack ``i`` cycles through the kinds; its ``n`` and seed
come from ``default_rng([--seed, i])``, so a stack is named by
``(kind, n, seed)`` and rebuilt exactly by ``fuzz_case``.

Every backend solves every stack with ``on_failure="return"`` in a worker
process; a solve that takes longer than ``--timeout`` seconds is killed
(the worker is restarted) and counted *over-time*. Each answer is one of:

- ``certified``: status SOLVED, hard levels hold, and, for a strict backend
  (``hqp*``, ``daqp-hier``; ``tp`` on equality-only stacks without hard
  levels), :func:`tpqp.certify` passes at the profile's certificate
  tolerance;
- ``solved``: status SOLVED, hard levels hold, not a strict backend (not
  certified: soft priorities, regularization bias or activation bands by
  design);
- ``wrong``: strict, SOLVED, the certificate fails and its better point is
  checked independently (:func:`tpqp.violations`): better by more than the
  tolerance on the failing level, and no worse than the answer on the hard
  and higher soft levels (up to round-off, :data:`ROUND_OFF`), or worse
  there by ``d <= SPENT`` only while its gain exceeds ``TRADE * sqrt(d)``
  (what spending ``d`` higher can buy lower is about ``sqrt(d)``); and,
  unless it is better in norm at a higher level first, moving no row of a
  higher level further out than round-off (:data:`ROW_ROUND_OFF`; a norm
  that is not zero is flat to second order, so "no worse in norm" alone let
  a point that spent 4.9e-7 on one row confirm);
- ``disputed``: strict, SOLVED, the certificate fails but its better point
  does not confirm it, or the reference solve failed;
- ``hard-violated``: SOLVED with a hard level violated beyond the tolerance;
- ``non-finite``: SOLVED with NaN or infinity in ``ydot``;
- ``failed``: any other status on a stack whose hard levels are feasible
  (``failed-infeasible`` on a stack built with contradictory hard levels:
  the right answer there);
- ``refused``: a :class:`tpqp.TpqpError` (e.g. a backend refusing a level
  kind); ``crashed``: any other exception, or the worker died.

Tolerances are scale-aware (``problems.level_scaled``): each soft level is
divided by its largest row norm before certifying (one number per level
changes neither the level's optimal set nor the order) and each hard row by
its own norm (its feasible set stays), so the tolerance is relative to the
row norms. ``daqp-hier`` is certified on the
row-normalized stack, the problem DAQP's hierarchical mode solves by design
(it measures each row's slack divided by the row's norm). The certificate
of the first answer that passes gives each level's optimal violation; a
later answer within the tolerance of all of them passes without a new
certificate (the references are independent of the answer while every
higher level passes), any other answer gets its own certificate.

Usage::

    nice -n 10 python benchmarks/soak.py --stacks 2000 --out table.md --out table.json
    python benchmarks/soak.py --stacks 200 --backend hqp --backend hqp-osqp --seed 1
    python benchmarks/soak.py --stacks 10000 --stacks-for hqp-cvxpy=300 --budget 2400

``--budget`` stops starting new stacks after that many seconds (the table
says how many stacks each backend saw); the tables are rewritten every
``--flush`` stacks, so an interrupted soak leaves its figures behind.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
import warnings  # noqa: E402
from collections import Counter, defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

#: a better point confirms a wrong answer only if it is no worse on every higher
#: level (and every hard level) than the answer by more than this
ROUND_OFF = 1e-9
#: ... or worse by at most SPENT there, when its gain is above TRADE * sqrt(SPENT used)
SPENT = 1e-7
TRADE = 100.0
#: ... and, unless it is better in norm at a higher level first, it moves no row of
#: a higher level further out than this, relative to ``1 + ||J_i|| ||y||``
#: (round-off of ``J_i y`` is about 1e-15 of that)
ROW_ROUND_OFF = 1e-11

#: the classes of an answer, in the order of the table
CLASSES = (
    "certified",
    "solved",
    "failed",
    "failed-infeasible",
    "wrong",
    "disputed",
    "hard-violated",
    "non-finite",
    "refused",
    "crashed",
    "over-time",
)


def _problems() -> Any:
    from tpqp import problems

    return problems


def case_spec(seed: int, index: int, n_max: int) -> tuple[str, int, int]:
    """The ``(kind, n, seed)`` of stack ``index`` of a soak seeded ``seed``."""
    kinds = _problems().FUZZ_KINDS
    rng = np.random.default_rng([seed, index])
    n = int(rng.integers(1, n_max + 1))
    return kinds[index % len(kinds)], n, int(rng.integers(0, 2**31))


def is_strict(backend: str, case: Any) -> bool:
    """The backend promises the lexicographic optimum on this stack."""
    if backend.startswith("hqp") or backend == "daqp-hier":
        return True
    return backend == "tp" and case.equality_only


# --- the worker: one solve at a time, killed when it runs over ------------------------


def _worker(conn: Any) -> None:
    warnings.simplefilter("ignore")
    problems = _problems()
    import importlib

    import tpqp
    from tpqp.backends.registry import get_spec

    for name in tpqp.available_backends():  # import every solver now, outside the watchdog
        for module in get_spec(name).requires:
            importlib.import_module(module)
        tpqp.solve(problems.fuzz_case("mixed", 2, 0).levels, name, on_failure="return")
    conn.send("ready")
    while True:
        task = conn.recv()
        if task is None:
            return
        backend, kind, n, seed = task
        case = problems.fuzz_case(kind, n, seed)
        start = time.perf_counter()
        out: dict[str, Any] = {}
        try:
            solution = tpqp.solve(case.levels, backend, on_failure="return")
            out.update(
                status=solution.status.value,
                ydot=np.asarray(solution.ydot, dtype=float).tolist(),
                native=solution.native_status,
                level=solution.failed_level,
                solver=solution.solver,
                time=solution.solve_time,
            )
        except tpqp.TpqpError as error:
            out.update(refused=f"{type(error).__name__}: {error}")
        except Exception as error:  # a crash is what the soak looks for
            where = traceback.extract_tb(error.__traceback__)[-1]
            out.update(
                crashed=f"{type(error).__name__}: {error} "
                f"({Path(where.filename).name}:{where.lineno})"
            )
        out["wall"] = time.perf_counter() - start
        conn.send(out)


class Pool:
    """One worker process, a spare one starting in the background, and the watchdog.

    A killed worker is replaced by the spare at once (its imports and warm-up
    solves took place while the killed one was running), and a new spare starts.
    """

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.context = mp.get_context("spawn")
        self.process: Any = None
        self.conn: Any = None
        self.spare: tuple[Any, Any] | None = None
        self.restarts = 0

    def _spawn(self) -> tuple[Any, Any]:
        parent, child = self.context.Pipe()
        process = self.context.Process(target=_worker, args=(child,), daemon=True)
        process.start()
        return process, parent

    def _start(self) -> None:
        self.process, self.conn = self.spare if self.spare is not None else self._spawn()
        self.spare = self._spawn()
        if not self.conn.poll(600) or self.conn.recv() != "ready":  # imports are not timed
            raise RuntimeError("the soak worker did not start")

    def run(self, backend: str, kind: str, n: int, seed: int) -> dict[str, Any]:
        """Solve in the worker: its answer, or ``{"over_time": t}`` / ``{"crashed": ...}``."""
        if self.process is None or not self.process.is_alive():
            self._start()
        self.conn.send((backend, kind, n, seed))
        start = time.perf_counter()
        try:
            if self.conn.poll(self.timeout):
                return self.conn.recv()
        except EOFError:
            pass
        alive = self.process.is_alive()
        self.process.kill()
        self.process.join()
        code = self.process.exitcode
        self.process, self.restarts = None, self.restarts + 1
        if alive:
            return {"over_time": time.perf_counter() - start}
        return {"crashed": f"worker died, exit code {code}", "wall": time.perf_counter() - start}

    def close(self) -> None:
        for process, conn in [(self.process, self.conn), self.spare or (None, None)]:
            if process is not None and process.is_alive():
                conn.send(None)
                process.join(5)
                if process.is_alive():
                    process.kill()


# --- certification -------------------------------------------------------------------


class Certifier:
    """Certificates of the answers on one stack, reusing the optimal violations once known."""

    def __init__(self, levels: list[Any], tol: float) -> None:
        self.levels, self.tol = levels, tol
        self.hard = np.array([lv.hard for lv in levels], dtype=bool)
        self.references: np.ndarray | None = None

    def check(self, ydot: np.ndarray) -> dict[str, Any]:
        """``{"ok", "gap", "below", ...}``; on failure whether the better point confirms it."""
        import tpqp

        vio = tpqp.violations(self.levels, ydot)
        if self.references is not None:
            gaps = vio - self.references
            gaps[self.hard] = vio[self.hard]
            if (gaps <= self.tol).all():
                return {"ok": True, "gap": float(gaps.max()), "below": _below(gaps, self)}
        cert = tpqp.certify(self.levels, ydot, self.tol)
        gaps = np.array(cert.gaps)
        if cert.ok:
            if self.references is None:
                self.references = np.array(cert.references)
            return {"ok": True, "gap": cert.worst_gap, "below": _below(gaps, self)}
        return {"ok": False, "gap": cert.worst_gap, **self._confirm(cert, vio, ydot)}

    def _confirm(self, cert: Any, vio: np.ndarray, ydot: np.ndarray) -> dict[str, Any]:
        import tpqp

        soft_bad = [
            k
            for k in range(len(self.levels))
            if not self.hard[k] and (k in cert.failed_levels or cert.gaps[k] > self.tol)
        ]
        if not soft_bad:  # only a hard level failed: the caller saw it already
            return {"confirmed": False, "why": "hard violation"}
        k = soft_bad[0]
        if k in cert.failed_levels:
            return {"confirmed": False, "level": k, "why": f"reference failed: {cert.statuses[k]}"}
        better = np.asarray(cert.reference_points[k])
        vr = tpqp.violations(self.levels, better)
        # the rows above the first level where the better point is better in norm
        # (level k if none) and the hard rows must not have moved out
        ahead = [
            i for i in range(k) if not self.hard[i] and vr[i] < vio[i] - ROUND_OFF * (1.0 + vio[i])
        ]
        stop = ahead[0] if ahead else k
        kept = [lv for i, lv in enumerate(self.levels) if self.hard[i] or i < stop]
        confirmed = _lexicographically_better(vr, vio, self.hard, k, self.tol) and (
            _row_spent(kept, better, ydot) <= ROW_ROUND_OFF
        )
        return {
            "confirmed": confirmed,
            "level": k,
            "level_gap": float(cert.gaps[k]),
            "why": f"level {k}: violation {vio[k]:.3e}, better point {vr[k]:.3e}",
        }


def _lexicographically_better(
    better: np.ndarray, vio: np.ndarray, hard: np.ndarray, k: int, tol: float
) -> bool:
    """``better`` beats the answer: hard levels no worse, higher soft levels compared in order.

    Per level, violations within :data:`ROUND_OFF` count as equal; the first
    higher soft level where they differ decides, and level ``k`` must be
    better by more than ``tol``. Spending ``d`` on a higher level can buy
    about ``sqrt(d)`` on a lower one, so a better point that is worse than
    the answer somewhere above (by at most :data:`SPENT`, as a certificate's
    reference point on a widened bound is) still confirms when its gain at
    level ``k`` exceeds ``TRADE * sqrt(d)``: that much cannot be bought.
    """
    gain = float(vio[k] - better[k])
    if gain <= tol:
        return False
    spent = float(np.maximum(better[hard] - vio[hard], 0.0).max(initial=0.0))
    for i in range(k):
        if hard[i]:
            continue
        delta, eps = better[i] - vio[i], ROUND_OFF * (1.0 + vio[i])
        if delta < -eps and spent <= ROUND_OFF:
            return True  # better at a higher level first: lexicographically better
        spent = max(spent, float(delta))
    if spent <= ROUND_OFF:
        return True
    return spent <= SPENT and gain > TRADE * np.sqrt(spent)


def _row_spent(levels: list[Any], better: np.ndarray, ydot: np.ndarray) -> float:
    """The largest increase of one row's violation from ``ydot`` to ``better`` over
    ``levels``, relative to the row's round-off scale ``1 + ||J_i|| max(||y||)``.

    A level's violation is a norm, flat to second order where it is not zero:
    a point that is no worse there in norm (within :data:`ROUND_OFF`) may still
    have moved a row by ``sqrt(2 v ROUND_OFF)`` and bought a lower level with it.
    The optimal violation of each row is unique, so a truly better point
    leaves every row of the higher levels where it was.
    """
    size = max(float(np.linalg.norm(better)), float(np.linalg.norm(ydot)))
    worst = 0.0
    for level in levels:
        rows = level.activation > 0
        if not rows.any():
            continue
        J, lo, hi = level.J[rows], level.lower[rows], level.upper[rows]
        a, b = J @ better, J @ ydot
        moved = np.maximum(a - hi, 0.0) + np.maximum(lo - a, 0.0)
        moved -= np.maximum(b - hi, 0.0) + np.maximum(lo - b, 0.0)
        increase = moved / (1.0 + np.linalg.norm(J, axis=1) * size)
        worst = max(worst, float(increase.max()))
    return worst


def _below(gaps: np.ndarray, certifier: Certifier) -> bool:
    """Some soft level is below its certified optimum by more than the tolerance (traded)."""
    return bool((gaps[~certifier.hard] < -certifier.tol).any())


def classify(
    backend: str, case: Any, result: dict[str, Any], certifiers: dict[str, Certifier], tol: float
) -> dict[str, Any]:
    """The class of one answer (see the module docstring) and its details."""
    import tpqp

    if "over_time" in result:
        return {"class": "over-time", "time": result["over_time"]}
    if "crashed" in result:
        return {"class": "crashed", "detail": result["crashed"]}
    if "refused" in result:
        return {"class": "refused", "detail": result["refused"]}
    record: dict[str, Any] = {"time": result["time"], "status": result["status"]}
    if result["status"] != tpqp.Status.SOLVED.value:
        record["detail"] = f"{result['status']} at level {result['level']}: {result['native']}"
        record["class"] = "failed" if case.hard_feasible else "failed-infeasible"
        return record
    ydot = np.array(result["ydot"], dtype=float)
    if not np.isfinite(ydot).all():
        return {**record, "class": "non-finite"}
    scaled = certifiers["level"].levels
    vio = tpqp.violations(scaled, ydot)
    hard = certifiers["level"].hard
    if (vio[hard] > tol).any():
        record["detail"] = f"hard violation {float(vio[hard].max()):.3e}"
        return {**record, "class": "hard-violated"}
    if not is_strict(backend, case):
        return {**record, "class": "solved"}
    check = certifiers["row" if backend == "daqp-hier" else "level"].check(ydot)
    record.update(gap=check["gap"], below=check.get("below", False))
    if check["ok"]:
        return {**record, "class": "certified"}
    record["detail"] = check["why"]
    return {**record, "class": "wrong" if check["confirmed"] else "disputed"}


# --- the run --------------------------------------------------------------------------


def run(args: argparse.Namespace) -> dict[str, Any]:
    warnings.simplefilter("ignore")
    problems = _problems()
    import tpqp
    from tpqp.profiles import get_profile

    profile = get_profile("default")
    tol = profile.certify_tol
    backends = args.backend or tpqp.available_backends()
    caps = {name: args.stacks for name in backends}
    for item in args.stacks_for:
        name, _, count = item.partition("=")
        caps[name] = int(count)
    pool = Pool(args.timeout)
    records: dict[str, list[dict[str, Any]]] = defaultdict(list)
    start = time.perf_counter()
    done = 0
    try:
        for index in range(max(caps.values())):
            if args.budget and time.perf_counter() - start > args.budget:
                break
            kind, n, seed = case_spec(args.seed, index, args.n_max)
            case = problems.fuzz_case(kind, n, seed)
            certifiers = {
                "level": Certifier(problems.level_scaled(case.levels), tol),
                "row": Certifier(problems.row_normalized(case.levels), tol),
            }
            for backend in backends:
                if index >= caps[backend]:
                    continue
                result = pool.run(backend, kind, n, seed)
                record = classify(backend, case, result, certifiers, tol)
                record.update(kind=kind, n=n, seed=seed)
                records[backend].append(record)
            done = index + 1
            if done % args.flush == 0:
                # the JSON (every record) grows with the run: rewritten 10 times less often
                full = done % (10 * args.flush) == 0
                _write(args, records, backends, done, time.perf_counter() - start, json_too=full)
                print(f"{done} stacks, {time.perf_counter() - start:.0f} s", file=sys.stderr)
    finally:
        pool.close()
    return _write(args, records, backends, done, time.perf_counter() - start)


def _limit() -> float:
    """The default profile's time limit plus 10 % [s]: no solve should take longer."""
    from tpqp.profiles import get_profile

    return 1.1 * get_profile("default").time_limit


def summarize(records: dict[str, list[dict[str, Any]]], backends: list[str]) -> list[dict]:
    """One row per backend: counts per class, times, the commonest failure statuses."""
    rows = []
    for backend in backends:
        recs = records.get(backend, [])
        counts = Counter(r["class"] for r in recs)
        times = np.array([r["time"] for r in recs if "time" in r and r["class"] != "over-time"])
        failures = Counter(
            r.get("detail", "").split(" at level")[0]
            + ": "
            + r.get("detail", "").split(": ", 1)[-1][:50]
            for r in recs
            if r["class"] == "failed"
        )
        rows.append(
            {
                "backend": backend,
                "stacks": len(recs),
                **{c: counts.get(c, 0) for c in CLASSES},
                "below": sum(bool(r.get("below")) for r in recs),
                "over_limit": sum(r.get("time", 0.0) > _limit() for r in recs),
                "median_ms": float(np.median(times) * 1e3) if times.size else float("nan"),
                "p99_ms": float(np.percentile(times, 99) * 1e3) if times.size else float("nan"),
                "max_ms": float(times.max() * 1e3) if times.size else float("nan"),
                "failed_by_status": dict(
                    Counter(r.get("status", "?") for r in recs if r["class"] == "failed")
                ),
                "failures": failures.most_common(3),
            }
        )
    return rows


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.2f}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {v}" for k, v in sorted(value.items())) or "-"
    return str(value)


def table(rows: list[dict], done: int, elapsed: float, args: argparse.Namespace) -> str:
    """The Markdown table of :func:`summarize`'s rows."""
    head = [
        "backend",
        "stacks",
        "certified",
        "solved",
        "failed",
        "failed (hard infeasible)",
        "wrong",
        "disputed",
        "hard-violated",
        "non-finite",
        "refused",
        "crashed",
        "over-time",
        f"> {_limit():g} s",
        "below optimum",
        "median ms",
        "p99 ms",
        "max ms",
        "failed by status",
    ]
    keys = [
        "backend",
        "stacks",
        *CLASSES,
        "over_limit",
        "below",
        "median_ms",
        "p99_ms",
        "max_ms",
        "failed_by_status",
    ]
    lines = [
        f"Soak: {done} stacks (seed {args.seed}, n in 1..{args.n_max}, watchdog "
        f"{args.timeout:g} s), {elapsed:.0f} s.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in rows:
        cells = [_cell(row[k]) for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Commonest failures (status: native status):", ""]
    for row in rows:
        if row["failures"]:
            text = "; ".join(f"{what} x{count}" for what, count in row["failures"])
            lines.append(f"- {row['backend']}: {text}")
    return "\n".join(lines) + "\n"


#: the classes that are bugs: an answer called solved that is not, or no answer at all
BAD = ("wrong", "hard-violated", "non-finite", "crashed", "over-time")


def by_kind(records: dict[str, list[dict[str, Any]]], backends: list[str]) -> str:
    """Per backend and stack kind, the answers of a class in :data:`BAD`; worst examples."""
    kinds = _problems().FUZZ_KINDS
    lines = [
        "Bad answers (" + ", ".join(BAD) + ") per stack kind:",
        "",
        "| backend | " + " | ".join(kinds) + " |",
        "|" + "---|" * (len(kinds) + 1),
    ]
    examples = []
    for backend in backends:
        recs = records.get(backend, [])
        cells = []
        for kind in kinds:
            bad = [r for r in recs if r["kind"] == kind and r["class"] in BAD]
            total = sum(r["kind"] == kind for r in recs)
            cells.append(f"{len(bad)}/{total}")
        lines.append(f"| {backend} | " + " | ".join(cells) + " |")
        bad = [r for r in recs if r["class"] in BAD]
        bad.sort(key=lambda r: (r["class"] != "wrong", r["n"]))
        for r in bad[:3]:
            what = r.get("detail") or r["class"]
            examples.append(
                f"- {backend} {r['kind']} {r['n']} {r['seed']}: {r['class']}"
                + (f", gap {r['gap']:.3g}" if r.get("gap") else "")
                + f" ({what[:90]})"
            )
    lines += ["", "Smallest examples (`soak.py --repro BACKEND KIND N SEED`):", "", *examples]
    return "\n".join(lines) + "\n"


def _write(args, records, backends, done, elapsed, json_too: bool = True) -> dict[str, Any]:
    rows = summarize(records, backends)
    text = table(rows, done, elapsed, args) + "\n" + by_kind(records, backends)
    report = {
        "stacks": done,
        "seed": args.seed,
        "n_max": args.n_max,
        "timeout": args.timeout,
        "elapsed": elapsed,
        "rows": rows,
        "records": records,
    }
    for out in args.out:
        path = Path(out)
        if path.suffix == ".json":
            if json_too:
                path.write_text(json.dumps(report, default=str))
        else:
            path.write_text(text)
    report["text"] = text
    return report


def snippet(levels: list[Any]) -> str:
    """Self-contained Python building ``levels`` with explicit numbers (for a bug report)."""
    lines = ["import numpy as np", "import tpqp", "", "inf = np.inf", "levels = ["]
    for level in levels:
        args = [f"np.array({level.J.tolist()!r})"]
        args += [f"lower={level.lower.tolist()!r}", f"upper={level.upper.tolist()!r}"]
        if (level.activation != 1.0).any():
            args.append(f"activation={level.activation.tolist()!r}")
        if level.hard:
            args.append("hard=True")
        args.append(f"name={level.name!r}")
        lines.append(f"    tpqp.Level({', '.join(args)}),")
    return "\n".join([*lines, "]"])


def _reclassify(backend: str, kind: str, n: int, seed: int) -> dict[str, Any]:
    """Solve one stack in this process and classify the answer (no watchdog)."""
    import tpqp
    from tpqp.profiles import get_profile

    warnings.simplefilter("ignore")
    problems = _problems()
    case = problems.fuzz_case(kind, n, seed)
    tol = get_profile("default").certify_tol
    certifiers = {
        "level": Certifier(problems.level_scaled(case.levels), tol),
        "row": Certifier(problems.row_normalized(case.levels), tol),
    }
    try:
        s = tpqp.solve(case.levels, backend, on_failure="return")
        result = {
            "status": s.status.value,
            "ydot": s.ydot.tolist(),
            "native": s.native_status,
            "level": s.failed_level,
            "time": s.solve_time,
        }
    except tpqp.TpqpError as error:
        result = {"refused": f"{type(error).__name__}: {error}"}
    except Exception as error:  # shown, not hidden
        result = {"crashed": f"{type(error).__name__}: {error}"}
    record = classify(backend, case, result, certifiers, tol)
    record["ydot"] = result.get("ydot")
    return record


def repro(backend: str, kind: str, n: int, seed: int) -> str:
    """Solve one stack in this process; its class, details and a snippet rebuilding it."""
    record = _reclassify(backend, kind, n, seed)
    ydot = record.pop("ydot")
    levels = _problems().fuzz_case(kind, n, seed).levels
    head = f"# {backend} on fuzz_case({kind!r}, n={n}, seed={seed}): {record}\n# ydot = {ydot}"
    return f"{head}\n{snippet(levels)}\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=2000, help="stacks per backend")
    parser.add_argument(
        "--backend",
        action="append",
        default=[],
        help="backend to soak (repeatable; default: every installed one)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        action="append",
        default=[],
        help="write the table (.md) or every record (.json); repeatable",
    )
    parser.add_argument("--n-max", type=int, default=40, help="largest number of variables")
    parser.add_argument(
        "--timeout",
        type=float,
        default=20.0,
        help="watchdog: a solve running longer is killed, counted over-time [s]",
    )
    parser.add_argument(
        "--stacks-for",
        action="append",
        default=[],
        metavar="BACKEND=N",
        help="fewer stacks for a slow backend (repeatable)",
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=0.0,
        help="stop starting new stacks after this many seconds (0: no limit)",
    )
    parser.add_argument("--flush", type=int, default=50, help="rewrite the outputs every N stacks")
    parser.add_argument(
        "--repro",
        nargs=4,
        metavar=("BACKEND", "KIND", "N", "SEED"),
        help="solve one stack here and print a snippet that rebuilds it",
    )
    parser.add_argument(
        "--table-from",
        metavar="JSON",
        help="print (and --out) the tables of an earlier run's JSON",
    )
    parser.add_argument(
        "--recheck",
        action="append",
        default=[],
        metavar="CLASS",
        help="with --table-from: solve the records of CLASS again here, classify them anew",
    )
    args = parser.parse_args(argv)
    if args.table_from:
        old = json.loads(Path(args.table_from).read_text())
        args.seed, args.n_max, args.timeout = old["seed"], old["n_max"], old["timeout"]
        names = [row["backend"] for row in old["rows"]]
        for backend, recs in old["records"].items():
            for i, r in enumerate(recs):
                if r["class"] in args.recheck:  # solved again here, classified by this code
                    again = _reclassify(backend, r["kind"], r["n"], r["seed"])
                    recs[i] = {
                        **again,
                        "time": r.get("time", again.get("time")),
                        "kind": r["kind"],
                        "n": r["n"],
                        "seed": r["seed"],
                    }
        print(_write(args, old["records"], names, old["stacks"], old["elapsed"])["text"])
        return 0
    if args.repro:
        backend, kind, n, seed = args.repro
        print(repro(backend, kind, int(n), int(seed)))
        return 0
    report = run(args)
    print(report["text"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
