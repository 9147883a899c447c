"""
Deadtime between the controller and the valve, as the paper's software deadtime (Sec. 5.2).

Two forms of the same thing:

* :class:`DelayLine`, an exact delay by a whole number of samples, for the offline closed loop
  (``simulation.simulate``), where the controller and the plant share one clock;
* :class:`TimedDelayQueue`, a time-stamped queue for the relay node: each value is released
  ``deadtime`` seconds after it was received, on whatever clock the caller passes in (wall or
  sim time). Release is driven by the caller's timer, not by the next arrival.

Before the first delayed value is due, both output ``initial`` (0.0 by default: valve closed).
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


class TimedDelayQueue:
    """
    Release each value ``deadtime`` seconds after it was pushed (times in seconds).

    * A deadtime change applies to values pushed after it (release times are fixed on push).
      After a decrease, a newer value can fall due before older ones: it is released and the
      older ones still waiting are dropped as superseded (counted in ``superseded``), so a stale
      command is never applied after a newer one.
    * The queue is bounded (``max_length``); overflowing drops the oldest value and counts it.
    * Time running backwards (a sim-time reset, a bag restarting) clears the queue and the held
      output, since the queued release times refer to a timeline that no longer exists.
    """

    def __init__(self, deadtime, max_length=10000, initial=0.0):
        self.set_deadtime(deadtime)
        if not isinstance(max_length, int) or max_length < 1:
            raise ValueError(f'max_length must be a positive int, got {max_length!r}')
        self.initial = float(initial)
        self._queue = deque()
        self._max_length = max_length
        self._last_time = -math.inf
        self.output = self.initial
        self.dropped = 0
        self.superseded = 0
        self.last_delay = math.nan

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

    def _observe(self, now):
        if now < self._last_time:
            self.clear()
        self._last_time = now

    def push(self, now, value):
        """Queue ``value`` received at time ``now``; return True if it is due at once."""
        self._observe(now)
        if len(self._queue) >= self._max_length:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append((now + self._deadtime, now, value))
        return self._deadtime == 0.0

    def release(self, now):
        """Return the values due at ``now`` (oldest first) and hold the newest as ``output``."""
        self._observe(now)
        queue = self._queue
        newest_due = -1
        for i, item in enumerate(queue):
            if item[0] <= now:
                newest_due = i
        due = []
        for _ in range(newest_due + 1):
            release_time, received, value = queue.popleft()
            if release_time <= now:
                due.append(value)
                self.last_delay = now - received
            else:
                self.superseded += 1
        if due:
            self.output = due[-1]
        return due

    def clear(self):
        """Drop every queued value and return the output to ``initial``."""
        self._queue.clear()
        self.output = self.initial
        self._last_time = -math.inf
