"""The rest of netem's semantics against theory worked out by hand: distributions (KS against
netem's tables), the loss models, duplicate, corrupt, reorder/gap, rate, slot, ecn, and the
kernel's order of decisions. Tolerances are a few standard errors of each estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from mmt.netem.dist import builtin_table
from mmt.netem.link import NetemLink
from mmt.netem.spec import parse_netem

DT = 1e-3


def _run(text: str, n: int, seed: int = 1, size: int = 0) -> tuple[NetemLink, list, list[bool]]:
    link: NetemLink = NetemLink(parse_netem(text), seed=seed)
    out: list[tuple[float, object]] = []
    accepted = []
    for i in range(n):
        out += link.pop_due_timed(i * DT)
        accepted.append(link.send(i * DT, i, size))
    out += link.pop_due_timed(math.inf)
    return link, out, accepted


def _offsets(text: str, n: int, delay: float, jitter: float) -> np.ndarray:
    _, out, _ = _run(text, n)
    d = np.empty(n)
    for release, i in out:
        d[i] = release - i * DT
    return (d - delay) / jitter


@pytest.mark.parametrize("name", ["normal", "pareto", "paretonormal"])
def test_table_distributions_ks(name: str) -> None:
    off = _offsets(f"delay 100ms 10ms distribution {name}", 20_000, 0.1, 0.01)
    table = np.sort(builtin_table(name).astype(float) / 8192)

    def cdf(x: np.ndarray) -> np.ndarray:
        return np.searchsorted(table, x, side="right") / len(table)

    # Compare on the table's own grid (offsets are table entries up to float rounding).
    result = stats.kstest(np.round(off * 8192) / 8192, cdf)
    assert result.pvalue > 1e-3, result
    assert off.mean() == pytest.approx(table.mean(), abs=4 * table.std() / math.sqrt(len(off)))


def test_uniform_ks() -> None:
    off = _offsets("delay 100ms 10ms", 20_000, 0.1, 0.01)
    assert stats.kstest(off, "uniform", args=(-1, 2)).pvalue > 1e-3


@pytest.mark.parametrize("name", ["uniform", "pareto"])
def test_correlated_delay_keeps_marginal_and_lag1(name: str) -> None:
    dist = "" if name == "uniform" else f" distribution {name}"
    off = _offsets(f"delay 100ms 10ms 70%{dist}", 60_000, 0.1, 0.01)
    lag1 = float(np.corrcoef(off[:-1], off[1:])[0, 1])
    assert lag1 == pytest.approx(0.70, abs=0.03)
    # The marginal: std as the table's; the AR(1) inflates the standard error of the mean
    # by sqrt((1 + rho) / (1 - rho)) = 2.4.
    table = (np.linspace(-1, 1, 4097)[:-1] + 1 / 4096 if name == "uniform"
             else builtin_table(name).astype(float) / 8192)
    assert off.std() == pytest.approx(table.std(), rel=0.05)
    assert off.mean() == pytest.approx(table.mean(), abs=4 * 2.4 * table.std() / math.sqrt(6e4))


def _runs(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_loss_state_two_state_gilbert() -> None:
    # p13 = 5 %, p31 = 40 % (p32 = 0, p23 = 1, p14 = 0 by default): a two-state chain with
    # stationary loss 0.05 / 0.45 and geometric bursts of mean 1 / 0.4.
    _, _, ok = _run("loss state 5% 40%", 200_000)
    lost = ~np.array(ok)
    assert lost.mean() == pytest.approx(0.05 / 0.45, rel=0.04)
    assert _runs(lost).mean() == pytest.approx(2.5, rel=0.04)


def test_loss_state_isolated_losses() -> None:
    # Only p14 = 5 %: state 4 always returns to 1, so every loss is alone; rate 0.05 / 1.05.
    _, _, ok = _run("loss state 0% 100% 0% 100% 5%", 100_000)
    lost = ~np.array(ok)
    assert set(_runs(lost)) == {1}
    assert lost.mean() == pytest.approx(0.05 / 1.05, rel=0.06)


def test_loss_state_defaults_are_bernoulli() -> None:
    _, _, ok = _run("loss state 10%", 100_000)
    lost = (~np.array(ok)).astype(float)
    assert lost.mean() == pytest.approx(0.10, abs=4 * math.sqrt(0.09 / 1e5))
    assert abs(np.corrcoef(lost[:-1], lost[1:])[0, 1]) < 0.015


def test_loss_gemodel() -> None:
    # p = 1 %, r = 10 %: bad state 1/11 of the time; loses 70 % there and 0.1 % when good.
    _, _, ok = _run("loss gemodel 1% 10% 70% 0.1%", 300_000)
    lost = ~np.array(ok)
    bad = 0.01 / 0.11
    assert lost.mean() == pytest.approx(bad * 0.7 + (1 - bad) * 0.001, rel=0.08)


def test_ecn_marks_instead_of_dropping() -> None:
    link, out, ok = _run("loss 10% ecn", 50_000)
    assert all(ok) and len(out) == 50_000
    c = link.counters
    assert c.dropped == 0
    assert c.ecn_marked == pytest.approx(5000, abs=4 * math.sqrt(50_000 * 0.09))


def test_duplicate_rate_and_correlation() -> None:
    link, out, _ = _run("duplicate 10% 50%", 100_000)
    counts = np.bincount([i for _, i in out], minlength=100_000)
    assert set(np.unique(counts)) == {1, 2}
    dup = (counts == 2).astype(float)
    assert dup.mean() == pytest.approx(0.10, abs=0.006)  # SE inflated ~sqrt(3) by the chain
    assert np.corrcoef(dup[:-1], dup[1:])[0, 1] == pytest.approx(0.5, abs=0.02)
    c = link.counters
    assert c.received + c.duplicated == c.released + c.queued + c.dropped


def test_duplicate_then_loss_in_kernel_order() -> None:
    # The original is lost with 50 % (then no copy is made); otherwise the copy goes through
    # the loss again: 0.5 * 1 + 0.5 * (1 + 0.5) = 1.25 packets out per packet in.
    _, out, _ = _run("duplicate 100% loss 50%", 40_000)
    assert len(out) / 40_000 == pytest.approx(1.25, abs=0.01)


def test_corrupt_flips_exactly_one_bit() -> None:
    link: NetemLink = NetemLink(parse_netem("corrupt 20% limit 100000"), seed=3)
    payloads = [bytes([i % 256]) * 16 for i in range(20_000)]
    for i, p in enumerate(payloads):
        link.send(i * DT, p)
    got = link.pop_due(math.inf)
    flips = [bin(int.from_bytes(a, "big") ^ int.from_bytes(b, "big")).count("1")
             for a, b in zip(payloads, got, strict=True)]
    assert set(flips) == {0, 1}
    assert np.mean(flips) == pytest.approx(0.2, abs=4 * math.sqrt(0.16 / 20_000))
    assert link.counters.corrupted == sum(flips)


def test_reorder_gap_pattern() -> None:
    # reorder 100% gap 5: four packets delayed, the fifth sent at once, and again.
    link, out, _ = _run("delay 10ms reorder 100% gap 5", 50)
    immediate = sorted(i for release, i in out if release == i * DT)
    assert immediate == list(range(4, 50, 5))
    assert link.counters.reordered == 10


def test_reorder_rate_without_gap() -> None:
    link, out, _ = _run("delay 10ms reorder 25%", 40_000)
    immediate = sum(1 for release, i in out if release == i * DT)
    assert immediate / 40_000 == pytest.approx(0.25, abs=4 * math.sqrt(0.1875 / 40_000))
    order = [i for _, i in out]
    assert order != sorted(order)


def test_rate_serialises_fifo() -> None:
    # 1000 B every 1 ms into 1 Mbit/s: each takes 8 ms, so releases are 8 ms apart.
    link, out, _ = _run("rate 1mbit", 200, size=1000)
    times = np.array([t for t, _ in out])
    assert [i for _, i in out] == list(range(200))
    assert np.allclose(np.diff(times), 0.008)
    assert times[0] == pytest.approx(0.008)
    assert link.counters.dropped == 0


def test_rate_cells() -> None:
    # 50 B + 20 B overhead = 70 B -> one 100 B cell + 5 B cell overhead = 105 B at 625 B/s.
    link, out, _ = _run("rate 5kbit 20 100 5", 3, size=50)
    times = [t for t, _ in out]
    assert times[0] == pytest.approx(105 / 625)
    assert times[1] - times[0] == pytest.approx(105 / 625)


def test_rate_throughput_with_delay() -> None:
    # 100 B every 1 ms (100 kB/s offered) through 400 kbit/s (50 kB/s): half gets through per
    # unit time; the spacing of releases is the serialisation time 2 ms.
    _, out, _ = _run("delay 20ms rate 400kbit limit 100000", 2000, size=100)
    times = np.array([t for t, _ in out])
    assert np.allclose(np.diff(times), 0.002)
    assert times[0] == pytest.approx(0.022)


def test_slot_batches() -> None:
    # A 10 ms slot that carries at most 3 packets; arrivals every 1 ms from t = 0.
    _, out, _ = _run("slot 10ms packets 3 limit 100000", 100)
    times = np.array([t for t, _ in out])
    values, counts = np.unique(times, return_counts=True)
    assert np.all(counts <= 3) and np.all(counts[:-1] == 3)
    assert np.allclose(np.diff(values), 0.010)
    assert values[0] == pytest.approx(0.010)


def test_slot_random_spacing_within_bounds() -> None:
    _, out, _ = _run("slot 2ms 6ms", 20_000)
    values = np.unique([t for t, _ in out])
    gaps = np.diff(values)
    # Each slot opens 2-6 ms after the instant the queue head appeared (<= the last slot).
    assert gaps.min() >= 0.002 - 1e-9 and gaps.max() <= 0.006 + 1e-3 + 1e-9
    assert len(values) < 20_000 / 2  # packets do travel in batches


def test_set_spec_keeps_the_queue() -> None:
    link: NetemLink = NetemLink(parse_netem("delay 100ms"), seed=0)
    for i in range(10):
        link.send(i * DT, i)
    link.set_spec(parse_netem("delay 5ms"))
    link.send(0.010, "new")
    assert link.pop_due(0.015) == ["new"]
    assert link.pop_due(0.2) == list(range(10))
    assert link.counters.received == 11


def test_set_spec_between_plain_and_impaired_keeps_release_times() -> None:
    # Plain delay queues in a FIFO, anything else in a heap: switching either way must keep
    # every queued packet, its release time and the release order.
    link: NetemLink = NetemLink(parse_netem("delay 50ms"), seed=3)
    sent = {}
    for i in range(20):  # plain: releases at i ms + 50 ms
        link.send(i * DT, ("a", i))
        sent[("a", i)] = i * DT + 0.050
    link.set_spec(parse_netem("delay 20ms 5ms"))  # impaired: jitter
    assert len(link) == 20 and link.next_release() == pytest.approx(0.050)
    for i in range(20, 40):
        link.send(i * DT, ("b", i))
    link.set_spec(parse_netem("delay 30ms"))  # plain again, with jittered packets queued
    for i in range(40, 60):
        link.send(i * DT, ("c", i))
        sent[("c", i)] = i * DT + 0.030
    out = link.pop_due_timed(1.0)
    assert len(out) == 60 and len(link) == 0
    assert {item for _, item in out} == {("a", i) for i in range(20)} | \
        {("b", i) for i in range(20, 40)} | {("c", i) for i in range(40, 60)}
    releases = [r for r, _ in out]
    assert releases == sorted(releases)  # released in release-time order
    for r, item in out:
        if item in sent:  # the plain ones: exactly their own arrival + delay
            assert r == pytest.approx(sent[item], abs=1e-12)
        else:  # jittered: within delay ± jitter of arrival (uniform, the default table)
            assert 0.015 - 1e-9 <= r - item[1] * DT <= 0.025 + 1e-9
    assert link.counters.received == 60 and link.counters.released == 60


def test_everything_is_deterministic() -> None:
    text = ("delay 20ms 5ms 30% distribution paretonormal loss gemodel 2% 20% 50% 1% "
            "duplicate 5% corrupt 5% reorder 10% gap 3 slot 1ms 3ms packets 5 limit 5000")

    def run(seed: int) -> list:
        link: NetemLink = NetemLink(parse_netem(text), seed=seed)
        out = []
        for i in range(5000):
            out += link.pop_due_timed(i * DT)
            link.send(i * DT, bytes([i % 256]) * 8, 8)
        return out + link.pop_due_timed(math.inf)

    assert run(5) == run(5)
    assert run(5) != run(6)
