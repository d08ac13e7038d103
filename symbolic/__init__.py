"""Build-time half of nullimpact: the exact symbolic model (CasADi) and its code generation.

Importing this package does not import CasADi; `symbolic.models.planar`, `kdjsd`,
`functions` and `codegen` do. The CasADi-free modules (`robot`, `manifest`,
`validation`, `errors`) are shared with the runtime.
"""

from .errors import BuildError, ConfigError, NullimpactError
from .robot import DDARM_II, PAPER_Q0, Link, RobotSpec, load_robot

__all__ = [
    "BuildError",
    "ConfigError",
    "NullimpactError",
    "DDARM_II",
    "PAPER_Q0",
    "Link",
    "RobotSpec",
    "load_robot",
]
