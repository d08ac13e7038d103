"""Spatial test robots, their CasADi Functions (built once per session) and Pinocchio oracles.

The SX expressions are evaluated through `ca.Function` (codegen of the spatial kernels comes
with the pipeline integration). `functions(name)` is cached, so every test module shares one
build per robot.
"""

from __future__ import annotations

import functools
import textwrap
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from nullimpact.description.builtin import chain_from_mapping
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.models import interface
from nullimpact.symbolic.models.spatial import SpatialExpressions, build_spatial
from nullimpact.symbolic.models.spatial_aba import plant_dynamics

ROBOTS = ("panda", "iiwa14", "user")

# A user-style arm: a mount at an angle (fixed), unaligned axes, offsets in all three
# directions, a fixed joint with mass inside the chain, a prismatic joint on the chain that is
# locked (telescope at 0.05 m), a continuous joint, and a branch (a sensor on a revolute joint
# whose limits exclude 0, so its default lock value is clipped to 0.2 rad).
USER_URDF = textwrap.dedent(
    """\
    <?xml version="1.0"?>
    <robot name="user_arm">
      <link name="world"/>
      <joint name="mount" type="fixed">
        <parent link="world"/><child link="base"/>
        <origin xyz="0.1 -0.05 0.2" rpy="0.1 -0.2 0.3"/>
      </joint>
      <link name="base"><inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <joint name="j1" type="revolute">
        <parent link="base"/><child link="l1"/>
        <origin xyz="0 0 0.15" rpy="0 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-2.5" upper="2.5" effort="150" velocity="2"/>
      </joint>
      <link name="l1">
        <inertial><origin xyz="0.01 0.02 0.08" rpy="0.3 0.1 -0.2"/><mass value="2.5"/>
          <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.0015" izz="0.01"/></inertial>
      </link>
      <joint name="j2" type="revolute">
        <parent link="l1"/><child link="l2"/>
        <origin xyz="0.03 0 0.12" rpy="0 0.2 0"/><axis xyz="0 1 0"/>
        <limit lower="-1.8" upper="1.8" effort="150" velocity="2"/>
      </joint>
      <link name="l2">
        <inertial><origin xyz="0.0 0.01 0.15" rpy="0 0 0"/><mass value="2.0"/>
          <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.004"/></inertial>
      </link>
      <joint name="telescope" type="prismatic">
        <parent link="l2"/><child link="l2b"/>
        <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
        <limit lower="0" upper="0.1" effort="50" velocity="0.1"/>
      </joint>
      <link name="l2b">
        <inertial><origin xyz="0 0 0.02" rpy="0 0 0"/><mass value="0.4"/>
          <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/></inertial>
      </link>
      <joint name="j3" type="revolute">
        <parent link="l2b"/><child link="l3"/>
        <origin xyz="0 0.02 0.05" rpy="0.5 0 0"/><axis xyz="0.3 0.5 -0.8"/>
        <limit lower="-2.0" upper="2.0" effort="80" velocity="2"/>
      </joint>
      <link name="l3">
        <inertial><origin xyz="0.02 0 0.12" rpy="0 0 0"/><mass value="1.5"/>
          <inertia ixx="0.012" ixy="0.0005" ixz="0" iyy="0.011" iyz="0" izz="0.003"/></inertial>
      </link>
      <joint name="elbow_plate" type="fixed">
        <parent link="l3"/><child link="plate"/>
        <origin xyz="0 0 0.25" rpy="0 -0.4 0.2"/>
      </joint>
      <link name="plate">
        <inertial><origin xyz="0 0.01 0" rpy="0 0 0"/><mass value="0.5"/>
          <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0007" iyz="0" izz="0.0009"/></inertial>
      </link>
      <joint name="sensor_tilt" type="revolute">
        <parent link="plate"/><child link="sensor"/>
        <origin xyz="0.05 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
        <limit lower="0.2" upper="1.0" effort="5" velocity="1"/>
      </joint>
      <link name="sensor">
        <inertial><origin xyz="0.03 0.02 0.01" rpy="0 0 0"/><mass value="0.3"/>
          <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0002"/></inertial>
      </link>
      <joint name="j4" type="revolute">
        <parent link="plate"/><child link="l4"/>
        <origin xyz="0 0 0.02" rpy="0 0 0"/><axis xyz="1 0 0"/>
        <limit lower="-2.0" upper="2.0" effort="60" velocity="2"/>
      </joint>
      <link name="l4">
        <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="1.0"/>
          <inertia ixx="0.006" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.001"/></inertial>
      </link>
      <joint name="j5" type="continuous">
        <parent link="l4"/><child link="l5"/>
        <origin xyz="0 -0.02 0.2" rpy="0 0 0.7"/><axis xyz="0 0 1"/>
        <limit effort="20" velocity="3"/>
      </joint>
      <link name="l5">
        <inertial><origin xyz="0.01 0 0.04" rpy="0 0 0"/><mass value="0.6"/>
          <inertia ixx="0.0011" ixy="0.0001" ixz="0" iyy="0.0012" iyz="0" izz="0.0006"/></inertial>
      </link>
      <joint name="j6" type="revolute">
        <parent link="l5"/><child link="l6"/>
        <origin xyz="0.02 0 0.08" rpy="-0.3 0 0"/><axis xyz="0 1 0"/>
        <limit lower="-2.2" upper="2.2" effort="20" velocity="3"/>
      </joint>
      <link name="l6">
        <inertial><origin xyz="0 0 0.03" rpy="0 0 0"/><mass value="0.4"/>
          <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0003"/></inertial>
      </link>
      <joint name="flange" type="fixed">
        <parent link="l6"/><child link="tool"/>
        <origin xyz="0 0 0.06" rpy="0 0 0"/>
      </joint>
      <link name="tool"/>
    </robot>
    """
)
USER_LOCKED = {"telescope": 0.05}
USER_TOOL_OFFSET = (0.01, -0.02, 0.05)


def user_table(directory: Path) -> dict:
    """The `[robot]` table of the user arm (its URDF written into `directory`)."""
    path = directory / "user_arm.urdf"
    if not path.exists():
        path.write_text(USER_URDF)
    return {
        "urdf": str(path),
        "base_link": "world",
        "tool_link": "tool",
        "tool_offset": list(USER_TOOL_OFFSET),
        "locked_joints": dict(USER_LOCKED),
    }


@dataclass
class Robot:
    """A chain, its expressions and the Functions the tests call."""

    chain: SpatialChain
    model: SpatialExpressions
    f: dict[str, ca.Function]

    @property
    def n(self) -> int:
        return self.chain.n

    def sample(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        lo = np.where(np.isfinite(self.chain.lower), self.chain.lower, -np.pi) + margin
        hi = np.where(np.isfinite(self.chain.upper), self.chain.upper, np.pi) - margin
        return rng.uniform(lo, hi)

    def __call__(self, name: str, *args) -> list[float | np.ndarray]:
        out = self.f[name](*args)
        out = out if isinstance(out, (list, tuple)) else [out]
        return [float(o) if o.shape == (1, 1) else np.array(o) for o in out]


def _build(chain: SpatialChain) -> Robot:
    model = build_spatial(chain)
    n = chain.n
    q, qd = model.q, model.qd
    u, F = ca.SX.sym("u", 3), ca.SX.sym("F", 3)
    tau = ca.SX.sym("tau", n)
    kappa = ca.SX.sym("kappa")
    kp, kd, kn = ca.SX.sym("kp", 3), ca.SX.sym("kd", 3), ca.SX.sym("kn")
    p_d, pd_dot, pd_ddot = ca.SX.sym("p_d", 3), ca.SX.sym("pd_dot", 3), ca.SX.sym("pd_ddot", 3)
    dec = kdjsd.decompose(model)
    gains = kdjsd.Gains(kp=kp, kd=kd, kn=kn, kappa=kappa)
    null = kdjsd.null_terms(model, dec, u, kappa, ca.SX.sym("dt"))
    law = kdjsd.control_law(model, dec, gains, u, p_d, pd_dot, pd_ddot, null)
    tau_law = model.M @ law.qdd_star + model.h + model.g  # spatial.md: gravity compensated
    opts = {"cse": True}
    plant = plant_dynamics(chain)

    def fn(name, ins, outs):
        return ca.Function(name, ins, outs, opts)

    f = {
        "kin": fn("kin", [q, qd], [model.p, model.J, model.Jdot_qd]),
        "dyn": fn("dyn", [q, qd], [model.M, model.h, model.g]),
        "fd": fn("fd", [q, qd, tau, F], [interface.forward_dynamics(model, tau, F)]),
        # the RK4 stages' plant: free (φ = 0), and with a wall whose φ = gap + 2·speed is linear,
        # so that both projections the plant computes itself show in the force
        "plant_free": fn("plant_free", [q, qd, tau], [plant(q, qd, tau, u, u, lambda gap, speed: 0)[0]]),
        "plant_wall": fn("plant_wall", [q, qd, tau, u, F], list(plant(q, qd, tau, u, F, lambda gap, speed: gap + 2 * speed))),
        "linv": fn("linv", [q], [model.Linv]),
        "index": fn("index", [q, u], [interface.impact_index(model, u), interface.index_gradient(model, u)]),
        "kdjsd": fn("kdjsd", [q], [dec.Z, dec.Jsharp, dec.Zhat, kdjsd.condition(dec.Ja), dec.Ja]),
        "null": fn(
            "null_terms",
            [q, qd, u, kappa],
            [law.null.nu, law.null.nu_d, law.null.nu_d_dot, law.null.Zhat_dot_qd],
        ),
        "law": fn("law", [q, qd, u, kappa, kp, kd, kn, p_d, pd_dot, pd_ddot], [tau_law, law.qdd_star]),
    }
    return Robot(chain, model, f)


@functools.cache
def robot(name: str, directory: str) -> Robot:
    """Built once per session per robot (`directory` holds the user URDF)."""
    table = {"urdf": name} if name != "user" else user_table(Path(directory))
    return _build(chain_from_mapping(table))


# ------------------------------------------------------------------ Pinocchio side


@dataclass
class PinArm:
    """Pinocchio model of the same URDF, reduced by the same locked joints, with a tool frame.

    Its velocity coordinates are the chain's moving joints in chain order (checked on
    construction); only positions differ where a continuous joint is stored as (cos, sin).
    """

    model: object
    data: object
    tool: int
    q_index: list[tuple[int, int]]  # (idx_q, nq) per chain joint

    def q(self, q: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        out = pin.neutral(self.model)
        for (iq, nq), x in zip(self.q_index, q, strict=False):
            if nq == 2:  # continuous joint: (cos, sin)
                out[iq : iq + 2] = np.cos(x), np.sin(x)
            else:
                out[iq] = x
        return out


def pinocchio_arm(chain: SpatialChain, tool_offset=(0.0, 0.0, 0.0)) -> PinArm:
    """Load `chain.urdf` in Pinocchio and lock what nullimpact locks (its own reading of the file)."""
    import pinocchio as pin

    full = pin.buildModelFromUrdf(chain.urdf)
    moving = set(chain.joint_names)
    locked_values = dict(chain.locked)
    lock_ids, q_ref = [], pin.neutral(full)
    for jid in range(1, full.njoints):
        name = full.names[jid]
        if name in moving:
            continue
        joint = full.joints[jid]
        lower = full.lowerPositionLimit[joint.idx_q]
        upper = full.upperPositionLimit[joint.idx_q]
        q_ref[joint.idx_q] = locked_values.get(name, float(np.clip(0.0, lower, upper)))
        lock_ids.append(jid)
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    model.gravity.linear = np.array(chain.gravity)
    parent_frame = model.getFrameId(chain.tool_link)
    frame = model.frames[parent_frame]
    placement = frame.placement * pin.SE3(np.eye(3), np.array(tool_offset, dtype=float))
    tool = model.addFrame(pin.Frame("tool_point", frame.parentJoint, parent_frame, placement, pin.FrameType.OP_FRAME))
    names = list(model.names)
    joints = [model.joints[names.index(n)] for n in chain.joint_names]
    assert [j.idx_v for j in joints] == list(range(chain.n)) and model.nv == chain.n
    return PinArm(model, model.createData(), tool, [(j.idx_q, j.nq) for j in joints])
