"""MuJoCo as the plant: the project's controller against an engine nobody here wrote.

The arm comes from the same robot description (runtime/plants/mjcf.py: MJCF for a
planar arm, MuJoCo's own URDF import for a spatial one, gravity in MuJoCo); MuJoCo's
RK4 integrates it at the scenario's substep (timestep = dt / substeps). Once per
control period the generated `sense` (the sensor model and the eq. 18 index switch),
`control` and `actuate` (the control delay and the torque limit) run on MuJoCo's own
state and the force at the sample, as in the embedded plant's period; the torque that
acts goes straight into `qfrc_applied` and is held over the period.
(With MuJoCo's contact the force also depends on the torque; the sample reads it
with the torque that acted up to that instant, then the accelerations are redone
with the new one.)

Per substep Python does one step and one log write: `mj_forward` then
`mj_RungeKutta` (together what `mj_step` does with the RK4 integrator, minus its
checks), so the log row is taken at the substep's start like the embedded log.

Two walls (`wall.model`):

- "penalty" and "hunt-crossley": MuJoCo contact off; the project's wall law (linear or
  Hunt–Crossley, with friction; the generated `wall_law`, symbolic/contact.py) at the tool
  site, from MuJoCo's kinematics, added as Jᵀ F to `qfrc_passive` (`mj_applyFT`)
  by a passive callback. MuJoCo calls it inside every RK4 stage, so the wall is evaluated where
  the embedded plant evaluates it (a force held over a step would be first order).
- "mujoco": MuJoCo's native soft contact, a sphere at the tool point against a
  plane, frictionless (condim 1), constant impedance d = CONTACT_IMPEDANCE. For one
  contact MuJoCo's solver gives f = (a_ref − a₀)/(A + R), A = 1/m_eff,
  R = (1 − d)/d·Ã, a_ref = −(k/d)δ − (b/d)δ̇ (a negative solref (−k, −b) is divided
  by d² and d, and a_ref's stiffness term is multiplied by d again). With Ã = A:
  f = m_eff k δ + m_eff b δ̇ − d·m_eff a₀. So k = K_s/m_eff, b = D/m_eff give the
  wall K_s, D at any d, and d is the share of the controller's push a₀ that the
  contact cancels at once (a spring wall cancels none). d is MuJoCo's minimum, so
  the contact is the spring wall up to 1e-4 of that push. Ã is MuJoCo's
  approximate inverse inertia (body_invweight0, from qpos0), which the plant sets
  to the exact A; m_eff = 1/(nᵀ Λ⁻¹ n) from the project's Λ⁻¹ at the first substep
  the contact is listed (within DETECTION_BAND of the wall, before it touches),
  again at every new contact. The force comes from `mj_contactForce`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from nullimpact.description.body_model import BodyRegion
from nullimpact.description.scenario import Scenario
from nullimpact.description.sensors import noise_samples
from nullimpact.model import Model
from nullimpact.plants import require_mujoco
from nullimpact.plants.mjcf import robot_spec
from nullimpact.verdict import RawRun, finish_run, over_speed
from nullimpact.vocab import SafetyMode, WallModel

if TYPE_CHECKING:
    pass

TOOL_SITE = "tool"
TOOL_SPHERE = "tool_sphere"
WALL_PLANE = "wall"
SPHERE_RADIUS = 0.005  # m; the plane sits this far behind the wall line, so the sphere touches it when the tool point reaches the wall
DETECTION_BAND = 1e-3  # m: MuJoCo lists the contact (inactive) this far out; used to set k before touching
CONTACT_IMPEDANCE = 1e-4  # MuJoCo's minimum (mjMINIMP): the share of the push into the wall the contact cancels (docs/plants.md)
SOLVER_TOLERANCE = 1e-12
_PASSIVE_CALLBACK = threading.Lock()
"""mjcb_passive is one global per process: penalty runs in threads take turns."""


def _vec3(v: Any) -> np.ndarray:
    """A planar vector padded to 3-D (z = 0); a 3-vector unchanged."""
    out = np.zeros(3)
    out[: len(v)] = v
    return out


def build_mj_model(mujoco, sc: Scenario):
    """Compile the MuJoCo model of a scenario: arm, tool site, options and its wall model."""
    mr = robot_spec(mujoco, sc.robot)
    spec = mr.spec
    spec.option.timestep = sc.timing.dt / sc.timing.substeps
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = list(mr.gravity)
    spec.option.tolerance = SOLVER_TOLERANCE
    tool = spec.body(mr.tool_body)
    tool.add_site(name=TOOL_SITE, pos=list(mr.tool_offset))
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT  # a joint limit ends a run with a status, it is no constraint
    if sc.wall.model != WallModel.MUJOCO:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        if has_partner(sc):
            _add_partner(spec, mujoco, sc, cast(BodyRegion, sc.contact_region).mass)
    else:
        normal = _vec3(sc.wall.normal)
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, normal)  # the plane's z axis is its normal
        tool.add_geom(name=TOOL_SPHERE, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[SPHERE_RADIUS, 0, 0],
                      pos=list(mr.tool_offset), contype=0, conaffinity=0)
        spec.worldbody.add_geom(name=WALL_PLANE, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01],
                                pos=list(_vec3(sc.wall.point) - SPHERE_RADIUS * normal), quat=list(quat),
                                contype=0, conaffinity=0)
        d = CONTACT_IMPEDANCE
        spec.add_pair(geomname1=WALL_PLANE, geomname2=TOOL_SPHERE, condim=1, margin=0.0, gap=DETECTION_BAND,
                      solref=[-1.0, 0.0], solimp=[d, d, 0.001, 0.5, 2.0])
    return spec.compile(), spec


PARTNER_BODY = "partner"
PARTNER_INERTIA = 1e-6  # kg m²: a slide joint turns no body, but MuJoCo wants a positive inertia


def has_partner(sc: Scenario) -> bool:
    """Whether the wall is a body region that recoils (a finite m_H): a slide joint after the arm's."""
    region = sc.contact_region
    return region is not None and math.isfinite(region.mass)


def _add_partner(spec, mujoco, sc: Scenario, mass: float) -> None:
    """The body region as a free mass on a slide joint along the wall normal, after the arm's
    joints (so qpos[:n] stays the arm's), weightless (gravcomp) and touching nothing: the wall
    law's reaction is the only force on it."""
    body = spec.worldbody.add_body(name=PARTNER_BODY, pos=list(_vec3(sc.wall.point)), mass=mass,
                                   inertia=[PARTNER_INERTIA] * 3, gravcomp=1.0)
    body.add_joint(name=PARTNER_BODY, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(_vec3(sc.wall.normal)))


class _PenaltyWall:
    """The project's wall law as a MuJoCo passive-force callback (every RK4 stage)."""

    def __init__(self, mujoco, m, d, sc: Scenario, site: int, law, theta: np.ndarray) -> None:
        self._set_cb = mujoco.set_mjcb_passive
        self.force = np.zeros(3)
        self._callback = _penalty_callback(mujoco, m, d, sc, site, self.force, law, theta)

    def install(self) -> None:
        _PASSIVE_CALLBACK.acquire()
        self._set_cb(self._callback)

    def remove(self) -> None:
        self._set_cb(None)
        _PASSIVE_CALLBACK.release()

    def after_forward(self, t: float) -> None:
        """Nothing to do: the callback already set `force` at this state."""


def _penalty_callback(mujoco, m, d, sc: Scenario, site: int, force: np.ndarray, law, theta: np.ndarray):
    """mjcb_passive: the wall law F(p, ṗ) (the generated `wall_law`) while the tool site is in the
    wall, Jᵀ F into qfrc_passive.

    The law is symbolic/contact.py's, on MuJoCo's site position and velocity; `mj_applyFT` maps
    F at the site to joint torques (Jᵀ F) in C. The free-space path is one dot product: the
    callback runs four times per substep.
    """
    apply_ft, object_velocity = mujoco.mj_applyFT, mujoco.mj_objectVelocity
    site_type = int(mujoco.mjtObj.mjOBJ_SITE)
    body = int(m.site_bodyid[site])
    xpos, qfrc = d.site_xpos[site], d.qfrc_passive
    dim = len(sc.wall.normal)
    normal = _vec3(sc.wall.normal)
    offset = float(_vec3(sc.wall.point) @ normal)
    velocity, no_torque = np.zeros(6), np.zeros(3)
    partner = has_partner(sc)  # the region recoils: the wall is its surface, displaced by qpos[n] along the normal
    n_arm = int(m.nv) - 1 if partner else int(m.nv)
    p_in, pdot_in = law.inputs[0], law.inputs[1]
    law.inputs[2][:, 0] = theta
    law.bind_output(0, force.ctypes.data)  # F (dim entries) straight into the force buffer
    call = law.call
    touching = [False]

    def callback(m, d) -> None:
        shift = d.qpos[n_arm] if partner else 0.0
        if xpos.dot(normal) - offset - shift < 0:
            object_velocity(m, d, site_type, site, velocity, 0)  # [angular; linear], world frame
            p_in[:, 0] = xpos[:dim]
            pdot_in[:, 0] = velocity[3:3 + dim]
            if partner:  # the law against the moving surface: the point and velocity relative to it
                p_in[:, 0] -= shift * normal[:dim]
                pdot_in[:, 0] -= d.qvel[n_arm] * normal[:dim]
            call()
            if force.any():
                apply_ft(m, d, force, no_torque, xpos, body, qfrc)
                if partner:
                    qfrc[n_arm] -= force.dot(normal)  # the reaction along the slide
                touching[0] = True
                return
        if touching[0]:
            force[:] = 0.0
            touching[0] = False

    return callback


class _NativeWall:
    """MuJoCo's own contact; k = K_s/m_eff and Ã = 1/m_eff set when a contact appears, force from mj_contactForce."""

    def __init__(self, mujoco, m, d, sc: Scenario, model: Model, log: list) -> None:
        self._mj, self._m, self._d = mujoco, m, d
        self._model = model
        self._q = d.qpos
        self._normal_task = np.asarray(sc.wall.normal, float)
        self._k, self._c = sc.wall.stiffness, sc.wall.damping
        self._f6 = np.zeros(6)
        self.force = np.zeros(3)
        self._armed = False
        self._body = int(m.geom_bodyid[m.geom(TOOL_SPHERE).id])
        self._log = log
        self._calibrate(0.0, record=False)

    def _calibrate(self, t: float, record: bool = True) -> None:
        m_eff = 1.0 / float(self._model.index(np.array(self._q), self._normal_task))
        self._m.pair_solref[0] = (-self._k / m_eff, -self._c / m_eff)
        self._m.body_invweight0[self._body, 0] = 1.0 / m_eff  # Ã in R = (1-d)/d·Ã: the exact A
        if record:
            self._log.append({"t": t, "m_eff": m_eff, "k": self._k / m_eff})

    def install(self) -> None:
        pass

    def remove(self) -> None:
        pass

    def after_forward(self, t: float) -> None:
        d = self._d
        if d.ncon:
            if not self._armed:
                self._armed = True
                self._calibrate(t)
                if d.nefc:  # already touching (a very fast approach): redo this state with the new k
                    self._mj.mj_forward(self._m, d)
        else:
            self._armed = False
        if d.nefc:
            self._mj.mj_contactForce(self._m, d, 0, self._f6)
            np.multiply(d.contact.frame[0, :3], self._f6[0], out=self.force)  # normal from the plane to the sphere
        elif self.force.any():
            self.force[:] = 0.0


@dataclass
class _Compiled:
    """One compiled MuJoCo model with its data, and the scenario parts it was built for."""

    key: tuple
    m: Any
    spec: Any
    d: Any


class _ControllerLoop:
    """The controller's side of one period on MuJoCo, as the embedded period runs it: the
    generated `sense` (sensor and eq. 18), `control` and `actuate` (control delay, torque
    limit) on bound buffers, the memory carried in `z`, the acting τ written into qfrc_applied."""

    def __init__(self, model: Model, d, theta: np.ndarray, z0: np.ndarray, force: np.ndarray,
                 ctrl: np.ndarray, zs: np.ndarray, noise: np.ndarray) -> None:
        lib = model.library
        self.z = np.array(z0, float)
        self._mem = {k: slice(*v) for k, v in model.memory_layout.offsets().items()}
        self._ctrl_offs = {k: slice(*v) for k, v in model.control_layout.offsets().items()}
        self._ctrl, self._zs, self._noise, self._dt = ctrl, zs, noise, float(theta[slice(*model.theta_layout.offsets()["dt"])][0])
        self._sense, self._control, self._actuate = lib["sense"], lib["control"], lib["actuate"]
        for fn in (self._sense, self._control, self._actuate):
            fn.inputs[fn.input_names.index("theta")][:, 0] = theta
            fn.bind_input(fn.input_names.index("theta"), fn.inputs[fn.input_names.index("theta")].ctypes.data)
        self._sense.bind_input(0, force.ctypes.data)
        self._sense.bind_input(2, self.z.ctypes.data)
        self._noise_in = self._sense.inputs[1]
        self._sense.bind_input(1, self._noise_in.ctypes.data)
        ctl = self._control
        names = ctl.input_names
        ctl.bind_input(names.index("q"), d.qpos.ctypes.data)
        ctl.bind_input(names.index("qd"), d.qvel.ctypes.data)
        self._t_in, self._u_in = ctl.inputs[names.index("t")], ctl.inputs[names.index("u")]
        self._path_in = ctl.inputs[names.index("path")]
        for name in ("t", "u", "path"):
            ctl.bind_input(names.index(name), ctl.inputs[names.index(name)].ctypes.data)
        self._tau = np.zeros(model.n)
        ctl.bind_output(0, self._tau.ctypes.data)
        self._path_next = ctl.outputs[ctl.output_names.index("path_next")]
        self._arc_slot = ctl.output_names.index("arc")
        self.arcs = np.zeros((len(zs), ctl.outputs[self._arc_slot].shape[0]))  # each period's (s, ṡ, s̈ held): the log's p_d
        self._actuate.bind_input(0, self._tau.ctypes.data)
        self._actuate.bind_input(1, self.z.ctypes.data)
        self._actuate.bind_output(0, d.qfrc_applied.ctypes.data)
        self._qfrc = d.qfrc_applied[:model.n]  # the arm's (a recoiling region's slide joint comes after)

    def step(self, k: int) -> None:
        """Period k: read the force, update the memory, write τ into qfrc_applied and log the rows."""
        z, mem, sense = self.z, self._mem, self._sense
        self._noise_in[:, 0] = self._noise[k]
        sense.call()
        f_read, u, impacted, s_in, s_out, f_line = sense.outputs
        self._t_in[0, 0] = z[mem["t"]][0]
        self._u_in[:, 0] = u[:, 0]
        self._path_in[:, 0] = z[mem["path"]]
        row = self._ctrl[k]
        self._control.res_table[1] = row.ctypes.data  # the law's row: the first columns of the log row
        self._control.res_table[self._arc_slot] = self.arcs[k].ctypes.data
        self._control.call()
        self._actuate.call()  # reads the torque line of z before this period's update
        t_line = self._actuate.outputs[1]
        c = self._ctrl_offs
        row[c["force_sensed"]] = f_read[:, 0]
        row[c["tau_applied"]] = self._qfrc
        z[mem["u"]], z[mem["impacted"]] = u[:, 0], impacted[:, 0]
        z[mem["sensor_in"]], z[mem["sensor_out"]], z[mem["force_line"]] = s_in[:, 0], s_out[:, 0], f_line[:, 0]
        z[mem["torque_line"]] = t_line[:, 0]
        z[mem["path"]] = self._path_next[:, 0]
        z[mem["t"]] += self._dt
        z[mem["periods"]] += 1.0
        self._zs[k] = z

class MujocoPlant:
    """Runs scenarios on MuJoCo with the generated controller of `model` (same `run` as `EmbeddedPlant`)."""

    def __init__(self, model: Model) -> None:
        self.mujoco = require_mujoco()
        self.model = model
        self._compiled: _Compiled | None = None
        self.calibrations: list[dict] = []  # native wall: (t, m_eff, k) of the last run's contacts

    def mj_model(self, sc: Scenario):
        """The compiled MjModel and MjData for a scenario (rebuilt only when the wall or timing change)."""
        key = (sc.robot, sc.wall, sc.timing.dt, sc.timing.substeps)
        if self._compiled is None or self._compiled.key != key:
            m, spec = build_mj_model(self.mujoco, sc)
            self._compiled = _Compiled(key, m, spec, self.mujoco.MjData(m))
        return self._compiled.m, self._compiled.d

    def mjcf(self, sc: Scenario) -> str:
        """The MJCF of the scenario's MuJoCo model (for inspection)."""
        self.mj_model(sc)
        assert self._compiled is not None  # mj_model compiled it
        return self._compiled.spec.to_xml()

    def run(self, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, n_periods: int, sc: Scenario) -> RawRun:
        """Simulate `n_periods` control periods from (x0, z0) in MuJoCo."""
        mj, model = self.mujoco, self.model
        m, d = self.mj_model(sc)
        n, N, dim = model.n, model.substeps, len(sc.wall.normal)
        mj.mj_resetData(m, d)
        qpos, qvel = d.qpos[:n], d.qvel[:n]  # the arm's (a recoiling body region's slide joint comes after)
        qpos[:], qvel[:] = x0[:n], x0[n:]
        sub = np.zeros((n_periods * N, model.substep_layout.size))
        ctrl = np.zeros((n_periods, model.control_layout.size))
        zs = np.zeros((n_periods, model.memory_layout.size))
        xs = np.zeros((n_periods, 2 * n))
        noise = noise_samples(sc.sensor.noise_std, sc.sensor.seed, np.zeros((n_periods, dim)))
        offs = model.substep_layout.offsets()
        qs, ps, fs = slice(*offs["q"]), slice(*offs["p"]), slice(*offs["force"])
        vs = slice(*offs["qd"])
        dt = sc.timing.dt
        limit = sc.limits.max_joint_speed
        limit_sq = limit**2
        self.calibrations = []
        site = m.site(TOOL_SITE).id
        wall: _PenaltyWall | _NativeWall = (_NativeWall(mj, m, d, sc, model, self.calibrations) if sc.wall.model == WallModel.MUJOCO
                                            else _PenaltyWall(mj, m, d, sc, site, model.library["wall_law"], theta))
        force = wall.force[:dim]
        xpos = d.site_xpos[site][:dim]
        partner = slice(*model.memory_layout.offsets()["partner"]) if has_partner(sc) else None
        loop = _ControllerLoop(model, d, theta, z0, force, ctrl, zs, noise)
        forward, forward_skip, rk4 = mj.mj_forward, mj.mj_forwardSkip, mj.mj_RungeKutta
        vel_stage = int(mj.mjtStage.mjSTAGE_VEL)
        start = time.perf_counter()
        wall.install()
        try:
            done, i = 0, 0
            for k in range(n_periods):
                t = k * dt
                forward(m, d)
                wall.after_forward(t)
                loop.step(k)  # sense, control, actuate: the acting τ in qfrc_applied, the rows logged
                forward_skip(m, d, vel_stage, 1)  # accelerations (and contact force) with the new torque
                wall.after_forward(t)
                for j in range(N):
                    if j:
                        forward(m, d)
                        wall.after_forward(t + j * dt / N)
                    row = sub[i]
                    row[qs], row[vs], row[ps], row[fs] = qpos, qvel, xpos, force
                    rk4(m, d, 4)
                    i += 1
                xs[k, :n], xs[k, n:] = qpos, qvel
                if partner is not None:
                    zs[k, partner] = d.qpos[n], d.qvel[n]
                done = k + 1
                if over_speed(qvel, limit, limit_sq):  # early stop
                    break
        finally:
            wall.remove()
        if done < n_periods:  # stopped early: log the state that tripped the guard, so finish_run names it
            sub[i, qs], sub[i, vs] = qpos, qvel
            done += 1
        if sc.safety.mode == SafetyMode.LIMIT:  # p_d from the paced arc, else the nominal path of t
            _fill_paced(sub[: done * N], loop.arcs[:done], theta, model, dt / N, slice(*offs["p_d"]))
        else:
            self._fill_desired(sub[: done * N], theta, dt / N, offs["p_d"][0])
        elapsed = time.perf_counter() - start
        return finish_run(model, sc, done, sub, ctrl, zs, xs, x0, elapsed)

    def _fill_desired(self, sub: np.ndarray, theta: np.ndarray, h: float, col: int) -> None:
        """p_d at every substep, by the generated `desired` writing straight into the log rows."""
        fn = self.model.library["desired"]
        fn.inputs[1][:, 0] = theta
        fn.bind_input(1, fn.inputs[1].ctypes.data)
        t_in, res = fn.inputs[0], fn.res_table
        base, stride = sub.ctypes.data + 8 * col, sub.strides[0]
        for i in range(sub.shape[0]):
            t_in[0, 0] = i * h
            res[0] = base + i * stride
            fn.call()


def _fill_paced(sub: np.ndarray, arcs: np.ndarray, theta: np.ndarray, model: Model, h: float, cols: slice) -> None:
    """p_d of a paced path at every substep: start + s v, s from each period's (s, ṡ, s̈ held)
    (pacing.arc_at, as the embedded plant's log)."""
    offs = model.theta_layout.offsets()
    start, direction = theta[slice(*offs["start"])], theta[slice(*offs["direction"])]
    substeps = sub.shape[0] // max(len(arcs), 1)
    tau = np.arange(substeps) * h
    s = arcs[:, :1] + arcs[:, 1:2] * tau + 0.5 * arcs[:, 2:3] * tau**2
    sub[:, cols] = start + s.reshape(-1, 1)[: sub.shape[0]] * direction
