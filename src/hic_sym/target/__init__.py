"""The controller on its target, verified: ``pil`` closes the loop with the generated tick on the
emulated Cortex-M4F (processor in the loop), ``verify_target`` writes the verification report
(docs/verification.md). Built on ``codegen.target`` and ``codegen.pil`` (the firmware, the channel)
and ``sim.device`` (the plant's loop)."""

from hic_sym.target.compare import Equivalence, SameInputs, equivalence, same_inputs
from hic_sym.target.pil_run import (
    EXPORTED_INPUTS,
    NO_FAULTS,
    PRECISIONS,
    Faults,
    PilResult,
    device_inputs,
    pil,
    run_ticks,
)
from hic_sym.target.report import BARS, Verification, verify_target

__all__ = ["verify_target", "Verification", "BARS", "pil", "PilResult", "Faults", "NO_FAULTS",
           "Equivalence", "SameInputs", "equivalence", "same_inputs", "PRECISIONS", "run_ticks",
           "device_inputs", "EXPORTED_INPUTS"]
