"""The ``tpqp`` command line: every subcommand end to end on tiny sizes, schema, resumption,
bad arguments."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("matplotlib")

import tpqp  # noqa: E402
from tpqp import cli  # noqa: E402
from tpqp.backends import registry  # noqa: E402
from tpqp.bench.environment import ENVIRONMENT_KEYS  # noqa: E402
from tpqp.bench.schema import RESULT_COLUMNS  # noqa: E402

SCENARIO = "uvms-navigate"
STEPS = "25"


def read_csv(path):
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return reader.fieldnames, list(reader)


class FailsOnOddCalls(tpqp.Backend):
    """icat's answer on even calls, a failure on odd ones (a flaky solver)."""

    def __init__(self, name, **options):
        super().__init__(name, **options)
        self.inner = tpqp.Solver("icat")
        self.calls = 0

    def solve(self, levels, n):
        self.calls += 1
        if self.calls % 2:
            return tpqp.Solution(np.zeros(n), self.name, status=tpqp.Status.FAILED)
        return self.inner.solve(levels)


class Raises(tpqp.Backend):
    """Raises a foreign exception, as a buggy binding would."""

    def solve(self, levels, n):
        raise RuntimeError("binding crashed")


@pytest.fixture
def flaky(monkeypatch):
    for name, factory in (("flaky", FailsOnOddCalls), ("crashes", Raises)):
        monkeypatch.setitem(registry._REGISTRY, name, tpqp.BackendSpec(name, factory, "for tests"))


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", ["bench", "simulate", "report", "demo", "list"])
def test_every_subcommand_has_help_with_examples(capsys, command):
    with pytest.raises(SystemExit) as exit_:
        cli.main([command, "--help"])
    assert exit_.value.code == 0
    assert "example" in capsys.readouterr().out


def test_list(capsys):
    code, out, _ = run(capsys, "list")
    assert code == 0
    assert "hqp-daqp" in out and "daqp 0." in out  # a solver version
    assert "uvms-navigate-grasp" in out and "arm-reach" in out
    assert "low_accuracy" in out


def test_bench_end_to_end_schema_and_ratios(capsys, tmp_path):
    out = tmp_path / "bench"
    code, text, _ = run(
        capsys, "bench", "--scenario", SCENARIO, "--backend", "tp", "--backend", "hqp-daqp",
        "--steps", STEPS, "--out", str(out), "--seeds", "1",
    )  # fmt: skip
    assert code == 0, text
    header, rows = read_csv(out / "results.csv")
    assert tuple(header) == RESULT_COLUMNS
    assert {(r["backend"], r["profile"]) for r in rows} == {("tp", "-"), ("hqp-daqp", "default")}
    for r in rows:
        assert r["status"] == "completed" and int(r["steps"]) == int(STEPS)
        assert float(r["solved_rate"]) == 1.0
        assert int(r["cert_samples"]) == int(STEPS) // 20
    # the ratio is the warm median over the baseline's, in the same run
    by = {r["backend"]: r for r in rows}
    assert by["tp"]["baseline"] == "hqp-daqp"
    expected = float(by["tp"]["warm_median_s"]) / float(by["hqp-daqp"]["warm_median_s"])
    assert float(by["tp"]["ratio_to_baseline"]) == pytest.approx(expected)
    assert float(by["hqp-daqp"]["ratio_to_baseline"]) == 1.0
    payload = json.loads((out / "results.json").read_text())
    assert payload["columns"] == list(RESULT_COLUMNS)
    assert set(ENVIRONMENT_KEYS) <= set(payload["environment"])
    assert payload["environment"]["blas_num_threads"] == "1"
    assert len(payload["rows"]) == 2 and payload["rows"][0]["seed"] == 0
    trace = np.load(out / "traces" / f"{SCENARIO}__tp__-__seed0.npz")
    assert trace["t"].shape == (int(STEPS) + 1,) and trace["jump"].shape == (int(STEPS) - 1,)
    # the recorded max jump is the trace's
    assert float(by["tp"]["max_jump"]) == pytest.approx(trace["jump"].max())
    report = (out / "report.md").read_text()
    assert SCENARIO in report and "hqp-daqp" in report
    # tpqp report rebuilds it from the saved files
    (out / "report.md").unlink()
    code, text, _ = run(capsys, "report", str(out))
    assert code == 0 and (out / "report.md").read_text() == report


def test_bench_resumes_and_reruns(capsys, tmp_path):
    out = str(tmp_path / "bench")
    args = ["bench", "--scenario", SCENARIO, "--steps", STEPS, "--out", out, "--seeds", "1"]
    assert run(capsys, *args, "--backend", "tp")[0] == 0
    _, first = read_csv(tmp_path / "bench" / "results.csv")
    code, _, err = run(capsys, *args, "--backend", "tp", "--backend", "icat")
    assert code == 0 and "1 runs already in" in err  # the skip is said
    _, second = read_csv(tmp_path / "bench" / "results.csv")
    assert [r["backend"] for r in second] == ["icat", "tp"]
    old = next(r for r in second if r["backend"] == "tp")
    assert old == first[0]  # skipped, not run again
    assert run(capsys, *args, "--backend", "tp", "--rerun")[0] == 0
    _, third = read_csv(tmp_path / "bench" / "results.csv")
    rerun = next(r for r in third if r["backend"] == "tp")
    assert rerun["wall_s"] != old["wall_s"] and len(third) == 2
    # a second seed adds rows
    assert run(capsys, *args[:-2], "--backend", "tp", "--seeds", "2")[0] == 0
    _, fourth = read_csv(tmp_path / "bench" / "results.csv")
    assert sorted((r["backend"], r["seed"]) for r in fourth) == [
        ("icat", "0"), ("tp", "0"), ("tp", "1"),
    ]  # fmt: skip


def test_solver_failures_mid_benchmark_are_recorded(capsys, tmp_path, flaky):
    out = tmp_path / "bench"
    code, text, _ = run(
        capsys, "bench", "--scenario", SCENARIO, "--backend", "flaky", "--backend", "crashes",
        "--backend", "tp", "--steps", "10", "--out", str(out), "--seeds", "1",
    )  # fmt: skip
    assert code == 0
    _, rows = read_csv(out / "results.csv")
    by = {r["backend"]: r for r in rows}
    assert by["flaky"]["status"] == "completed"
    assert int(by["flaky"]["failures"]) == 5 and float(by["flaky"]["solved_rate"]) == 0.5
    assert "returned failed" in by["flaky"]["message"]
    assert by["crashes"]["status"] == "error" and "binding crashed" in by["crashes"]["message"]
    assert by["tp"]["status"] == "completed" and float(by["tp"]["solved_rate"]) == 1.0
    assert "binding crashed" in text
    # each failed run is named at the end with its reason
    assert f"{SCENARIO} / crashes / seed 0: run failed: " in text
    assert f"{SCENARIO} / flaky / seed 0: 5 failed steps: " in text


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["bench", "--scenario", "uvms-nowhere"], "uvms-nowhere"),
        (["bench", "--backend", "hqp-nosolver"], "hqp-nosolver"),
        (["bench", "--steps", "-3"], "-3"),
        (["bench", "--steps", "0"], "0"),
        (["bench", "--profile", "sloppy"], "sloppy"),
        (["simulate", "uvms-nowhere"], "uvms-nowhere"),
        (["simulate", SCENARIO, "--backend", "nope"], "nope"),
        (["report", "/nonexistent/dir"], "results.csv"),
        (["simulate", SCENARIO, "--plot", "x.jpgg"], "did you mean 'jpg'"),
        (["simulate", SCENARIO, "--seed", "-1"], "-1"),
        (["simulate", SCENARIO, "--out", "/nonexistent/dir/x.md"], "does not exist"),
        (["simulate", SCENARIO, "--out", "x.txt"], ".csv, .json, .md"),
        (["bench", "--scenario", "uvms-rech"], "did you mean 'uvms-reach'"),
        (["bench", "--backend", "hqp-daqpp"], "did you mean 'hqp-daqp'"),
        (["bench", "--option", "icat:etta=1"], "did you mean 'eta'"),
        (["bench", "--option", "icat:eta=-1"], "eta=-1"),
        (["bench", "--option", "icat-eta"], "BACKEND:KEY=VALUE"),
        (["bench", "--backend", "tp", "--option", "icat:eta=1"], "not in this run"),
        (["bench", "--quick", "--full"], "exclude"),
    ],
)
def test_bad_arguments_give_one_line_and_a_nonzero_exit(capsys, argv, needle, monkeypatch):
    from tpqp import sim

    def no_work(*args, **kwargs):  # the error must come before any run
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(sim, "Run", no_work)
    monkeypatch.setattr(sim, "compare", no_work)
    try:
        code = cli.main(argv)
    except SystemExit as exit_:
        code = exit_.code
    out, err = capsys.readouterr()
    assert code == 2 and out == ""  # no banner either
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tpqp: error:") and needle in lines[0]


def test_unwritable_output(capsys, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    code, _, err = run(capsys, "bench", "--scenario", SCENARIO, "--backend", "tp",
                       "--steps", "3", "--out", str(blocker / "sub"))  # fmt: skip
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "cannot write" in err


def test_simulate_writes_metrics_and_plot(capsys, tmp_path):
    metrics, plot = tmp_path / "m.csv", tmp_path / "p.png"
    code, out, _ = run(
        capsys, "simulate", SCENARIO, "--backend", "icat", "--backend", "hqp-daqp",
        "--steps", "30", "--out", str(metrics), "--plot", str(plot),
    )  # fmt: skip
    assert code == 0
    assert "| icat |" in out and "max tool distance" in out
    _, rows = read_csv(metrics)
    assert [r["backend"] for r in rows] == ["icat", "hqp-daqp"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scaling(capsys, tmp_path, monkeypatch):
    from tpqp.bench import scaling

    calls = {}
    original = scaling.run_scaling

    def small(backends, **kwargs):  # the CLI's sizes, with 2 repeats
        calls.update(kwargs)
        kwargs.update(repeats=2, warmup=1)
        return original(backends, **kwargs)

    monkeypatch.setattr(scaling, "run_scaling", small)
    out = tmp_path / "scaling"
    code, _, _ = run(capsys, "bench", "--scaling", "--quick", "--backend", "tp",
                     "--backend", "hqp-daqp", "--out", str(out))  # fmt: skip
    assert code == 0
    header, rows = read_csv(out / "scaling.csv")
    assert tuple(header) == scaling.SCALING_COLUMNS
    sizes = {int(r["n"]) for r in rows if r["sweep"] == "variables"}
    assert min(sizes) == 6 and max(sizes) >= 50
    levels = {int(r["n_levels"]) for r in rows if r["sweep"] == "levels"}
    assert min(levels) == 1 and max(levels) == 10
    assert all(not math.isnan(float(r["median_s"])) for r in rows)


def test_option_values_are_parsed_and_recorded(capsys, tmp_path):
    assert cli._parse_value("100") == 100 and cli._parse_value("1e-3") == 1e-3
    assert cli._parse_value("true") is True and cli._parse_value("False") is False
    assert cli._parse_value("dls") == "dls"
    out = tmp_path / "bench"
    code, text, _ = run(
        capsys, "bench", "--scenario", SCENARIO, "--backend", "tp", "--backend", "weighted-daqp",
        "--option", "weighted-daqp:weight_ratio=100", "--option", "tp:pinv=dls",
        "--steps", "10", "--seeds", "1", "--out", str(out),
    )  # fmt: skip
    assert code == 0, text
    _, rows = read_csv(out / "results.csv")
    by = {r["backend"]: r for r in rows}
    assert by["weighted-daqp"]["options"] == "weight_ratio=100"
    assert by["tp"]["options"] == "pinv='dls'"
    assert "weight_ratio=100" in (out / "report.md").read_text()


def test_progress_lines_when_not_a_terminal(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "PROGRESS_EVERY", 0.0)
    code, _, err = run(capsys, "bench", "--scenario", SCENARIO, "--backend", "tp",
                       "--steps", "4", "--seeds", "1", "--out", str(tmp_path / "b"))  # fmt: skip
    assert code == 0
    lines = [line for line in err.splitlines() if line.startswith("tpqp bench: ")]
    assert lines[-1].startswith("tpqp bench: 100 % (4/4)")
    assert len(lines) == 4  # one per lockstep step with a zero period


def test_scaling_writes_its_own_report(capsys, tmp_path, monkeypatch):
    from tpqp.bench import scaling

    original = scaling.run_scaling

    def tiny(backends, **kwargs):
        kwargs.update(variables=(6,), levels=(2,), repeats=2, warmup=1)
        return original(backends, **kwargs)

    monkeypatch.setattr(scaling, "run_scaling", tiny)
    out = tmp_path / "scaling"
    code, text, _ = run(capsys, "bench", "--scaling", "--backend", "tp", "--seeds", "1",
                        "--out", str(out))  # fmt: skip
    assert code == 0 and (out / "report.md").is_file() and "## Scaling" in (
        out / "report.md").read_text()  # fmt: skip
    (out / "report.md").unlink()
    assert run(capsys, "report", str(out))[0] == 0 and (out / "report.md").is_file()


def test_bench_plant_and_coordination_are_the_runs_of_simulate(capsys, tmp_path):
    """``--plant``/``--coordination`` reach every run and are recorded in the row's options;
    the row's final error is the one of the same run made by ``tpqp.sim.simulate``."""
    from tpqp import sim

    out = tmp_path / "bench"
    args = ("bench", "--scenario", SCENARIO, "--backend", "icat", "--steps", STEPS,
            "--out", str(out), "--seeds", "1")  # fmt: skip
    code, text, _ = run(capsys, *args, "--plant", "vehicle-lag", "--coordination")
    assert code == 0, text
    _, rows = read_csv(out / "results.csv")
    (row,) = rows
    assert row["options"] == "coordination=True;plant='vehicle-lag'"
    direct = sim.simulate(SCENARIO, "icat", seed=0, steps=int(STEPS), plant="vehicle-lag",
                          coordination=True)  # fmt: skip
    first = next(iter(direct.metrics().final_errors.values()))
    assert float(row["final_error_1"]) == pytest.approx(first, rel=1e-9)
    plain = sim.simulate(SCENARIO, "icat", seed=0, steps=int(STEPS))
    assert abs(next(iter(plain.metrics().final_errors.values())) - first) > 1e-6
    # the same directory without them: other conditions, so the row is run again
    code, text, err = run(capsys, *args)
    assert code == 0, text
    _, rows = read_csv(out / "results.csv")
    (row,) = rows
    assert row["options"] == ""
    assert float(row["final_error_1"]) == pytest.approx(
        next(iter(plain.metrics().final_errors.values())), rel=1e-9
    )
    with pytest.raises(SystemExit) as exit_:
        cli.main(["bench", "--scenario", SCENARIO, "--plant", "lagging"])
    assert exit_.value.code == 2
    assert "invalid choice: 'lagging'" in capsys.readouterr().err


def test_time_left_leaves_the_first_step_out():
    """The first step (imports, numba compilation) took 38 s of a 292 s run; one step
    later the old estimate said 532173 s left. The rate is that of the steps after it."""
    remaining = cli._Remaining()
    remaining.update(38.0, 1)
    assert math.isnan(remaining.left(14000))
    remaining.update(38.5, 51)  # 50 steps in 0.5 s: 0.01 s a step
    assert remaining.left(14000) == pytest.approx(0.01 * (14000 - 51))
    remaining.update(60.0, 14000)
    assert remaining.left(14000) == 0.0
