"""netem-like impairment for Zenoh: the netem-syntax parser, the seeded link, the proxy.

The parser and the link need neither Zenoh nor a clock; :mod:`mmt.netem.proxy` and
:mod:`mmt.netem.cli` (the ``mmt-netem`` program) do.
"""

import mmt.common  # noqa: F401  (first: its guard decides compiled or pure, mmt.common.native)

from .link import LinkCounters, NetemLink
from .spec import NetemError, NetemSpec, parse_netem

__all__ = ["LinkCounters", "NetemError", "NetemLink", "NetemSpec", "parse_netem"]
