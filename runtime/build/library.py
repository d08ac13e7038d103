"""ctypes bindings to one generated library: buffers allocated once, calls in ~1 µs.

The runtime never calls CasADi here. Each `CompiledFunction` owns Fortran-ordered
numpy input/output arrays whose addresses are fixed in the CasADi `arg`/`res`
pointer tables, plus the `iw`/`w` work vectors sized by the generated `*_work`
function. Shapes, density and type widths are checked against the manifest at load.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.build.manifest import CorruptBuild
from nullimpact.errors import NullimpactError

_INT = ctypes.c_longlong  # casadi_int in the generated code (checked at load)
_REAL = ctypes.c_double


class LibraryError(NullimpactError):
    """The generated library does not match its manifest or this runtime."""


def _shape(entry: dict) -> tuple[int, int]:
    rows, cols = entry["shape"]
    return int(rows), int(cols)


class CompiledFunction:
    """One generated function bound to preallocated numpy buffers."""

    def __init__(self, lib: ctypes.CDLL, name: str, info: dict[str, Any]) -> None:
        self.name = name
        symbol = info["symbol"]
        try:
            self._fn = getattr(lib, symbol)
            work = getattr(lib, symbol + "_work")
            n_in = getattr(lib, symbol + "_n_in")
            n_out = getattr(lib, symbol + "_n_out")
            sp_in = getattr(lib, symbol + "_sparsity_in")
            sp_out = getattr(lib, symbol + "_sparsity_out")
            checkout = getattr(lib, symbol + "_checkout")
            incref = getattr(lib, symbol + "_incref")
        except AttributeError as exc:
            raise LibraryError(f"library lacks symbol for {name!r}: {exc}") from None
        n_in.restype = n_out.restype = _INT
        sp_in.restype = sp_out.restype = ctypes.POINTER(_INT)
        sp_in.argtypes = sp_out.argtypes = [_INT]
        self._fn.restype = ctypes.c_int
        if n_in() != len(info["inputs"]) or n_out() != len(info["outputs"]):
            raise LibraryError(f"{symbol}: input/output count differs from the manifest")
        for kind, entries, sp in (("input", info["inputs"], sp_in), ("output", info["outputs"], sp_out)):
            for i, entry in enumerate(entries):
                pattern = sp(i)
                rows, cols = int(pattern[0]), int(pattern[1])
                # CasADi's compressed column format; {nrow, ncol, 1} marks a dense pattern
                dense = int(pattern[2]) == 1 or int(pattern[2 + cols]) == rows * cols
                nnz = rows * cols if dense else int(pattern[2 + cols])
                if (rows, cols) != _shape(entry) or not dense:
                    raise LibraryError(
                        f"{symbol} {kind} {entry['name']!r}: library has {rows}x{cols} with {nnz} "
                        f"nonzeros, manifest says {entry['shape']} dense"
                    )
        sizes = [_INT() for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sizes]) != 0:
            raise LibraryError(f"{symbol}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sizes)
        if sz_arg < len(info["inputs"]) or sz_res < len(info["outputs"]):
            raise LibraryError(f"{symbol}_work reports too few argument slots")
        self.input_names = [e["name"] for e in info["inputs"]]
        self.output_names = [e["name"] for e in info["outputs"]]
        self.inputs = [np.zeros(_shape(e), order="F") for e in info["inputs"]]
        self.outputs = [np.zeros(_shape(e), order="F") for e in info["outputs"]]
        # void* tables, filled from int addresses (ctypes converts them; the cast keeps mypy's
        # ctypes plugin from asking for lists of c_void_p)
        self._arg = cast("ctypes.Array[Any]", (ctypes.c_void_p * max(sz_arg, 1))())
        self._res = cast("ctypes.Array[Any]", (ctypes.c_void_p * max(sz_res, 1))())
        self._in_addrs = [a.ctypes.data for a in self.inputs]
        self._out_addrs = [a.ctypes.data for a in self.outputs]
        self._arg[0 : len(self.inputs)] = self._in_addrs
        self._res[0 : len(self.outputs)] = self._out_addrs
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1), dtype=np.float64)
        incref()
        checkout.restype = ctypes.c_int
        mem = checkout()
        self._call_args = (
            self._arg,
            self._res,
            ctypes.c_void_p(self._iw.ctypes.data),
            ctypes.c_void_p(self._w.ctypes.data),
            ctypes.c_int(mem),
        )

    @property
    def arg_table(self) -> ctypes.Array:
        """The input pointer table (hot loops assign slices of it directly)."""
        return self._arg

    @property
    def res_table(self) -> ctypes.Array:
        """The output pointer table."""
        return self._res

    def call(self) -> None:
        """Evaluate on the bound buffers (the hot path: no allocation, no conversion)."""
        if self._fn(*self._call_args):
            raise LibraryError(f"{self.name}: generated code returned an error")

    def bind_input(self, i: int, address: int) -> None:
        """Point input i at external memory (must hold the input's size in doubles)."""
        self._arg[i] = address

    def bind_output(self, i: int, address: int) -> None:
        """Point output i at external memory (must hold the output's size in doubles)."""
        self._res[i] = address

    def __call__(self, *values: Any) -> Any:
        """Convenience call: copy numpy inputs in, return copies of the outputs."""
        if len(values) != len(self.inputs):
            raise TypeError(f"{self.name} takes {len(self.inputs)} inputs ({', '.join(self.input_names)})")
        for i, (buf, val) in enumerate(zip(self.inputs, values, strict=False)):
            arr = np.asarray(val, dtype=float)
            if arr.size != buf.size:
                raise ValueError(
                    f"{self.name}: input {self.input_names[i]!r} needs {buf.shape[0]}x{buf.shape[1]} "
                    f"values, got shape {arr.shape}"
                )
            buf.T.flat[:] = arr.T.flat if arr.ndim == 2 else arr  # column-major fill
        # re-point in case bind_input/bind_output moved them
        self._arg[0 : len(self.inputs)] = self._in_addrs
        self._res[0 : len(self.outputs)] = self._out_addrs
        self.call()
        outs = [_natural(o) for o in self.outputs]
        return outs[0] if len(outs) == 1 else tuple(outs)


def _natural(a: np.ndarray) -> Any:
    """(1,1) -> float, (k,1) -> 1-D copy, otherwise a 2-D copy."""
    if a.shape == (1, 1):
        return float(a[0, 0])
    if a.shape[1] == 1:
        return a[:, 0].copy()
    return np.array(a, order="C")


class Library:
    """A loaded build: the CDLL plus one `CompiledFunction` per manifest entry."""

    def __init__(self, directory: Path, manifest: dict[str, Any]) -> None:
        self.directory = directory
        self.manifest = manifest
        path = directory / manifest["library"]
        try:
            self._lib = ctypes.CDLL(str(path))
        except OSError as exc:
            raise CorruptBuild(f"cannot load {path}: {exc}") from None
        prefix = manifest["prefix"]
        for what, ctype, key in (("casadi_int", _INT, "int_size"), ("casadi_real", _REAL, "real_size")):
            probe = getattr(self._lib, f"{prefix}_abi_{key}", None)
            if probe is None:
                raise LibraryError(f"{path} has no ABI probe {prefix}_abi_{key}")
            width = probe()
            if width != ctypes.sizeof(ctype) or width != manifest["abi"][key]:
                raise LibraryError(
                    f"{path}: {what} is {width} bytes, runtime expects {ctypes.sizeof(ctype)}"
                )
        self.functions = {
            name: CompiledFunction(self._lib, name, info) for name, info in manifest["functions"].items()
        }
        self._check_probe(path)

    def _check_probe(self, path: Path) -> None:
        """Call the manifest's probe function: the known answer (from CasADi's interpreter at build
        time) catches a library that loads but computes garbage. Microseconds, so at every load."""
        probe = self.manifest["probe"]
        fn = self.functions.get(probe["function"])
        if fn is None:
            raise LibraryError(f"{path}: the probe function {probe['function']!r} is not in the manifest")
        got = fn(*probe["inputs"])
        got = got if isinstance(got, tuple) else (got,)
        for name, value, expected in zip(fn.output_names, got, probe["outputs"], strict=False):
            value = np.asarray(value, float).ravel(order="F")
            expected = np.asarray(expected, float)
            # the same expression in C and in CasADi's interpreter: equal to a few roundings
            if value.shape != expected.shape or not np.allclose(value, expected, rtol=1e-9, atol=1e-12):
                raise LibraryError(
                    f"{path} computes {probe['function']} {name} = {np.round(value, 6).tolist()[:6]} at the "
                    f"probe point, expected {np.round(expected, 6).tolist()[:6]}: the compiled code is wrong"
                )

    def __getitem__(self, name: str) -> CompiledFunction:
        return self.functions[name]
