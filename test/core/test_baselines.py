"""Baseline controllers: each law by hand, tuning rules, reset/state/errors, closed-loop sanity."""

from dataclasses import replace
import math

from hydro_force_control.algorithms import ALGORITHMS, make_controller
from hydro_force_control.analysis import PAPER_RIG, recommend_proxy_viscosity
from hydro_force_control.baselines import (AdmittanceController, PIForceController, ProxyLargeBx,
                                           RIG_DEADTIME, SmithPredictorProxy, valve_velocity_gain)
from hydro_force_control.controller import BRANCH_OFF, ControllerParams, ForceController
from hydro_force_control.hydraulics import QuasiStaticModel
from hydro_force_control.sim.scenario import Scenario
from hydro_force_control.sim.simulation import simulate
from hydro_force_control.study.metrics import evaluate
from hydro_force_control.target import TargetProfile
import pytest

MODEL = QuasiStaticModel()
BASELINES = ('proxy_large_bx', 'smith', 'admittance', 'pi')
# (f, f_d, v, position) samples: approach, contact, overshoot, retreat.
SAMPLES = [(0.0, 200.0, 0.0, 0.098), (30.0, 200.0, 1e-3, 0.0981), (250.0, 200.0, 2e-4, 0.1004),
           (180.0, 700.0, -1e-4, 0.1003), (650.0, 700.0, 0.0, 0.1013)]


def params(**kw):
    return replace(ControllerParams(), **kw)


def step(ctrl, sample):
    f, f_d, v, p = sample
    if getattr(ctrl, 'uses_position', False):
        return ctrl.step(f, f_d, v, p)
    return ctrl.step(f, f_d, v)


# ---------------------------------------------------------------- the laws by hand
def test_proxy_large_bx_uses_the_phase_margin_rule_and_eq_13():
    p = params(estimated_deadtime=0.3)
    ctrl = make_controller('proxy_large_bx', p, MODEL)
    b_x = recommend_proxy_viscosity(0.3 + RIG_DEADTIME, 45.0, **PAPER_RIG)
    assert ctrl.params.proxy_viscosity == pytest.approx(b_x)
    assert 1.5e5 < b_x < 2.5e5                     # docs/tuning.md: 1.77e5 at 0.3 s
    assert not ctrl.params.stabilizer_enabled
    v_x = 0.0
    for f, f_d, v, _ in SAMPLES:
        v_x = (8.0 * v_x + (f_d - f) * 0.01) / (8.0 + b_x * 0.01)          # (13a)
        u = ctrl.step(f, f_d, v)
        assert u == MODEL.theta_s(v_x, f)                                  # (13b)
        assert ctrl.state.v_x == pytest.approx(v_x, rel=1e-12)
        assert ctrl.state.branch == BRANCH_OFF


def test_proxy_large_bx_options_explicit_viscosity_and_phase_margin():
    p = params(estimated_deadtime=0.3)
    assert make_controller('proxy_large_bx', p, MODEL,
                           {'proxy_viscosity': 5e4}).params.proxy_viscosity == 5e4
    b45 = make_controller('proxy_large_bx', p, MODEL).params.proxy_viscosity
    b60 = make_controller('proxy_large_bx', p, MODEL,
                          {'phase_margin_deg': 60}).params.proxy_viscosity
    stiff = make_controller('proxy_large_bx', params(estimated_deadtime=0.3,
                                                     estimated_stiffness=1e6), MODEL)
    assert b60 > b45 and stiff.params.proxy_viscosity > b45   # more margin / stiffer: larger


def test_smith_predictor_by_hand():
    p = params(estimated_deadtime=0.03, estimated_stiffness=4e5)   # window of 3 samples
    ctrl = make_controller('smith', p, MODEL)
    assert ctrl.tuning['window_samples'] == 3
    # B_x: the 45 deg rule for the unpredicted rig deadtime alone, with K_r = K_s.
    b_x = recommend_proxy_viscosity(RIG_DEADTIME, 45.0, **{**PAPER_RIG, 'K_r': 4e5})
    assert ctrl.tuning['proxy_viscosity'] == pytest.approx(b_x) and b_x > 1e4
    sent = []
    v_x = 0.0
    for f, f_d, v, _ in SAMPLES:
        f_pred = f + 4e5 * 0.01 * sum(sent[-3:])
        v_x = (8.0 * v_x + (f_d - f_pred) * 0.01) / (8.0 + b_x * 0.01)
        u = ctrl.step(f, f_d, v)
        assert ctrl.predicted_force == pytest.approx(f_pred, rel=1e-12, abs=1e-12)
        assert ctrl.state.v_x == pytest.approx(v_x, rel=1e-12)
        assert u == pytest.approx(MODEL.theta_s(v_x, f), rel=1e-9)
        sent.append(v_x)


def test_smith_without_window_is_eq_13():
    p = params(estimated_deadtime=0.0, stabilizer_enabled=False)
    smith = make_controller('smith', p, MODEL, {'proxy_viscosity': 1e4})
    paper = ForceController(p, MODEL)
    for f, f_d, v, _ in SAMPLES:
        assert smith.step(f, f_d, v) == paper.step(f, f_d, v)


def test_admittance_by_hand_and_tuning_rule():
    p = params(estimated_deadtime=0.3)
    ctrl = make_controller('admittance', p, MODEL)
    t_tot = 0.3 + RIG_DEADTIME
    k_p = 0.25 / t_tot
    b_x = 5e5 * t_tot / (math.pi / 4.0)           # 45 deg on K^_r exp(-T_tot s) / (B_x s)
    assert ctrl.tuning['position_gain'] == pytest.approx(k_p)
    assert ctrl.tuning['proxy_viscosity'] == pytest.approx(b_x)
    v_r, x_r = 0.0, SAMPLES[0][3]
    for f, f_d, v, pos in SAMPLES:
        v_r = (8.0 * v_r + (f_d - f) * 0.01) / (8.0 + b_x * 0.01)
        x_r += 0.01 * v_r
        v_ref = v_r + k_p * (x_r - pos)
        u = ctrl.step(f, f_d, v, pos)
        assert ctrl.reference_position == pytest.approx(x_r, rel=1e-12)
        assert ctrl.state.v_x_raw == pytest.approx(v_r, rel=1e-12)
        assert ctrl.state.v_x == pytest.approx(v_ref, rel=1e-9)   # what Theta_s was asked
        assert u == pytest.approx(MODEL.theta_s(v_ref, f), rel=1e-9)


def test_admittance_needs_the_position():
    ctrl = make_controller('admittance', params(), MODEL)
    with pytest.raises(ValueError, match='needs the measured position'):
        ctrl.step(0.0, 200.0, 0.0)


def test_pi_by_hand_and_simc_rule():
    p = params(estimated_deadtime=0.3)
    ctrl = make_controller('pi', p, MODEL)
    theta = 0.3 + RIG_DEADTIME + 0.005
    k = 5e5 * valve_velocity_gain(MODEL, 450.0)
    k_p = 1.0 / (k * 2.0 * theta)
    k_i = k_p / (8.0 * theta)
    assert ctrl.tuning['proportional_gain'] == pytest.approx(k_p)
    assert ctrl.tuning['integral_gain'] == pytest.approx(k_i)
    assert 0.3 < ctrl.tuning['valve_velocity_gain'] < 1.5   # m/s per unit opening, eq. (4)
    integral = 0.0
    for f, f_d, v, _ in SAMPLES:
        integral += 0.01 * (f_d - f)
        u = ctrl.step(f, f_d, v)
        assert u == pytest.approx(k_p * (f_d - f) + k_i * integral, rel=1e-12)
        assert ctrl.state.v_x == 0.0 and ctrl.state.u == u


def test_pi_clamping_anti_windup_holds_the_integral_while_saturated():
    ctrl = make_controller('pi', params(), MODEL, {'proportional_gain': 1e-2,
                                                   'integral_gain': 1e-2})
    assert ctrl.step(0.0, 500.0, 0.0) == 1.0        # 5 + 0.05 > 1: saturated
    assert ctrl.integral == 0.0                     # ... so the integral is held
    ctrl.step(0.0, 500.0, 0.0)
    assert ctrl.integral == 0.0
    u = ctrl.step(510.0, 500.0, 0.0)                # error reverses: integrates again
    assert ctrl.integral == pytest.approx(-0.1) and u == pytest.approx(-0.1 - 1e-3)


# ---------------------------------------------------------------- common interface
@pytest.mark.parametrize('name', BASELINES)
def test_non_finite_input_raises_and_leaves_the_controller_unchanged(name):
    p = params(estimated_deadtime=0.05)
    a, b = make_controller(name, p, MODEL), make_controller(name, p, MODEL)
    for s in SAMPLES[:3]:
        step(a, s)
        step(b, s)
    before = a.state
    for bad in ((math.nan, 200.0, 0.0, 0.1), (0.0, math.inf, 0.0, 0.1),
                (0.0, 200.0, -math.inf, 0.1)):
        with pytest.raises(ValueError, match='non-finite'):
            step(a, bad)
    assert a.state == before
    for s in SAMPLES[3:]:
        assert step(a, s) == step(b, s)


def test_admittance_rejects_a_non_finite_position():
    ctrl = make_controller('admittance', params(), MODEL)
    with pytest.raises(ValueError, match='position=nan'):
        ctrl.step(0.0, 200.0, 0.0, math.nan)
    assert ctrl.reference_position is None


@pytest.mark.parametrize('name', BASELINES)
def test_reset_restarts_like_a_fresh_controller(name):
    p = params(estimated_deadtime=0.05)
    used, fresh = make_controller(name, p, MODEL), make_controller(name, p, MODEL)
    for s in SAMPLES:
        step(used, s)
    used.reset()
    assert used.state.u == 0.0 and used.state.v_x == 0.0
    for s in SAMPLES:
        assert step(used, s) == step(fresh, s)


@pytest.mark.parametrize('name', BASELINES)
def test_state_fields_and_command_range(name):
    ctrl = make_controller(name, params(estimated_deadtime=0.05), MODEL)
    for s in SAMPLES + [(0.0, 1500.0, 0.0, 0.098), (1500.0, 0.0, 0.0, 0.11)]:
        u = step(ctrl, s)
        st = ctrl.state
        assert -1.0 <= u <= 1.0 and st.u == u
        assert (st.f, st.f_d, st.v) == s[:3]
        assert st.branch == BRANCH_OFF and st.limited == 0
        assert (st.bound_min, st.bound_max) == (-math.inf, math.inf)
        if name != 'proxy_large_bx':                # eq. (13) keeps its energies for plots
            assert st.V_RE == 0.0 and st.V_D == 0.0


# ---------------------------------------------------------------- registry
def test_registry_has_the_paper_and_every_baseline():
    # ... and the identification run, the one algorithm of another kind (its own commands).
    assert set(ALGORITHMS) == {'paper', 'identify', *BASELINES}
    assert {n for n, e in ALGORITHMS.items() if e.kind != 'force control'} == {'identify'}
    kinds = {'proxy_large_bx': ProxyLargeBx, 'smith': SmithPredictorProxy,
             'admittance': AdmittanceController, 'pi': PIForceController}
    for name, cls in kinds.items():
        assert isinstance(make_controller(name, params(), MODEL), cls)


def test_registry_rejects_unknown_names_and_options_clearly():
    with pytest.raises(ValueError, match=r"unknown algorithm 'lqr'; choose from \['admittance'"):
        make_controller('lqr', params(), MODEL)
    with pytest.raises(ValueError, match=r"'smith': unknown options \['gain'\]; accepted"):
        make_controller('smith', params(), MODEL, {'gain': 1.0})
    with pytest.raises(ValueError, match="'paper' takes no options"):
        make_controller('paper', params(), MODEL, {'gain': 1.0})


@pytest.mark.parametrize('name, options, match', [
    ('proxy_large_bx', {'proxy_viscosity': -1.0}, 'proxy_viscosity must be > 0'),
    ('proxy_large_bx', {'phase_margin_deg': 200.0}, 'phase_margin_deg must be <= 179'),
    ('smith', {'window': math.nan}, 'window must be a finite number'),
    ('admittance', {'position_gain': 'fast'}, 'position_gain must be a finite number'),
    ('admittance', {'crossover_fraction': 2.0}, 'crossover_fraction must be <= 1'),
    ('pi', {'integral_gain': -1.0}, 'integral_gain must be >= 0'),
    ('pi', {'proportional_gain': True}, 'proportional_gain must be a finite number')])
def test_registry_rejects_bad_option_values_naming_the_option(name, options, match):
    with pytest.raises(ValueError, match=f"algorithm '{name}': option {match}"):
        make_controller(name, params(), MODEL, options)


def test_scenarios_select_baselines_and_their_options_by_name():
    s = Scenario.from_dict({'algorithm': {'name': 'pi', 'operating_force': 300}})
    assert s.algorithm == 'pi' and dict(s.algorithm_options) == {'operating_force': 300}
    with pytest.raises(ValueError, match='unknown options'):
        Scenario.from_dict({'algorithm': {'name': 'pi', 'operating_farce': 300}})


# ---------------------------------------------------------------- closed loop
@pytest.mark.parametrize('name', BASELINES)
def test_each_baseline_settles_on_a_short_rubber_scenario_without_deadtime(name):
    sc = Scenario(controller=params(estimated_deadtime=0.0), deadtime=0.0, algorithm=name,
                  start_time=0.5, duration=6.0,
                  target=TargetProfile.steps([0.0, 300.0], [0.0, 0.5]))
    tr = simulate(sc)
    m = evaluate(tr, sc)
    assert m['contact_losses'] == 0
    assert m['settling_time_max'] < 4.0
    assert m['steady_rms_max'] < 15.0 and m['steady_bias_max_abs'] < 10.0
    assert m['relief_fraction'] == 0.0


@pytest.mark.parametrize('name', sorted(ALGORITHMS))
def test_every_registered_algorithm_satisfies_the_protocol(name):
    import inspect
    from hydro_force_control.algorithms import Algorithm
    entry = ALGORITHMS[name]
    assert isinstance(make_controller(name, params(), MODEL), Algorithm)
    # The registry's options are exactly the class's keyword options (no drift between them).
    accepted = set(inspect.signature(entry.cls.__init__).parameters) - {'self', 'params',
                                                                        'model'}
    assert set(entry.options) == accepted
    assert all(unit and text for unit, text in entry.options.values())
