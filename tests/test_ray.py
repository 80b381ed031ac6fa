"""The Ray path of scale-out: ``simulate peg``, ``tune`` and ``assemble peg`` with
``--ray-address`` give exactly what the process pool gives for the same seeds.

One local Ray cluster (one node, 2 CPUs) is started for the module with ``ray start
--head``, and the commands connect to it by its ``HOST:PORT`` address, as ``--ray-address``
does on a real cluster. The references run with ``--workers 1``; ``tests/sim/test_workers.py`` pins
that 1 and 2 pool workers give the same results, so equality with 1 worker is equality
with the pool.
"""

import csv
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from assemblykit.cli import app
from assemblykit.data import Dataset
from assemblykit.errors import ConfigError
from assemblykit.sim.peg import traces_path
from assemblykit.sim.record import connect_ray, run_episodes

# Ray 2.61 starts clusters with token authentication unless RAY_AUTH_MODE=disabled
# (docs/scaleout.md). The test cluster is one node on 127.0.0.1; its head reads the mode
# from the environment it inherits, and a client reads it once per process, so it is set
# before Ray is imported.
os.environ.setdefault("RAY_AUTH_MODE", "disabled")
ray = pytest.importorskip("ray", reason="Ray is in the test extra: pip install -e '.[test]'")

PEG_TOML = (
    "positions_mm = [[0.0, 0.0], [8.0, -8.0], [-12.0, 0.0], [4.0, 4.0]]\n"
    "hold_ms = 100.0\nsettle_ms = 100.0\napproach_height_mm = 0.3\ndescent_speed_mm_s = 1.0\n"
)
_RUN_META = ("wall_seconds", "realtime_factor", "sim_seconds", "traces", "run_dir", "workers")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A one-node 2-CPU Ray cluster, started as the docs say (``ray start --head``), for
    this module; its address ``HOST:PORT``. This process connects to it by that address
    (the first ``--ray-address`` below), as a command run on a cluster node does."""
    if ray.is_initialized():
        ray.shutdown()
    port = _free_port()
    address = f"127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("ray-head") / "ray-start.log"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    cmd = [str(Path(sys.executable).parent / "ray"), "start", "--head", f"--port={port}",
           "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false",
           f"--object-store-memory={100 * 1024**2}", "--block"]  # fmt: skip
    with open(log, "w") as out:
        head = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        deadline = time.monotonic() + 90
        while "will now block" not in log.read_text():
            assert head.poll() is None, log.read_text()[-2000:]
            assert time.monotonic() < deadline, "ray start --head did not come up in 90 s"
            time.sleep(0.2)
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        head.terminate()  # `ray start --block` stops the node's processes on SIGTERM
        head.wait(timeout=60)
        current = Path(tempfile.gettempdir(), "ray", "ray_current_cluster")
        if current.is_file() and current.read_text().strip().endswith(f":{port}"):
            current.unlink()  # `ray start` left it; `auto` must not find a stopped cluster


def _cli(args):
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res.output


def _same_peg(a, b):
    for pa, pb in ((a, b), (traces_path(a), traces_path(b))):
        da, db = Dataset.load(pa), Dataset.load(pb)
        assert len(da) == 4 and np.ptp(da.X) > 0  # real episodes, not empty arrays
        for name in ("X", "y", "targets", "groups", "lengths"):
            va, vb = getattr(da, name), getattr(db, name)
            assert (va is None) == (vb is None), name
            if va is not None:
                np.testing.assert_array_equal(va, vb, err_msg=name)
        strip = lambda m: {k: v for k, v in m.items() if k not in _RUN_META}  # noqa: E731
        assert strip(da.meta) == strip(db.meta)


@pytest.fixture(scope="module")
def peg(tmp_path_factory):
    """``simulate peg`` of 4 positions with --workers 1: (folder, config, dataset path)."""
    d = tmp_path_factory.mktemp("ray")
    (d / "peg.toml").write_text(PEG_TOML)
    _cli(["simulate", "peg", "--config", d / "peg.toml", "--workers", "1", "--no-progress",
          "--out", d / "pool.h5"])  # fmt: skip
    return d, d / "peg.toml", d / "pool.h5"


def test_simulate_peg_on_ray_writes_the_pool_dataset(cluster, peg):
    d, toml, pool = peg
    first = not ray.is_initialized()  # the module's first Ray run connects here
    out = _cli(["simulate", "peg", "--config", toml, "--ray-address", cluster, "--no-progress",
                "--out", d / "ray.h5"])  # fmt: skip
    assert f"Ray cluster {cluster}" in out
    assert f"in this run, Ray cluster {cluster})" in out and "worker(s)" not in out  # the summary too
    # connected by the address: this process is a driver of that cluster, with its 2 CPUs
    assert ray.is_initialized() and ray.cluster_resources()["CPU"] == 2
    if first:
        assert ray.get_runtime_context().gcs_address.rsplit(":", 1)[1] == cluster.rsplit(":", 1)[1]
    _same_peg(pool, d / "ray.h5")


def _numbers(doc):
    """A result document without timings (wall seconds, cycle latencies), paths and the
    backend's name."""
    if isinstance(doc, dict):
        return {
            k: _numbers(v)
            for k, v in doc.items()
            if k not in ("run_dir", "backend") and "seconds" not in k and "latency" not in k
        }
    if isinstance(doc, list):
        return [_numbers(v) for v in doc]
    return doc


@pytest.fixture(scope="module")
def tuned(cluster, peg, tmp_path_factory):
    from assemblykit.tasks.tune import TuneConfig, run_tune

    d = tmp_path_factory.mktemp("tune")
    cfg = TuneConfig(dataset=str(peg[2]), trials=2, epochs=2, window=5, per_episode=3,
                     sampler="random", device="cpu", out=str(d))  # fmt: skip
    pool = run_tune(cfg, workers=1, progress=False, run_dir=d / "pool")
    on_ray = run_tune(cfg, ray_address=cluster, progress=False, run_dir=d / "ray")
    return pool, on_ray


def test_tune_on_ray_gives_the_pool_trials_best_and_test_score(tuned):
    pool, on_ray = tuned
    assert on_ray["backend"].startswith("optuna+ray") and pool["backend"] == "optuna"
    assert len(pool["trials"]) == 2 and pool["trials"][0]["value"] != pool["trials"][1]["value"]
    assert _numbers(pool) == _numbers(on_ray)


def _rows(run_dir):
    with open(os.path.join(run_dir, "results.csv"), newline="") as f:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(f)]


def test_assemble_peg_on_ray_gives_the_pool_trials(cluster, tuned, tmp_path):
    model = tuned[0]["run_dir"]  # the refitted best model is a predictor directory
    args = ["assemble", "peg", "--model", model, "--trials", "2", "--seed", "3",
            "--strategy", "search-and-hop", "--strategy", "spiral", "--error-mm", "3",
            "--time-limit", "2", "--predictor", "torch", "--no-gif", "--json"]  # fmt: skip
    docs = {}
    for where, extra in (("pool", ["--workers", "1"]), ("ray", ["--ray-address", cluster])):
        out = _cli([*args, *extra, "--out", tmp_path / where])
        docs[where] = json.JSONDecoder().raw_decode(out[out.index("{") :])[0]
    pool, on_ray = (_rows(docs[w]["run_dir"]) for w in ("pool", "ray"))
    assert len(pool) == 4 and {r["strategy"] for r in pool} == {"search-and-hop", "spiral"}
    assert len({r["peak_force"] for r in pool}) >= 3  # distinct trajectories, not one repeated
    assert pool == on_ray
    assert _numbers(docs["pool"]["strategies"]) == _numbers(docs["ray"]["strategies"])


def _square(p):
    return p["x"] ** 2


def test_run_episodes_on_ray_keeps_the_order_of_the_params(cluster):
    def slow_first(p):  # a local function: Ray ships it by value (no import of this file)
        time.sleep(0.3 if p["x"] == 0 else 0.0)
        return p["x"] ** 2

    got = run_episodes(slow_first, [{"x": x} for x in range(7)], ray_address=cluster,
                       progress=False)  # fmt: skip
    assert got == [x**2 for x in range(7)]


def test_missing_ray_and_a_bad_address_are_clear_errors(monkeypatch):
    with pytest.raises(ConfigError, match="address"):
        connect_ray("  ")
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ConfigError, match=r"needs Ray, which is not installed: pip install ray"):
        run_episodes(_square, [{"x": 1}], ray_address="auto", progress=False)
