"""Run-time half of nullimpact: load the generated C library and drive it from numpy.

The hot path imports only numpy and ctypes. CasADi is imported lazily, for two
build-time jobs: building a missing library, and the IPOPT search for the
initial configuration.
"""

from runtime.loader import StaleLibraryError, load_model
from runtime.model import Model
from runtime.reports.study_loader import load_study  # pandas is imported when it is called

__all__ = ["Model", "StaleLibraryError", "load_model", "load_study"]
