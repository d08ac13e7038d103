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


PROBE_RTOL = 1e-9
"""How far a compiled value may lie from its known answer, relative to it. The C and CasADi's
interpreter run the same operation sequence (after the same common-subexpression elimination) in
IEEE double, without contraction (-std=c99) or reassociation, calling the same libm, so they agree
to a few roundings; a changed operation moves a result by far more than 1e-9 of itself."""

PROBE_ATOL = 1e-12
"""The absolute slack, relative to the largest entry of the output (a cancellation to ~0 keeps
roundings of its terms' size, not of its own)."""


def _compare(path: Path, what: str, value: Any, expected: Any, where: str, equal_nan: bool = False) -> None:
    """Raise LibraryError, naming the first differing entry, unless `value` matches `expected`
    (`equal_nan`: a NaN matches a NaN, for two compiled results of the same run)."""
    value = np.asarray(value, float).ravel(order="F")
    expected = np.asarray(expected, float).ravel(order="F")
    if value.shape != expected.shape:
        raise LibraryError(f"{path} computes {what} with {value.size} values {where}, expected {expected.size}")
    scale = max(1.0, float(np.max(np.abs(expected[np.isfinite(expected)]), initial=0.0)))
    close = np.isclose(value, expected, rtol=PROBE_RTOL, atol=PROBE_ATOL * scale, equal_nan=equal_nan)
    if not close.all():
        i = int(np.argmin(close))
        raise LibraryError(
            f"{path} computes {what} = {value[i]:.10g} (entry {i}) {where}, expected {expected[i]:.10g}: "
            "the compiled code is wrong"
        )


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
        """Run the manifest's probe: every function against its known answer (from CasADi's
        interpreter at build time), and each accumulated function (`chunk`) against repeated calls
        of its step (`period`). It catches a library that loads but computes garbage, and a
        compiler that changed one operation of one function. Below a millisecond for small arms."""
        probe = self.manifest["probe"]
        for case in probe["cases"]:
            fn = self.functions[case["function"]]
            got = fn(*case["inputs"])
            got = got if isinstance(got, tuple) else (got,)
            for name, value, expected in zip(fn.output_names, got, case["outputs"], strict=False):
                _compare(path, f"{fn.name} {name}", value, expected, "at the probe point")
        for acc in probe["accumulated"]:
            self._check_accumulated(path, acc)

    def _check_accumulated(self, path: Path, acc: dict[str, Any]) -> None:
        """`function` (K steps in one call) against K calls of `step`, each one's `carry` outputs
        fed to the next one's inputs: column block k of every output is step k's output."""
        fn, step = self.functions[acc["function"]], self.functions[acc["step"]]
        got = fn(*acc["inputs"])
        got = [np.atleast_2d(np.asarray(g, float).T).T if np.ndim(g) < 2 else np.asarray(g) for g in
               (got if isinstance(got, tuple) else (got,))]
        widths = [_shape(e)[1] for e in self.manifest["functions"][acc["step"]]["outputs"]]
        repeats = _shape(self.manifest["functions"][acc["function"]]["outputs"][0])[1] // widths[0]
        whole_in = [np.asarray(v, float) for v in acc["inputs"]]
        step_in = [_shape(e) for e in self.manifest["functions"][acc["step"]]["inputs"]]
        fn_in = [_shape(e) for e in self.manifest["functions"][acc["function"]]["inputs"]]
        args = list(whole_in)
        for k in range(repeats):
            for i, (a, b) in enumerate(zip(step_in, fn_in, strict=False)):
                if a != b:  # an input with one column block per step (the sensor's noise)
                    args[i] = whole_in[i].reshape(b, order="F")[:, k * a[1]:(k + 1) * a[1]].ravel(order="F")
            outs = step(*args)
            outs = outs if isinstance(outs, tuple) else (outs,)
            for name, width, value, whole in zip(step.output_names, widths, outs, got, strict=False):
                block = whole.reshape(whole.shape[0], -1)[:, k * width:(k + 1) * width]
                # compiled against compiled: a run that leaves the sane range does so in both
                _compare(path, f"{fn.name} {name}", block, value, f"in {acc['step']} {k + 1} of {repeats}", equal_nan=True)
            for out, into in acc["carry"]:
                args[into] = np.asarray(outs[out], float).ravel(order="F")

    def __getitem__(self, name: str) -> CompiledFunction:
        return self.functions[name]
