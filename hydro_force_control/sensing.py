"""
Sensor conversions shared by the offline simulation and the ROS nodes (no ROS imports).

``simulation.simulate`` and ``controller_node`` must turn the plant's measurements into the
controller's inputs ``f`` (N) and ``v`` (m/s) with the same arithmetic, so that a lockstep ROS
run reproduces the offline trace bit for bit. Both call the functions here.

Pressures: the plant node publishes ``sensor_msgs/FluidPressure``, which is defined as
*absolute* Pa, as ``gauge + ATMOSPHERIC_PRESSURE``; the controller node subtracts the same
constant. The force uses gauge pressures (tank pressure is 0 gauge in the model).
"""

import math

ATMOSPHERIC_PRESSURE = 101325.0
"""Standard atmosphere (Pa) added to gauge pressures to publish absolute pressures."""


def gauge_to_absolute(p_gauge):
    """Return the absolute pressure (Pa) of a gauge pressure ``p_gauge`` (Pa)."""
    return p_gauge + ATMOSPHERIC_PRESSURE


def absolute_to_gauge(p_absolute):
    """Return the gauge pressure (Pa) of an absolute pressure ``p_absolute`` (Pa)."""
    return p_absolute - ATMOSPHERIC_PRESSURE


def through_fluid_pressure(p_gauge):
    """
    Return ``p_gauge`` (Pa) as a subscriber sees it after the absolute FluidPressure round trip.

    ``(p + 101325) - 101325`` differs from ``p`` in the last bits; an offline loop that calls
    this reproduces the ROS controller node's force bit for bit.
    """
    return absolute_to_gauge(gauge_to_absolute(p_gauge))


def force_from_pressures(p_head_gauge, p_rod_gauge, actuator_params):
    """
    Return the actuator force ``f = A_h p_h - A_r p_r`` (N) from gauge pressures (Pa).

    ``actuator_params`` is an ``ActuatorParams`` (only ``A_h`` and ``A_r``, m^2, are used).
    """
    return actuator_params.A_h * p_head_gauge - actuator_params.A_r * p_rod_gauge


class VelocityEstimator:
    """
    Backward-difference velocity (m/s) from encoder positions (m).

    ``update(position, t)`` returns ``(position - previous) / (t - t_previous)``; the first
    sample (and any sample whose time did not advance, e.g. sim time standing still) returns the
    last estimate, which is 0.0 after construction or :meth:`reset`. ``period`` (s) is the
    nominal sample period, used when ``t`` is None.
    """

    def __init__(self, period):
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0.0):
            raise ValueError(f'period must be a finite number > 0 s, got {period!r}')
        self.period = float(period)
        self.reset()

    def reset(self):
        """Forget the previous sample: the next update returns 0.0."""
        self._position = None
        self._t = None
        self.velocity = 0.0

    def update(self, position, t=None):
        """
        Return the velocity estimate (m/s) after a new ``position`` (m) at time ``t`` (s).

        With ``t`` None the samples are taken as ``period`` apart.
        """
        if self._position is None:
            self._position = position
            self._t = t
            self.velocity = 0.0
            return self.velocity
        if t is None or self._t is None:
            dt = self.period
        else:
            dt = t - self._t
        if dt > 0.0:
            self.velocity = (position - self._position) / dt
            self._position = position
            self._t = t
        return self.velocity
