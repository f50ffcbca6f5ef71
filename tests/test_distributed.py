"""Benchmark campaigns on Dask: same rows as in-process, killed workers, resumption,
unreachable schedulers, sweeps, seed lists and the host-aware baseline."""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time

import pytest

pytest.importorskip("pinocchio")
distributed = pytest.importorskip("distributed")

from tpqp import cli  # noqa: E402
from tpqp.bench import runner  # noqa: E402
from tpqp.bench.report import load_results  # noqa: E402
from tpqp.bench.schema import RESULT_COLUMNS, RESULT_COLUMNS_V2  # noqa: E402

SCENARIOS = ("uvms-reach", "uvms4-reach")
BACKENDS = ("icat", "hqp-daqp")
STEPS = 20
#: what differs between two runs of the same unit: timings, host, and what is
#: derived from timings
TIMED = {"host", "cpu", "ratio_to_baseline", "overhead_share"}


def comparable(rows):
    """Rows by key, without the timing and host fields."""
    out = {}
    for row in rows:
        kept = {c: v for c, v in row.items() if not c.endswith("_s") and c not in TIMED}
        kept = {c: "nan" if isinstance(v, float) and math.isnan(v) else v for c, v in kept.items()}
        out[(row["scenario"], row["backend"], row["profile"], row["seed"])] = kept
    return out


@pytest.fixture(scope="module")
def cluster():
    """A local cluster of 2 single-threaded worker processes, shared by the tests."""
    from tpqp.bench.distributed import WORKER_ENV

    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        env=WORKER_ENV,
    ) as local:
        yield local


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    """The reference campaign (2 scenarios x 2 seeds x 2 backends), run in this process."""
    out = tmp_path_factory.mktemp("in_process")
    rows = runner.run_bench(SCENARIOS, BACKENDS, out=out, seeds=[0, 1], steps=STEPS)
    return out, rows


def test_local_cluster_gives_the_in_process_rows(in_process, tmp_path, capsys):
    out = tmp_path / "d"
    code = cli.main([
        "bench", *(f"--scenario={s}" for s in SCENARIOS), *(f"--backend={b}" for b in BACKENDS),
        "--seeds", "0-1", "--steps", str(STEPS), "--workers", "2", "--out", str(out),
    ])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    rows, _ = load_results(out)
    assert len(rows) == 8
    assert comparable(rows) == comparable(in_process[1])
    assert all(r["host"] == socket.gethostname() and r["cpu"] for r in rows)
    assert sorted(p.name for p in (out / "traces").iterdir()) == sorted(
        p.name for p in (in_process[0] / "traces").iterdir()
    )


def test_external_scheduler_gives_the_same_rows(cluster, in_process, tmp_path):
    rows = runner.run_bench(
        SCENARIOS[:1],
        BACKENDS,
        out=tmp_path,
        seeds=[1],
        steps=STEPS,
        scheduler=cluster.scheduler_address,
    )
    reference = {
        k: v for k, v in comparable(in_process[1]).items() if k[0] == SCENARIOS[0] and k[3] == 1
    }
    assert comparable(rows) == reference
    # every worker that ran a unit has its BLAS/OpenMP pools at one thread
    with distributed.Client(cluster) as client:
        pools = client.run(_pool_threads)
    assert pools and all(threads and set(threads) == {1} for threads in pools.values())


def _pool_threads():
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info()]


def test_killed_worker_yields_every_row_exactly_once(cluster, in_process, tmp_path):
    client = distributed.Client(cluster)
    client.wait_for_workers(2, timeout=60)
    pids = client.run(os.getpid)
    killed = {}

    def kill_a_busy_worker():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
            if busy:
                killed[busy[0]] = client.processing()[busy[0]]
                os.kill(pids[busy[0]], signal.SIGKILL)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=kill_a_busy_worker)
    thread.start()
    try:
        rows = runner.run_bench(
            SCENARIOS,
            BACKENDS,
            out=tmp_path,
            seeds=[0, 1],
            steps=STEPS,
            scheduler=cluster.scheduler_address,
            timeout=60,
        )
    finally:
        thread.join()
    assert killed, "no worker was seen running a unit"
    (tasks,) = killed.values()
    assert any(str(t).startswith("tpqp-unit-") for t in tasks)  # it died mid-unit
    on_disk, _ = load_results(tmp_path)
    keys = [(r["scenario"], r["backend"], r["profile"], r["seed"]) for r in on_disk]
    assert len(keys) == len(set(keys)) == 8
    assert all(r["status"] == "completed" for r in on_disk)
    assert comparable(on_disk) == comparable(in_process[1]) == comparable(rows)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it, for the next tests
    client.close()


def test_interrupted_campaign_resumes_without_duplicates(cluster, in_process, tmp_path):
    def interrupt(done, total, label):
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runner.run_bench(
            SCENARIOS,
            BACKENDS,
            out=tmp_path,
            seeds=[0, 1],
            steps=STEPS,
            scheduler=cluster.scheduler_address,
            progress=interrupt,
        )
    partial, _ = load_results(tmp_path)  # the finished unit was written
    assert 2 <= len(partial) < 8 and len(partial) % 2 == 0
    notes = []
    rows = runner.run_bench(
        SCENARIOS,
        BACKENDS,
        out=tmp_path,
        seeds=[0, 1],
        steps=STEPS,
        scheduler=cluster.scheduler_address,
        notify=notes.append,
    )
    assert notes and notes[0].startswith(f"{len(partial)} runs already")
    on_disk, _ = load_results(tmp_path)
    keys = [(r["scenario"], r["backend"], r["profile"], r["seed"]) for r in on_disk]
    assert len(keys) == len(set(keys)) == 8
    assert comparable(on_disk) == comparable(in_process[1]) == comparable(rows)
    old = {(r["scenario"], r["backend"], r["seed"]): r["wall_s"] for r in partial}
    for r in on_disk:  # the finished rows were kept, not run again
        if (r["scenario"], r["backend"], r["seed"]) in old:
            assert r["wall_s"] == old[(r["scenario"], r["backend"], r["seed"])]


def silent_listener():
    """A TCP port that accepts connections and never says anything."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    return server


def closed_port():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    return port


@pytest.mark.parametrize("kind", ["closed", "silent"])
def test_unreachable_scheduler_is_a_one_line_error(kind, tmp_path, capsys):
    server = silent_listener() if kind == "silent" else None
    port = server.getsockname()[1] if server else closed_port()
    try:
        code = cli.main([
            "bench", "--scenario", "uvms-reach", "--backend", "icat", "--steps", "5",
            "--seeds", "1", "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2",
            "--out", str(tmp_path),
        ])  # fmt: skip
    finally:
        if server:
            server.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("tpqp: error: no Dask scheduler answered at")
    assert "within 2 s" in err[-1]
    assert [line for line in err if line.startswith("tpqp: error")] == [err[-1]]
    assert not (tmp_path / "results.csv").exists()


def test_sweep_rows_equal_runs_with_the_option_given(cluster, tmp_path):
    values = (0.001, 0.1)
    rows = runner.run_bench(
        ["uvms-reach"],
        ["icat", "tp"],
        out=tmp_path / "sweep",
        seeds=[0],
        steps=STEPS,
        sweep={"icat": {"reg_threshold": list(values)}},
        scheduler=cluster.scheduler_address,
    )
    labels = sorted(r["backend"] for r in rows)
    assert labels == ["icat[reg_threshold=0.001]", "icat[reg_threshold=0.1]", "tp"]
    for value in values:  # each variant equals a plain run with that option
        plain = runner.run_bench(
            ["uvms-reach"],
            ["icat"],
            out=tmp_path / str(value),
            seeds=[0],
            steps=STEPS,
            options={"icat": {"reg_threshold": value}},
        )
        (variant,) = [r for r in rows if r["backend"] == f"icat[reg_threshold={value!r}]"]
        (reference,) = comparable(plain).values()
        (got,) = comparable([variant]).values()
        # the baseline differs by construction (tp ran next to the variants)
        assert {**got, "backend": "icat", "baseline": ""} == {**reference, "baseline": ""}
        assert variant["options"] == f"reg_threshold={value!r}"
    # the two thresholds give different runs (the sweep is not a no-op)
    a, b = (r for r in rows if r["backend"].startswith("icat"))
    assert (a["final_error_1"], a["max_jump"]) != (b["final_error_1"], b["max_jump"])


def test_option_sets_are_the_cartesian_product():
    points = runner.option_sets(
        ["icat", "tp"],
        {"icat": {"eta": 0.5}},
        {"icat": {"reg_threshold": [0.001, 0.01], "reg_max": [0.1, 0.2, 0.3]}},
    )
    labels = [label for point in points for label, _, _ in point]
    assert len(labels) == len(set(labels)) == 2 * 3 + 1  # tp once
    assert points[0][0] == (
        "icat[reg_max=0.1,reg_threshold=0.001]",
        "icat",
        {"eta": 0.5, "reg_threshold": 0.001, "reg_max": 0.1},
    )
    combos = {(o["reg_threshold"], o["reg_max"]) for p in points for _, b, o in p if b == "icat"}
    assert combos == {(t, m) for t in (0.001, 0.01) for m in (0.1, 0.2, 0.3)}


@pytest.mark.parametrize(
    ("text", "seeds"),
    [
        ("4", [0, 1, 2, 3]),
        ("0-3", [0, 1, 2, 3]),
        ("3,7,11", [3, 7, 11]),
        ("2-4,9,3", [2, 3, 4, 9]),
        ("5-5", [5]),
    ],
)
def test_seed_ranges_and_lists(text, seeds):
    assert cli._seeds(text) == seeds


@pytest.mark.parametrize("text", ["0", "3-1", "a", "-1", "1,,2", "1-", "2.5"])
def test_bad_seeds_are_one_line_errors(text, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["bench", "--seeds", text, "--out", str(tmp_path)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tpqp: error:") and "--seeds" in err[0]


def test_bad_sweeps_are_usage_errors(tmp_path):
    base = ["bench", "--scenario", "uvms-reach", "--backend", "icat", "--out", str(tmp_path)]
    for sweep, words in [
        ("icat:reg_threshold", "expected BACKEND:KEY"),
        ("icat:nope=1,2", "has no option 'nope'"),
        ("tp:pinv=dls", "not in this run"),
        ("icat:reg_threshold=0.1,0.1", "repeated"),
    ]:
        with pytest.raises(cli.UsageError, match=words):
            cli._bench_setup(cli.build_parser().parse_args([*base, "--sweep", sweep]))
    with pytest.raises(cli.UsageError, match="exclude each other"):
        cli._bench_setup(
            cli.build_parser().parse_args(
                [*base, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]
            )
        )


def test_baseline_ratio_only_within_a_host():
    def row(backend, host, median):
        return {
            "scenario": "s",
            "backend": backend,
            "profile": "-",
            "seed": 0,
            "status": "completed",
            "warm_median_s": median,
            "host": host,
            "ratio_to_baseline": math.nan,
            "baseline": "",
        }

    existing = {("s", "icat", "-", 0): row("icat", "a", 2.0)}
    new = {("s", "tp", "-", 0): row("tp", "b", 3.0), ("s", "hqp", "-", 0): row("hqp", "b", 6.0)}
    runner.merge_unit(existing, new)
    # on host b the baseline is hqp (icat ran on host a): 3 / 6, not 3 / 2
    assert existing[("s", "tp", "-", 0)]["ratio_to_baseline"] == 0.5
    assert existing[("s", "tp", "-", 0)]["baseline"] == "hqp"
    assert existing[("s", "icat", "-", 0)]["ratio_to_baseline"] != 1.5


def test_schema_2_files_still_load(in_process, tmp_path):
    import csv

    rows = in_process[1]
    with (tmp_path / "results.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=RESULT_COLUMNS_V2, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    loaded, _ = load_results(tmp_path)
    assert [r["host"] for r in loaded] == [""] * len(rows)
    assert [r["warm_median_s"] for r in loaded] == [r["warm_median_s"] for r in rows]
    assert set(RESULT_COLUMNS) - set(RESULT_COLUMNS_V2) == {"host", "cpu"}


def test_report_compares_times_within_a_host(in_process, tmp_path):
    from tpqp.bench.report import write_report

    rows = [dict(r, host="node-a" if r["backend"] == "icat" else "node-b") for r in in_process[1]]
    runner.write_rows(tmp_path, rows, {}, {})
    text = write_report(tmp_path, plots=False).read_text()
    for scenario in SCENARIOS:
        assert f"Rows of `{scenario}` were measured on 2 hosts (node-a, node-b)" in text
        for host, backend in (("node-a", "icat"), ("node-b", "hqp-daqp")):
            section = text.split(f"## Scenario `{scenario}` on host `{host}`")[1].split("## ")[0]
            table = [line for line in section.splitlines() if line.startswith(f"| {backend}")]
            other = "hqp-daqp" if backend == "icat" else "icat"
            assert len(table) == 1 and f"| {other} |" not in section
            # alone on its host, the backend is its own fastest: ratio 1.00
            assert "| 1.00 |" in table[0]


def test_scheduler_without_workers_is_an_error(tmp_path):
    with distributed.LocalCluster(n_workers=0, dashboard_address=None) as empty:
        with pytest.raises(runner.TpqpError, match="has no worker after 1 s"):
            runner.run_bench(
                ["uvms-reach"],
                ["icat"],
                out=tmp_path,
                steps=5,
                scheduler=empty.scheduler_address,
                timeout=1,
            )
    assert not (tmp_path / "results.csv").exists()
