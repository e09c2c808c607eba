"""runtime.CFunction: the direct ctypes path into the generated library."""

import threading

import numpy as np
import pytest

import hic_sym
from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction


@pytest.fixture(scope="module")
def tick():
    return CFunction(codegen.library("hic_controller"), "hic_controller")


def test_matches_casadi_external(tick):
    ext = hic_sym.controller("compiled")
    rng = np.random.default_rng(41)
    assert tick.names_in == ext.name_in() and tick.names_out == ext.name_out()
    for _ in range(20):
        args = {"q": rng.uniform(-1, 1, 3), "dq": rng.uniform(-1, 1, 3),
                "x_d": rng.uniform(0.2, 0.5, 2),
                "F_e": rng.uniform(-30, 0, 2), "S": [1.0, 0.0], "F_d": [0.0, -30.0]}
        out = tick(copy=True, **args)
        ref = ext.call(args)
        for k in ext.name_out():
            # the same compiled code called two ways: identical results
            np.testing.assert_array_equal(out[k], np.array(ref[k]).ravel(), err_msg=k)


def test_defaults_are_the_functions(tick):
    fresh = tick.copy()
    assert (fresh.inputs["M_d"][0] == 5.0 and fresh.inputs["W_v"][0] == 20.0
            and fresh.inputs["tau_max"][0] == 40.0)


def test_bad_input_names_field(tick):
    with pytest.raises(ValueError, match="no input 'qq'"):
        tick(qq=[0, 0, 0])
    with pytest.raises(ValueError, match="q must have 3 entries"):
        tick(q=[0.0, 1.0])


def test_threads_share_an_instance_safely(tick):
    """The lock serialises calls on one instance; with copy=True every thread keeps its own
    result."""
    rng = np.random.default_rng(42)
    qs = rng.uniform(-1, 1, (64, 3))
    expected = [tick(copy=True, q=q, dq=np.zeros(3), x_d=[0.4, 0.13])["tau"] for q in qs]
    got = [None] * len(qs)

    def work(i):
        got[i] = tick(copy=True, q=qs[i], dq=np.zeros(3), x_d=[0.4, 0.13])["tau"]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(qs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a, b)


def test_horizon_layout_is_one_row_per_time_point():
    H = CFunction(codegen.library("hic_horizon"), "hic_horizon")
    assert H.outputs["s"].shape == (4001, 6) and H.outputs["tau"].shape == (4001, 3)
    r = hic_sym.simulate("ic")
    H(s0=np.r_[r.q[0], r.dq[0]], h=1e-3, S=[1, 1], wall=[0, 0, 0, np.inf],
      ref=r.scenario.ref.vector())  # t_loss: never
    np.testing.assert_array_equal(H.outputs["s"][:, :3], r.q)


def test_on_threads_and_thread_copy_give_each_thread_its_own_copy(tick):
    """on_threads runs work on threads; a work that calls tick.thread_copy() gets copies of the
    base, one a thread: the calling thread's kept from one call to the next (a run-by-run loop
    must not load the library again each run), a pool thread's one for the call; the base itself
    is never handed out, the results are in order and equal to a fresh copy's, and a nested call
    completes."""
    from hic_sym.codegen.runtime import on_threads

    qs = np.random.default_rng(43).uniform(-1, 1, (8, 3))

    def work(q):
        fn = tick.thread_copy()
        return fn, threading.get_ident(), fn(copy=True, q=q, dq=np.zeros(3), x_d=[0.4, 0.13])["tau"]

    serial = on_threads(work, qs, 1) + on_threads(work, qs, 1)
    assert len({id(fn) for fn, _, _ in serial}) == 1 and serial[0][0] is not tick  # one kept copy
    fresh = tick.copy()  # the copies' other inputs are the defaults (the base's may have been set)
    for threads in (1, 2):
        got = on_threads(work, qs, threads)
        owners = {}
        for fn, ident, _ in got:
            assert fn is not tick
            assert owners.setdefault(ident, fn) is fn  # one copy a thread within the call
        for q, (_, _, tau) in zip(qs, got):
            np.testing.assert_array_equal(tau, fresh(copy=True, q=q, dq=np.zeros(3),
                                                     x_d=[0.4, 0.13])["tau"])
    done = []
    t = threading.Thread(target=lambda: done.append(on_threads(
        lambda i: sum(on_threads(lambda j: j, range(3), 2)),
                                                               range(4), 2)))
    t.start()
    t.join(60)  # a deadlock would leave it running
    assert done == [[3, 3, 3, 3]]
