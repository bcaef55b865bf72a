"""The experiment's fast path of the lock-step loop runs the same logic as the wire path."""

import dataclasses

import numpy as np

from mmt.common.geometry import Arc
from mmt.lab.lockstep import LockstepConfig, simulate
from mmt.master.haptic import MasterConfig


def test_wire_off_gives_the_same_run_bit_for_bit():
    for mode in ("mmt", "direct"):
        cfg = LockstepConfig(arc=Arc.with_top_offset(0.072, 0.003), duration=2.0, seed=5,
                             master=MasterConfig(mode=mode), up="delay 50ms 5ms",
                             down="delay 50ms 5ms")
        on = simulate(cfg)
        off = simulate(dataclasses.replace(cfg, wire=False))
        assert np.array_equal(on.records, off.records, equal_nan=True)
        assert on.counters.rtt == off.counters.rtt
