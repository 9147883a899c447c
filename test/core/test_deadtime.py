"""Deadtime: exact sample delay line and the relay's time-stamped queue."""

from hydro_force_control.deadtime import delay_samples, DelayLine, TimedDelayQueue
import pytest


@pytest.mark.parametrize('deadtime, period, n', [
    (0.0, 0.01, 0), (0.03, 0.01, 3), (0.3, 0.01, 30), (0.6, 0.01, 60), (1.2, 0.01, 120),
    (0.07, 0.01, 7)])
def test_delay_samples_exact_multiples(deadtime, period, n):
    assert delay_samples(deadtime, period) == n


@pytest.mark.parametrize('deadtime', [0.015, -0.01, float('nan')])
def test_delay_samples_rejects_non_multiples_and_bad_values(deadtime):
    with pytest.raises(ValueError, match='deadtime'):
        delay_samples(deadtime, 0.01)


def test_delay_line_delays_by_n_samples_and_starts_at_initial():
    line = DelayLine(3)
    out = [line.push(float(k)) for k in range(1, 8)]
    assert out == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    assert DelayLine(0).push(5.0) == 5.0
    line.reset()
    assert line.push(9.0) == 0.0


def test_delay_line_rejects_bad_length():
    with pytest.raises(ValueError, match='n must'):
        DelayLine(-1)
    with pytest.raises(ValueError, match='n must'):
        DelayLine(2.5)


def test_timed_queue_releases_after_deadtime():
    q = TimedDelayQueue(0.3)
    q.push(0.0, 0.1)
    q.push(0.01, 0.2)
    assert q.release(0.29) == [] and q.output == 0.0
    assert q.release(0.30) == [0.1] and q.output == 0.1
    assert q.last_delay == pytest.approx(0.30)
    assert q.release(0.35) == [0.2] and len(q) == 0


def test_timed_queue_deadtime_change_applies_to_later_values():
    q = TimedDelayQueue(0.5)
    q.push(0.0, 1.0)
    q.set_deadtime(0.1)
    q.push(0.05, 2.0)
    # The second value was pushed after the change: it is due first, at 0.15 s, and the
    # older value still waiting is superseded rather than applied after it.
    assert q.release(0.14) == [] and q.output == 0.0
    assert q.release(0.16) == [2.0] and q.output == 2.0
    assert q.superseded == 1 and len(q) == 0
    assert q.release(0.5) == [] and q.output == 2.0


def test_timed_queue_zero_deadtime_is_due_at_once():
    q = TimedDelayQueue(0.0)
    assert q.push(1.0, 0.4) is True
    assert q.release(1.0) == [0.4]


def test_timed_queue_is_bounded_and_counts_drops():
    q = TimedDelayQueue(10.0, max_length=5)
    for k in range(8):
        q.push(0.001 * k, float(k))
    assert len(q) == 5 and q.dropped == 3
    assert q.release(20.0) == [3.0, 4.0, 5.0, 6.0, 7.0]


def test_timed_queue_clears_when_time_jumps_back():
    q = TimedDelayQueue(0.2)
    q.push(5.0, 0.7)
    assert q.release(5.2) == [0.7] and q.output == 0.7
    q.push(5.25, 0.8)
    assert q.release(1.0) == [] and len(q) == 0 and q.output == 0.0
