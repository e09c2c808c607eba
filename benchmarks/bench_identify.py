"""The identification's time (issue 24's bar: a 3-link arm from a 60-s log at 1 kHz in under 30 s),
apart from bench_cases so that it needs no compiled library. Under the project's default options
(--benchmark-disable) it runs once, with its check."""

import numpy as np

from hic_sym import ArmParams
from hic_sym.arm.regressor import friction_parameters
from hic_sym.studies.fourier import FourierTrajectory, synthetic_log
from hic_sym.studies.identify import identify


def test_identification_of_a_3_link_arm(benchmark):
    """Filtering, the regressor at 60000 samples and the WLS (measured about 1.3 s on the
    development machine)."""
    p = ArmParams.paper()
    truth = ArmParams(**{**p.as_dict(), "viscous_friction": (0.05, 0.04, 0.02),
                         "coulomb_friction": (0.1, 0.08, 0.05)})
    rng = np.random.default_rng(0)
    mid = 0.5 * (np.asarray(p.q_min) + np.asarray(p.q_max))
    traj = FourierTrajectory(10.0, tuple(mid), rng.uniform(-0.3, 0.3, (3, 5)),
                             rng.uniform(-0.3, 0.3, (3, 5)))
    log = synthetic_log(truth, traj, 60.0, 1000.0, q_step=2 * np.pi / 2**16, tau_noise=0.05, seed=1)
    benchmark.group = "identification"
    ident = benchmark(identify, p, log)
    z = (ident.beta - ident.base.of(friction_parameters(truth))) / ident.std
    # about standard normal z-scores (tests/test_identify.py measured the RMS 1.1): a wrong fit
    # fails
    assert np.abs(z).max() < 4.0
