"""
The identification run as a control algorithm: ``'identify'`` in the registry.

A short, guarded excitation that ``identify`` (``identification.py``) fits the actuator model
to. It runs on the controller node like any algorithm (a rig has no ``simulate()``), so the
same run works in ``simulate()``, ``bringup`` (real time or lockstep), ``ros2 launch`` on a rig
and bag replay. Time is the count of control periods since activation (``reset``).

Every motion is a **move and wait**: an open-loop opening held for a planned time, then the
valve closed until the rod has moved and stood still for ``still_time`` (at most
``max_wait``). So each move starts from rest and its whole response is seen, whatever the
deadtime, and nothing the run does depends on knowing the deadtime beforehand. Phases:

1. ``settle`` (``settle_time``): valve closed; the start position ``p_s`` and the force at
   rest are the references of the guards.
2. ``pulses``: for each of ``amplitude_count`` openings ``a`` from ``amplitude_min`` to
   ``amplitude_max`` (geometric), a retraction ``u = -a``; then the extensions ``u = +a``
   back. A pulse lasts at most ``pulse_time`` and, by the controller's (data-sheet) valve
   model, travels at most ``pulse_travel``; the extensions are planned from the measured
   retractions to come back 85 % of the way, so the rod stays behind the start position.
   Guards end a pulse at once: retracting beyond ``p_s - travel``, extending beyond
   ``p_s - approach_margin``. The measured speeds of the pulses plan every later move.
3. ``return``: up to three moves to ``p_s - approach_margin``.
4. ``approach``: a small constant opening, scaled from the slowest measured pulse to move at
   about ``approach_speed`` (raised by half whenever the rod stands still for ``max_wait``, up
   to four times the planned opening; a rod still standing then stops the run), until the
   force rises ``contact_force`` above the free-space force; then the valve closes.
   Beyond ``p_s + approach_travel`` without contact the run stops.
5. ``steps``: press moves in contact to ``force_low``, ``force_high`` and their mean (within
   ``force_tolerance``, at most five moves each), each planned from the stiffness of the
   static points so far (``stiffness_max`` before two of them) and slow enough that the
   commands in flight during the measured deadtime add at most a quarter of the step.
6. ``release``: one move back out of contact by ``approach_margin``; then ``done`` (valve
   closed).

A force beyond ``force_guard`` (default 90 % of the head relief force) at any time stops the
run with the valve closed (phase ``stopped``). The openings are small (``|u| <=
amplitude_max``) and the moves short, so the run stays clear of the reliefs and, within
``travel``, of the end stops. With the options of ``config/scenarios/identify.yaml`` it lasts
about ``11 + 38 T_d`` s for a total deadtime ``T_d`` (22 s at 0.3 s, 38 s at 0.7 s: 17-38 s
over the random plants of docs/identify.md). Plain Python, no ROS import.
"""

from collections import deque
import math

from hydro_force_control.controller import (BRANCH_OFF, ControllerParams, ControllerState,
                                            INITIAL_STATE)
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.spec import check_finite

#: Phases in order (the ``phase`` attribute); ``stopped`` only after a guard.
PHASES = ('settle', 'pulses', 'return', 'approach', 'steps', 'release', 'done', 'stopped')

#: Options: name -> (unit, description); the defaults are those of the constructor.
OPTIONS = {
    'amplitude_min': ('1', 'Smallest open-loop pulse opening |u|'),
    'amplitude_max': ('1', 'Largest open-loop pulse opening |u|'),
    'amplitude_count': ('1', 'Number of pulse openings (geometric from min to max, integer)'),
    'pulse_time': ('s', 'Longest pulse'),
    'pulse_travel': ('m', "Longest travel of one pulse by the controller's valve model"),
    'travel': ('m', 'Free stroke behind the start position the pulses may use'),
    'settle_time': ('s', 'Valve closed at the start (the references of the guards)'),
    'still_time': ('s', 'The rod stands still when it moves less than still_speed over this'),
    'still_speed': ('m/s', 'Speed below which the rod counts as standing still'),
    'max_wait': ('s', 'Longest wait for a move to start and end (> the total deadtime)'),
    'approach_margin': ('m', 'The return stops this far short of the start position'),
    'approach_speed': ('m/s', 'Speed of the guarded approach to contact'),
    'approach_travel': ('m', 'Farthest the approach may go beyond the start position'),
    'contact_force': ('N', 'Force rise above the free-space force that means contact'),
    'force_low': ('N', 'First force level of the press steps'),
    'force_high': ('N', 'Second force level (the third is their mean)'),
    'force_tolerance': ('N', 'A force level is reached within this'),
    'stiffness_max': ('N/m', 'Stiffest environment expected (plans the first press)'),
    'force_guard': ('N', 'Force beyond which the run stops (default 90 % of the head relief '
                    'force)'),
}

_BACK_FRACTION = 0.85   # the extensions bring the rod back this part of the retractions
_MOVE_FRACTION = 0.85   # a planned move covers this part of the distance (speeds vary)
_RETURN_MOVES = 3
_STEP_MOVES = 5
_MIN_PULSE = 0.25       # s: the shortest pulse that reaches a steady speed (~20 Hz spool)
_IN_FLIGHT = 0.25       # the commands in flight may add at most this part of a force step
_MIN_EFFICIENCY = 0.02  # the least part of the free-space speed a press is planned to make


def _option(name, value, lo=0.0, hi=1e9, lo_open=True):
    value = check_finite(f'option {name}', value)
    if (value <= lo if lo_open else value < lo) or value > hi:
        bound = f'> {lo:g}' if lo_open else f'>= {lo:g}'
        raise ValueError(f'option {name} must be {bound} and <= {hi:g}, got {value!r}')
    return value


class IdentificationExcitation:
    """
    The identification run (module doc): pulses, guarded approach, press steps, release.

    ``params``: the run's :class:`ControllerParams` (only the period is used: it counts
    time); ``model``: the controller's :class:`QuasiStaticModel` (data-sheet values), which
    bounds the pulse lengths. The options are those of :data:`OPTIONS`; a bad one raises
    ``ValueError`` naming it. A parameter change rebuilds the algorithm (there is no
    ``set_params``), so the run restarts with the settle phase.
    """

    #: The guards need the encoder position (``step(f, f_d, v, position)``).
    uses_position = True

    def __init__(self, params=None, model=None, amplitude_min=0.02, amplitude_max=0.1,
                 amplitude_count=4.0, pulse_time=0.4, pulse_travel=0.01, travel=0.05,
                 settle_time=0.5, still_time=0.2, still_speed=2.5e-4, max_wait=2.0,
                 approach_margin=0.001, approach_speed=4.0e-4, approach_travel=0.01,
                 contact_force=60.0, force_low=200.0, force_high=700.0, force_tolerance=40.0,
                 stiffness_max=2.0e6, force_guard=None):
        self.params = params if params is not None else ControllerParams()
        self.model = model if model is not None else QuasiStaticModel()
        self.amplitude_min = _option('amplitude_min', amplitude_min, hi=0.5)
        self.amplitude_max = _option('amplitude_max', amplitude_max, hi=0.5)
        if self.amplitude_max < self.amplitude_min:
            raise ValueError(f'option amplitude_max ({self.amplitude_max!r}) must be >= '
                             f'amplitude_min ({self.amplitude_min!r})')
        count = _option('amplitude_count', amplitude_count, lo=1.0, hi=10.0, lo_open=False)
        if count != int(count):
            raise ValueError(f'option amplitude_count must be a whole number, got {count!r}')
        n = int(count)
        ratio = (self.amplitude_max / self.amplitude_min) ** (1.0 / (n - 1)) if n > 1 else 1.0
        #: The pulse openings, ascending.
        self.amplitudes = tuple(self.amplitude_min * ratio ** i for i in range(n - 1)) + (
            self.amplitude_max,)
        self.pulse_time = _option('pulse_time', pulse_time, hi=10.0)
        self.pulse_travel = _option('pulse_travel', pulse_travel, hi=10.0)
        self.travel = _option('travel', travel, hi=10.0)
        self.settle_time = _option('settle_time', settle_time, lo_open=False, hi=60.0)
        self.still_time = _option('still_time', still_time, hi=10.0)
        self.still_speed = _option('still_speed', still_speed, hi=1.0)
        self.max_wait = _option('max_wait', max_wait, hi=60.0)
        self.approach_margin = _option('approach_margin', approach_margin, hi=1.0)
        self.approach_speed = _option('approach_speed', approach_speed, hi=1.0)
        self.approach_travel = _option('approach_travel', approach_travel, hi=10.0)
        self.contact_force = _option('contact_force', contact_force)
        self.force_low = _option('force_low', force_low)
        self.force_high = _option('force_high', force_high)
        self.force_tolerance = _option('force_tolerance', force_tolerance)
        self.stiffness_max = _option('stiffness_max', stiffness_max, hi=1e12)
        if self.force_high < self.force_low:
            raise ValueError(f'option force_high ({self.force_high!r} N) must be >= force_low '
                             f'({self.force_low!r} N)')
        if self.max_wait <= self.still_time:
            raise ValueError(f'option max_wait ({self.max_wait!r} s) must exceed still_time '
                             f'({self.still_time!r} s)')
        f_hM = self.model.force_limits()[1]
        self.force_guard = (0.9 * f_hM if force_guard is None
                            else _option('force_guard', force_guard, hi=f_hM))
        if not self.force_guard > self.force_high + self.force_tolerance:
            raise ValueError(f'option force_guard ({self.force_guard:g} N) must be above '
                             f'force_high + force_tolerance '
                             f'({self.force_high + self.force_tolerance:g} N)')
        self.reset()

    # ------------------------------------------------------------------ protocol
    def reset(self):
        """Start the run over (settle phase, valve closed)."""
        self.phase = 'settle'
        self.stop_reason = ''
        self.p_start = math.nan
        self.f_rest = math.nan
        #: Measured free-space speeds of the pulses: signed opening -> m/s.
        self.speeds = {}
        #: Periods from a pulse's start to visible motion (the longest is the deadtime bound).
        self.onsets = []
        #: Static contact points (position m, force N, direction of the move before it).
        self.points = []
        self._f = self._v = self._p = 0.0
        self._contact = False
        self._detected = None
        self._efficiency = 1.0
        self._state = INITIAL_STATE
        self._program = self._run()

    @property
    def state(self):
        """Return the last cycle's ``ControllerState`` (open loop: only ``u`` is set)."""
        return self._state

    def step(self, f, f_d, v, position=None):
        """
        Run one period; return the valve command ``u`` in [-1, 1].

        ``f`` (N), ``v`` (m/s) and ``position`` (m) as measured; ``f_d`` is not used (the run
        sets its own force levels). Non-finite inputs raise ``ValueError`` and change nothing.
        """
        if position is None:
            raise ValueError("algorithm 'identify' needs the measured position: "
                             'call step(f, f_d, v, position)')
        for name, value in (('f', f), ('f_d', f_d), ('v', v), ('position', position)):
            if not math.isfinite(value):
                raise ValueError(f'non-finite controller input: {name}={value!r}')
        self._f, self._v, self._p = float(f), float(v), float(position)
        if self.phase != 'stopped' and abs(self._f) > self.force_guard:
            self._stop(f'force {self._f:.1f} N beyond force_guard {self.force_guard:.1f} N')
        u = next(self._program)
        self._state = ControllerState(f, 0.0, v, 0.0, 0.0, 0.0, 0.0, BRANCH_OFF, -math.inf,
                                      math.inf, 0, u)
        return u

    @property
    def deadtime_bound(self):
        """Return the longest measured delay from a pulse to visible motion (s), or NaN."""
        return max(self.onsets) * self.params.period if self.onsets else math.nan

    @property
    def stiffness(self):
        """
        Return the slope of the contact points so far (N/m), or NaN before it is measurable.

        The points are the static ones and the point where contact was detected (moving at
        the approach speed, so a little friction in it: good enough to plan the presses).
        """
        pts = [(p, f) for p, f, _ in self.points]
        if self._detected:
            pts.append(self._detected)
        if len(pts) < 2:
            return math.nan
        ps = [p for p, _ in pts]
        fs = [f for _, f in pts]
        pm, fm = sum(ps) / len(ps), sum(fs) / len(fs)
        sxx = sum((p - pm) ** 2 for p in ps)
        if sxx <= (0.1 * self.still_speed * self.still_time) ** 2 * len(ps):
            return math.nan
        k = sum((p - pm) * (f - fm) for p, f in zip(ps, fs)) / sxx
        return k if k > 0.0 else math.nan

    # ------------------------------------------------------------------ the run
    def _stop(self, why):
        self.phase = 'stopped'
        self.stop_reason = why
        self._program = self._closed()

    @staticmethod
    def _closed():
        while True:
            yield 0.0

    def _n(self, seconds):
        return max(1, int(round(seconds / self.params.period)))

    def _model_speed(self, u):
        # The data-sheet speed of opening u in free space (m/s, signed; 0 if none).
        span = self.model.lam(u, self.f_rest)
        return span[0] if span is not None and math.isfinite(span[0]) else 0.0

    def _run(self):
        forces, positions = [], []
        for _ in range(self._n(self.settle_time)):
            forces.append(self._f)
            positions.append(self._p)
            yield 0.0
        forces.append(self._f)
        positions.append(self._p)
        self.p_start = sorted(positions)[len(positions) // 2]
        self.f_rest = math.fsum(forces) / len(forces)
        self.phase = 'pulses'
        yield from self._pulses()
        if not any(a > 0.0 for a in self.speeds) or not any(a < 0.0 for a in self.speeds):
            self._stop('the pulses did not move the rod in both directions')
            yield from self._closed()
        self.phase = 'return'
        goal = self.p_start - self.approach_margin
        for _ in range(_RETURN_MOVES):
            if goal - self._p < 0.5 * self.approach_margin:
                break
            yield from self._move(goal - self._p, lambda: self._p > goal)
        self.phase = 'approach'
        contact = yield from self._approach()
        if not contact:
            self._stop(self.stop_reason or f'no contact within approach_travel '
                       f'{self.approach_travel:g} m of the start position')
            yield from self._closed()
        p_contact = self._p
        self._detected = (self._p, self._f)
        self._contact = True
        yield from self._wait((self._p, self._f), onset=0)
        self.points.append(self._still + (1,))
        self.phase = 'steps'
        for level in (self.force_low, self.force_high, 0.5 * (self.force_low + self.force_high)):
            yield from self._press(level)
        self.phase = 'release'
        for _ in range(2):
            if self._p < p_contact - 0.5 * self.approach_margin:
                break
            yield from self._move(p_contact - self.approach_margin - self._p, lambda: False)
        self.phase = 'done'
        yield from self._closed()

    def _pulses(self):
        # All retractions first (ascending), then the extensions back: each extension has
        # room, and together they bring the rod back 85 % of the way.
        low = self.p_start - self.travel
        high = self.p_start - self.approach_margin
        back = []
        for a in self.amplitudes:
            v_model = abs(self._model_speed(-a))
            if v_model <= 0.0:
                continue
            seconds = min(self.pulse_time, max(_MIN_PULSE, self.pulse_travel / v_model))
            room = self._p - low
            seconds = min(seconds, 0.8 * room / v_model)
            if seconds < _MIN_PULSE:
                break
            moved, n = yield from self._pulse(-a, seconds, lambda: self._p < low)
            if moved < 0.0:
                back.append((a, -moved, n))
        for a, moved, n in back:
            ratio = abs(self._model_speed(a)) / abs(self._model_speed(-a))
            speed = moved / (n * self.params.period) * ratio
            seconds = min(self.pulse_time, _BACK_FRACTION * moved / speed,
                          0.8 * max(0.0, high - self._p) / speed)
            if seconds >= self.params.period:
                yield from self._pulse(a, seconds, lambda: self._p > high)

    def _pulse(self, u, seconds, guard):
        # One pulse and its wait; records the speed and the onset; returns (moved m, periods).
        start = (self._p, self._f)
        n, onset = yield from self._hold(u, seconds, guard, start)
        onset = yield from self._wait(start, n, onset)
        moved = self._p - start[0]
        if n > 0 and onset is not None and moved * u > 0.0:
            self.speeds[u] = moved / (n * self.params.period)
            self.onsets.append(onset)
            return moved, n
        return 0.0, n

    def _hold(self, u, seconds, guard, start):
        # Command u for ``seconds`` or until the guard trips. Returns the periods held and
        # the period at which the move's response was first seen (None if not yet).
        onset = None
        n = self._n(seconds)
        for i in range(n):
            if onset is None and self._responded(start):
                onset = i
            if guard():
                return i, onset
            yield u
        return n, onset

    def _responded(self, start):
        # The rod moved from ``start`` = (position, force); in contact also when the force
        # changed (a small press changes the force more visibly than the position). In free
        # space the force changes before the rod moves, so it does not count there.
        return (abs(self._p - start[0]) > self.still_speed * self.still_time
                or (self._contact and abs(self._f - start[1]) > 0.5 * self.force_tolerance))

    def _still_window(self, ps, fs):
        # Still: the position (and in contact the force) steady over the window.
        limit = self.still_speed * self.still_time
        return max(ps) - min(ps) <= limit and (
            not self._contact or max(fs) - min(fs) <= 0.5 * self.force_tolerance)

    def _wait(self, start, first=0, onset=None):
        # Valve closed until the move from ``start`` has responded and the rod has then stood
        # still for still_time, or at most max_wait. Returns the period, counted from the
        # move's start (``first`` periods before the wait), of the first response (or None).
        # The still window's mean position and force are kept for the contact points.
        n = self._n(self.still_time) + 1
        ps, fs = deque(maxlen=n), deque(maxlen=n)
        for i in range(self._n(self.max_wait)):
            ps.append(self._p)
            fs.append(self._f)
            if onset is None and self._responded(start):
                onset = first + i
            if onset is not None and len(ps) == n and self._still_window(ps, fs):
                break
            yield 0.0
        self._still = (math.fsum(ps) / len(ps), math.fsum(fs) / len(fs))
        return onset

    def _move(self, distance, guard, speed_limit=math.inf, fraction=_MOVE_FRACTION,
              efficiency=1.0):
        """
        Move by ``distance`` (m, signed) with the measured pulse speeds, then wait until still.

        ``efficiency``: the part of the free-space speed the rod is expected to make (in
        contact the oil's compression takes part of the flow). Returns the efficiency the move
        made (displacement over the free-space speed times the time held), or None if nothing
        was commanded (no measured speed for the direction, or a guard tripped at once).
        """
        u, speed = self._opening_for(distance, speed_limit / efficiency)
        if u == 0.0:
            return None
        seconds = fraction * abs(distance) / (speed * efficiency)
        start = (self._p, self._f)
        n, onset = yield from self._hold(u, seconds, guard, start)
        yield from self._wait(start, n, onset)
        if n == 0:
            return None
        return (self._p - start[0]) / (math.copysign(speed, u) * n * self.params.period)

    def _opening_for(self, distance, speed_limit):
        # The largest measured opening of the move's direction that takes at least one pulse
        # time (else the smallest), slowed linearly to speed_limit; (0, 0) without data.
        options = sorted((abs(a), abs(s)) for a, s in self.speeds.items()
                         if a * distance > 0.0 and s * distance > 0.0)
        if not options:
            return 0.0, 0.0
        a, speed = options[0]
        for a_i, s_i in options:
            if s_i * self.pulse_time <= abs(distance) and s_i <= speed_limit:
                a, speed = a_i, s_i
        if speed > speed_limit:
            a, speed = a * speed_limit / speed, speed_limit
        return math.copysign(a, distance), speed

    def _approach(self):
        u, _ = self._opening_for(1.0, self.approach_speed)
        # A rod that sticks gets more opening, but never more than four times the planned one
        # (nor the smallest pulse's): once it breaks away it must not hit the block fast.
        u_max = min(4.0 * u, self.amplitude_min)
        limit = self.p_start + self.approach_travel
        wait = self._n(self.max_wait)
        settle, window = self._n(self.still_time), self._n(1.0)
        start, since, moving = self._p, 0, False
        # Contact: the force rises contact_force above the free-space force, the mean over
        # the first second of steady motion (friction); until then the force at rest.
        reference, total, count = self._f, 0.0, 0
        while True:
            if self._p > limit:
                return False
            if self._f > reference + self.contact_force:
                return True
            since += 1
            if not moving:
                if self._p - start > self.still_speed * self.still_time:
                    moving, since = True, 0
                elif since >= wait:
                    if u >= u_max:
                        self.stop_reason = (f'the rod does not move at the approach opening '
                                            f'{u:.3g}')
                        return False
                    # Standing still: a little more opening (stiction, a weak valve).
                    u, since, start = min(u_max, 1.5 * u), 0, self._p
            elif settle < since <= settle + window:
                total += self._f
                count += 1
                reference = total / count
            yield u

    def _press(self, level):
        for _ in range(_STEP_MOVES):
            error = level - self._f
            if abs(error) <= self.force_tolerance:
                return
            k = self.stiffness
            k = self.stiffness_max if not (math.isfinite(k) and k > 0.0) else k
            # Slow enough that the commands in flight over the deadtime stay within a quarter
            # of the step: K v T_d <= 0.25 |error|.
            t_d = self.deadtime_bound if math.isfinite(self.deadtime_bound) else self.max_wait
            limit = _IN_FLIGHT * abs(error) / (k * max(t_d, self.params.period))
            bound = level + self.force_tolerance if error > 0.0 else level - self.force_tolerance
            guard = ((lambda: self._f > bound) if error > 0.0 else (lambda: self._f < bound))
            made = yield from self._move(error / k, guard, limit, 1.0, self._efficiency)
            if made is not None:
                self.points.append(self._still + (1 if error > 0.0 else -1,))
                # In contact the rod makes W / (W + K_r) of the free-space speed (and less at
                # the tiniest openings): learn it, within sane bounds.
                self._efficiency = min(1.0, max(_MIN_EFFICIENCY, made))
