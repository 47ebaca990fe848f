"""The physical plant: the MuJoCo model of the robot (``models/needlebot.xml``) and a thin driver.

Per axis (order (x_a, y_a, x_b, y_b)) a motor rotor (hinge, armature = rotor inertia) drives a lead
screw (stiff joint equality ``beta = (2 pi / lead) * x``) that moves a carriage slide with viscous
damping, Coulomb friction and hard end stops at +-travel. The motor driver is MuJoCo's position
actuator on the rotor angle (the control input is the motor angle in rad) with a torque limit and
a first-order lag. The needle hangs in a gimbal at block b's pivot and slides through a sleeve held
in block a's ball socket (connect equality), so the tip site is where the physics puts it.

Every physical parameter lives in :class:`PlantParams` (defaults = the XML's values, documented
in ``docs/plant.md``); geometry (d, h, travel) comes from :class:`needlebot.kinematics.Geometry`.
Both are applied by editing a :class:`mujoco.MjSpec` of the XML before compiling.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry
from needlebot.plant.drive import finish_drive_limits, nut_qpos_addresses
from needlebot.plant.mujoco_log import install_warning_handler
from needlebot.plant.params import PlantParams, SensorParams
from needlebot.plant.spec import AXES, MODEL_PATH, build_spec, reflect_slide_invweights
from needlebot.plant.tissue import TissueForce

__all__ = ["AXES", "MODEL_PATH", "Plant", "PlantParams", "SensorParams", "build_spec"]

#: Rows of encoder noise drawn at once.
_NOISE_BLOCK = 256
#: Slack allowed on travel limits in ``reset`` (m).
_TRAVEL_TOL_M = 1e-12


#: MuJoCo's warnings that mean the simulation went unstable (it then resets the state).
_UNSTABLE_WARNINGS: tuple[str, ...] = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")


class Plant:
    """The robot's physics: a compiled MuJoCo model, its data, and a small driver API.

    Args:
        params: physical and numerical parameters (default ``PlantParams()``).
        geometry: d, h and travel (default ``Geometry()``).
        sensors: encoder model (default ``SensorParams()``).
        seed: seed of the encoder-noise generator.
        model_path: MJCF file to load (default ``models/needlebot.xml``).
    """

    def __init__(
        self,
        params: PlantParams | None = None,
        geometry: Geometry | None = None,
        sensors: SensorParams | None = None,
        seed: int = 0,
        model_path: Path | str = MODEL_PATH,
    ) -> None:
        self.params = params if params is not None else PlantParams()
        self.geometry = geometry if geometry is not None else Geometry()
        self.sensors = sensors if sensors is not None else SensorParams()
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        install_warning_handler()
        self.spec = build_spec(self.params, self.geometry, model_path)
        self.model: mujoco.MjModel = self.spec.compile()
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        m = self.model
        reflect_slide_invweights(m, self.params)
        if self.params.drive_limits:
            finish_drive_limits(
                m,
                self.params.drive,
                torque_limit_n_m=self.params.servo_torque_limit_n_m,
                servo_kv_n_m_s_per_rad=self.params.servo_kv_n_m_s_per_rad,
                reflected_mass_kg=self.params.rotor_inertia_kg_m2 / self.m_per_rad**2,
            )
        self._nut_q = nut_qpos_addresses(m)
        self._tissue = TissueForce(m, self.params.tissue) if self.params.drive_limits else None
        if self._tissue is not None:
            self._tissue.bind(self.data)
        self._dt = float(m.opt.timestep)  # (MjModel.opt makes a new wrapper at every look)
        self._slide_q = np.array([m.joint(f"slide_{a}").qposadr[0] for a in AXES])
        self._rotor_q = np.array([m.joint(f"rotor_{a}").qposadr[0] for a in AXES])
        self._rotor_dof = np.array([m.joint(f"rotor_{a}").dofadr[0] for a in AXES])
        self._act = np.array([m.actuator(f"motor_{a}").id for a in AXES])
        self._act_state = m.actuator_actadr[self._act]
        self._gimbal_x_q = m.joint("gimbal_x").qposadr[0]
        self._gimbal_y_q = m.joint("gimbal_y").qposadr[0]
        self._sleeve_q = m.joint("sleeve_slide").qposadr[0]
        self._tip_site = m.site("tip").id
        # views bound once (MjData's buffers never move): the per-period reads skip the bindings
        self._qpos = self.data.qpos
        self._tip_xpos = self.data.site_xpos[self._tip_site]
        act = self._act
        contiguous = bool(np.array_equal(act, np.arange(act[0], act[0] + 4)))
        self._ctrl = self.data.ctrl[act[0] : act[0] + 4] if contiguous else None
        # encoder noise drawn in blocks from self.rng (the same sequence as one draw per sample)
        self._noise = self._noise_scaled = np.zeros((_NOISE_BLOCK, 4))
        self._noise_rows: list[list[float]] = []
        self._noise_next = _NOISE_BLOCK  # none drawn yet
        self._noise_std = math.nan  # the std of _noise_scaled
        # MuJoCo's warning counters, as views bound once (read after every physics chunk): the
        # instability warnings' counts, as one contiguous slice when their indices are adjacent
        self._unstable = [
            (n, self.data.warning[int(getattr(mujoco.mjtWarning, n))]) for n in _UNSTABLE_WARNINGS
        ]
        idx = sorted(int(getattr(mujoco.mjtWarning, n)) for n in _UNSTABLE_WARNINGS)
        counts = self.data.warning.number
        # as a memoryview: its tobytes() skips numpy's method dispatch
        self._unstable_counts = (
            memoryview(counts[idx[0] : idx[-1] + 1])
            if idx == list(range(idx[0], idx[-1] + 1))
            else None
        )
        self._no_warnings = bytes(0 if self._unstable_counts is None else counts[idx].nbytes)
        #: simulated time (s) of the state whose stage 1 (kinematics, velocities) was computed
        #: last by this plant; anything else moving the state makes the two differ
        self._staged_time = float("nan")
        self.reset()

    # ------------------------------------------------------------------ properties
    @property
    def timestep_s(self) -> float:
        """Physics step (s)."""
        return float(self.model.opt.timestep)

    @property
    def m_per_rad(self) -> float:
        """Block travel per motor radian, lead / (2 pi) (m/rad)."""
        return self.params.m_per_rad

    @property
    def time_s(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    def u_limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_min, u_max), each (4,): the motor-angle commands (rad) of the blocks' travel."""
        u_max = self.geometry.q_max / self.m_per_rad
        return -u_max, u_max

    # ------------------------------------------------------------------ state
    def reset(self, q_m: ArrayLike | None = None) -> None:
        """Put the robot at rest at block coordinates ``q_m`` (4,) (m), default home.

        Rotors, slides, the needle's joints, the drivers' filter states and the commands are all
        set consistently (command = motor angles of ``q_m``), velocities zero, time zero.

        Raises:
            ValueError: ``q_m`` has the wrong shape, is not finite, or is out of travel.
        """
        q = np.zeros(4) if q_m is None else np.asarray(q_m, dtype=float)
        if q.shape != (4,):
            raise UserError(
                f"reset: q_m must have shape (4,) (x_a, y_a, x_b, y_b) in m, got {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise UserError(f"reset: q_m must be finite, got {q.tolist()}")
        violation = self.geometry.travel_violation(q, tol=_TRAVEL_TOL_M)
        if violation:
            raise UserError(f"reset: {violation}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        beta = q / self.m_per_rad
        d.qpos[self._slide_q] = q
        if len(self._nut_q):
            d.qpos[self._nut_q] = q
        d.qpos[self._rotor_q] = beta
        if self._tissue is not None:
            self._tissue.reset(d)
        alpha, gamma, sleeve = self._needle_joints(q)
        d.qpos[self._gimbal_x_q] = alpha
        d.qpos[self._gimbal_y_q] = gamma
        d.qpos[self._sleeve_q] = sleeve
        d.ctrl[self._act] = beta
        d.act[self._act_state] = beta
        mujoco.mj_forward(m, d)
        self._staged_time = d.time

    def _needle_joints(self, q: np.ndarray) -> tuple[float, float, float]:
        """Gimbal angles (rad) and sleeve travel (m) that put the needle through both pivots.

        The needle body's +z axis is R_x(alpha) R_y(gamma) e_z = (sin g, -cos g sin a, cos g cos a),
        which must point from block b's pivot to block a's; the sleeve sits at |p_a - p_b| along
        it, its slide measured from the model's d.
        """
        p_a = np.array([q[0], q[1], self.geometry.d])
        p_b = np.array([q[2], q[3], 0.0])
        v = p_a - p_b
        length = float(np.linalg.norm(v))
        u = v / length
        gamma = float(np.arcsin(np.clip(u[0], -1.0, 1.0)))
        alpha = float(np.arctan2(-u[1], u[2]))
        return alpha, gamma, length - self.geometry.d

    # ------------------------------------------------------------------ driving
    def set_command(self, beta_rad: ArrayLike) -> None:
        """Set the four motor-angle commands (rad), axis order (x_a, y_a, x_b, y_b).

        Raises:
            ValueError: wrong shape or a non-finite value.
        """
        beta = np.asarray(beta_rad, dtype=float)
        if beta.shape != (4,):
            raise UserError(f"set_command: beta_rad must have shape (4,), got {beta.shape}")
        if not np.isfinite(beta).all():
            raise UserError(f"set_command: motor-angle command must be finite, got {beta.tolist()}")
        self.set_checked_command(beta)

    def set_checked_command(self, beta_rad: np.ndarray) -> None:
        """:meth:`set_command` without its checks, for a caller that has already made sure
        ``beta_rad`` is four finite motor angles (rad), shape (4,)."""
        if self._ctrl is not None:
            self._ctrl[:] = beta_rad
        else:
            self.data.ctrl[self._act] = beta_rad

    def step(self, n: int = 1) -> None:
        """Advance ``n`` >= 1 physics steps.

        Each call ends with ``mj_step1`` of the new state (its position and velocity stages:
        the kinematics the readings and the renderer use), and the next call's first step is
        its ``mj_step2``, with the commands set in between; the physics is that of ``mj_step``,
        without a second kinematics pass per control period to read the tip.
        """
        if type(n) is not int:
            if int(n) != n:
                raise UserError(f"step: n must be a positive integer, got {n!r}")
            n = int(n)
        if n < 1:
            raise UserError(f"step: n must be a positive integer, got {n!r}")
        m, d, tissue = self.model, self.data, self._tissue
        t_s = d.time
        if t_s != self._staged_time:  # moved outside the plant: stage the state first
            mujoco.mj_step1(m, d)
        # the tissue force is recomputed every hold_steps from the call's first step on; a call
        # ending (with a step of slack for the rounding of time) before it starts has none to do
        if tissue is None or t_s + (n + 1) * self._dt < tissue.start_s:
            mujoco.mj_step2(m, d)
            if n > 1:
                mujoco.mj_step(m, d, n - 1)
        else:
            self._step_held(n, tissue)
        mujoco.mj_step1(m, d)
        self._staged_time = d.time

    def _step_held(self, n: int, tissue: TissueForce) -> None:
        """:meth:`step`'s ``n`` steps with the tissue force recomputed every ``hold_steps``."""
        m, d = self.model, self.data
        hold, start_s, apply = tissue.hold_steps, tissue.start_s, tissue.apply_bound
        t_s = d.time
        if t_s >= start_s:
            apply(t_s)
        mujoco.mj_step2(m, d)  # the call's first step: its stage 1 is done
        if n <= hold:
            if n > 1:
                mujoco.mj_step(m, d, n - 1)
            return
        if hold > 1:
            mujoco.mj_step(m, d, hold - 1)
        left = n - hold
        while left > 0:
            t_s = d.time
            if t_s >= start_s:
                apply(t_s)
            chunk = left if left < hold else hold
            mujoco.mj_step(m, d, chunk)
            left -= chunk

    def instability(self) -> str | None:
        """None while the physics is sound; otherwise which of MuJoCo's instability warnings
        (bad accelerations, positions or velocities: MuJoCo then resets the state) fired since
        the last :meth:`reset`, and how often."""
        counts = self._unstable_counts
        # the counts' bytes all zero: one comparison, cheaper than any numpy reduction
        if counts is not None and counts.tobytes() == self._no_warnings:
            return None
        for name, stat in self._unstable:
            if stat.number:
                return f"{name} x{stat.number} (in DoF {stat.lastinfo})"
        return None

    # ------------------------------------------------------------------ readings
    def blocks_m(self) -> np.ndarray:
        """(4,) true block positions (slide qpos) (m)."""
        return self.data.qpos[self._slide_q].copy()

    def motor_angles_rad(self) -> np.ndarray:
        """(4,) rotor angles (rad)."""
        return self.data.qpos[self._rotor_q].copy()

    def motor_torques_n_m(self) -> np.ndarray:
        """(4,) motor torques of the last step (N m), after saturation (with ``drive_limits``:
        servo plus back-EMF, after the rotor's total torque limit)."""
        return self.data.qfrc_actuator[self._rotor_dof].copy()

    def tip_m(self) -> np.ndarray:
        """(3,) physics tip-site position at the current state (m)."""
        # After a bare mj_step, site_xpos belongs to the state before the step; :meth:`step`
        # leaves the current state's kinematics, anything else gets them recomputed.
        if self.data.time != self._staged_time:
            mujoco.mj_kinematics(self.model, self.data)
        return self._tip_xpos.copy()

    def encoders_m(self) -> np.ndarray:
        """(4,) encoder readings (m): true block position plus Gaussian noise, then quantised."""
        return self._encode(self.data.qpos[self._slide_q])

    def sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(encoders (4,), true blocks (4,), physics tip (3,)) at the current state (m), in one
        call: what the loop records at a control instant. The encoders draw noise as
        :meth:`encoders_m` does."""
        blocks = self._qpos.take(self._slide_q)  # a copy
        s = self.sensors
        std, res = s.encoder_noise_m, s.encoder_resolution_m
        if std > 0 and res > 0:
            encoders = self._encode_floats(blocks, std, res)
        else:
            encoders = self._encode(blocks)
        if self.data.time != self._staged_time:
            mujoco.mj_kinematics(self.model, self.data)
        return encoders, blocks, self._tip_xpos.copy()

    def _encode_floats(self, blocks: np.ndarray, std_m: float, res_m: float) -> np.ndarray:
        """:meth:`_encode` of ``blocks`` (4,) m with noise of std ``std_m`` and resolution
        ``res_m`` (m), in plain floats: the same operations, value by value, as numpy's on four
        values (whose per-call cost is many times the arithmetic's)."""
        i = self._noise_row(std_m)
        n0, n1, n2, n3 = self._noise_rows[i]
        b0, b1, b2, b3 = blocks.tolist()
        x0, x1, x2, x3 = (b0 + n0) / res_m, (b1 + n1) / res_m, (b2 + n2) / res_m, (b3 + n3) / res_m
        try:
            # round: half to even as np.rint, but an int; a zero takes x's sign as rint's does
            r0, r1, r2, r3 = round(x0), round(x1), round(x2), round(x3)
        except (ValueError, OverflowError):  # a non-finite block: numpy's way, the same draw
            return _quantise(blocks + self._noise_scaled[i], res_m)
        return np.array(
            (
                r0 * res_m if r0 else math.copysign(0.0, x0) * res_m,
                r1 * res_m if r1 else math.copysign(0.0, x1) * res_m,
                r2 * res_m if r2 else math.copysign(0.0, x2) * res_m,
                r3 * res_m if r3 else math.copysign(0.0, x3) * res_m,
            )
        )

    def _encode(self, y: np.ndarray) -> np.ndarray:
        s = self.sensors
        std = s.encoder_noise_m
        if std > 0:
            i = self._noise_row(std)  # (before _noise_scaled is read: it may draw a new block)
            y = y + self._noise_scaled[i]  # a new array: _quantise may work in place
            if s.encoder_resolution_m > 0:
                y = _quantise(y, s.encoder_resolution_m)
        elif s.encoder_resolution_m > 0:
            y = _quantise(y.copy(), s.encoder_resolution_m)
        return y

    def _noise_row(self, std_m: float) -> int:
        """The index of the next row of Gaussian encoder noise of std ``std_m`` (m) in
        ``_noise_scaled`` (4,) and ``_noise_rows`` (its floats): the next row of a block of
        standard normals drawn from ``self.rng``, the same sequence as one ``normal(0, std, 4)``
        per row."""
        i = self._noise_next
        if i >= _NOISE_BLOCK:
            self._noise = self.rng.standard_normal((_NOISE_BLOCK, 4))
            self._noise_std = math.nan
            i = 0
        if std_m != self._noise_std:
            # normal(0, std) is 0 + std * standard_normal, bit for bit: scaled once per block
            self._noise_scaled = std_m * self._noise
            self._noise_rows = self._noise_scaled.tolist()
            self._noise_std = std_m
        self._noise_next = i + 1
        return i


def _quantise(y: np.ndarray, res_m: float) -> np.ndarray:
    """``y`` (m), an array of the caller's own, rounded in place to whole multiples of
    ``res_m`` (m), half to even; returned."""
    # rint: the same as np.round(., 0) (half to even), without its Python wrapper
    np.divide(y, res_m, out=y)
    np.rint(y, out=y)
    y *= res_m
    return y
