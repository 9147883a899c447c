"""
The README's identification recipe end to end over DDS, in lockstep.

The identification run (``bringup --scenario config/scenarios/identify.yaml --lockstep
--record BAG``), ``identify BAG --out DIR``, ``bag replay BAG --params DIR/controller.yaml``,
and the controller node running with ``DIR/controller.yaml`` on the same plant.
"""

from dataclasses import replace
import json
import math
import os
from pathlib import Path
import subprocess
import sys

from hydro_force_control.bag import replay, storage
from hydro_force_control.identification import identify, RunData
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study import identify as sid
from hydro_force_control.study.metrics import evaluate
from hydro_force_control.target import TargetProfile
from hydro_force_control.tools import bringup_engine
import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
SCENARIO_FILE = ROOT / 'config' / 'scenarios' / 'identify.yaml'


def tool(*argv, timeout=300):
    result = subprocess.run([sys.executable, '-m', *argv], capture_output=True, text=True,
                            timeout=timeout, env=os.environ.copy())
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def test_identify_recipe_end_to_end_in_lockstep(tmp_path):
    scenario = Scenario.from_yaml(SCENARIO_FILE)
    bag, out = tmp_path / 'id_bag', tmp_path / 'id'
    # 1. The identification run over DDS, recorded.
    summary = json.loads(tool('hydro_force_control.tools.bringup', '--scenario',
                              str(SCENARIO_FILE), '--lockstep', '--record', str(bag)))
    assert summary['exit_codes'] == {'controller': 0, 'deadtime_relay': 0, 'plant': 0,
                                     'bag_record': 0}
    # 2. identify: the bag of the lockstep run gives what the offline run gives.
    printed = tool('hydro_force_control.tools.identify', str(bag), '--out', str(out))
    assert 'controller.yaml' in printed and (out / 'report.md').is_file()
    values = storage.load_params_files([out / 'controller.yaml'])
    config = replay.replay_config(values)
    offline = identify(RunData.from_trace(simulate(scenario), scenario))
    c = config.controller
    assert c.estimated_deadtime == pytest.approx(offline.deadtime.value, rel=1e-6)
    assert c.estimated_stiffness == pytest.approx(offline.stiffness.value, rel=1e-6)
    assert config.actuator.flow_gain == pytest.approx(offline.actuator.flow_gain, rel=1e-6)
    # ... and the truth within the goals.
    amplitudes = sorted({abs(p.u) for p in offline.pulses if p.used and p.kind == 'pulse'})
    td = sid.true_deadtime(scenario.plant, scenario.deadtime, amplitudes)
    assert c.estimated_deadtime == pytest.approx(td, rel=sid.GOALS['deadtime_error'])
    assert c.estimated_stiffness == pytest.approx(scenario.plant.environment_stiffness,
                                                  rel=sid.GOALS['stiffness_error'])
    assert 'of T_d: software (relay) | 0.3 |' in (out / 'report.md').read_text()
    # 3. bag replay takes the file as it is, over the recorded parameters.
    metrics = json.loads(tool('hydro_force_control.tools.bag', 'replay', str(bag), '--params',
                              str(out / 'controller.yaml'), '--out', str(tmp_path / 'rp')))
    assert 'controller.yaml' in metrics['parameters']
    # 4. The controller node with controller.yaml (the launch argument controller_params) on
    #    the same plant: a 400 N step, reached and held without losing contact, exactly as
    #    the offline loop with those values.
    closed = replace(scenario, controller=config.controller, actuator=config.actuator,
                     algorithm='paper', algorithm_options=(), start_time=0.5, duration=8.0,
                     target=TargetProfile.steps([0.0, 400.0], [0.0, 0.5]), name='tuned')
    result = bringup_engine.run({'controller_params': str(out / 'controller.yaml')}, closed,
                                lockstep=True)
    trace, metrics, codes = result.trace, result.metrics, result.exit_codes
    assert codes == {'controller': 0, 'deadtime_relay': 0, 'plant': 0}
    assert metrics['contact_losses'] == 0
    assert abs(metrics['plateaus'][-1]['steady_bias']) < 10.0
    assert metrics['settling_time_max'] < 6.0
    reference = simulate(closed)
    np.testing.assert_allclose(trace.u_cmd, reference.u_cmd, rtol=0, atol=1e-9)
    assert evaluate(reference, closed)['contact_losses'] == 0
    assert math.isfinite(metrics['steady_rms_max'])
