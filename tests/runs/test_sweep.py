"""Sweeps on Dask: parameters, a 2-worker LocalCluster on loopback against serial runs."""

import operator

import numpy as np
import pytest

import springfem
from springfem.commands.cli import main
from springfem.protocols.bistability import survey
from springfem.runs.store import TIMING_FIELDS, Store
from springfem.runs.sweep import DaskExecutor, apply_params, expand, parse_param
from springfem.scene import SceneError, dumps_toml, load_scene
from springfem.solvers.starts import relaxed_flat

SCENE = {"lattice": {"type": "random", "rows": 8, "cols": 8},
         "energy": {"bending": "paper", "edge_springs": 0.1},
         "output": {"vtu": "relaxed.vtu"}}


@pytest.fixture(scope="module")
def cluster():
    """One 2-worker LocalCluster on 127.0.0.1 for the whole module."""
    with DaskExecutor("local", workers=2) as executor:
        yield executor


def comparable(store):
    return {r["task"]: {k: v for k, v in r.items() if k not in TIMING_FIELDS}
            for r in store.records()}


@pytest.mark.parametrize(("text", "key", "values"), [
    ("lattice.seed=0:5", "lattice.seed", [0, 1, 2, 3, 4]),
    ("lattice.seed=2:9:3", "lattice.seed", [2, 5, 8]),
    ("lattice.size=4,6,8", "lattice.size", [4, 6, 8]),
    ("lattice.size=6", "lattice.size", [6]),
    ("energy.C=1e-3,0.5", "energy.C", [1e-3, 0.5]),
    ("lattice.rotate=true,false", "lattice.rotate", [True, False]),
    ("energy.bending=paper,dihedral", "energy.bending", ["paper", "dihedral"]),
    ("loads.radial.strength=0.1", "loads.radial.strength", [0.1]),
])
def test_parse_param(text, key, values):
    got_key, got = parse_param(text)
    assert (got_key, list(got)) == (key, values)


@pytest.mark.parametrize(("text", "message"), [
    ("lattice.seed", "expected TABLE.KEY=VALUES"),
    ("seed=0:3", "expected TABLE.KEY=VALUES"),
    ("lattis.seed=0:3", "unknown table 'lattis'"),
    ("lattice.seed=3:3", "is empty"),
    ("lattice.seed=0:4:0", "must not be 0"),
    ("lattice.seed=0.5:4", "with integers"),
    ("lattice.size=4,,6", "empty value"),
])
def test_parse_param_rejects(text, message):
    with pytest.raises(SceneError, match=message):
        parse_param(text)


def test_expand_is_the_product_with_the_first_parameter_slowest():
    tasks = expand({"lattice.size": [4, 6, 8], "lattice.seed": list(range(5))})
    assert len(tasks) == 15 and len({tuple(t.values()) for t in tasks}) == 15
    assert [t["lattice.size"] for t in tasks[:6]] == [4] * 5 + [6]
    assert expand({}) == [{}]


def test_size_shorthand_and_swept_values_override_the_scene():
    assert load_scene({"lattice": {"size": 5}})["lattice"]["rows"] == 5
    assert load_scene({"lattice": {"size": 5}})["lattice"]["cols"] == 5
    scene = apply_params(SCENE, {"lattice.size": 4, "start.seed": 2})
    resolved = load_scene(scene)
    assert (resolved["lattice"]["rows"], resolved["lattice"]["cols"]) == (4, 4)
    assert resolved["start"]["seed"] == 2 and SCENE["lattice"]["rows"] == 8  # a copy
    resolved = load_scene(apply_params({"lattice": {"size": 5}}, {"lattice.rows": 3}))
    assert (resolved["lattice"]["rows"], resolved["lattice"]["cols"]) == (3, 5)


def test_executor_map_keeps_input_order(cluster):
    assert cluster.n_workers == 2
    assert list(cluster.map(operator.neg, range(40))) == [-i for i in range(40)]
    assert list(cluster.map(operator.add, [1, 2], [10, 20])) == [11, 22]


@pytest.mark.slow
def test_local_cluster_sweep_equals_the_serial_sweep_record_for_record(cluster, tmp_path,
                                                                       capsys):
    """Through the CLI: a running scheduler by its address (a plain one, as `dask
    scheduler` starts it), then serially."""
    import logging

    from distributed import LocalCluster

    path = tmp_path / "scene.toml"
    path.write_text(dumps_toml(SCENE))
    params = ["--param", "lattice.seed=0:3", "--param", "lattice.size=4,5"]
    users = LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                         dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    address = users.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    try:
        assert main(["sweep", str(path), *params, "--scheduler", address, "--out",
                     str(tmp_path / "dask"), "-q"]) == 0
    finally:
        users.close()
    assert main(["sweep", str(path), *params, "--scheduler", "none", "--out",
                 str(tmp_path / "serial"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "6 tasks: 0 already done, 6 run, 0 failed" in out
    dask, serial = Store.read(tmp_path / "dask"), Store.read(tmp_path / "serial")
    assert len(comparable(dask)) == 6
    assert comparable(dask) == comparable(serial)
    for tid in comparable(serial):  # the VTU files too, byte for byte
        a, b = (s.task_dir(tid) / "relaxed.vtu" for s in (dask, serial))
        assert a.read_bytes() == b.read_bytes()
    hosts = {r["host"] for r in dask.records()}
    assert len(hosts) == 1  # loopback: every worker is this machine
    # A re-run skips everything; a longer range runs only the new tasks.
    assert main(["sweep", str(path), "--param", "lattice.seed=0:4", "--param",
                 "lattice.size=4,5", "--scheduler", "none", "--out",
                 str(tmp_path / "serial"), "-q"]) == 0
    assert "8 tasks: 6 already done, 2 run, 0 failed" in capsys.readouterr().out


def test_local_cluster_speaks_tls_and_serves_no_dashboard(cluster):
    """Another local process cannot use the scheduler without the temporary credentials,
    and there is no dashboard unless asked for."""
    import urllib.error
    import urllib.request

    from distributed import Client

    address = cluster.client.scheduler.address
    assert address.startswith("tls://127.0.0.1:")
    assert cluster.client.submit(sum, [1, 2]).result() == 3  # with the credentials: fine
    plain = address.replace("tls://", "tcp://")
    for target in (address, plain):
        with pytest.raises(Exception):  # noqa: B017 - TypeError (no TLS context), OSError
            Client(target, timeout=2).submit(sum, [1, 2]).result(timeout=5)
    assert cluster.dashboard_link is None
    assert "dashboard" not in cluster.client.scheduler_info()["services"]
    for port in _listening_ports():  # no page of any Dask server answers plain HTTP
        with pytest.raises((urllib.error.URLError, OSError)):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/json/identity.json", timeout=5)


def _listening_ports():
    """TCP ports this process and its children (the local cluster's workers) listen on."""
    import psutil  # a dependency of distributed

    me = psutil.Process()
    return sorted({c.laddr.port for p in [me, *me.children(recursive=True)]
                   for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN})


def _tls_handshake(port, context, wait=0.5):
    """Complete a TLS handshake with 127.0.0.1:port and read from it for ``wait`` seconds;
    OSError if refused."""
    import socket

    with socket.create_connection(("127.0.0.1", port), timeout=60) as raw:
        with context.wrap_socket(raw, server_hostname="127.0.0.1") as tls:
            tls.settimeout(wait)
            try:
                tls.recv(1)  # TLS 1.3: a server refusing the client's certificate says so here
            except TimeoutError:
                pass  # a Dask server waits for the client to speak first
            return tls.version()


def test_every_port_of_a_local_cluster_is_tls_with_its_credentials(cluster):
    """While a task runs, every TCP port the cluster's processes listen on (scheduler,
    nannies, workers: no HTTP server) completes a TLS handshake with the sweep's own
    credentials only."""
    import ssl
    import time

    future = cluster.submit(time.sleep, 1.0)  # during a sweep
    ports = _listening_ports()
    assert len(ports) >= 1 + 2 * 2  # the scheduler, and per worker its nanny and itself
    mine = cluster.cluster.security.get_connection_args("client")["ssl_context"]
    stranger = ssl.create_default_context()
    stranger.check_hostname, stranger.verify_mode = False, ssl.CERT_NONE
    for port in ports:
        assert _tls_handshake(port, mine).startswith("TLS"), port
        with pytest.raises(OSError):  # no client certificate of the sweep: refused
            # a refusal arrives however busy the machine is; only a bug waits out the 60 s
            _tls_handshake(port, stranger, wait=60)
    future.result()


def test_the_scheduler_serves_http_only_for_the_dashboard():
    """``serve_http`` (``--dashboard``) brings the scheduler's HTTP server back; without it
    there is none."""
    import asyncio
    import urllib.request

    from springfem.runs._nodes import Scheduler

    async def start(serve):
        async with Scheduler(serve_http=serve, host="127.0.0.1", port=0,
                             dashboard_address="127.0.0.1:0", dashboard=False) as s:
            if not serve:
                return getattr(s, "http_server", None), s.services
            url = f"http://127.0.0.1:{s.http_server.port}/health"
            return await asyncio.to_thread(lambda: urllib.request.urlopen(url, timeout=5)
                                           .read()), s.services

    assert asyncio.run(start(False)) == (None, {})
    body, services = asyncio.run(start(True))
    assert body == b"ok" and "dashboard" in services


def test_local_workers_ignore_ctrl_c(cluster):
    """The workers' SIGINT disposition is 'ignore' (SigIgn of /proc/PID/status): a Ctrl-C
    on the terminal reaches the sweep's own process only."""
    import os

    pids = cluster.client.run(os.getpid)
    assert len(pids) == 2
    for pid in pids.values():
        status = dict(line.split(":\t", 1) for line in
                      open(f"/proc/{pid}/status").read().splitlines() if ":\t" in line)
        assert int(status["SigIgn"], 16) & (1 << (2 - 1)), pid  # SIGINT is signal 2


def _slow_sweep_scene(tmp_path):
    """A hysteresis scene whose tasks run long enough to be interrupted, and the environment
    of a ``springfem`` subprocess that imports this checkout."""
    import os
    import sys

    path = tmp_path / "slow.toml"
    path.write_text(dumps_toml({"lattice": {"type": "random", "size": 5},
                                "energy": {"bending": "paper"},
                                "protocol": {"type": "hysteresis", "amplitude": 0.5,
                                             "step": 0.25, "cycles": 2}}))
    return path, {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


@pytest.mark.slow
def test_ctrl_c_stops_a_local_sweep_quietly(tmp_path):
    """SIGINT to the whole process group, as a terminal sends it, while the tasks run:
    exit 130, one line on stderr, no worker traceback, no leaked semaphore, no process left."""
    import os
    import signal
    import subprocess
    import sys
    import time

    path, env = _slow_sweep_scene(tmp_path)
    # As from a terminal: SIGINT at its default disposition even where this test itself runs
    # with it ignored (a shell's background job), which Python and its children inherit.
    proc = subprocess.Popen([sys.executable, "-m", "springfem", "sweep", str(path), "--param",
                             "start.seed=0:8", "--workers", "2", "--out", str(tmp_path / "r")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not any((tmp_path / "r").glob("checkpoints/*/step-*.npz")):  # tasks are running
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=300)  # running tasks finish their step first
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert "Traceback" not in err and "leaked" not in err, err
    assert err.strip().splitlines()[-1].startswith("springfem: error: interrupted")
    deadline = time.monotonic() + 300  # the workers end too: a hang guard, not a timing claim
    while True:
        left = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True)
        if not left.stdout.split() or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert left.stdout.split() == []


@pytest.mark.slow
def test_kill_9_of_a_local_sweep_prints_no_leaked_semaphore_warning(tmp_path):
    """SIGKILL to the sweep's own process while its 2 workers run tasks: what is left of the
    cluster (workers, multiprocessing's resource tracker) ends without a word on stderr."""
    import os
    import signal
    import subprocess
    import sys
    import time

    path, env = _slow_sweep_scene(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "springfem", "sweep", str(path), "--param",
                             "start.seed=0:8", "--workers", "2", "--out", str(tmp_path / "r"),
                             "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 120  # a hang guard, not a timing claim
        while not any((tmp_path / "r").glob("checkpoints/*/step-*.npz")):  # tasks are running
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        proc.kill()
        _, err = proc.communicate(timeout=120)  # EOF: every process holding stderr ended
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    assert "leaked" not in err and "Traceback" not in err, err


@pytest.mark.slow
def test_bistability_survey_on_the_cluster_equals_the_serial_survey(cluster):
    lat, model, res = relaxed_flat(springfem.lattices.puckered(5, 5), bending=None)
    serial = survey(model, res.x, trials=5)
    parallel = survey(model, res.x, trials=5, executor=cluster)
    assert serial["n_bistable"] > 0
    for key in ("bistable", "other_energy", "other_position", "displacement",
                "relax_converged", "local_position", "trials_used"):
        np.testing.assert_array_equal(parallel[key], serial[key], err_msg=key)


def test_ensemble_run_accepts_the_dask_executor(cluster):
    """springfem.runs.ensemble.run (the reproduce ensembles) maps through the same executor."""
    from springfem.runs import ensemble
    from springfem.scene import run_scene

    scenes = [load_scene({"lattice": {"type": "random", "size": 4, "seed": s}})
              for s in range(4)]
    serial = ensemble.run(run_scene, scenes, merge=False)
    parallel = ensemble.run(run_scene, scenes, executor=cluster, merge=False)
    assert [r["energy"] for r in parallel] == [r["energy"] for r in serial]
    assert len({r["energy"] for r in serial}) == 4  # four different sheets, in input order
