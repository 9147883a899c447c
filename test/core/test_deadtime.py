"""Deadtime: exact sample delay line, the relay's time-stamped queue, loss counting."""

from hydro_force_control.deadtime import (clamp_command, delay_samples, DelayLine,
                                          SequenceGaps, TimedDelayQueue)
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


def test_timed_queue_drops_a_value_already_late_on_push():
    # Received 0.30 s ago (it waited in a subscription queue) with a 0.25 s deadtime: it can no
    # longer be released in time, so it is dropped and counted, never queued.
    q = TimedDelayQueue(0.25, late_tolerance=0.002)
    assert q.push(10.0, 0.5, received=9.70) is False
    assert len(q) == 0 and q.dropped_late == 1
    # Within the tolerance it is kept and due at once.
    assert q.push(10.0, 0.6, received=9.749) is True
    assert q.release(10.0) == [0.6] and q.max_delay_error == pytest.approx(0.001)


def test_timed_queue_never_releases_later_than_the_tolerance():
    q = TimedDelayQueue(0.3, late_tolerance=0.002)
    for k in range(5):
        q.push(0.01 * k, float(k) / 10)     # due at 0.30, 0.31, ..., 0.34
    # The release timer fires late, at 0.3325: the four values due by then are 32.5, 22.5, 12.5
    # and 2.5 ms late, all beyond 2 ms: dropped and counted, not released late.
    assert q.release(0.3325) == [] and q.dropped_late == 4
    assert q.release(0.341) == [0.4] and q.max_delay_error == pytest.approx(0.001)
    assert q.released == 1 and q.output == 0.4


def test_timed_queue_checks_each_value_against_a_fresh_clock():
    # A mocked clock: 1.5 ms pass per emit. Five values due together at 1.0 s: the first two
    # are released (0 and 1.5 ms late), the third would be 3 ms late by the time its turn
    # comes and is dropped, and so on; no value is emitted later than the tolerance.
    q = TimedDelayQueue(0.5, late_tolerance=0.002)
    for k in range(5):
        q.push(0.5, float(k) / 10)
    clock = [1.0]
    emitted = []

    def emit(value):
        emitted.append((clock[0], value))
        clock[0] += 0.0015
    released = q.release(1.0, emit=emit, clock=lambda: clock[0])
    assert released == [v for _, v in emitted]
    assert all(t - 1.0 <= 0.002 for t, _ in emitted)
    assert len(released) + q.dropped_late == 5 and q.dropped_late >= 1
    # The delay is read after each emit returned: the true (upper-bound) release time.
    assert q.max_delay_error == pytest.approx(0.0015 * len(released))
    assert q.released_late == sum(1 for t, _ in emitted if t + 0.0015 - 1.0 > 0.002)


def test_timed_queue_counts_a_release_that_returned_late():
    # The check passes (0.5 ms late) but the publish is preempted for 5 ms: released, and the
    # record says so (released_late, max_delay_error), instead of claiming 0.5 ms.
    q = TimedDelayQueue(0.1, late_tolerance=0.002)
    q.push(0.0, 0.2)
    clock = [0.1005]

    def emit(value):
        clock[0] += 0.005
    assert q.release(0.1005, emit=emit, clock=lambda: clock[0]) == [0.2]
    assert q.released_late == 1 and q.max_delay_error == pytest.approx(0.0055)


def test_timed_queue_max_delay_error_is_the_max_over_all_releases():
    q = TimedDelayQueue(0.1)
    q.push(0.0, 0.1)
    q.release(0.105)                      # 5 ms late
    q.push(0.5, 0.2)
    q.release(0.601)                      # 1 ms late: the max stays 5 ms
    q.push(1.0, 0.3)
    q.release(1.103)
    assert q.max_delay_error == pytest.approx(0.005) and q.released == 3


def test_timed_queue_without_tolerance_releases_late_values():
    q = TimedDelayQueue(0.1)              # sim time: the clock advances in steps
    q.push(0.0, 0.7)
    assert q.release(0.5) == [0.7] and q.dropped_late == 0


def test_clamp_command():
    assert clamp_command(5.0) == (1.0, True)
    assert clamp_command(-7.0) == (-1.0, True)
    assert clamp_command(1e308) == (1.0, True)
    assert clamp_command(-1.0) == (-1.0, False)
    assert clamp_command(0.25) == (0.25, False)


def test_sequence_gaps_one_publisher():
    g = SequenceGaps()
    assert [g.observe(s) for s in (1, 2, 3, 7, 8, 10)] == [0, 0, 0, 3, 0, 1]
    assert g.lost == 4


def test_sequence_gaps_first_sample_and_restarted_publisher_are_not_losses():
    g = SequenceGaps()
    assert g.observe(500) == 0            # joined a publisher that had already published
    assert g.observe(501) == 0
    assert g.observe(1) == 0              # a restarted publisher numbers from 1 again
    assert g.observe(2) == 0
    assert g.observe(502) == 0 and g.lost == 0


def test_sequence_gaps_two_interleaved_publishers():
    g = SequenceGaps()
    a, b = iter(range(100, 200)), iter(range(1, 100))
    for _ in range(20):
        g.observe(next(a))
        g.observe(next(b))
    assert g.lost == 0
    for _ in range(5):                    # five of b's samples lost
        next(b)
    g.observe(next(b))
    g.observe(next(a))
    assert g.lost == 5


def test_sequence_gaps_rejects_bad_stream_count():
    with pytest.raises(ValueError, match='max_streams'):
        SequenceGaps(max_streams=0)
