"""nullimpact.symbolic: the build-time layer, the exact symbolic model (CasADi) and its C.

Only this subpackage imports CasADi. It turns a robot description (`nullimpact.description`)
into generated C under the build contract (`nullimpact.build`); the runtime never imports it
except to build a missing library. Importing the package itself loads nothing.
"""
