"""theta's `null_flow` selects one entry of kdjsd.NULL_FLOWS at run time, in CasADi and in C.

With one registered flow the controller calls it directly. This test registers a second,
deliberately different flow (the paper's with ν_d doubled) and checks that code 0 gives the
paper's torque, code 1 the other one's, in the interpreter and in the compiled C switch,
and that the two differ (so the test could fail).
"""

from __future__ import annotations

import dataclasses
import subprocess

import casadi as ca
import numpy as np
import pytest

from _common import paper_theta
from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions
from nullimpact.build.layouts import THETA
from nullimpact.description.planar import DDARM_II, PAPER_Q0
from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.functions import LAW_INPUTS, build_functions


def _doubled(arm, dec, u, kappa, dt, cap=None):
    null = kdjsd.null_terms(arm, dec, u, kappa, dt, cap)
    return dataclasses.replace(null, nu_d=2 * null.nu_d, nu_d_dot=2 * null.nu_d_dot)


@pytest.fixture(scope="module")
def two_flows():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(kdjsd, "NULL_FLOWS", {"paper": kdjsd.null_terms, "doubled": _doubled})
        yield build_functions(DDARM_II, BuildOptions(), "disp")


class _Theta:  # paper_theta needs only .theta(**fields)
    @staticmethod
    def theta(**fields):
        out = np.zeros(THETA.size)
        for key, val in fields.items():
            a, b = THETA.offsets()[key]
            out[a:b] = val
        return out


def _inputs(code: int):
    q = np.array(PAPER_Q0)
    qd = np.array([0.3, -0.2, 0.5])
    return [q, qd, 0.3, np.array([0.0, 1.0]), paper_theta(_Theta, null_flow=code), np.zeros(4)]


def test_code_selects_the_flow_in_the_interpreter(two_flows):
    control = two_flows["control"]
    tau0 = np.array(control.call(_inputs(0))[0]).ravel()
    tau1 = np.array(control.call(_inputs(1))[0]).ravel()
    law = two_flows["control_law"]
    for code, tau, kernel in ((0, tau0, "null_paper"), (1, tau1, "null_doubled")):
        q, qd, t, u, theta, path = _inputs(code)
        null = two_flows[kernel].call([q, qd, u, theta[THETA.offsets()["kappa"][0]], 1e-3, 0.0])
        want = np.array(law.call([q, qd, t, u, theta, path, *null[:LAW_INPUTS]])[0]).ravel()
        np.testing.assert_array_equal(tau, want)
    assert np.abs(tau1 - tau0).max() > 1e-3 * np.abs(tau0).max()


def test_compiled_switch_runs_the_selected_flow(two_flows, tmp_path):
    control = two_flows["control"]
    gen = ca.CodeGenerator("dispatch.c")
    gen.add(control)
    gen.generate(str(tmp_path) + "/")
    flags = [f for f in DEFAULT_FLAGS if f != "-O3"] + ["-O0"]  # compiles fast; a C question only
    lib = tmp_path / "dispatch.so"
    subprocess.run(["gcc", *flags, "-o", str(lib), str(tmp_path / "dispatch.c"), "-lm"], check=True)
    compiled = ca.external(control.name(), str(lib))
    for code in (0, 1):
        want = np.array(control.call(_inputs(code))[0]).ravel()
        got = np.array(compiled.call(_inputs(code))[0]).ravel()
        # same graph, compiled: 12 significant digits (cf. test_codegen_matches_casadi)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
