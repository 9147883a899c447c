"""
bringup's result is data: the engine returns a RunResult, the command line prints it.

No DDS here: a RunResult built from an offline trace goes through the printing side
(``bringup.summary``), which must report each way a run can fall short (a stop signal,
malformed messages, a bag that lacks messages) from the result alone.
"""

from dataclasses import replace
import json

from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.tools import bringup
from hydro_force_control.tools.bringup_engine import RunResult


def _trace():
    return simulate(replace(Scenario(), duration=0.2))


def test_a_complete_run_prints_its_samples_and_final_force(capsys):
    trace = _trace()
    result = RunResult(trace=trace, metrics=None, exit_codes={'controller': 0, 'plant': 0},
                       wall_time=1.23456)
    out = bringup.summary(result)
    assert result.ok and result.interrupted is None and result.bag_missing == {}
    assert out['samples'] == len(trace) and out['wall_time_s'] == 1.235
    assert out['final_force_n'] == float(trace.f[-1])
    assert not {'interrupted', 'malformed_messages_dropped', 'bag_messages_missing',
                'bag', 'metrics'} & set(out)
    assert capsys.readouterr().err == ''
    json.dumps(bringup.strict_json(out), allow_nan=False)


def test_what_a_run_lacked_is_printed_from_the_result(capsys):
    result = RunResult(trace=_trace(), metrics={'target_lag_max': 0.0, 'plateaus': []},
                       exit_codes={'controller': 0, 'plant': -9}, wall_time=4.0,
                       interrupted='SIGTERM', malformed=3, bag_missing={'/plant/truth': 2})
    out = bringup.summary(result, record='run_bag')
    assert not result.ok
    assert out['interrupted'] == 'SIGTERM' and out['malformed_messages_dropped'] == 3
    assert out['bag_messages_missing'] == {'/plant/truth': 2} and out['bag'] == 'run_bag'
    assert out['metrics'] == {'target_lag_max': 0.0}      # lists are not summary lines
    err = capsys.readouterr().err
    assert 'stopped by SIGTERM after 4.0 s' in err
    assert 'the bag run_bag lacks messages' in err and '/plant/truth: 2' in err
