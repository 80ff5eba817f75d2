"""The machine a measurement ran on, in one line for generated reports."""

from __future__ import annotations

import os
import platform

__all__ = ["describe"]


def describe():
    """Host name, CPU count, platform and load average, e.g. for a benchmark's header.

    Returns
    -------
    str
        ``"NAME (2 CPUs, Linux-...), load average 1.0, 0.8, 0.5"``: the 1-, 5- and 15-minute
        load averages at the time of the call (timings taken under load are pessimistic).
    """
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (f"{platform.node() or 'unknown host'} ({os.cpu_count()} CPUs, "
            f"{platform.platform()}), load average {load}")
