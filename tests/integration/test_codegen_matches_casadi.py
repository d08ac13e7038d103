"""The generated C library computes what the CasADi interpreter computes, for every function.

Both sides evaluate the *same* expression graph (the C file is a transcription of the SX
algorithm) in IEEE double precision. They can differ only through operation order (CasADi's
virtual machine vs the compiled statements), the compiler's floating-point contraction and the
libm used for sin/cos/sqrt. Each of those changes a result by a few ulps, amplified at most by
the condition number of the expression. We therefore demand 12 significant digits:

    |compiled - reference| <= 1e-12 * max(|reference|, scale)

elementwise, where `scale` is the largest magnitude of the same physical quantity: for the
packed vectors and logs (x, z, log_sub, log_ctrl and their histories) the max over that field's
rows (e.g. all of tau, or all of the force) and over every column (samples in time); for every
other output the max over the whole output (a matrix's entries share one scale: they come out
of the same solves).
A difference in *any* generated formula (wrong sign, missing term, stale library built from
other sources, mis-bound buffer) is O(1) relative and fails by many orders of magnitude.

Configurations with cond(J_a) > 1e6 are skipped: near the KD-JSD singularity Z = -J_a^-1 J_b
contains 1/det(J_a), so the condition of every Z-dependent expression is ~cond(J_a) and the
legitimate ulp-level disagreement could exceed the 1e-12 budget there (the singularity itself
is detected and reported by the library through cond_ja; it is not a codegen question).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from _common import DT, IDEAL_WORLD, KAPPA, KD, KN, KP, WALL_NORMAL, unit
from nullimpact.build.key import BuildOptions
from nullimpact.build.layouts import Layout
from nullimpact.symbolic.functions import build_functions

N_SAMPLES = 120
RTOL = 1e-12
COND_SKIP = 1e6
SEED = 20240611


FUNCTIONS = [
    "fk",
    "jacobian",
    "jdot_qd",
    "mass_matrix",
    "bias",
    "kinetic_energy",
    "inverse_task_inertia",
    "index",
    "index_gradient",
    "kdjsd",
    "null_terms",
    "null_paper",
    "null_stable",
    "null_terms_stable",
    "desired",
    "contact_force",
    "partner_force",
    "wall_law",
    "sense",
    "actuate",
    "forward_dynamics",
    "control_law",
    "control",
    "rk4_step",
    "rk4_period",
    "period",
    "chunk",
]


@pytest.fixture(scope="module")
def reference(model):
    """The CasADi Functions (interpreted) built from the same robot and options as the library."""
    options = BuildOptions(substeps=model.substeps, chunk=model.chunk_periods)
    return build_functions(model.robot, options, "ref")


def _kappa(model, rng, q, qd, directions):
    """The paper's kappa = 30, reduced where it would command more than 2 rad/s of null motion.

    At arbitrary configurations Z^T grad m can be ~10x larger than along the paper's path, and
    kappa = 30 then asks for ~300 rad/s of self-motion: the closed loop diverges within a few
    periods (NaN), which says nothing about code generation. A quarter of the samples use
    kappa = 0 (strategy "none").
    """
    if rng.random() < 0.25:
        return 0.0
    null = model.function("null_terms")
    rate = max(abs(float(null(q, qd, d, 1.0)[1])) for d in directions)
    return min(KAPPA, 2.0 / rate)


def _memory(model, rng, u, t: float) -> np.ndarray:
    """A controller memory: u, a random impact flag, t, random sensor state and delay lines, a
    paced path and a contact partner in motion."""
    z = rng.normal(size=model.memory_layout.size) * 5.0
    offs = model.memory_layout.offsets()
    z[slice(*offs["u"])] = u
    z[offs["impacted"][0]] = float(rng.integers(2))
    z[offs["t"][0]] = t
    z[offs["periods"][0]] = float(rng.integers(6))
    z[slice(*offs["path"])] = rng.uniform(0, 0.2), rng.uniform(0, 0.4), rng.normal(), rng.uniform(0, 0.5)  # a paced path
    z[slice(*offs["partner"])] = rng.uniform(-1e-3, 0), rng.normal() * 0.1  # a region recoiling
    return z


def _theta(model, rng, q, qd, u, flow: int = 0):
    """A sensible scenario around configuration q: paper gains, a wall with a random contact state.

    The wall passes at signed gap `g` from p(q) (g < 0: already penetrating by up to 2 mm, i.e.
    up to 400 N; 0 <= g < 2 mm: free, may be hit during a period or chunk; g = 1 m: far away).
    """
    p = model.fk(q)
    normal = unit(rng.normal(size=2)) if rng.random() < 0.5 else WALL_NORMAL
    state = rng.integers(3)
    gap = {0: -rng.uniform(0, 2e-3), 1: rng.uniform(0, 2e-3), 2: 1.0}[int(state)]
    return model.theta(
        start=p + rng.uniform(-0.01, 0.01, 2),
        direction=unit(rng.normal(size=2)),
        speed=0.4,
        ramp_time=0.2,
        kp=[KP, KP],
        kd=[KD, KD],
        kn=KN,
        kappa=_kappa(model, rng, q, qd, (u, normal)),
        wall_point=p - gap * normal,
        wall_normal=normal,
        wall_stiffness=2e5,
        wall_damping=float(rng.choice([0.0, 50.0])),
        threshold=1.0,
        force_switch=float(rng.integers(2)),
        dt=DT,
        null_flow=float(flow),
        **_world(rng),
    )


def _world(rng: np.random.Generator) -> dict[str, Any]:
    """A random sensor, drives and wall law: each sample is either the ideal world or a noisy,
    filtered, delayed, quantised sensor with a Hunt-Crossley or frictional wall."""
    if rng.integers(2) == 0:
        return dict(IDEAL_WORLD)
    limit = dict(partner_inv_mass=float(rng.choice([0.0, 1 / 0.6, 1 / 40])), speed_limit=float(rng.integers(2)),
                 limit_force=float(rng.uniform(100, 400)), limit_stiffness=float(rng.uniform(1e4, 1.5e5)),
                 limit_inv_mass=float(rng.uniform(0, 2)), cone=float(rng.uniform(0.05, 1.5)),
                 limit_accel=float(rng.uniform(1, 10)), limit_jerk=float(rng.uniform(10, 100)))
    k = np.tan(np.pi * rng.uniform(10, 400) * DT)
    return dict(trust_force=float(rng.uniform(1, 20)), hc=float(rng.integers(2)), hc_exponent=float(rng.uniform(1, 2)),
                hc_damping=float(rng.uniform(0, 1e4)), friction=float(rng.uniform(0, 1)), slip_velocity=0.01,
                noise_std=float(rng.uniform(0, 3)), bias=rng.uniform(-2, 2, 2), lowpass=[k / (1 + k), k / (1 + k), (1 - k) / (1 + k)],
                resolution=float(rng.choice([0.0, 0.0625])), sense_delay=float(rng.integers(4)),
                control_delay=float(rng.integers(4)), **limit)


@pytest.fixture(scope="module")
def samples(model):
    """Named input values; every function picks its inputs by the manifest's input names."""
    rng = np.random.default_rng(SEED)
    n = model.n
    out: list[dict[str, Any]] = []
    while len(out) < N_SAMPLES:
        q = rng.uniform(-np.pi, np.pi, n)
        if model.decomposition(q)["cond_ja"] > COND_SKIP:
            continue
        qd = rng.normal(0.0, 1.0, n)  # moderate joint rates (rad/s)
        u = unit(rng.normal(size=2))
        t = rng.uniform(0.0, 0.5)  # covers the speed ramp (0.2 s) and the cruise phase
        flow = len(out) % 2  # alternate 0 = paper, 1 = stable (kdjsd.NULL_FLOWS); rng stream unchanged
        theta = _theta(model, rng, q, qd, u, flow)
        sample = dict(
            q=q,
            qd=qd,
            u=u,
            kappa=float(rng.uniform(0, 50)),
            dt=DT,
            t=t,
            theta=theta,
            tau=rng.uniform(-20.0, 20.0, n),
            x=np.concatenate([q, qd]),
            z=_memory(model, rng, u, t),
            noise=rng.normal(size=2),
            cap=0.0,
            f=rng.normal(size=2) * 20.0,
            p=np.asarray(model.fk(q), float).ravel() + rng.uniform(-2e-3, 2e-3, 2),
            pdot=rng.normal(size=2) * 0.3,
            partner=np.array([rng.uniform(-1e-3, 0), rng.normal() * 0.1]),
            path=np.array([rng.uniform(0, 0.2), rng.uniform(0, 0.4), rng.normal(), rng.uniform(0, 0.5)]),
            s=rng.uniform(0, 0.2),
            arc=np.array([rng.uniform(0, 0.2), rng.uniform(0, 0.4), rng.normal()]),
        )
        sample["chunk_noise"] = rng.normal(size=(2, model.chunk_periods))
        # control_law's null-term inputs: what the selected flow's kernel gives at this sample
        null = model.function(("null_paper", "null_stable")[flow])
        sample.update(zip(null.output_names, null(q, qd, u, sample["kappa"], DT, 0.0), strict=False))
        out.append(sample)
    return out


def test_reference_has_the_manifest_function_set(model, reference):
    manifest = model.manifest["functions"]
    assert set(reference) == set(manifest)
    assert set(manifest) <= set(FUNCTIONS), "a new generated function is not covered by this test"
    for name, f in reference.items():
        info = manifest[name]
        assert f.name_in() == [e["name"] for e in info["inputs"]]
        assert f.name_out() == [e["name"] for e in info["outputs"]]
        assert [list(f.size_out(i)) for i in range(f.n_out())] == [e["shape"] for e in info["outputs"]]


def _field_layouts(model):
    """Row layouts of the packed outputs: each field is one physical quantity."""
    n = model.n
    state = Layout((("q", n), ("qd", n)))
    return {
        "x_next": state,
        "xs": state,
        "z_next": model.memory_layout,
        "zs": model.memory_layout,
        "log_sub": model.substep_layout,
        "log_ctrl": model.control_layout,
        "law_ctrl": Layout(model.control_layout.fields[:-2]),  # control and control_law: the law's row
    }


def _scale(ref: np.ndarray, name: str, layouts) -> np.ndarray:
    layout = layouts.get(name)
    if name == "log_ctrl" and layout is not None and layout.size != ref.shape[0]:
        layout = layouts["law_ctrl"]
    if layout is None:
        return np.full_like(ref, np.max(np.abs(ref)))
    assert layout.size == ref.shape[0], name
    scale = np.empty_like(ref)
    for a, b in layout.offsets().values():
        scale[a:b, :] = np.max(np.abs(ref[a:b, :]))
    return scale


@pytest.mark.parametrize("name", FUNCTIONS)
def test_compiled_matches_interpreter(model, reference, samples, name):
    if name not in model.manifest["functions"]:
        pytest.fail(f"{name} is not generated any more (update FUNCTIONS)")
    compiled = model.library[name]
    ref_fn = reference[name]
    info = model.manifest["functions"][name]
    layouts = _field_layouts(model)
    worst = 0.0
    diverged = 0
    for k, s in enumerate(samples):
        args = [s["chunk_noise" if (name, e["name"]) == ("chunk", "noise") else e["name"]] for e in info["inputs"]]
        got = compiled(*args)
        got = got if isinstance(got, tuple) else (got,)
        want = ref_fn.call([np.asarray(a, dtype=float) for a in args])
        assert len(got) == len(want) == len(info["outputs"])
        if name == "chunk" and not all(np.all(np.isfinite(np.array(w))) for w in want):
            # 25 closed-loop periods from a random state can leave the valid region (the
            # interpreter's own result blows up); at most 5% of the samples may do so
            diverged += 1
            assert diverged <= 0.05 * len(samples), f"{diverged} chunk samples diverge in the interpreter"
            continue
        for entry, g, w in zip(info["outputs"], got, want, strict=False):
            w = np.array(w, dtype=float)
            g = np.asarray(g, dtype=float).reshape(w.shape)
            assert np.all(np.isfinite(w)), f"{name}.{entry['name']}: reference not finite at sample {k}"
            scale = np.maximum(np.abs(w), _scale(w, entry["name"], layouts))
            bound = RTOL * scale
            err = np.abs(g - w)
            bad = err > bound
            assert not bad.any(), (
                f"{name}.{entry['name']} sample {k}: max |diff| {err.max():.3e} exceeds "
                f"1e-12 x scale at {np.argwhere(bad)[:3].tolist()} (inputs {args})"
            )
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.where(err > 0, err / scale, 0.0)
            worst = max(worst, float(rel.max()))
    print(f"{name}: max relative difference {worst:.2e}")


def test_samples_exercise_contact_and_switching(model, samples):
    """The random scenarios really cover contact, impact switching and the free case."""
    forces = np.array([np.linalg.norm(model.function("contact_force")(s["q"], s["qd"], s["theta"]))
                       for s in samples])
    assert (forces > 1.0).sum() >= 10  # in contact above the impact threshold
    assert (forces == 0.0).sum() >= 10  # free
    switched = 0
    for s in samples:
        _, z_next, _, _ = model.period(s["x"], s["z"], s["theta"], s["noise"])
        switched += not np.array_equal(z_next[:2], s["z"][:2])
    assert switched >= 5  # eq. 18 direction switch taken in some samples
