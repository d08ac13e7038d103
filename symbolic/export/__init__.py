"""Export of the controller as a self-contained C99 package (build time; uses CasADi)."""

from nullimpact.symbolic.export.package import PACKAGE_FILES, export_package

__all__ = ["PACKAGE_FILES", "export_package"]
