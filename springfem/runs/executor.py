"""A ``concurrent.futures`` executor on a Dask scheduler: a local cluster or a running one.

:class:`DaskExecutor` is a :class:`concurrent.futures.Executor` on a Dask scheduler: a
local cluster (``"local"``: one single-threaded worker process per core, on loopback) or
an existing scheduler's address. Anything that takes a ``concurrent.futures``-style
executor (``map(fn, iterable)``, results in input order) runs on it: the tasks of a sweep
(:mod:`springfem.runs.sweep`), the bistability survey
(:func:`springfem.protocols.bistability.survey`) and the ``reproduce`` ensembles.
"""

from __future__ import annotations

import concurrent.futures
import importlib.util
import logging
import os
import signal
import sys
import threading
import warnings

from springfem.errors import SchedulerError

__all__ = ["DaskExecutor", "CONNECT_TIMEOUT"]

CONNECT_TIMEOUT = 5.0
"""Seconds to wait for a scheduler before giving up (``--timeout``)."""


class DaskExecutor(concurrent.futures.Executor):
    """A ``concurrent.futures`` executor whose tasks run on a Dask scheduler.

    Parameters
    ----------
    scheduler : str
        ``"local"``: start a :class:`distributed.LocalCluster` on 127.0.0.1 with ``workers``
        single-threaded worker processes (default: one per core); otherwise the address
        of a running scheduler (``tcp://host:8786``, or ``host:port``).
    workers : int, optional
        Worker processes of a local cluster (ignored for an address).
    timeout : float
        Seconds to wait for the scheduler (:data:`CONNECT_TIMEOUT`).
    dashboard : bool
        Serve the Dask dashboard of a local cluster (on a free loopback port, printed on
        stderr; needs bokeh). Off by default.

    Raises
    ------
    SchedulerError
        If the scheduler cannot be reached within ``timeout`` or the local cluster does not
        start.

    Notes
    -----
    :meth:`map` submits everything at once and yields the results in input order, like
    :meth:`concurrent.futures.Executor.map`; a task's exception is raised when its result
    is reached. Functions and arguments travel by (cloud)pickle, so they must be
    importable or picklable. Use the executor as a context manager, or call
    :meth:`shutdown`, to stop a local cluster.

    A local cluster talks TLS with temporary credentials
    (:meth:`distributed.security.Security.temporary`: a fresh key and certificate held in
    memory by this process and handed to its workers), so no other local process can
    connect to its scheduler and run code in the workers. Without the dashboard no process
    of the cluster serves HTTP (:mod:`springfem.runs._nodes`): every port it listens on is
    TLS with those credentials. The dashboard is plain HTTP on a loopback port: every local
    user and process can read it (tasks, worker logs, call stacks). Its worker processes ignore
    SIGINT: Ctrl-C reaches this process only, which then stops the cluster in order (no
    tracebacks from the workers, no leaked semaphores).
    """

    def __init__(self, scheduler="local", *, workers=None, timeout=CONNECT_TIMEOUT,
                 dashboard=False):
        from distributed import Client

        self.cluster = None
        self.scheduler = scheduler
        if scheduler == "local":
            n = (os.cpu_count() or 1) if workers is None else int(workers)
            try:
                self.cluster = _local_cluster(n, dashboard)
                self.client = Client(self.cluster, timeout=timeout)
            except Exception as err:
                self.shutdown()
                raise SchedulerError("--scheduler local", f"the local Dask cluster did not "
                                     f"start: {type(err).__name__}: {err}") from None
        else:
            address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
            try:
                self.client = Client(address, timeout=timeout)
            except Exception as err:  # OSError, TimeoutError, ValueError for a bad address
                why = f"{type(err).__name__}: {err}"
                raise SchedulerError(f"--scheduler {scheduler}", f"cannot reach the Dask "
                                     f"scheduler within {timeout:g} s ({why})") from None

    @property
    def dashboard_link(self):
        """The dashboard's address, or None when it is not served."""
        if self.cluster is None or not self.dashboard:
            return None
        return self.cluster.dashboard_link

    @property
    def dashboard(self):
        """True when a local cluster serves the dashboard."""
        return bool(getattr(self.cluster, "_springfem_dashboard", False))

    @property
    def n_workers(self):
        """Number of workers the scheduler knows now."""
        return len(self.client.scheduler_info().get("workers", {}))

    def submit(self, fn, /, *args, **kwargs):
        """Run ``fn(*args, **kwargs)`` on a worker; a future with ``result()``."""
        return self.client.submit(fn, *args, pure=False, **kwargs)

    def map(self, fn, *iterables, timeout=None, chunksize=1):
        """``fn`` over the iterables on the workers; an iterator of results in input order."""
        args = [list(it) for it in iterables]
        futures = self.client.map(fn, *args, pure=False) if args and args[0] else []

        def results():
            try:
                for future in futures:
                    yield future.result(timeout=timeout)
            finally:
                for future in futures:
                    future.release()
        return results()

    def as_completed(self, futures):
        """The futures in the order they finish."""
        from distributed import as_completed

        return as_completed(futures)

    def shutdown(self, wait=True, *, cancel_futures=False):
        """Close the client and stop a local cluster (a Ctrl-C meanwhile waits for it)."""
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            client = getattr(self, "client", None)
            if client is not None:
                client.close()
                self.client = None
            if self.cluster is not None:
                self.cluster.close()
                self.cluster = None
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: The ``-W`` option that multiprocessing passes to the processes it starts (its resource
#: tracker, the workers): the tracker's warnings about semaphores it cleans up itself.
_TRACKER_QUIET = "ignore:resource_tracker:UserWarning:multiprocessing.resource_tracker"


def _quiet_resource_tracker():
    """Start multiprocessing's resource tracker without its warnings about leaked semaphores.

    After a ``kill -9`` of this process, the tracker (a process of its own) removes the
    semaphores the cluster's worker processes were started with, and warns about each kind
    on the terminal: nothing leaks, but the warning says otherwise. The tracker takes its
    warning filters from ``sys.warnoptions`` when it starts, so the filter goes there first
    (a tracker already running keeps its own).
    """
    from multiprocessing import resource_tracker

    if _TRACKER_QUIET not in sys.warnoptions:
        sys.warnoptions.append(_TRACKER_QUIET)
    resource_tracker.ensure_running()


def _local_cluster(n, dashboard):
    """A TLS LocalCluster of ``n`` single-threaded worker processes on loopback.

    SIGINT is ignored while the cluster starts: the worker processes inherit that (a
    signal mask would not survive their exec), so a Ctrl-C later reaches this process only,
    which stops the cluster in order. A Ctrl-C while the cluster starts is lost.
    """
    from distributed.security import Security

    from springfem.runs._nodes import Cluster

    have_bokeh = importlib.util.find_spec("bokeh") is not None
    if dashboard and not have_bokeh:
        warnings.warn("the Dask dashboard needs bokeh (pip install bokeh): running without it",
                      RuntimeWarning, stacklevel=3)
    serve = bool(dashboard and have_bokeh)
    # without the dashboard no process of the cluster serves HTTP (springfem.runs._nodes);
    # with it the scheduler does, on a free loopback port (never another cluster's 8787)
    # silence_logs: on a loaded machine a worker can outlive the scheduler by a heartbeat
    # while the cluster stops, and distributed logs that as an ERROR with a traceback; task
    # failures reach the caller through their futures, not the logs
    options = dict(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address="127.0.0.1:0", security=Security.temporary(),
                   scheduler_kwargs={"dashboard": serve}, serve_http=serve,
                   silence_logs=logging.CRITICAL)
    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        _quiet_resource_tracker()  # SIGINT ignored: the tracker inherits that too
        cluster = Cluster(**options)
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, old)
    cluster._springfem_dashboard = serve
    return cluster
