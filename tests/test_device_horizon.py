"""The device loop as one compiled Function (``hic_device_horizon``, ``sim.device_horizon``) against
the Python loop it replaces (``sim.device.run(..., python_loop=True)``), the reference: bit for bit,
every log, the tank's E_t and the fault bits on every tick, with the sensor's delay and noise, the
wall's loss and the tank, on a diverging run and on a mismatched plant."""

import re
import warnings

import numpy as np
import pytest

import hic_sym
from hic_sym.arm.params import ArmParams
from hic_sym.sim.device import run
from hic_sym.sim.step_size import StepSizeWarning

FIELDS = ("t", "q", "dq", "x", "x_d", "F_e", "F_d", "tau", "Phi", "z", "fault", "E", "tank")


def _pair(**kw):
    """The run through the compiled horizon and through the Python loop."""
    return run("hic", True, **kw), run("hic", True, python_loop=True, **kw)


def _assert_same_bits(a, b):
    assert (a.backend, b.backend) == ("device", "device-loop")
    for k in FIELDS:
        va, vb = getattr(a, k), getattr(b, k)
        # the same SX graph evaluated by two generated functions: no tolerance (NaN where both are)
        assert va.shape == vb.shape and np.array_equal(va, vb, equal_nan=True), k
    assert a.diverged == b.diverged and a.logs == b.logs


@pytest.mark.parametrize("case", [
    {},
    {"F_delay": 1.5, "noise": 0.5},  # two samples interpolated, noisy
    # (3 ticks of delay make the paper's gains chatter on the wall faster than v_max: latched,
    # SR-11; the limit opened, the comparison sees the fault-free run)
    {"F_delay": 3.0, "noise": 0.2, "v_max": 1e3},
    {"t_loss": 2.0, "tank": 1, "E_t0": 2.0, "E_t_max": 5.0},  # the wall gives way; the tank on
    {"F_delay": 0.7, "noise": 1.0, "t_loss": 1.2345, "tank": 1, "E_t0": 1.0, "E_t_max": 4.0,
     "f_c": 50.0,
     "dtau_max": 500.0},
], ids=["paper", "delay-1.5-noise", "delay-3-noise", "loss-tank", "all"])
def test_horizon_is_the_python_loop_bit_for_bit(case):
    """The HIC study, fault-free (never latched; bit 8, a joint past its limit under the JLA task,
    and with dtau_max = 500 N m/s bit 64, the rate limit acting): every output the same bits; the
    tank's E_t moves (the comparison sees it)."""
    case = dict(case)
    sigma = case.pop("noise", 0.0)
    if sigma:
        case["F_noise"] = np.random.default_rng(23).normal(0.0, sigma, (4000, 2))
    a, b = _pair(**case)
    _assert_same_bits(a, b)
    assert a.fault.any() and not (a.fault & 1).any()  # fault bits to compare; never latched
    if "dtau_max" in case:
        assert (a.fault & 64).any()  # the rate limit acts
    if case.get("tank"):
        assert np.ptp(a.tank[:, 0]) > 0.1  # E_t moves (J)
    assert np.isnan(a.tank[:, 1:]).all()  # W_out, W_in: the tick does not integrate them


def test_a_diverging_run_diverges_the_same_way():
    """A wall too stiff for the step: the state goes non-finite, the tick latches (bit 1) on the
    same ticks, and both runs report the same divergence (raised by default, kept on request)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StepSizeWarning)  # the point of the run
        # (v_max opened: the speed limit would latch the run before its state goes non-finite)
        # (1e11 N/m: non-finite at step 54; 1e8 is chaotic, finite or not by the last bits)
        a, b = _pair(K_e=1e11, E_max=None, p_max=None, v_max=1e9, raise_on_divergence=False)
        # the kept run's, raised alike
        step = re.search(r"non-finite at step (\d+)", a.diverged).group(1)
        with pytest.raises(hic_sym.SimulationError, match=f"non-finite at step {step} "):
            run("hic", True, K_e=1e11, E_max=None, p_max=None, v_max=1e9)
    _assert_same_bits(a, b)
    assert "non-finite" in a.diverged and (a.fault & 1).sum() > 1000 and np.isnan(a.q).any()


def test_mismatched_plant_steps_the_plant_and_ticks_the_controller():
    """The plant heavier than the controller's model: the horizon steps the plant's arm and ticks
    the controller's, as the loop does (swapped, the runs would differ), and the plant change is
    visible."""
    p = ArmParams.paper()
    heavy = ArmParams(**{**p.as_dict(), "masses": tuple(1.2 * m for m in p.masses),
                         "inertias": tuple(1.2 * i for i in p.inertias)})
    a, b = _pair(plant=heavy, T=1.0)
    _assert_same_bits(a, b)
    assert np.abs(a.q - run("hic", True, T=1.0).q).max() > 1e-4  # (rad)


def test_simulate_tick_takes_the_horizon_and_the_loop_on_request():
    """``simulate(sampling="tick")`` runs the compiled horizon; ``python_loop=True`` the reference
    loop."""
    a = hic_sym.simulate("hic", sampling="tick", T=1.0)
    b = hic_sym.simulate("hic", sampling="tick", T=1.0, python_loop=True)
    _assert_same_bits(a, b)


@pytest.mark.parametrize("field, value", [("f_c", 600.0), ("dtau_max", -1.0), ("k_stale", 0.0)])
def test_bad_tick_parameter_is_refused_by_name(field, value):
    """The horizon checks the tick's parameters as ``Device`` does: a ValueError naming the
    field."""
    with pytest.raises(ValueError, match=field):
        run("hic", True, T=0.01, **{field: value})


@pytest.mark.slow
def test_sensor_counter_wraps_as_the_device_takes_it():
    """65 600 ticks (h = 10 ms, f_c below its Nyquist 50 Hz): the sensor's counter passes 2^16 and
    wraps to 0 as ``Device.tick`` takes it (a counter of 65536 is out of range and would latch); the
    same bits as the loop's, never latched."""
    a, b = (run("ic", True, h=0.01, T=656.0, f_c=40.0, python_loop=pl) for pl in (False, True))
    _assert_same_bits(a, b)
    assert not (a.fault & 1).any()
