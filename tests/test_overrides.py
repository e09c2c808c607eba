"""A run's overrides in bundles (``sim.overrides``): a bundle and the flat keywords it stands for
make the same run, bit for bit; a flat keyword beside its bundle is applied on top; a bundle of the
wrong kind, or with an unknown key, is refused naming it; a gains bundle's selectors must be the
run's."""

from __future__ import annotations

import numpy as np
import pytest

import hic_sym
from hic_sym.control.gain_spec import GAIN_NAMES
from hic_sym.control.gains import ControllerGains
from hic_sym.control.tank import TankParams
from hic_sym.sim.environment import WallParams
from hic_sym.sim.overrides import OVERRIDES, SensorParams, TickParams, group
from hic_sym.sim.runs import prepare


def _same(a, b):
    assert a.args.keys() == b.args.keys()
    for k in a.args:
        # the horizon's inputs, bit for bit
        np.testing.assert_array_equal(a.args[k], b.args[k], err_msg=k)
    assert a.gains == b.gains and a.sc == b.sc and a.sampling == b.sampling


def test_bundles_make_the_run_their_keywords_make():
    # the HIC scenario's selectors: S = (1, 0), jla on
    g = ControllerGains.paper(3).with_changes(S=(1.0, 0.0), W_v=(0.5, 1.0, 2.0),
                                              K_d=(4000.0, 3000.0))
    flat = {f: getattr(g, f) for f in GAIN_NAMES if f not in ("S", "jla")}
    noise = np.random.default_rng(3).normal(0.0, 0.5, (4000, 2))
    for tick, sensor in (({"f_c": 50.0, "k_stale": 5}, {"F_delay": 1.5, "F_noise": noise}),
                         (TickParams(f_c=50.0, k_stale=5), SensorParams(1.5, noise))):
        bundled = prepare("hic", True, {"gains": g, "tank": TankParams(tank=1.0, E_t0=0.2),
                                        "sampling": "tick", "tick": tick, "sensor": sensor,
                                        "wall": WallParams(y_wall=0.25, K_e=2e4, B_e=5.0)})
        keywords = prepare("hic", True, {**flat, "tank": 1.0, "E_t0": 0.2, "sampling": "tick",
                                         "f_c": 50.0, "k_stale": 5,
                                         "F_delay": 1.5, "F_noise": noise, "y_wall": 0.25,
                                         "K_e": 2e4, "B_e": 5.0})
        _same(bundled, keywords)


def test_a_gains_bundle_with_other_selectors_is_refused_not_dropped():
    """gains= must agree with the run on S and jla (the scenario's, or given by name beside it): a
    bundle whose selectors differ is refused naming the field and both values, never silently
    replaced by the scenario's (nor turning the HIC scenario into the IC one)."""
    g = ControllerGains.paper(3)  # S = (1, 1), jla = 1
    with pytest.raises(ValueError, match=r"the bundle's S = \(1.0, 1.0\) is not the run's S = "
                                         r"\(1.0, 0.0\) \(the 'hic' scenario's"):
        prepare("hic", True, {"gains": g})
    with pytest.raises(ValueError, match=r"the bundle's jla = 1.0 is not the run's jla = 0.0"):
        prepare("hic", False, {"gains": g.with_changes(S=(1.0, 0.0))})
    # the scenario's own: accepted, and the run's selectors are the bundle's
    p = prepare("hic", False, {"gains": g.with_changes(S=(1.0, 0.0), jla=0.0)})
    assert p.gains.S == (1.0, 0.0) and p.gains.jla == 0.0
    # given by name beside it, S and jla are the run's (on top of the bundle, as every keyword)
    p = prepare("hic", False, {"gains": g, "S": (1.0, 1.0), "jla": 1.0})
    assert p.gains.S == (1.0, 1.0) and p.gains.jla == 1.0
    # the IC scenario's selectors are the paper's
    assert prepare("ic", True, {"gains": g}).gains == g


def test_tick_and_sensor_bundles_are_typed():
    """TickParams and SensorParams: frozen, a field per parameter (None: not given), an unknown
    one refused naming it."""
    import dataclasses

    from hic_sym.control.tick import TICK_PARAMS

    assert tuple(f.name for f in dataclasses.fields(TickParams)) == TICK_PARAMS
    assert tuple(f.name for f in dataclasses.fields(SensorParams)) == ("F_delay", "F_noise")
    with pytest.raises(dataclasses.FrozenInstanceError):
        TickParams().f_c = 1.0
    for cls in (TickParams, SensorParams):
        with pytest.raises(TypeError, match="unexpected keyword argument 'fc'"):
            cls(fc=50.0)
    assert group({"tick": TickParams(f_c=50.0)}).tick == {"f_c": 50.0}
    assert group({"sensor": SensorParams(F_delay=1.0)}).sensor == {"F_delay": 1.0}


def test_a_keyword_beside_its_bundle_goes_on_top():
    g = ControllerGains.paper(3).with_changes(S=(1.0, 0.0))
    on_top = prepare("hic", True, {"gains": g, "W_v": (0.1,) * 3, "tick": {"f_c": 50.0},
                                   "f_c": 30.0,
                                   "sampling": "tick", "sensor": {"F_delay": 1.0}, "F_delay": 2.0})
    np.testing.assert_array_equal(on_top.args["W_v"], [0.1] * 3)
    assert float(on_top.args["f_c"][0]) == 30.0 and float(on_top.args["F_delay"][0]) == 2.0


def test_bundles_run_as_keywords_do():
    g = ControllerGains.paper(3).with_changes(S=(1.0, 0.0), W_v=(0.5,) * 3)
    a = hic_sym.simulate("hic", True, T=0.2, gains=g, sensor=SensorParams(F_delay=1.0))
    b = hic_sym.simulate("hic", True, T=0.2, W_v=(0.5,) * 3, F_delay=1.0)
    np.testing.assert_array_equal(a.q, b.q)  # the same compiled call on the same inputs: identical


@pytest.mark.parametrize("overrides, message", [
    ({"gains": {"W_v": 1.0}}, "gains must be a ControllerGains, got dict"),
    ({"wall": 1e4}, "wall must be a WallParams, got float"),
    ({"tick": 50.0}, "tick must be a TickParams or a mapping of dt, f_c"),
    ({"sensor": 1.0}, "sensor must be a SensorParams or a mapping of F_delay, F_noise"),
    ({"tick": {"fc": 50.0}}, "tick: unknown key 'fc'"),
    ({"sensor": {"delay": 1}}, "sensor: unknown key 'delay'"),
    ({"gain": 1.0}, "unknown override 'gain'"),
])
def test_a_bad_bundle_is_refused_naming_it(overrides, message):
    with pytest.raises(ValueError, match=message):
        group(overrides)
    with pytest.raises(ValueError, match=message):
        prepare("hic", True, overrides)


def test_every_override_is_in_one_group():
    every = group({k: None for k in OVERRIDES if k not in ("gains", "tick", "sensor", "wall")})
    named = (set(every.run) | set(every.arm) | set(every.gains) | set(every.wall_fields)
             | set(every.tank) | set(every.tick) | set(every.sensor))
    assert named == set(OVERRIDES) - {"gains", "tick", "sensor", "wall"}


def test_one_number_fills_a_vector_gain_as_the_cli_does():
    """K_d = 4000 is (4000, 4000) in simulate as in ``--gain K_d=4000`` (control.gains.filled, one
    rule)."""
    a, b = prepare("hic", True, {"K_d": 4000.0, "W_v": 0.5}), prepare("hic", True,
            {"K_d": (4000.0,) * 2, "W_v": (0.5,) * 3})
    _same(a, b)
    with pytest.raises(ValueError, match=r"K_d must be finite, got \(nan, nan\)"):
        prepare("hic", True, {"K_d": float("nan")})


def test_a_long_input_names_its_first_bad_entry_not_every_entry():
    """A run's noise with a NaN: the message names the first bad entry and its index, in one short
    line."""
    noise = np.zeros((4000, 2))
    noise[17, 1] = np.nan
    with pytest.raises(ValueError,
                       match=r"F_noise must be finite, got nan at "
                             r"F_noise\[17, 1\] \(1 of 8000") as exc:
        prepare("hic", True, {"F_noise": noise})
    assert len(str(exc.value)) < 200
