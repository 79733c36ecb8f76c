"""The ECBF filter as standalone C: CasADi generates the closed form and the qrqp path, a small
hand-written API wraps them (templates), gcc builds the shared library the loop calls and the
package's harness (build), ctypes loads the library (loader), and the package folder holds the C with
a harness checked against reference vectors computed in Python (package)."""

from ecoassist.safety.codegen.build import HARNESS_COMMAND, EcbfSources, compiled_library, run_harness
from ecoassist.safety.codegen.loader import CLibrary
from ecoassist.safety.codegen.package import reference_states, write_ecbf_package
from ecoassist.safety.codegen.templates import row_descriptions, sources

__all__ = [
    "HARNESS_COMMAND", "CLibrary", "EcbfSources", "compiled_library", "reference_states", "row_descriptions",
    "run_harness", "sources", "write_ecbf_package",
]
