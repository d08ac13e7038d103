"""Export of the controller as a self-contained C99 package (build time; uses CasADi)."""

from .package import PACKAGE_FILES, export_package

__all__ = ["PACKAGE_FILES", "export_package"]
