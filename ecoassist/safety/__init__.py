"""The ECBF safety filter (paper section 3): the design (one value: gains, z0, margin, rows), its
derivation from the symbolic truck model, the QP (closed form and qrqp), generated C, the filter in
the loop and the feasibility map.

The names below load on first use, so that the plain design values (ecoassist.safety.design) load
without CasADi for the config and the report.
"""

from importlib import import_module

_MODULE_OF = {
    "PAPER_ECBF": "design", "BrakingRow": "design", "EcbfDesign": "design", "SafetyError": "design",
    "StoppingRow": "design",
    "Ecbf": "derivation", "derive_ecbf": "derivation", "gains_from_poles": "derivation", "truck_ecbf": "derivation",
    "FilterEquations": "qp",
    "EcbfFilter": "filter", "back_to_back": "filter",
    "feasibility_map": "feasibility",
    "write_ecbf_package": "codegen",
}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    if name not in _MODULE_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_MODULE_OF[name]}"), name)
