"""
Tests of the orifice-level plant (``hydro_force_control.sim.plant``).

Expected values come from the physics (Table 1, the design notes), from the independent
quasi-static model of ``hydraulics.py`` or from an independent stiff solver (scipy Radau), never
from the plant's own printed output.
"""

import dataclasses
import math
import time

from hydro_force_control.hydraulics import ActuatorParams, QuasiStaticModel
from hydro_force_control.ros.nodegraph import LAUNCH_ARGUMENTS, launch_arguments
from hydro_force_control.ros.parameters import plant_specs
from hydro_force_control.sim import plant as plant_module
from hydro_force_control.sim.plant import HydraulicPlant, Measurement, PlantParams, Truth
from hydro_force_control.tools.experiments import main as experiments_main
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

TABLE1 = ActuatorParams()
F_HM = TABLE1.A_h * TABLE1.P_hM
F_RM = TABLE1.A_r * TABLE1.P_rM


def force(head, rod):
    return TABLE1.A_h * head - TABLE1.A_r * rod


def run_profile(plant, profile, period=0.01):
    """Apply ``[(u, duration), ...]`` in ``period`` chunks; return the truths after each chunk."""
    out = []
    for u, duration in profile:
        for _ in range(round(duration / period)):
            plant.advance(u, period)
            out.append(plant.truth())
    return out


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize('name, value', [
    ('mass', -1.0),
    ('mass', float('nan')),
    ('viscosity', -5.0),
    ('internal_step', 0.0),
    ('flow_gain', 0.0),
    ('air_fraction', 0.5),
    ('spool_damping', float('inf')),
    ('environment', 'wood'),
    ('noise_seed', -3),
    ('noise_seed', 1.5),
    ('contact_position', 0.3),
    ('initial_position', 0.25),
    ('initial_head_pressure', 3.0e6),
    ('encoder_resolution', 0.0),
    ('actuator', 'table1'),
    ('pressure_sensor_time_constant', -1e-3),
    ('environment_relaxation_time', 0.0),
    ('environment_relaxation_stiffness', -1.0),
    ('flow_gain_at_knee', 0.0),
])
def test_validation_error_names_the_field(name, value):
    with pytest.raises(ValueError, match=f'^{name} must'):
        PlantParams(**{name: value})


def test_preset_rejects_unknown_names():
    with pytest.raises(ValueError, match='^name must'):
        PlantParams.preset('garage')
    with pytest.raises(ValueError, match='^environment must'):
        PlantParams.preset('ideal', environment='wood')


def test_fields_carry_metadata_for_parameter_tables():
    # The same spec.param declaration as the actuator's and the controller's fields.
    declared = {'description', 'unit', 'min', 'max', 'min_open', 'read_only'}
    assert all(set(f.metadata) == declared for f in dataclasses.fields(ActuatorParams))
    for f in dataclasses.fields(PlantParams):
        if f.name == 'actuator':
            continue
        extra = {'choices'} if f.name == 'environment' else set()
        assert set(f.metadata) == declared | extra, f.name
        assert f.metadata['description'], f.name


def test_presets_follow_the_design_note():
    assert PlantParams.preset_names() == ('paper_lab', 'ideal')
    assert PlantParams.environment_names() == ('free', 'rubber', 'steel')
    ideal = PlantParams.preset('ideal')
    assert ideal.flow_gain == 1.0 and ideal.air_fraction == 0.0
    assert ideal.coulomb_friction == 0.0 and ideal.pressure_noise_std == 0.0
    # 1/(1/1.6 + 1/4.8) GPa = 1.2 GPa, the modulus behind the design note's W_0 = 6.6e6 N/m.
    e = 1.0 / (1.0 / ideal.oil_bulk_modulus + 1.0 / ideal.hose_bulk_modulus)
    assert e == pytest.approx(1.2e9, rel=1e-9)
    lab = PlantParams.preset('paper_lab', environment='steel')
    assert lab.flow_gain < 1.0 and lab.air_fraction > 0.0
    assert lab.environment_stiffness == pytest.approx(1e6)
    rubber = PlantParams.preset('paper_lab')
    assert rubber.environment == 'rubber' and rubber.environment_stiffness == 5e5
    assert rubber.mass == 6.0 and rubber.encoder_resolution == 5e-6
    # The rod starts a little short of the contact, within the stroke.
    assert 0.0 < rubber.contact_position - rubber.initial_position < 0.01
    assert rubber.actuator == TABLE1
    assert PlantParams.preset('ideal', mass=7.0).mass == 7.0


def test_a_preset_added_to_the_mapping_is_accepted_and_listed_everywhere(monkeypatch, capsys):
    monkeypatch.setitem(plant_module.PRESETS, 'test_rig', {'mass': 7.5, 'flow_gain': 0.4})
    rig = PlantParams.preset('test_rig', environment='steel')
    assert rig.mass == 7.5 and rig.flow_gain == 0.4 and rig.environment_stiffness == 1e6
    assert PlantParams.preset_names() == ('paper_lab', 'ideal', 'test_rig')
    with pytest.raises(ValueError, match=r"^name must be one of \('paper_lab', 'ideal', "
                                         r"'test_rig'\), got 'garage'"):
        PlantParams.preset('garage')
    rows = {s.name: s for s in plant_specs('test_rig', 'steel')}
    assert rows['preset'].description.endswith('(paper_lab, ideal, test_rig)')
    assert rows['mass'].default == 7.5
    assert launch_arguments()['preset'][1] == 'Plant preset: paper_lab, ideal or test_rig'
    with pytest.raises(SystemExit):
        experiments_main(['--help'])
    assert 'paper_lab, ideal or test_rig' in ' '.join(capsys.readouterr().out.split())


def test_an_environment_added_to_the_mapping_is_accepted_and_listed(monkeypatch):
    monkeypatch.setitem(plant_module.ENVIRONMENTS, 'wall',
                        {'environment_stiffness': 2e7, 'environment_damping': 800.0})
    wall = PlantParams.preset('paper_lab', environment='wall')
    assert wall.environment_stiffness == 2e7 and wall.environment_damping == 800.0
    assert PlantParams(environment='wall').environment == 'wall'
    assert PlantParams.environment_names() == ('free', 'rubber', 'steel', 'wall')
    with pytest.raises(ValueError, match=r"^environment must be one of \('free', 'rubber', "
                                         r"'steel', 'wall'\), got 'wood'"):
        PlantParams(environment='wood')
    assert launch_arguments()['environment'][1] == 'Plant environment: free, rubber, steel or wall'
    # The plant's contact model takes the new kind as a contact (only 'free' has none).
    plant = HydraulicPlant(wall.replace(initial_position=wall.contact_position + 1e-4,
                                        pressure_noise_std=0.0))
    assert plant.truth().contact_force == pytest.approx(2e7 * 1e-4)


def test_the_shipped_descriptions_are_built_from_the_mappings():
    assert LAUNCH_ARGUMENTS == launch_arguments()
    rows = {s.name: s for s in plant_specs()}
    assert rows['preset'].description == ('PlantParams preset supplying the defaults '
                                          '(paper_lab, ideal)')
    assert rows['environment'].description.startswith(
        "environment kind: 'free', 'rubber' or 'steel'")


def test_preset_names_of_the_wrong_type_fail_with_a_value_error():
    for bad in (['ideal'], None, 3):
        with pytest.raises(ValueError, match='^name must'):
            PlantParams.preset(bad)
        with pytest.raises(ValueError, match='^environment must'):
            PlantParams.preset('ideal', environment=bad)


# --------------------------------------------------------------------------- API basics
def test_advance_rejects_non_finite_command_and_clips():
    plant = HydraulicPlant(PlantParams.preset('ideal', environment='free'))
    for bad in (float('nan'), float('inf'), None, 'a'):
        with pytest.raises(ValueError, match='^u must'):
            plant.advance(bad, 0.01)
    with pytest.raises(ValueError, match='^duration must'):
        plant.advance(0.0, -0.01)
    a = HydraulicPlant(PlantParams.preset('ideal', environment='free'))
    b = HydraulicPlant(PlantParams.preset('ideal', environment='free'))
    for _ in range(10):
        a.advance(5.0, 0.01)
        b.advance(1.0, 0.01)
    assert a.truth() == b.truth()
    assert a.time == pytest.approx(0.1, abs=1e-12)
    assert isinstance(a.measure(), Measurement) and isinstance(a.truth(), Truth)


def test_determinism_and_reset():
    params = PlantParams.preset('paper_lab')

    def closed_loop(plant):
        log = []
        for _ in range(150):
            m = plant.measure()
            u = 2e-5 * (400.0 - force(m.head_pressure, m.rod_pressure))
            plant.advance(u, 0.01)
            log.append((plant.measure(), plant.truth()))
        return log

    first = HydraulicPlant(params)
    run1 = closed_loop(first)
    run2 = closed_loop(HydraulicPlant(params))
    assert run1 == run2  # bit-identical, including the seeded sensor noise
    first.reset()
    assert first.time == 0.0
    assert closed_loop(first) == run1


def test_noise_is_seeded_and_has_the_configured_std():
    def noise(seed, std=2e3, n=2000):
        plant = HydraulicPlant(PlantParams.preset('paper_lab', environment='free',
                                                  noise_seed=seed, pressure_noise_std=std))
        out = []
        for _ in range(n):
            plant.advance(0.0, 0.01)
            m, t = plant.measure(), plant.truth()
            out.append((m.head_pressure - t.head_pressure, m.rod_pressure - t.rod_pressure))
        return np.array(out)

    a, b, c = noise(1), noise(1), noise(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # Sample std of 4000 normal draws is within ~3.5 % (3 sigma of 1/sqrt(2n)) of the true std.
    assert np.std(a) == pytest.approx(2e3, rel=0.035)
    assert abs(np.mean(a)) < 3 * 2e3 / math.sqrt(a.size)
    assert np.all(noise(1, std=0.0, n=20) == 0.0)


def test_encoder_is_quantised_to_5_um():
    plant = HydraulicPlant(PlantParams.preset('paper_lab', environment='free'))
    res = 5e-6
    seen = set()
    for _ in range(300):
        plant.advance(0.004, 0.001)  # slow motion, a few um per sample
        m, t = plant.measure(), plant.truth()
        counts = m.position / res
        assert counts == pytest.approx(round(counts), abs=1e-6)
        # count * res may exceed p by one ulp when p sits exactly on a count (1e-12 m).
        assert -1e-12 <= t.position - m.position < res * (1 + 1e-6)
        seen.add(round(counts))
    assert len(seen) > 5  # it did move through several counts


def test_measurement_reports_gauge_pressures_without_noise_in_ideal():
    plant = HydraulicPlant(PlantParams.preset('ideal'))
    plant.advance(0.03, 0.2)
    m, t = plant.measure(), plant.truth()
    assert (m.head_pressure, m.rod_pressure) == (t.head_pressure, t.rod_pressure)
    assert m.t == t.t == plant.time
    assert t.hydraulic_force == pytest.approx(force(t.head_pressure, t.rod_pressure))


# --------------------------------------------------------------------------- circuit limits
def test_standby_pump_pressure_sits_on_the_relief_override():
    # u = 0: the pump flow leaves through the bleed and the relief (linear over the override).
    params = PlantParams.preset('ideal', environment='free')
    plant = HydraulicPlant(params)
    plant.advance(0.0, 0.05)
    cbub = TABLE1.flow_coefficient(TABLE1.a_b) * TABLE1.u_b
    k = TABLE1.Q / params.relief_override
    expected = brentq(lambda p: cbub * math.sqrt(p) + k * (p - TABLE1.P_M) - TABLE1.Q,
                      TABLE1.P_M, TABLE1.P_M + params.relief_override)
    assert plant.truth().pump_pressure == pytest.approx(expected, abs=5.0)


@pytest.mark.parametrize('preset', ['paper_lab', 'ideal'])
def test_pressures_stay_non_negative_and_within_the_reliefs(preset):
    params = PlantParams.preset(preset, environment='steel')
    override = params.relief_override
    plant = HydraulicPlant(params)
    # Press on steel at full opening (head relief), retract onto the end stop (rod relief),
    # then extend again and press.
    truths = run_profile(plant, [(1.0, 0.5), (-1.0, 0.5), (1.0, 0.5)], period=0.002)
    ps = np.array([t.pump_pressure for t in truths])
    ph = np.array([t.head_pressure for t in truths])
    pr = np.array([t.rod_pressure for t in truths])
    assert ps.min() >= 0.0 and ph.min() >= 0.0 and pr.min() >= 0.0
    assert ps.max() <= TABLE1.P_M + override
    assert ph.max() <= TABLE1.P_hM + override
    assert pr.max() <= TABLE1.P_rM + override
    f = np.array([t.hydraulic_force for t in truths])
    assert f.max() <= F_HM + TABLE1.A_h * override
    assert f.min() >= -F_RM - TABLE1.A_r * override
    pressing = truths[240]  # t = 0.48 s, u = +1 against steel for a while
    assert pressing.in_contact and pressing.at_relief
    # At the head relief: force within the override (minus the load-check cracking) of F_hM.
    assert pressing.hydraulic_force > F_HM - TABLE1.A_h * params.load_check_cracking_pressure
    retracted = truths[490]  # rod on the lower end stop, rod side at the relief
    assert retracted.position < 1e-4 and retracted.at_relief
    assert retracted.rod_pressure > TABLE1.P_rM and retracted.head_pressure < 1e4


def test_make_up_check_holds_the_cavitating_chamber_at_tank():
    # An external force pulls the rod out faster than the meter-in valve can fill the head.
    params = PlantParams.preset('paper_lab', environment='free', external_force=1000.0,
                                initial_position=0.05)
    plant = HydraulicPlant(params)
    truths = run_profile(plant, [(0.02, 0.5)], period=0.001)
    assert min(t.head_pressure for t in truths) >= 0.0
    assert truths[-1].head_pressure == 0.0  # make-up open
    assert truths[-1].velocity > 0.0


# --------------------------------------------------------------------------- E0 deadtime
@pytest.mark.parametrize('u', [1.0, -1.0])
def test_free_space_step_moves_the_rod_after_about_30_ms(u):
    plant = HydraulicPlant(PlantParams.preset('paper_lab', environment='free'))
    free_speed = 0.49  # m/s, Lambda(1, 0) of design note 11 (retraction is faster)
    onset = None
    while plant.time < 0.15:
        plant.advance(u, 0.001)
        v = plant.truth().velocity
        if onset is None and u * v > 0.1 * free_speed:
            onset = plant.time
        assert u * v > -1e-3  # never moves the wrong way
    assert onset is not None and 0.02 <= onset <= 0.04  # paper Sec. 5.2: about 0.03 s
    assert u * plant.truth().velocity > 0.6 * free_speed


# --------------------------------------------------------------------------- quasi-static
@pytest.mark.parametrize('u, g', [
    (0.02, -1000.0), (0.05, -300.0), (0.02, 400.0), (-0.02, 1000.0), (-0.05, 200.0),
    (1.0, 0.0),
])
def test_steady_slow_motion_agrees_with_gamma_and_lambda(u, g):
    """
    At steady motion the plant sits on the quasi-static graph (eq. 5).

    No viscosity, so ``f = -g`` exactly (eq. 10b at steady velocity). The remaining differences
    are the plant's regularisation and relief override, bounded per orifice with pressure drop
    ``dP`` by ``p_cr^2 / (2 dP)`` in pressure (relative ``p_cr^2 / (4 dP^2)`` in flow) and by the
    override in the pump pressure.
    """
    params = PlantParams.preset('ideal', environment='free', viscosity=0.0,
                                relief_override=1e3, external_force=g, transport_delay=0.0,
                                initial_position=0.01 if u == 1.0 else 0.1)
    plant = HydraulicPlant(params)
    settle = 0.1 if u == 1.0 else 0.5
    plant.advance(u, settle)
    p1 = plant.truth().position
    plant.advance(u, 0.1)
    t = plant.truth()
    v = (t.position - p1) / 0.1
    assert t.velocity == pytest.approx(v, rel=1e-6)  # steady
    model = QuasiStaticModel(params.actuator)
    if u > 0:
        drops = (t.pump_pressure - t.head_pressure, t.rod_pressure)
    else:
        drops = (t.pump_pressure - t.rod_pressure, t.head_pressure)
    dp = min(drops)
    pcr, ovr = params.transition_pressure, params.relief_override
    rel = pcr ** 2 / (2 * dp ** 2) + ovr / (2 * dp) + 1e-4
    f_tol = (TABLE1.A_h + TABLE1.A_r) * pcr ** 2 / dp + TABLE1.A_h * ovr + 0.05
    assert t.hydraulic_force == pytest.approx(-g, abs=1e-6)
    v_lo, v_hi = model.lam(u, -g)
    assert v_lo == v_hi
    assert v == pytest.approx(v_lo, rel=rel)
    f_lo, f_hi = model.gamma(v, u)
    assert t.hydraulic_force == pytest.approx(f_lo, abs=f_tol)
    if abs(u) < 1.0:
        assert model.theta_s(v, t.hydraulic_force) == pytest.approx(u, rel=rel)


# --------------------------------------------------------------------------- numerics
PRESS_PROFILE = [(0.05, 0.15), (0.005, 0.3), (-0.004, 0.2), (0.0, 0.1)]


@pytest.mark.parametrize('environment', ['rubber', 'steel'])
def test_step_refinement_changes_the_contact_force_trace_little(environment):
    # Open loop: approach, press on the block, creep, back off a little, hold.
    base = PlantParams.preset('paper_lab', environment=environment)
    traces = {}
    for h in (1e-3, 5e-4, 2.5e-4):
        plant = HydraulicPlant(base.replace(internal_step=h))
        traces[h] = np.array([t.contact_force for t in run_profile(plant, PRESS_PROFILE)])
    peak = traces[2.5e-4].max()
    assert peak > 300.0  # it did press
    d_default = np.sqrt(np.mean((traces[1e-3] - traces[5e-4]) ** 2))
    d_fine = np.sqrt(np.mean((traces[5e-4] - traces[2.5e-4]) ** 2))
    # Halving the default step changes the trace by < 1 % of the peak force (RMS).
    assert d_default < 0.01 * peak
    # Backward Euler is first order: halving the step again about halves the change.
    assert 1.5 < d_default / d_fine < 3.0


@pytest.mark.parametrize('relaxation', [0.0, 3e5])
def test_agrees_with_a_stiff_reference_solver(relaxation):
    # Smooth configuration: no transport delay (not an ODE), no friction, spool inside its limits;
    # entrained air on, so derivatives() and the stepper must agree on the air model (and, with
    # a relaxing branch in the rubber, on its law and its backward-Euler update).
    params = PlantParams.preset('ideal', environment='rubber', transport_delay=0.0,
                                air_fraction=0.005,
                                environment_relaxation_stiffness=relaxation,
                                environment_relaxation_time=0.05)
    segments = [(0.06, 0.1), (0.01, 0.1), (-0.005, 0.1)]
    ref_plant = HydraulicPlant(params)
    y = np.array(ref_plant.state())
    reference = []
    atol = [1e-2, 1e-2, 1e-2, 1e-10, 1e-9, 1e-9, 1e-7, 1e-10]
    for u, duration in segments:
        for _ in range(round(duration / 0.01)):
            sol = solve_ivp(lambda t, s: ref_plant.derivatives(s, u), (0.0, 0.01), y,
                            method='Radau', rtol=1e-8, atol=atol)
            assert sol.success
            y = sol.y[:, -1]
            reference.append(y)
    reference = np.array(reference)
    f_ref = force(reference[:, 1], reference[:, 2])
    assert f_ref.max() > 1000.0  # pressed into the rubber block

    errors = {}
    for h in (1e-3, 2.5e-4):
        plant = HydraulicPlant(params.replace(internal_step=h))
        states = []
        for u, duration in segments:
            for _ in range(round(duration / 0.01)):
                plant.advance(u, 0.01)
                states.append(plant.state())
        states = np.array(states)
        f = force(states[:, 1], states[:, 2])
        errors[h] = (np.sqrt(np.mean((f - f_ref) ** 2)),
                     np.max(np.abs(states[:, 3] - reference[:, 3])))
    f_err, p_err = errors[1e-3]
    assert f_err < 0.01 * f_ref.max()
    assert p_err < 5e-5  # 1/20 of the ~1 mm compression
    # Convergence towards the reference (first order, slower in the fast impact transient).
    assert errors[2.5e-4][0] < 0.7 * f_err
    assert errors[2.5e-4][1] < 0.4 * p_err


def test_derivatives_match_the_quasi_static_balance_at_rest():
    # Spool closed, rod at rest, no contact: chambers isolated, the pump line at standby.
    plant = HydraulicPlant(PlantParams.preset('ideal', environment='free'))
    plant.advance(0.0, 0.05)
    d = plant.derivatives(plant.state(), 0.0)
    assert d[1] == 0.0 and d[2] == 0.0 and d[3] == 0.0
    assert abs(d[0]) < 1.0  # Pa/s: settled
    assert abs(d[4]) < 1e-9


# --------------------------------------------------------------------------- environment
def test_environment_pushes_but_never_pulls():
    params = PlantParams.preset('paper_lab', environment='rubber')
    plant = HydraulicPlant(params)
    k, b, p0 = params.environment_stiffness, params.environment_damping, params.contact_position
    truths = run_profile(plant, [(0.1, 0.15), (-1.0, 0.08)], period=0.0005)
    separating = 0
    for t in truths:
        assert t.contact_force >= 0.0
        d = t.position - p0
        expected = max(0.0, k * d + b * t.velocity) if d > 0.0 else 0.0
        assert t.contact_force == pytest.approx(expected, abs=1e-9)
        assert t.in_contact == (d > 0.0)
        if d > 0.0 and k * d + b * t.velocity < 0.0:
            separating += 1
    assert max(t.contact_force for t in truths) > 300.0
    assert separating > 0  # the block let go while still compressed: it did not pull
    assert truths[-1].position < p0


def test_free_space_has_no_contact_force():
    plant = HydraulicPlant(PlantParams.preset('paper_lab', environment='free'))
    truths = run_profile(plant, [(0.1, 0.5)])
    assert all(t.contact_force == 0.0 and not t.in_contact for t in truths)
    assert truths[-1].position > 0.11


# --------------------------------------------------------------------------- performance
def test_advance_runs_well_over_20x_real_time():
    """30 simulated s of a proportional force loop on the rubber block, T = 0.01 s."""
    plant = HydraulicPlant(PlantParams.preset('paper_lab'))
    steps = 3000
    start = time.process_time()
    for _ in range(steps):
        m = plant.measure()
        plant.advance(2e-5 * (500.0 - force(m.head_pressure, m.rod_pressure)), 0.01)
    cpu = time.process_time() - start
    per_call = cpu / steps
    print(f'advance(u, 0.01): {per_call * 1e3:.3f} ms, real-time factor {0.01 / per_call:.0f}x')
    assert per_call < 0.5e-3  # >= 20x real time
    assert plant.truth().contact_force == pytest.approx(500.0, abs=25.0)


# --------------------------------------------------------------------------- physics checks
@pytest.mark.parametrize('preset', ['paper_lab', 'ideal'])
def test_closed_valve_stiffness_matches_eq7_with_entrained_air(preset):
    """
    With the spool closed, a small external force compresses the oil columns by g / W.

    ``W = E(P_h) A_h^2 / V_h + E(P_r) A_r^2 / V_r`` (paper Sec. 2.3) with the isothermal
    entrained-air modulus ``1/E = 1/E_oil + 1/E_hose + a0 p_atm / (P + p_atm)^2``.
    """
    params = PlantParams.preset(preset, environment='free', external_force=20.0,
                                coulomb_friction=0.0, stribeck_friction=0.0, viscosity=3000.0)
    plant = HydraulicPlant(params)
    p_init = plant.truth().position
    ph, pr = params.initial_head_pressure, params.initial_head_pressure * TABLE1.A_h / TABLE1.A_r

    def modulus(p):
        return 1.0 / (1.0 / params.oil_bulk_modulus + 1.0 / params.hose_bulk_modulus
                      + params.air_fraction * 101325.0 / (p + 101325.0) ** 2)

    v_h = params.head_dead_volume + TABLE1.A_h * p_init
    v_r = params.rod_dead_volume + TABLE1.A_r * (params.stroke - p_init)
    w = modulus(ph) * TABLE1.A_h ** 2 / v_h + modulus(pr) * TABLE1.A_r ** 2 / v_r
    plant.advance(0.0, 1.0)
    t = plant.truth()
    assert t.position - p_init == pytest.approx(20.0 / w, rel=0.03)
    assert t.hydraulic_force == pytest.approx(-20.0, abs=0.05)


def test_per_environment_preset_values_apply_on_their_environment_only(monkeypatch):
    monkeypatch.setitem(plant_module.PRESETS, 'test_rig', {
        'flow_gain': 0.4,
        'environments': {'rubber': {'environment_damping': 1500.0},
                         'steel': {'environment_stiffness': 9e5}}})
    rubber = PlantParams.preset('test_rig')
    steel = PlantParams.preset('test_rig', environment='steel')
    assert rubber.environment_damping == 1500.0 and rubber.environment_stiffness == 5e5
    assert steel.environment_damping == 500.0 and steel.environment_stiffness == 9e5
    assert rubber.flow_gain == steel.flow_gain == 0.4
    assert PlantParams.preset('test_rig', environment_damping=700.0).environment_damping == 700.0
    assert plant_module.PRESETS['test_rig']['environments']['rubber']   # not consumed


def test_pressure_sensors_lag_the_chamber_pressures_by_their_time_constant():
    # A valve step pressurises the chambers within milliseconds; a 5 ms sensor reports the
    # first-order lagged pressure (exact per internal step), the ideal sensor the pressure itself.
    tau = 0.005
    base = PlantParams.preset('paper_lab', pressure_noise_std=0.0)
    lagging = HydraulicPlant(base.replace(pressure_sensor_time_constant=tau))
    ideal = HydraulicPlant(base)
    h = base.internal_step
    a = -math.expm1(-h / tau)
    expected_h, expected_r = lagging.measure().head_pressure, lagging.measure().rod_pressure
    largest_lag = 0.0
    for k in range(200):
        u = 0.05 if k < 100 else -0.05
        lagging.advance(u, h)
        ideal.advance(u, h)
        truth = lagging.truth()
        expected_h += a * (truth.head_pressure - expected_h)
        expected_r += a * (truth.rod_pressure - expected_r)
        m = lagging.measure()
        assert m.head_pressure == pytest.approx(expected_h, abs=1e-6)
        assert m.rod_pressure == pytest.approx(expected_r, abs=1e-6)
        assert ideal.measure().head_pressure == ideal.truth().head_pressure
        largest_lag = max(largest_lag, abs(m.head_pressure - truth.head_pressure))
    assert largest_lag > 1e4           # the step moved the pressure faster than the sensor


def test_relaxing_rubber_is_stiffer_at_first_then_relaxes_to_its_static_stiffness():
    """
    A Maxwell branch ``K_m`` / ``tau`` in parallel with the rubber's ``K_r``.

    The rod starts 1 mm into the block (just compressed, the branch unrelaxed) with the valve
    closed and is pushed back by the block against the oil. The contact force starts at
    ``(K_r + K_m) d``; along the motion the branch force is ``K_m (d - z)`` with
    ``z' = (d - z) / tau``, integrated here exactly for ``d`` linear between samples; at rest it
    has relaxed and the block is as stiff as its static ``K_r``.
    """
    k_m, tau, h = 4e5, 0.1, 1e-4
    params = PlantParams.preset('paper_lab', pressure_noise_std=0.0, coulomb_friction=0.0,
                                stribeck_friction=0.0, environment_damping=0.0,
                                environment_relaxation_stiffness=k_m,
                                environment_relaxation_time=tau, internal_step=h)
    params = params.replace(initial_position=params.contact_position + 1e-3)
    plant = HydraulicPlant(params)
    k_r, p0 = params.environment_stiffness, params.contact_position
    assert plant.truth().contact_force == pytest.approx((k_r + k_m) * 1e-3)
    d0, z = 1e-3, 0.0
    for _ in range(round(1.0 / h)):
        plant.advance(0.0, h)
        t = plant.truth()
        d1 = t.position - p0
        slope = (d1 - d0) / h
        z = d1 - tau * slope + (z - d0 + tau * slope) * math.exp(-h / tau)
        d0 = d1
        assert t.contact_force == pytest.approx(k_r * d1 + k_m * (d1 - z),
                                                abs=2e-3 * k_m * 1e-3)
    assert d1 < 0.9e-3                          # the block pushed the rod back on the oil
    assert abs(d1 - z) < 1e-3 * d1              # relaxed after 10 tau
    assert t.contact_force == pytest.approx(k_r * d1, rel=1e-3)


def test_flow_gain_curve_passes_through_the_knee():
    # Piecewise-linear gain of the opening: g at 0, flow_gain_at_knee at the knee, 1 at full.
    def speed(u, **kw):
        params = PlantParams.preset('ideal', environment='free', transport_delay=0.0,
                                    initial_position=0.05, **kw)
        plant = HydraulicPlant(params)
        plant.advance(u, 0.4)
        return plant.truth().velocity

    curve = {'flow_gain': 0.4, 'flow_gain_knee': 0.01, 'flow_gain_at_knee': 0.8}
    for u, gain in ((0.005, 0.6), (0.01, 0.8), (0.02, 0.8 + 0.2 * 0.01 / 0.99)):
        assert speed(u, **curve) == pytest.approx(speed(u) * gain, rel=0.01), u
    # The default knee value 1 is the former law: g at 0, linear to 1 at the knee.
    assert speed(0.02, flow_gain=0.4, flow_gain_knee=0.04) == pytest.approx(
        speed(0.02) * 0.7, rel=0.01)


def test_flow_gain_and_dead_zone_scale_small_openings():
    # Main piece of Lambda is linear in the opening (design note 9): v = c a sqrt(...).
    def speed(**kw):
        params = PlantParams.preset('ideal', environment='free', transport_delay=0.0,
                                    initial_position=0.05, **kw)
        plant = HydraulicPlant(params)
        plant.advance(0.02, 0.4)
        return plant.truth().velocity

    nominal = speed()
    g = 0.5
    # Effective opening u (g + (1 - g) u / knee) with knee = 1.
    assert speed(flow_gain=g) == pytest.approx(nominal * (g + (1 - g) * 0.02), rel=0.01)
    # A dead zone wider than the command blocks the flow.
    assert abs(speed(spool_dead_zone=0.03)) < 1e-6
