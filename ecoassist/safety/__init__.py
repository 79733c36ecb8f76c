"""The ECBF safety filter (paper section 3): derivation from the symbolic truck model, the QP
(closed form and qrqp), generated C, the filter in the loop and the feasibility map."""

from ecoassist.safety.codegen import write_ecbf_package
from ecoassist.safety.derivation import Ecbf, SafetyError, derive_ecbf, gains_from_poles, truck_ecbf
from ecoassist.safety.feasibility import feasibility_map
from ecoassist.safety.filter import EcbfFilter, back_to_back
from ecoassist.safety.qp import FilterDesign

__all__ = [
    "Ecbf", "EcbfFilter", "FilterDesign", "SafetyError", "back_to_back", "derive_ecbf",
    "feasibility_map", "gains_from_poles", "truck_ecbf", "write_ecbf_package",
]
