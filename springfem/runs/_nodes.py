"""The Dask servers of a local cluster, without HTTP unless the dashboard is asked for.

A Dask scheduler and every worker start a plain-HTTP server next to their TLS listener, with
pages for anyone who can connect (``/info/call-stacks/<worker>``, ``/info/main/logs.html``,
``/json/identity.json``, ``/eventstream``, ``/metrics``, ``/health``). The classes here start
none: :class:`Scheduler` serves HTTP only with ``serve_http=True`` (the dashboard), and the
workers that :class:`Nanny` starts (:class:`Worker`) never do. Every port a local cluster
listens on is then its TLS listener, closed to any process without the cluster's
credentials.

This module imports ``distributed``; :mod:`springfem.runs.executor` imports it only when it
starts a local cluster. The worker processes import it by name (their class travels by
pickle).
"""

from __future__ import annotations

import distributed
from distributed import LocalCluster, SpecCluster
from distributed.http.routing import RoutingApplication

__all__ = ["Scheduler", "Worker", "Nanny", "Cluster"]


def _no_http(node):
    """What :meth:`distributed.node.ServerNode.start_http_server` sets up, without a server."""
    node.http_application = RoutingApplication([])


class Scheduler(distributed.Scheduler):
    """A scheduler that serves HTTP (routes and dashboard) only when ``serve_http`` is True."""

    def __init__(self, *args, serve_http=False, **kwargs):
        self._serve_http = serve_http
        super().__init__(*args, **kwargs)

    def start_http_server(self, *args, **kwargs):
        """Start the HTTP server when ``serve_http``, else set up its routes only."""
        if self._serve_http:
            return super().start_http_server(*args, **kwargs)
        return _no_http(self)


class Worker(distributed.Worker):
    """A worker without an HTTP server."""

    def start_http_server(self, *args, **kwargs):
        """Set up the HTTP routes only: no server."""
        return _no_http(self)


class Nanny(distributed.Nanny):
    """A nanny whose worker process runs :class:`Worker`."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("worker_class", Worker)
        super().__init__(*args, **kwargs)


class _SchedulerSpec(SpecCluster):
    """A SpecCluster whose scheduler is :class:`Scheduler`, serving HTTP as asked.

    :class:`distributed.LocalCluster` builds a scheduler spec naming
    :class:`distributed.Scheduler` and hands it to SpecCluster's public constructor, which
    this one sits before in :class:`Cluster`'s method resolution order.
    """

    #: Whether the scheduler serves HTTP (set by :class:`Cluster` before it starts).
    _serve_http = False

    def __init__(self, *args, scheduler=None, **kwargs):
        scheduler = dict(scheduler or {})
        scheduler["cls"] = Scheduler
        scheduler["options"] = {**scheduler.get("options", {}),
                                "serve_http": self._serve_http}
        super().__init__(*args, scheduler=scheduler, **kwargs)


class Cluster(LocalCluster, _SchedulerSpec):
    """A :class:`distributed.LocalCluster` of :class:`Nanny` workers and a :class:`Scheduler`.

    ``serve_http`` goes to the scheduler; the other arguments are LocalCluster's.
    """

    def __init__(self, *args, serve_http=False, **kwargs):
        self._serve_http = serve_http
        super().__init__(*args, worker_class=Nanny, **kwargs)
