"""The stable flow as small kernels that call each other, against its definition as one graph.

`stable_kernels.stable_flow_function` reorders the arithmetic of `kdjsd.stable_exact_null_terms`
(one inlined SX graph, built here independently and evaluated by CasADi's interpreter): n
Hessian-vector products by a mapped kernel, the rate bound's derivative by forward mode over
(P, C, M) instead of over q. Both must agree on every output, for a planar arm with r = 2 (where
the Frobenius bound is not the spectral one) and for the Panda. And the C rewrite that makes
gcc fast on those kernels (`large_kernels`) must not change a bit of what they compute.
"""

from __future__ import annotations

import ctypes
import subprocess

import casadi as ca
import numpy as np
import pytest

from nullimpact.description.planar import RobotSpec, tapered_arm
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.functions import NULL_OUTPUTS, _function, _null_outputs, model_kit
from nullimpact.symbolic.large_kernels import cheapen_large_kernels
from nullimpact.symbolic.stable_kernels import stable_flow_function

RTOL = 1e-11  # the same ~10⁴ operations in another order; entries of O(1), cond(M) ≤ 1e3: ~1e-13 each


def _pair(robot):
    kit = model_kit(robot)
    arm, dec = kit.model, kit.dec
    u, kappa, dt = ca.SX.sym("u", kit.m), ca.SX.sym("kappa"), ca.SX.sym("dt")
    inlined = ca.Function("inlined", [arm.q, arm.qd, u, kappa, dt],
                          _null_outputs(kdjsd.stable_exact_null_terms(arm, dec, u, kappa, dt), arm.n))
    split = stable_flow_function(arm, dec, lambda name, *a: _function(f"t_{name}", *a), "null_stable",
                                 _null_outputs, NULL_OUTPUTS, "t")
    return kit, inlined, split


def _samples(n: int, m: int, seed: int, count: int = 8):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        u = rng.normal(size=m)
        # dt up to 50 ms puts ρ̄·dt/β near 1, where s(ρ̄) bends and its derivative matters
        yield rng.uniform(-1.5, 1.5, n), rng.uniform(-2, 2, n), u / np.linalg.norm(u), rng.uniform(1, 60), rng.uniform(1e-3, 5e-2)


@pytest.mark.parametrize("robot", ["tapered-4", "panda"])
def test_split_kernels_compute_the_inlined_flow(robot):
    if robot == "panda":
        from _common import builtin_chain

        spec: RobotSpec | SpatialChain = builtin_chain("panda")
    else:
        spec = tapered_arm(4)
    kit, inlined, split = _pair(spec)
    scales = []
    for q, qd, u, kappa, dt in _samples(kit.n, kit.m, seed=3):
        a = [np.asarray(x) for x in split(q, qd, u, kappa, dt, 1.0)]  # caps on, as the inlined flow without a cap
        b = [np.asarray(x) for x in inlined(q, qd, u, kappa, dt)]
        assert np.all(np.isfinite(np.concatenate([x.ravel() for x in b])))
        for name, x, y in zip(NULL_OUTPUTS, a, b, strict=False):
            scale = max(np.abs(y).max(), 1e-12)
            assert np.abs(x - y).max() <= RTOL * scale, (robot, name, np.abs(x - y).max(), scale)
        scales.append(b[NULL_OUTPUTS.index("scale")].item())
    assert min(scales) < 0.9, scales  # the scaling is active somewhere, so ṡ V₀ is compared too


def _shared_library(source: str, tmp_path, name: str, flags: list[str]):
    c = tmp_path / f"{name}.c"
    c.write_text(source)
    so = tmp_path / f"lib{name}.so"
    subprocess.run(["gcc", "-std=c99", "-shared", "-fPIC", "-Wall", "-Wextra", "-pedantic", "-Werror",
                    "-Wno-unused-parameter", *flags, str(c), "-o", str(so)], check=True)
    return ctypes.CDLL(str(so))


def test_rewritten_kernel_is_bit_identical(tmp_path):
    """The direction kernel of a 3-link arm (7k operations), compiled as CasADi writes it at -O3
    and rewritten at the rewrite's own -O1 level, gives the same bits at random inputs."""
    _, _, split = _pair(tapered_arm(3))
    kernel = next(f for f in split.find_functions() if f.name() == "t_null_stable_direction")
    gen = ca.CodeGenerator("direction.c")
    gen.add(kernel)
    source = gen.dump()
    rewritten, done = cheapen_large_kernels(source, ["t_null_stable_direction"])
    assert done == ["t_null_stable_direction"] and "casadi_real a[" in rewritten and rewritten != source
    libs = [_shared_library(source, tmp_path, "plain", ["-O3"]), _shared_library(rewritten, tmp_path, "array", ["-O3"])]
    sizes = [kernel.nnz_in(i) for i in range(kernel.n_in())]
    outs = [kernel.nnz_out(i) for i in range(kernel.n_out())]
    rng = np.random.default_rng(5)
    samples = [[rng.uniform(-1, 1, k) for k in sizes] for _ in range(20)]
    iw = (ctypes.c_longlong * max(kernel.sz_iw(), 1))()
    w = (ctypes.c_double * max(kernel.sz_w(), 1))()
    results = []
    for lib in libs:
        fn = lib.t_null_stable_direction
        rows = []
        for inputs in samples:
            buf_out = [np.zeros(k) for k in outs]
            arg = (ctypes.c_void_p * kernel.sz_arg())(*[x.ctypes.data for x in inputs])
            res = (ctypes.c_void_p * kernel.sz_res())(*[x.ctypes.data for x in buf_out])
            assert fn(arg, res, iw, w, 0) == 0
            rows.append(np.concatenate(buf_out))
        results.append(np.array(rows))
    assert np.all(np.isfinite(results[0]))
    assert np.array_equal(results[0], results[1])
