"""
Fail-closed supervision of the force controller, free of ROS so it tests in microseconds.

The controller node feeds the :class:`Supervisor` with the (node-clock) receive times of its
sensor streams and asks it once per cycle whether it may run the control law. It may only when
it is armed and every stream is fresh (received within ``sensor_timeout``); otherwise the valve
command is 0.0. A transition to active asks for a proxy reset, so control resumes bumplessly
from a standing proxy rather than from a velocity integrated on stale data.
"""

import math
from typing import NamedTuple

SENSOR_STREAMS = ('head_pressure', 'rod_pressure', 'joint_states')


class Decision(NamedTuple):
    """
    The outcome of one supervision cycle.

    ``active``: run the control law (else command 0.0); ``reset``: reset the proxy first;
    ``stale``: the streams that are absent or older than the timeout; ``reason``: why inactive.
    """

    active: bool
    reset: bool
    stale: tuple
    reason: str


class Supervisor:
    """
    Arm/disarm state and sensor freshness; decides when the control law may run.

    Times are seconds on one clock (the node clock). A clock that runs backwards (sim time
    restarted) makes every stream absent until it is received again.
    """

    def __init__(self, sensor_timeout, armed=True, streams=SENSOR_STREAMS, start_time=-math.inf):
        self.set_timeout(sensor_timeout)
        self.streams = tuple(streams)
        self.start_time = start_time
        self._armed = bool(armed)
        self._received = {}
        self._active = False
        self._last_now = -math.inf
        self.stale_events = 0
        #: A reason from outside the sensors to keep the valve closed ('' for none), e.g.
        #: another node commanding the same valve. Clearing it resets the proxy.
        self.interlock = ''

    def set_timeout(self, sensor_timeout):
        """Set the freshness limit (s, > 0)."""
        if not (math.isfinite(sensor_timeout) and sensor_timeout > 0.0):
            raise ValueError(f'sensor_timeout must be finite and > 0 s, got {sensor_timeout!r}')
        self.sensor_timeout = float(sensor_timeout)

    @property
    def armed(self):
        """Return True when armed."""
        return self._armed

    @property
    def active(self):
        """Return the last decision's ``active``."""
        return self._active

    def arm(self, armed=True):
        """Set the armed state; arming resets the proxy on the next active cycle."""
        self._armed = bool(armed)
        if not self._armed:
            self._active = False

    def received(self, stream, now):
        """Record that ``stream`` delivered a valid message at ``now`` (s)."""
        if stream not in self.streams:
            raise ValueError(f'unknown stream {stream!r}; expected one of {self.streams}')
        self._received[stream] = now

    def forget(self):
        """Mark every stream absent."""
        self._received.clear()

    def ages(self, now):
        """Return ``{stream: age in s}`` (inf when absent)."""
        return {s: (now - self._received[s]) if s in self._received else math.inf
                for s in self.streams}

    def is_stale(self, stream, now):
        """Return True when ``stream`` is absent or older than ``sensor_timeout`` at ``now``."""
        t = self._received.get(stream)
        return t is None or not now - t <= self.sensor_timeout

    def stale(self, now):
        """Return the streams absent or older than ``sensor_timeout`` at ``now``."""
        # Called every cycle: no intermediate dict.
        return tuple(s for s in self.streams if self.is_stale(s, now))

    def decide(self, now, hold=''):
        """
        Return the :class:`Decision` for a cycle at ``now`` (s).

        ``hold``: a reason of the caller's to keep the valve closed this cycle ('' for none),
        e.g. no target received yet; clearing it resets the proxy like any other reason.
        """
        if now < self._last_now:
            self.forget()
        self._last_now = now
        stale = self.stale(now)
        if not self._armed:
            reason = 'disarmed'
        elif self.interlock:
            reason = self.interlock
        elif stale:
            reason = 'stale or absent sensor data: ' + ', '.join(stale)
        elif now < self.start_time:
            reason = f'waiting for start_time {self.start_time:g} s'
        elif hold:
            reason = hold
        else:
            reason = ''
        active = not reason
        if stale and self._active:
            self.stale_events += 1
        reset = active and not self._active
        self._active = active
        return Decision(active, reset, stale, reason)


def clamp(value, limits):
    """Return ``(value clamped to [lo, hi], True if it was outside)``."""
    lo, hi = limits
    if value < lo:
        return lo, True
    if value > hi:
        return hi, True
    return value, False


class Throttle:
    """Let an event through at most once per ``interval`` seconds (for warnings)."""

    def __init__(self, interval):
        self.interval = float(interval)
        self._last = {}
        self.suppressed = 0

    def ready(self, key, now):
        """Return True (and remember ``now``) if ``key`` was not let through in ``interval``."""
        last = self._last.get(key)
        if last is not None and now - last < self.interval and now >= last:
            self.suppressed += 1
            return False
        self._last[key] = now
        return True
