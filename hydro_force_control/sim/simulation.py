"""
Offline closed loop: control loop, deadtime and plant in one loop, with no DDS in between.

``simulate(scenario)`` runs exactly the pieces the ROS nodes wrap (``ControlLoop``,
``DelayLine``, ``HydraulicPlant``) and feeds the loop the very numbers the plant node publishes
(absolute pressures, the encoder position, stamps ``k T``), so a lockstep ROS run reproduces the
offline trace bit for bit and a behaviour seen in one is seen in the other. Each sample k:

1. the plant is measured at ``t_k = k T`` (gauge pressures, quantised encoder position);
2. the control loop takes the samples as the controller node does (plausibility, force
   ``f = A_h p_h - A_r p_r``, velocity by backward difference of the encoder, the target
   clamped to the model's force limits);
3. from ``start_time`` on the loop's supervisor lets the algorithm run
   (``u_cmd = step(f, f_d(t_k), v)``, reset at activation); before it the valve is held closed;
4. ``u_applied`` is ``u_cmd`` delayed by ``deadtime / T`` whole samples (the software deadtime);
5. the plant advances ``T`` with ``u_applied`` held (zero-order hold).

An open-loop ``command`` profile (the paper's E0) replaces step 3. The run is deterministic: the
same scenario gives the same trace bit for bit.
"""

from dataclasses import dataclass
import math

from hydro_force_control.control_loop import ControlLoop, JOINT_NAME, LoopSettings
from hydro_force_control.controller import INITIAL_STATE
from hydro_force_control.deadtime import delay_samples, DelayLine
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.sensing import gauge_to_absolute
from hydro_force_control.sim.plant import HydraulicPlant
import numpy as np


# Per-sample records of a run, in the order the columns appear in CSV files.
TRACE_FIELDS = ('t', 'f_d', 'f', 'v_est', 'u_cmd', 'u_applied', 'v_x_raw', 'v_x', 'V_RE', 'V_D',
                'limited', 'p_h', 'p_r', 'position', 'velocity', 'hydraulic_force',
                'contact_force', 'in_contact', 'at_relief', 'active', 'stiffness_estimate',
                'deadtime_estimate')


@dataclass(frozen=True)
class Trace:
    """
    Numpy arrays per controller sample (SI units), one attribute per name in TRACE_FIELDS.

    ``f``, ``p_h``, ``p_r``, ``position`` and ``v_est`` are what the controller saw (sensors);
    ``velocity``, ``hydraulic_force``, ``contact_force``, ``in_contact`` and ``at_relief`` are the
    plant's ground truth. ``active`` is True once the controller runs; ``limited`` is the
    stabilizer's projection (-1/0/+1). ``stiffness_estimate`` (N/m) and ``deadtime_estimate``
    (s) are the ``K^_r`` and ``T^_d`` each cycle used (configured or estimated online; NaN for
    an algorithm without them).
    """

    t: np.ndarray
    f_d: np.ndarray
    f: np.ndarray
    v_est: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    v_x_raw: np.ndarray
    v_x: np.ndarray
    V_RE: np.ndarray
    V_D: np.ndarray
    limited: np.ndarray
    p_h: np.ndarray
    p_r: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    hydraulic_force: np.ndarray
    contact_force: np.ndarray
    in_contact: np.ndarray
    at_relief: np.ndarray
    active: np.ndarray
    stiffness_estimate: np.ndarray
    deadtime_estimate: np.ndarray

    def __len__(self):
        """Return the number of samples."""
        return len(self.t)

    def to_csv(self, path):
        """Write the trace as CSV with a header row (booleans as 0/1)."""
        columns = np.column_stack([getattr(self, name).astype(float) for name in TRACE_FIELDS])
        np.savetxt(path, columns, delimiter=',', header=','.join(TRACE_FIELDS), comments='',
                   fmt='%.17g')

    @classmethod
    def from_csv(cls, path):
        """Read a trace written by :meth:`to_csv` (columns older files lack read as NaN)."""
        data = np.genfromtxt(path, delimiter=',', names=True)
        arrays = {}
        for name in TRACE_FIELDS:
            if name in data.dtype.names:
                column = np.asarray(data[name], dtype=float)
            else:
                column = np.full(data.shape, np.nan)
            if name in ('in_contact', 'at_relief', 'active'):
                column = column.astype(bool)
            elif name == 'limited':
                column = column.astype(np.int8)
            arrays[name] = column
        return cls(**arrays)


def simulate(scenario, progress=None):
    """
    Run ``scenario`` and return its :class:`Trace`.

    ``progress``, if given, is called as ``progress(k, n)`` every 500 samples.
    """
    T = scenario.controller.period
    n = scenario.steps
    plant = HydraulicPlant(scenario.plant)
    start_k = int(math.ceil(scenario.start_time / T - 1e-9))
    # Lockstep semantics, as the lockstep controller node: one sensor set stamped k T per
    # cycle, the velocity differenced over T, the start gate at exactly start_k T.
    # The node's default target range, inside a smaller actuator's force limit if need be (a
    # scenario declares no range; a profile inside it runs as it always did).
    f_hM = QuasiStaticModel(scenario.actuator).force_limits()[1]
    target_max = min(LoopSettings().target_force_max, f_hM)
    loop = ControlLoop(scenario.controller, scenario.actuator,
                       LoopSettings(lockstep=True, algorithm=scenario.algorithm,
                                    target_force_max=target_max),
                       dict(scenario.algorithm_options), start_time=start_k * T,
                       profile=scenario.target)
    delay = DelayLine(delay_samples(scenario.deadtime, T))
    command = scenario.command
    names = (JOINT_NAME,)
    rows = np.zeros((n, len(TRACE_FIELDS)))
    for k in range(n):
        t = k * T
        stamp_ns = round(t * 1e9)
        meas = plant.measure()
        # Absolute pascals, as FluidPressure carries them: the loop subtracts the atmosphere
        # again, so f here is bit for bit the f of the controller node.
        loop.pressure('head_pressure', gauge_to_absolute(meas.head_pressure), t, stamp_ns)
        loop.pressure('rod_pressure', gauge_to_absolute(meas.rod_pressure), t, stamp_ns)
        loop.joint(names, (meas.position,), (), t, stamp_ns)
        cycle = loop.cycle(t)
        s = cycle.state
        u_cmd = cycle.u
        if command is not None:
            u_cmd = min(max(command(t), -1.0), 1.0)
            s = INITIAL_STATE
        u_applied = delay.push(u_cmd)
        truth = plant.truth()
        rows[k] = (t, cycle.f_d, cycle.f, cycle.v, u_cmd, u_applied, s.v_x_raw, s.v_x, s.V_RE,
                   s.V_D, s.limited, meas.head_pressure, meas.rod_pressure, meas.position,
                   truth.velocity, truth.hydraulic_force, truth.contact_force,
                   truth.in_contact, truth.at_relief, k >= start_k, cycle.stiffness_estimate,
                   cycle.deadtime_estimate)
        plant.advance(u_applied, T)
        if progress is not None and (k + 1) % 500 == 0:
            progress(k + 1, n)
    arrays = {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}
    for name in ('in_contact', 'at_relief', 'active'):
        arrays[name] = arrays[name].astype(bool)
    arrays['limited'] = arrays['limited'].astype(np.int8)
    return Trace(**arrays)
