"""Running the pieces together: lock-step simulation, the demo launcher, run reports."""

import mmt.common  # noqa: F401  (first: its guard decides compiled or pure, mmt.common.native)
