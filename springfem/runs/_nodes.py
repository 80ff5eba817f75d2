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
from distributed.deploy.local import LocalCluster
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


class Cluster(LocalCluster):
    """A :class:`distributed.LocalCluster` of :class:`Nanny` workers and a :class:`Scheduler`.

    ``serve_http`` goes to the scheduler; the other arguments are LocalCluster's.
    """

    def __init__(self, *args, serve_http=False, **kwargs):
        self._serve_http = serve_http
        super().__init__(*args, worker_class=Nanny, **kwargs)

    async def _start(self):
        # LocalCluster names distributed.Scheduler; the spec is read here, when it starts
        self.scheduler_spec = {**self.scheduler_spec, "cls": Scheduler,
                               "options": {**self.scheduler_spec["options"],
                                           "serve_http": self._serve_http}}
        await super()._start()
