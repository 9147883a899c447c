"""
Deadtime between the controller and the valve, as the paper's software deadtime (Sec. 5.2).

Two forms of the same thing:

* :class:`DelayLine`, an exact delay by a whole number of samples, for the offline closed loop
  (``simulation.simulate``), where the controller and the plant share one clock;
* :class:`TimedDelayQueue`, a time-stamped queue for the relay node: each value is released
  ``deadtime`` seconds after it was received, on whatever clock the caller passes in (wall or
  sim time). Release is driven by the caller's timer, not by the next arrival. With a
  ``late_tolerance`` it never releases a value later than ``deadtime + late_tolerance``: a
  value that cannot make it is dropped and counted instead.

Before the first delayed value is due, both output ``initial`` (0.0 by default: valve closed).
:class:`SequenceGaps` counts samples lost before they reached the relay, from the publishers'
sequence numbers, and :func:`clamp_command` bounds a command to the valve's [-1, 1].
"""

from collections import deque
import math


def delay_samples(deadtime, period):
    """
    Return ``deadtime / period`` as an exact whole number of samples.

    Raises ``ValueError`` when the deadtime (s) is negative or not a multiple of the period (s)
    to within 1e-9 of a sample: an offline run delays by whole controller samples only.
    """
    if not (math.isfinite(deadtime) and deadtime >= 0.0):
        raise ValueError(f'deadtime must be finite and >= 0 s, got {deadtime!r}')
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f'period must be finite and > 0 s, got {period!r}')
    ratio = deadtime / period
    n = round(ratio)
    if abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f'deadtime {deadtime!r} s is not a whole number of periods of {period!r} s')
    return int(n)


class DelayLine:
    """Delay a sampled signal by exactly ``n`` samples: ``push(x_k)`` returns ``x_{k-n}``."""

    def __init__(self, n, initial=0.0):
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError(f'n must be a non-negative int, got {n!r}')
        self.n = n
        self.initial = float(initial)
        self._buffer = deque([self.initial] * n)

    def push(self, x):
        """Insert the newest sample and return the one from ``n`` samples ago."""
        if self.n == 0:
            return x
        self._buffer.append(x)
        return self._buffer.popleft()

    def reset(self):
        """Refill the line with ``initial``."""
        self._buffer = deque([self.initial] * self.n)


def clamp_command(value):
    """Return ``value`` clamped to [-1, 1] (a finite number) and whether it had to be clamped."""
    if value > 1.0:
        return 1.0, True
    if value < -1.0:
        return -1.0, True
    return value, False


class TimedDelayQueue:
    """
    Release each value ``deadtime`` seconds after it was received (times in seconds).

    * ``push(now, value, received)``: ``received`` is when the value arrived (defaults to
      ``now``; the relay passes the transport's reception time, earlier than ``now`` when the
      value waited in a subscription queue); it is due at ``received + deadtime``.
    * Never late: with a finite ``late_tolerance`` a value that would be released more than that
      after its due time (already on push, or because the caller's timer fired late) is dropped
      and counted in ``dropped_late``, never released late. The dropped values are the oldest
      ones (those that waited longest): the newer ones can still make their due time, and a
      held valve command is better replaced by a newer one than by a stale one. ``inf`` (the
      default; sim time, where the clock advances in steps) releases late values.
    * A deadtime change applies to values pushed after it (release times are fixed on push).
      After a decrease, a newer value falls due before older ones still waiting: those are
      dropped as superseded when it is pushed (counted in ``superseded``), so a stale command is
      never applied after a newer one and the due times in the queue never decrease (release
      and arming look at the head only).
    * The queue is bounded (``max_length``); overflowing drops the oldest value and counts it
      (``dropped``), for the same reason as above.
    * Time running backwards (a sim-time reset, a bag restarting) clears the queue and the held
      output, since the queued release times refer to a timeline that no longer exists.

    ``released`` counts the values released, ``max_delay_error`` is the largest (release time -
    due time) over every value released since construction, ``last_delay`` the delay of the
    last one (release time - received); see :meth:`release` for ``released_late``.
    """

    def __init__(self, deadtime, max_length=10000, initial=0.0, late_tolerance=math.inf):
        self.set_deadtime(deadtime)
        if not isinstance(max_length, int) or max_length < 1:
            raise ValueError(f'max_length must be a positive int, got {max_length!r}')
        if not late_tolerance >= 0.0:
            raise ValueError(f'late_tolerance must be >= 0 s, got {late_tolerance!r}')
        self.initial = float(initial)
        self.late_tolerance = float(late_tolerance)
        self._queue = deque()
        self._max_length = max_length
        self._last_time = -math.inf
        self.output = self.initial
        self.dropped = 0
        self.dropped_late = 0
        self.released_late = 0
        self.superseded = 0
        self.released = 0
        self.last_delay = math.nan
        self.max_delay_error = 0.0

    @property
    def deadtime(self):
        """Return the delay (s) applied to values pushed from now on."""
        return self._deadtime

    def set_deadtime(self, deadtime):
        """Change the deadtime (s) for values pushed after this call."""
        if not (math.isfinite(deadtime) and deadtime >= 0.0):
            raise ValueError(f'deadtime must be finite and >= 0 s, got {deadtime!r}')
        self._deadtime = float(deadtime)

    def __len__(self):
        """Return the number of values waiting."""
        return len(self._queue)

    def next_due(self):
        """Return the due time (s) of the oldest value waiting, or None when empty."""
        return self._queue[0][0] if self._queue else None

    def _observe(self, now):
        if now < self._last_time:
            self.clear()
        self._last_time = now

    def push(self, now, value, received=None):
        """
        Queue ``value`` received at ``received`` (default ``now``); return True if due at once.

        A value already later than ``late_tolerance`` past its due time is dropped (counted in
        ``dropped_late``) and False is returned.
        """
        self._observe(now)
        received = now if received is None else min(received, now)
        due = received + self._deadtime
        if now - due > self.late_tolerance:
            self.dropped_late += 1
            return False
        queue = self._queue
        while queue and queue[-1][0] > due:
            queue.pop()
            self.superseded += 1
        if len(queue) >= self._max_length:
            queue.popleft()
            self.dropped += 1
        queue.append((due, received, value))
        return due <= now

    def release(self, now, emit=None, clock=None):
        """
        Return the values due at ``now`` (oldest first) and hold the newest as ``output``.

        Values more than ``late_tolerance`` past their due time are dropped, not returned. With
        ``emit``, each value is passed to ``emit(value)`` as it is released. With ``clock`` (a
        callable returning the time on the same clock as ``now``) the lateness is checked
        against a fresh reading taken just before each value is emitted (values falling due
        meanwhile are released too), and the delay recorded (``last_delay``,
        ``max_delay_error``) is read just after ``emit`` returns: an upper bound of the true
        release time, so a caller preempted inside ``emit`` shows in ``max_delay_error`` and in
        ``released_late`` (released in time by the check, but ``emit`` returned past the
        tolerance), not nowhere.
        """
        self._observe(now)
        queue = self._queue
        due = []
        tolerance = self.late_tolerance
        t = now
        while queue and queue[0][0] <= t:
            due_time, received, value = queue.popleft()
            if clock is not None:
                t = max(t, clock())
            if t - due_time > tolerance:
                self.dropped_late += 1
                continue
            due.append(value)
            if emit is not None:
                emit(value)
                if clock is not None:
                    t = max(t, clock())
            error = t - due_time
            if error > tolerance:
                self.released_late += 1
            self.last_delay = t - received
            if error > self.max_delay_error:
                self.max_delay_error = error
        if due:
            self.output = due[-1]
            self.released += len(due)
        return due

    def clear(self):
        """Drop every queued value and return the output to ``initial``."""
        self._queue.clear()
        self.output = self.initial
        self._last_time = -math.inf


class SequenceGaps:
    """
    Count samples lost before receipt from the publishers' sequence numbers (1, 2, 3, ...).

    DDS numbers each writer's samples; a reader whose history overflowed (KEEP_LAST) never sees
    the overwritten ones, and the next sample it takes shows the gap. The sample does not say
    which writer sent it, so each number is matched to the stream whose last number is the
    largest one below it (a new stream when there is none: a new or restarted publisher).
    With one publisher this is exact; with several publishers whose numbers interleave closely a
    loss can be attributed to the wrong stream, but the total stays right in the usual cases.
    At most ``max_streams`` streams are remembered (the least recently matched is forgotten).
    """

    def __init__(self, max_streams=8):
        if not isinstance(max_streams, int) or max_streams < 1:
            raise ValueError(f'max_streams must be a positive int, got {max_streams!r}')
        self.max_streams = max_streams
        self._last = []        # last sequence number per stream, most recently matched last
        self.lost = 0

    def observe(self, sequence):
        """Account for a sample numbered ``sequence``; return how many it shows were lost."""
        last = self._last
        if last and sequence == last[-1] + 1:      # the common case: the same stream, no gap
            last[-1] = sequence
            return 0
        best = -1
        for i, s in enumerate(last):
            if s < sequence and (best < 0 or s > last[best]):
                best = i
        if best < 0:
            if len(last) >= self.max_streams:
                last.pop(0)
            last.append(sequence)
            return 0
        gap = sequence - last[best] - 1
        last.pop(best)
        last.append(sequence)
        self.lost += gap
        return gap
