"""``--executor dask://HOST:PORT``: a sweep's runs on an existing Dask cluster (here a LocalCluster of two
worker processes on 127.0.0.1, ports below the ephemeral range) give the numbers the local pool gives,
with the same progress display; bad addresses are usage errors."""

from __future__ import annotations

import json
import random
import socket

import distributed
import pytest

from hail_algorithms.experiments.stigmergy import executors, experiment



def _ephemeral_start() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except OSError:
        return 32768


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_tcp_range(n: int) -> int:
    top = _ephemeral_start() - n
    for _ in range(200):
        base = random.randint(20000, top)
        if all(_tcp_free(base + i) for i in range(n)):
            return base
    raise RuntimeError("no free TCP ports on 127.0.0.1")


@pytest.fixture(scope="module")
def cluster():
    base = _free_tcp_range(5)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  scheduler_port=base, dashboard_address=None,
                                  worker_port=f"{base + 1}:{base + 2}", port=f"{base + 3}:{base + 4}",
                                  silence_logs=50) as c:
        assert c.scheduler_address == f"tcp://127.0.0.1:{base}"
        yield f"dask://127.0.0.1:{base}"


def _run(capsys, *args):
    code = experiment.main(list(args))
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out), err


def test_a_sweep_on_the_cluster_gives_the_local_numbers(cluster, capsys):
    args = ("--preset", "table1-n2", "--runs", "5", "--duration", "300", "--seed", "7", "--json")
    local, _ = _run(capsys, *args, "--workers", "2")
    remote, err = _run(capsys, *args, "--executor", cluster)
    assert remote["metrics"] == local["metrics"]
    assert remote["parameters"] == local["parameters"]
    assert remote["executor"] == cluster and "executor" not in local
    assert "5/5 runs" in err  # the progress display, as local


def test_the_cluster_returns_every_run_summary_in_seed_order(cluster):
    settings, _, _ = experiment.resolve(experiment.build_parser().parse_args(
        ["--preset", "table1-n1", "--runs", "3", "--duration", "200", "--seed", "40"]))

    class Quiet(experiment.Progress):
        def step(self):
            self.done += 1

    progress = Quiet(3)
    remote = experiment.sweep(settings, 1, progress, executor=cluster)
    assert progress.done == 3
    alone = [experiment.run_one(i, experiment.run_kwargs(settings, 40 + i))[1] for i in range(3)]
    assert remote == alone


@pytest.mark.parametrize("address, says", [
    ("dask://127.0.0.1", "needs a host and a port"),
    ("dask://:8786", "needs a host and a port"),
    ("dask://127.0.0.1:notaport", "needs a host and a port"),
    ("tcp://127.0.0.1:8786", "is not process or dask://HOST:PORT"),
    ("dask://127.0.0.1:8786/x", "is not process or dask://HOST:PORT"),
])
def test_a_bad_address_is_a_usage_error(address, says, capsys):
    code = experiment.main(["--preset", "table1-n1", "--runs", "2", "--executor", address])
    _, err = capsys.readouterr()
    assert code == 2
    assert err.startswith("hail: error: ") and says in err


def test_an_unreachable_scheduler_is_a_usage_error(capsys):
    port = _free_tcp_range(1)
    with pytest.raises(executors.ExecutorError, match="cannot reach the Dask scheduler"):
        list(executors.dask_results([(0, {})], f"dask://127.0.0.1:{port}", None))


def test_chunks_cover_every_run_once_in_order():
    jobs = [(i, {"seed": i}) for i in range(101)]
    size = executors.chunk_size(len(jobs), 2)
    parts = executors.chunks(jobs, size)
    assert [j for part in parts for j in part] == jobs
    assert 1 <= size <= executors.MAX_CHUNK and len(parts) >= 2 * 2
    assert executors.chunk_size(3, 8) == 1
