"""Truth model: environment + spacecraft dynamics, stepped at the attitude rate.

:class:`TruthModel` holds the 17-element state of :mod:`sim_server.dynamics.rigid_body`
and advances it with the numba RK4 core under zero-order-held actuator commands.

Environment update scheme (docs/dynamics.md, "Environment update scheme"):

* Central gravity and J2 are evaluated analytically at every RK4 stage.
* The rest of the field (full EGM2008 minus central minus J2, the "residual") is sampled
  with ``env.gravity_only`` every ``gravity_dt_s`` at the position predicted for the
  end of the interval (second-order Taylor from the current state) and interpolated
  linearly in time in between; each attitude step uses the value at its midpoint.
* The full environment (density, wind, B, Sun, eclipse) is sampled the same way every
  ``env_dt_s`` and interpolated quadratically in time through the previous, start and
  end samples (linearly in the first interval; the density in its logarithm; the
  eclipse factor always linearly). The relative velocity and the body-frame field are
  recomputed from the state at every RK4 stage.
* Aerodynamic force and torque (body axes) are evaluated through the aero model every
  ``aero_dt_s`` (0: every attitude step) and held in body axes.
* ``gravity_every_stage=True`` is the reference mode: the full field at every RK4 stage
  (slow; used to measure the error of the scheme above).

Fault inputs (docs/faults.md; set by the simulator from its ``FaultState``):
:meth:`TruthModel.set_density_factor` (``density_scale``: every density times k, from
the next step on, cached samples rescaled), :meth:`TruthModel.set_cog_shift`
(``cog_shift``: added to ``params.dr_cog_B_m`` in the aerodynamic and thrust torques)
and :meth:`TruthModel.set_wheel_bearings` (``wheel_off`` / ``wheel_stuck`` /
``wheel_friction``: bearing torques outside the motor's limits, see
:class:`WheelBearings`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_server.dynamics import abep
from sim_server.dynamics import rigid_body as rb
from sim_server.dynamics.actuators import (
    MODE_IDLE,
    MODE_SPEED,
    MODE_TORQUE,
    wheel_motor_torques_core,
    wheel_rates_from_body_torque,
)
from sim_server.dynamics.flat_plate import FlatPlateAero
from sim_server.dynamics.integrators import rk4_step
from sim_server.dynamics.interfaces import AeroModel, EnvironmentModel, EnvSampleLike
from sim_server.dynamics.power import solar_array_power_W
from sim_server.params import SpacecraftParams
from vleo_hil.devices import wheel_column
from vleo_hil.messages import MagnetorquerCommand, PpuCommand, WheelCommand

FloatArray = NDArray[np.float64]

_RPM = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True, slots=True)
class TruthConfig:
    """Sampling intervals of the environment update scheme [s].

    ``gravity_dt_s`` and ``env_dt_s`` in (0, 60]; ``aero_dt_s`` >= 0 (0: every step).
    Defaults: gravity residual every 1 s, environment every 10 s, aero every 1 s.
    ``quadratic_env``: interpolate the environment through the previous, start and end
    samples (error O(Δ³)); False: linear between start and end.
    """

    gravity_dt_s: float = 1.0
    env_dt_s: float = 10.0
    aero_dt_s: float = 1.0
    corotating: bool = True
    gravity_every_stage: bool = False
    quadratic_env: bool = True

    def __post_init__(self) -> None:
        for name in ("gravity_dt_s", "env_dt_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 60.0):
                # the samples sit at states predicted by a Taylor step; its error grows
                # as Δ³ (0.4 km at 60 s), so longer intervals are refused
                raise ValueError(f"{name}: must lie in (0, 60] s, got {v!r}")
        if not (self.aero_dt_s >= 0.0 and math.isfinite(self.aero_dt_s)):
            raise ValueError(f"aero_dt_s: must be >= 0, got {self.aero_dt_s!r}")


@dataclass(frozen=True, slots=True)
class ActuatorCommands:
    """Actuator commands, zero-order held over a step.

    ``wheel_mode`` per wheel: 0 idle, 1 torque (``wheel_torque_Nm``, the motor torque
    ḣ_i), 2 speed (``wheel_speed_rpm``). If ``body_torque_B_Nm`` is given, it overrides the
    wheel commands: ḣ = −C_RW⁺ τ_RW (44), all wheels in torque mode.
    The thruster voltage is clamped by the PPU to the envelope of the parameters.
    """

    wheel_mode: tuple[int, int, int, int] = (MODE_IDLE,) * 4
    wheel_torque_Nm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    wheel_speed_rpm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    body_torque_B_Nm: tuple[float, float, float] | None = None
    dipole_B_Am2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thruster_voltage_V: float = 1500.0
    thruster_enable: bool = False

    def __post_init__(self) -> None:
        for name, n in (("wheel_mode", 4), ("wheel_torque_Nm", 4), ("wheel_speed_rpm", 4),
                        ("dipole_B_Am2", 3)):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"{name}: expected {n} finite numbers, got {getattr(self, name)!r}")
        if any(int(m) not in (MODE_IDLE, MODE_TORQUE, MODE_SPEED) for m in self.wheel_mode):
            raise ValueError(f"wheel_mode: each must be 0, 1 or 2, got {self.wheel_mode!r}")
        if self.body_torque_B_Nm is not None:
            a = np.asarray(self.body_torque_B_Nm, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"body_torque_B_Nm: expected 3 finite numbers, got "
                                 f"{self.body_torque_B_Nm!r}")
        if not math.isfinite(self.thruster_voltage_V):
            raise ValueError(f"thruster_voltage_V: non-finite {self.thruster_voltage_V!r}")

    @classmethod
    def from_messages(
        cls,
        wheels: Sequence[WheelCommand] = (),
        magnetorquer: MagnetorquerCommand | None = None,
        ppu: PpuCommand | None = None,
        previous: ActuatorCommands | None = None,
    ) -> ActuatorCommands:
        """Commands from the schema messages; anything not given keeps ``previous``.

        ``wheel_id`` is the harness wheel id 1..4 (:func:`vleo_hil.devices.wheel_column`
        gives its column of C_RW).
        """
        base = previous if previous is not None else cls()
        mode = list(base.wheel_mode)
        torque = list(base.wheel_torque_Nm)
        speed = list(base.wheel_speed_rpm)
        for w in wheels:
            j = wheel_column(w.wheel_id)
            mode[j] = int(w.mode)
            torque[j] = w.torque_Nm
            speed[j] = w.speed_rpm
        return cls(
            wheel_mode=(mode[0], mode[1], mode[2], mode[3]),
            wheel_torque_Nm=(torque[0], torque[1], torque[2], torque[3]),
            wheel_speed_rpm=(speed[0], speed[1], speed[2], speed[3]),
            body_torque_B_Nm=None,
            dipole_B_Am2=(magnetorquer.dipole_B_Am2 if magnetorquer is not None
                          else base.dipole_B_Am2),
            thruster_voltage_V=(ppu.voltage_setpoint_V if ppu is not None
                                else base.thruster_voltage_V),
            thruster_enable=ppu.enable if ppu is not None else base.thruster_enable,
        )


@dataclass(frozen=True, slots=True)
class TruthOutput:
    """Snapshot of the truth model (SI; frames and units in the names)."""

    t_ns: int
    r_ECI_m: FloatArray
    v_ECI_mps: FloatArray
    q_ECI2B: FloatArray
    omega_BN_B_radps: FloatArray
    wheel_speed_rpm: FloatArray
    wheel_torque_Nm: FloatArray
    dipole_B_Am2: FloatArray
    B_ECI_T: FloatArray
    B_B_T: FloatArray
    r_sun_ECI_m: FloatArray
    eclipse_factor: float
    P_SA_W: float
    thrust_B_N: FloatArray
    abep_power_W: float
    mdot_thr_kgps: float
    thruster_voltage_V: float
    thruster_on: bool
    drag_B_N: FloatArray
    tau_aero_B_Nm: FloatArray
    tau_gg_B_Nm: FloatArray
    tau_mt_B_Nm: FloatArray
    tau_thrust_B_Nm: FloatArray
    rho_kgm3: float
    u_rel_B_mps: FloatArray
    H_ECI_Nms: FloatArray


#: Bearing friction of a wheel, used only by the wheel faults: docs/model.md has no
#: friction (the wheel's own speed loop compensates it, so ḣ is the commanded motor
#: torque). Under ``wheel_friction`` k the uncompensated excess (k − 1) τ_f(ω) acts; an
#: unpowered wheel (``wheel_off``) coasts on k τ_f(ω). τ_f = τ_c + c |ω| against ω:
#: Coulomb 2e-6 N m plus viscous 2e-8 N m s/rad (1.5e-5 N m at 6000 rpm, 1 % of the
#: motor's 1.5e-3 N m): an assumption of the size of small-wheel data, docs/faults.md.
BEARING_COULOMB_Nm = 2e-6
BEARING_VISCOUS_Nms = 2e-8


@dataclass(frozen=True, slots=True)
class WheelBearings:
    """Wheel states outside the motor model, per wheel (4 entries each).

    :param motor_on: False: no motor torque (unpowered wheel).
    :param friction_scale: factor k on the bearing friction τ_f (1: nominal, compensated).
    :param stuck_remaining_s: seized bearing: time left to bring the wheel to rest [s]
        (the wheel's momentum goes into the body); NaN: not stuck.
    """

    motor_on: tuple[bool, bool, bool, bool] = (True, True, True, True)
    friction_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    stuck_remaining_s: tuple[float, float, float, float] = (math.nan,) * 4

    @property
    def nominal(self) -> bool:
        return (all(self.motor_on) and all(k == 1.0 for k in self.friction_scale)
                and all(math.isnan(r) for r in self.stuck_remaining_s))


NOMINAL_BEARINGS = WheelBearings()


def bearing_torques_Nm(h_Nms: FloatArray, motor_Nm: FloatArray, bearings: WheelBearings,
                       I_RW_kgm2: float, dt_s: float) -> FloatArray:
    """Net wheel torques ḣ [N m] over ``dt_s``: motor torques (already saturated, (45)-(46))
    with the bearing faults of ``bearings``.

    A seized wheel goes to rest linearly: ḣ = −h / max(remaining, dt) (no motor). Friction
    never reverses the wheel within a step (|ḣ_f| <= |h| / dt).
    """
    out = np.array(motor_Nm, dtype=float)
    for i in range(4):
        h = float(h_Nms[i])
        rem = bearings.stuck_remaining_s[i]
        if not math.isnan(rem):
            out[i] = -h / max(rem, dt_s)
            continue
        if not bearings.motor_on[i]:
            out[i] = 0.0
        k = bearings.friction_scale[i] - (1.0 if bearings.motor_on[i] else 0.0)
        if k != 0.0 and h != 0.0:
            w = h / I_RW_kgm2
            tf = k * (BEARING_COULOMB_Nm + BEARING_VISCOUS_Nms * abs(w))
            tf = min(tf, abs(h) / dt_s) if k > 0 else tf
            out[i] -= math.copysign(tf, h)
    return out


@dataclass
class _Interp:
    """Two samples of a time-interpolated quantity (times in ns)."""

    t_a: int = -1
    t_b: int = -1
    a: FloatArray = field(default_factory=lambda: np.zeros(rb.N_E))
    b: FloatArray = field(default_factory=lambda: np.zeros(rb.N_E))

    def frac(self, t_ns: float) -> float:
        """Fraction of the interval at ``t_ns``."""
        return (t_ns - self.t_a) / (self.t_b - self.t_a)


class TruthModel:
    """Truth simulator: state, :meth:`step` and :meth:`output`.

    Args:
        params: spacecraft parameters.
        env: environment (``evaluate`` and ``gravity_only``, see
            :class:`~sim_server.dynamics.interfaces.EnvironmentModel`).
        aero: aerodynamic model (``force_torque``); default the flat-plate placeholder.
        x0: initial 17-element state (see :mod:`sim_server.dynamics.rigid_body`).
        t0_ns: initial simulation time [ns since the run epoch].
        config: update rates of the environment scheme.
    """

    def __init__(
        self,
        params: SpacecraftParams,
        env: EnvironmentModel,
        aero: AeroModel | None = None,
        x0: FloatArray | None = None,
        t0_ns: int = 0,
        config: TruthConfig | None = None,
    ) -> None:
        self.params = params
        self.env = env
        self.aero: AeroModel = aero if aero is not None else FlatPlateAero(params.Cd_flat)
        self.config = config if config is not None else TruthConfig()
        env_cfg = getattr(env, "config", None)
        env_corot = getattr(env_cfg, "corotating", None)
        if env_corot is not None and bool(env_corot) != self.config.corotating:
            raise ValueError(
                f"corotating: TruthConfig.corotating={self.config.corotating} but the "
                f"environment was built with corotating={env_corot}; they must agree")
        self._p = rb.pack_params(params)
        self._u = np.zeros(rb.N_U)
        self._u[rb.U_COROT] = 1.0 if self.config.corotating else 0.0
        self._x = rb.check_state(x0).copy() if x0 is not None else None
        if not isinstance(t0_ns, int):
            raise TypeError(f"t0_ns: expected an int of nanoseconds, got {type(t0_ns).__name__}")
        self._t_ns = t0_ns
        self._grav = _Interp(a=np.zeros(3), b=np.zeros(3))
        self._envi = _Interp()
        self._n_m3 = np.zeros(8)
        self._species_mass_kg = np.ones(8)
        self._aero_next_ns = -1
        self._last_sample: Any = None
        self._commands: ActuatorCommands | None = None
        self._mode = np.zeros(4)
        self._torque_cmd = np.zeros(4)
        self._speed_cmd = np.zeros(4)
        self._voltage_V = params.voltage_nominal_V
        self._thruster_on = False
        self._thrust_state_dirty = True
        self._u_e_mps = 0.0
        self._n_next = np.zeros(8)
        self._Es = np.zeros((3, rb.N_E))  # environment samples: previous, start, end
        self._quad = False
        self._grav_ns = round(self.config.gravity_dt_s * 1e9)
        self._env_ns = round(self.config.env_dt_s * 1e9)
        self._aero_ns = round(self.config.aero_dt_s * 1e9)
        self._density_k = 1.0
        self._dcog_B_m = np.zeros(3)
        self._cog_sign = 1.0 if params.printed_eq55_sign else -1.0
        self.bearings = NOMINAL_BEARINGS
        self.set_commands(ActuatorCommands())

    # ------------------------------------------------------------------ state
    @property
    def t_ns(self) -> int:
        """Simulation time [ns since the run epoch]."""
        return self._t_ns

    @property
    def state(self) -> FloatArray:
        """Copy of the 17-element state."""
        if self._x is None:
            raise RuntimeError("TruthModel: no state set (pass x0 or call set_state)")
        return self._x.copy()

    def set_state(self, x: FloatArray, t_ns: int | None = None) -> None:
        """Replace the state (and optionally the time); the held environment is refreshed."""
        self._x = rb.check_state(x).copy()
        if t_ns is not None:
            self._t_ns = int(t_ns)
        self._grav.t_b = self._envi.t_b = -1
        self._aero_next_ns = -1

    # ------------------------------------------------------------------ fault inputs
    @property
    def density_factor(self) -> float:
        """Factor on every species density (``density_scale`` fault; 1 nominal)."""
        return self._density_k

    def set_density_factor(self, k: float) -> None:
        """Every density (ρ and the species densities) times ``k`` from now on (> 0).

        The cached environment samples are rescaled at once, so the factor acts from the
        next step, however the samples are spaced; the held aero and thrust terms are
        refreshed.
        """
        k = float(k)
        if not (math.isfinite(k) and k > 0.0):
            raise ValueError(f"density factor: must be finite and > 0, got {k!r}")
        if k == self._density_k:
            return
        r = k / self._density_k
        self._density_k = k
        self._Es[:, rb.E_RHO] *= r
        self._envi.a[rb.E_RHO] *= r
        self._envi.b[rb.E_RHO] *= r
        self._n_m3 = self._n_m3 * r
        self._n_next = self._n_next * r
        self._u[rb.U_RHO] *= r
        self._aero_next_ns = -1
        self._thrust_state_dirty = True

    @property
    def cog_shift_B_m(self) -> FloatArray:
        """Shift of the centre of gravity added to ``params.dr_cog_B_m`` [m, body]."""
        return self._dcog_B_m.copy()

    def set_cog_shift(self, dr_B_m: Sequence[float] | FloatArray) -> None:
        """Move the centre of gravity by ``dr_B_m`` [m, body] from ``params.dr_cog_B_m``
        (``cog_shift`` fault): aerodynamic torque (39) and thrust lever (55) follow."""
        d = np.asarray(dr_B_m, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)):
            raise ValueError(f"cog shift: expected 3 finite numbers, got {dr_B_m!r}")
        if np.array_equal(d, self._dcog_B_m):
            return
        self._dcog_B_m = d.copy()
        self._p[rb.P_DRCOG : rb.P_DRCOG + 3] = self._cog_sign * (
            np.asarray(self.params.dr_cog_B_m) + d)
        self._aero_next_ns = -1

    def set_wheel_bearings(self, bearings: WheelBearings) -> None:
        """Wheel bearing faults for the next steps (see :class:`WheelBearings`)."""
        self.bearings = bearings

    @property
    def last_env_sample(self) -> Any:
        """The most recent environment sample (e.g. for the temperature ``T_K``), or None."""
        return self._last_sample

    # ------------------------------------------------------------------ commands
    def set_commands(self, commands: ActuatorCommands) -> None:
        """Latch actuator commands (also done by :meth:`step`)."""
        if commands is self._commands:
            return
        P = self.params
        if commands.body_torque_B_Nm is not None:
            self._mode[:] = MODE_TORQUE
            self._torque_cmd[:] = wheel_rates_from_body_torque(
                np.asarray(commands.body_torque_B_Nm), P.C_RW_array)
        else:
            self._mode[:] = commands.wheel_mode
            self._torque_cmd[:] = commands.wheel_torque_Nm
        self._speed_cmd[:] = np.asarray(commands.wheel_speed_rpm) / _RPM
        self._u[rb.U_DIPOLE : rb.U_DIPOLE + 3] = np.clip(
            commands.dipole_B_Am2, -P.dipole_max_Am2, P.dipole_max_Am2)  # section 5
        v = min(max(commands.thruster_voltage_V, P.voltage_min_V), P.voltage_max_V)
        if v != self._voltage_V or commands.thruster_enable != self._thruster_on:
            self._voltage_V = v
            self._thruster_on = bool(commands.thruster_enable)
            self._thrust_state_dirty = True
        self._commands = commands

    # ------------------------------------------------------------------ environment
    def _predict(self, h_s: float) -> tuple[FloatArray, FloatArray]:
        """State ``h_s`` ahead by a second-order Taylor step in the central + J2 field."""
        x = self._x
        assert x is not None
        a = rb.accel_central_j2(x[0:3], self._p[rb.P_MU], self._p[rb.P_J2], self._p[rb.P_RE])
        return x[0:3] + x[3:6] * h_s + 0.5 * a * h_s * h_s, x[3:6] + a * h_s

    def _residual(self, t_ns: int, r_ECI_m: FloatArray) -> FloatArray:
        """Full gravity minus central and J2 [m/s²]."""
        a = np.asarray(self.env.gravity_only(t_ns, r_ECI_m), dtype=float)
        return np.asarray(a - rb.accel_central_j2(
            r_ECI_m, self._p[rb.P_MU], self._p[rb.P_J2], self._p[rb.P_RE]))

    def _advance_gravity(self) -> None:
        g, t, x = self._grav, self._t_ns, self._x
        assert x is not None
        if t == g.t_b:
            g.a = g.b
        else:  # first sample, or the step jumped over the sample time: evaluate here
            g.a = self._residual(t, x[0:3])
        g.t_a = t
        g.t_b = t + self._grav_ns
        r_b, _ = self._predict(self._grav_ns * 1e-9)
        g.b = self._residual(g.t_b, r_b)

    def _env_vector(self, s: EnvSampleLike) -> FloatArray:
        E = np.empty(rb.N_E)
        n = np.nan_to_num(np.asarray(s.n_m3, dtype=float), nan=0.0)
        m = np.asarray(s.species_mass_kg, dtype=float)
        E[rb.E_B : rb.E_B + 3] = s.B_ECI_T
        E[rb.E_RHO] = float(n @ m) * self._density_k  # Σ n_s m_s (38), (51); fault factor
        E[rb.E_WIND : rb.E_WIND + 3] = s.wind_ECI_mps
        E[rb.E_SUN : rb.E_SUN + 3] = s.r_sun_ECI_m
        E[rb.E_ECL] = min(max(float(s.eclipse_factor), 0.0), 1.0)
        return E

    def _advance_env(self) -> None:
        e, t, x = self._envi, self._t_ns, self._x
        assert x is not None
        if t == e.t_b:
            self._Es[0] = e.a
            e.a = e.b
            n_a = self._n_next
            self._quad = self.config.quadratic_env
        else:
            s = self.env.evaluate(t, x[0:3], x[3:6])
            e.a = self._env_vector(s)
            n_a = np.nan_to_num(np.asarray(s.n_m3, dtype=float), nan=0.0) * self._density_k
            self._quad = False
        e.t_a = t
        e.t_b = t + self._env_ns
        r_b, v_b = self._predict(self._env_ns * 1e-9)
        s = self.env.evaluate(e.t_b, r_b, v_b)
        self._last_sample = s
        e.b = self._env_vector(s)
        self._Es[1] = e.a
        self._Es[2] = e.b
        self._n_next = np.nan_to_num(np.asarray(s.n_m3, dtype=float), nan=0.0) * self._density_k
        # composition for the exhaust velocity (53): mean over the interval
        self._n_m3 = 0.5 * (n_a + self._n_next)
        self._species_mass_kg = np.asarray(s.species_mass_kg, dtype=float)
        self._thrust_state_dirty = True

    def _update_thrust_coef(self) -> None:
        P = self.params
        self._u_e_mps = 0.0
        if self._thruster_on:
            n_thr, m_thr = abep.thruster_composition(
                self._n_m3, self._species_mass_kg, P.dissociation)
            # (53)
            self._u_e_mps = abep.exhaust_velocity_mps(n_thr, m_thr, self._voltage_V, P.gamma)
        self._u[rb.U_THRCOEF] = P.eta_c * P.A_itk_m2 * self._u_e_mps  # (51)-(54)
        self._thrust_state_dirty = False

    def _update_aero(self) -> None:
        assert self._x is not None
        u_B = rb.relative_velocity_B(self._x, self._u, self._p)
        F, tau = self.aero.force_torque(u_B, float(self._u[rb.U_RHO]),
                                        np.asarray(self.params.dr_cog_B_m) + self._dcog_B_m)
        self._u[rb.U_FAERO : rb.U_FAERO + 3] = F
        self._u[rb.U_TAUAERO : rb.U_TAUAERO + 3] = tau
        self._aero_next_ns = self._t_ns + self._aero_ns

    def _refresh(self, t_eval_ns: float) -> tuple[float, float]:
        """Advance the samples if due; set the inputs at ``t_eval_ns``; return fractions."""
        t = self._t_ns
        if t >= self._envi.t_b:
            self._advance_env()
        if t >= self._grav.t_b and not self.config.gravity_every_stage:
            self._advance_gravity()
        if self._thrust_state_dirty:
            self._update_thrust_coef()
        g, e = self._grav, self._envi
        fg = g.frac(t_eval_ns) if g.t_b > g.t_a else 0.0
        fe = e.frac(t_eval_ns)
        if t >= self._aero_next_ns:
            # aero from the inputs at t itself, so that output() and step() at the same
            # instant give the same result (the run does not depend on who asks first)
            fg_t = g.frac(t) if g.t_b > g.t_a else 0.0
            rb.interp_inputs_core(self._u, fg_t, g.a, g.b, e.frac(t), self._Es, self._quad)
            self._update_aero()
        return fg, fe

    # ------------------------------------------------------------------ step
    def step(self, dt_s: float, commands: ActuatorCommands | None = None) -> None:
        """Advance by ``dt_s`` [s] under zero-order-held ``commands`` (None: keep last)."""
        if self._x is None:
            raise RuntimeError("TruthModel: no state set (pass x0 or call set_state)")
        if not dt_s > 0.0:
            raise ValueError(f"dt_s: must be > 0, got {dt_s!r}")
        if commands is not None:
            self.set_commands(commands)
        dt_ns = round(dt_s * 1e9)
        fg, fe = self._refresh(self._t_ns + 0.5 * dt_ns)
        g = self._grav
        if self.config.gravity_every_stage:
            rb.interp_inputs_core(self._u, 0.0, g.a, g.b, fe, self._Es, self._quad)
            P = self.params
            self._u[rb.U_HDOT : rb.U_HDOT + 4] = wheel_motor_torques_core(
                self._x[13:17], self._mode, self._torque_cmd, self._speed_cmd, dt_s,
                P.wheel_torque_max_Nm, self._p[rb.P_HMAX], P.I_RW_kgm2,
                P.wheel_speed_loop_time_s)
            self._x = self._step_full_gravity(dt_s)
        elif not self.bearings.nominal:
            # the steps of truth_step_core, with the bearing torques between them
            P = self.params
            rb.interp_inputs_core(self._u, fg, g.a, g.b, fe, self._Es, self._quad)
            motor = wheel_motor_torques_core(
                self._x[13:17], self._mode, self._torque_cmd, self._speed_cmd, dt_s,
                P.wheel_torque_max_Nm, self._p[rb.P_HMAX], P.I_RW_kgm2,
                P.wheel_speed_loop_time_s)
            self._u[rb.U_HDOT : rb.U_HDOT + 4] = bearing_torques_Nm(
                self._x[13:17], motor, self.bearings, P.I_RW_kgm2, dt_s)
            self._x = rb.rk4_step_core(self._x, self._u, self._p, dt_s)
        else:
            self._x = rb.truth_step_core(self._x, self._u, self._p, self._mode,
                                         self._torque_cmd, self._speed_cmd, dt_s, fg, g.a,
                                         g.b, fe, self._Es, self._quad)
        self._t_ns += dt_ns

    def advance(self, duration_s: float, dt_s: float,
                commands: ActuatorCommands | None = None) -> None:
        """``round(duration_s/dt_s)`` ticks of :meth:`step` under constant ``commands``.

        The same result as calling :meth:`step` in a loop (same scheme, same samples),
        but the ticks between two sample times run in one numba call: for campaigns
        where nothing changes the commands between ticks.
        """
        if self._x is None:
            raise RuntimeError("TruthModel: no state set (pass x0 or call set_state)")
        if not (dt_s > 0.0 and duration_s >= 0.0):
            raise ValueError(f"dt_s/duration_s: need dt_s > 0 and duration_s >= 0, got "
                             f"{dt_s!r}, {duration_s!r}")
        if commands is not None:
            self.set_commands(commands)
        n_left = round(duration_s / dt_s)
        if self.config.gravity_every_stage or not self.bearings.nominal:
            for _ in range(n_left):
                self.step(dt_s)
            return
        dt_ns = round(dt_s * 1e9)
        while n_left > 0:
            t0 = self._t_ns
            fg0, fe0 = self._refresh(t0 + 0.5 * dt_ns)
            g, e = self._grav, self._envi
            # ticks until the next sample or aero update is due (at least one)
            nxt = min(g.t_b, e.t_b, self._aero_next_ns if self._aero_ns > 0 else t0 + dt_ns)
            n = max(1, min(n_left, -(-(nxt - t0) // dt_ns)))
            dfg = dt_ns / (g.t_b - g.t_a)
            dfe = dt_ns / (e.t_b - e.t_a)
            self._x = rb.truth_multi_step_core(
                self._x, self._u, self._p, self._mode, self._torque_cmd, self._speed_cmd,
                dt_s, n, fg0, dfg, g.a, g.b, fe0, dfe, self._Es, self._quad)
            self._t_ns = t0 + n * dt_ns
            n_left -= n

    def _step_full_gravity(self, dt_s: float) -> FloatArray:
        """Reference RK4 step with the full field from ``env.gravity_only`` at each stage."""
        u = self._u.copy()
        p = self._p
        t0 = self._t_ns

        def f(t_s: float, x: FloatArray) -> FloatArray:
            r = x[0:3]
            a = np.asarray(self.env.gravity_only(t0 + round(t_s * 1e9), r))
            u[rb.U_ARES : rb.U_ARES + 3] = a - rb.accel_central_j2(
                r, p[rb.P_MU], p[rb.P_J2], p[rb.P_RE])
            return np.asarray(rb.derivatives_core(x, u, p))

        def post(x: FloatArray) -> FloatArray:
            rb.normalize_quat_inplace(x)
            return x

        assert self._x is not None
        return rk4_step(f, 0.0, self._x, dt_s, post)

    # ------------------------------------------------------------------ output
    def output(self) -> TruthOutput:
        """Snapshot at the current time (environment interpolated to it)."""
        if self._x is None:
            raise RuntimeError("TruthModel: no state set (pass x0 or call set_state)")
        fg, fe = self._refresh(self._t_ns)
        x, p, P = self._x, self._p, self.params
        u = self._u.copy()
        g = self._grav
        rb.interp_inputs_core(u, fg, g.a, g.b, fe, self._Es, self._quad)
        wc, wa, wb = rb.env_weights(fe, self._quad)
        E = wc * self._Es[0] + wa * self._Es[1] + wb * self._Es[2]
        tq = rb.torques_B(x, u, p)
        C = rb.dcm_from_quat(x[6:10])
        T_B = rb.thrust_B(x, u, p)
        u_B = rb.relative_velocity_B(x, u, p)
        mdot_thr = float(T_B[0] / self._u_e_mps) if self._u_e_mps > 0.0 else 0.0
        r_sun = E[rb.E_SUN : rb.E_SUN + 3]
        # eclipse factor linear in time (a quadratic through a shadow edge would overshoot)
        ecl = float((1.0 - fe) * self._Es[1, rb.E_ECL] + fe * self._Es[2, rb.E_ECL])
        ecl = min(max(ecl, 0.0), 1.0)
        return TruthOutput(
            t_ns=self._t_ns,
            r_ECI_m=x[0:3].copy(),
            v_ECI_mps=x[3:6].copy(),
            q_ECI2B=x[6:10].copy(),
            omega_BN_B_radps=x[10:13].copy(),
            wheel_speed_rpm=x[13:17] / P.I_RW_kgm2 * _RPM,
            wheel_torque_Nm=u[rb.U_HDOT : rb.U_HDOT + 4].copy(),
            dipole_B_Am2=u[rb.U_DIPOLE : rb.U_DIPOLE + 3].copy(),
            B_ECI_T=u[rb.U_B : rb.U_B + 3].copy(),
            B_B_T=C @ u[rb.U_B : rb.U_B + 3],
            r_sun_ECI_m=r_sun,
            eclipse_factor=ecl,
            P_SA_W=solar_array_power_W(x[6:10], x[0:3], r_sun, ecl, P),
            thrust_B_N=T_B,
            abep_power_W=mdot_thr * self._u_e_mps**2 / (2.0 * P.eta_T),  # (56)
            mdot_thr_kgps=mdot_thr,
            thruster_voltage_V=self._voltage_V,
            thruster_on=self._thruster_on,
            drag_B_N=u[rb.U_FAERO : rb.U_FAERO + 3].copy(),
            tau_aero_B_Nm=tq[1].copy(),
            tau_gg_B_Nm=tq[0].copy(),
            tau_mt_B_Nm=tq[3].copy(),
            tau_thrust_B_Nm=tq[2].copy(),
            rho_kgm3=float(u[rb.U_RHO]),
            u_rel_B_mps=u_B,
            H_ECI_Nms=rb.angular_momentum_ECI(x, P),
        )


def make_orbit_accel(env: EnvironmentModel, t0_ns: int = 0) -> Any:
    """Gravity-only acceleration ``accel(t_s, r, v)`` for
    :func:`sim_server.dynamics.integrators.propagate_orbit` (t_s from ``t0_ns``)."""

    def accel(t_s: float, r_ECI_m: FloatArray, v_ECI_mps: FloatArray) -> FloatArray:
        del v_ECI_mps
        return np.asarray(env.gravity_only(t0_ns + round(t_s * 1e9), r_ECI_m))

    return accel


def build_truth_model(
    params: SpacecraftParams,
    epoch_utc: datetime,
    x0: FloatArray,
    duration_s: float = 0.0,
    config: TruthConfig | None = None,
    use_aero_table: bool = True,
    layout: str | None = None,
    **env_settings: Any,
) -> TruthModel:
    """Truth model on the real environment (:mod:`sim_server.environment`) and aero table.

    Args:
        params: spacecraft parameters.
        epoch_utc: run epoch (UTC).
        x0: initial 17-element state.
        duration_s: planned run length [s] (the environment checks its data coverage).
        config: update scheme (its ``corotating`` is passed to the environment).
        use_aero_table: True: ``sim_server.aero.AeroTable.load()``; False: flat plate.
        layout: named wing layout (``sim_server.aero.layouts``; None: the default).
        **env_settings: further :class:`sim_server.environment.EnvironmentConfig` fields
            (``gravity_kind``, ``gravity_degree``, ``sun_model``, ...).
    """
    from sim_server.aero.layouts import DEFAULT_LAYOUT
    from sim_server.environment import Environment, EnvironmentConfig

    cfg = config if config is not None else TruthConfig()
    env = Environment(EnvironmentConfig(epoch_utc=epoch_utc, duration_s=duration_s,
                                        corotating=cfg.corotating, **env_settings))
    aero: AeroModel
    if use_aero_table:
        from sim_server.aero import AeroTable

        aero = AeroTable.load(layout=layout or DEFAULT_LAYOUT)
    else:
        aero = FlatPlateAero(params.Cd_flat, layout=layout or DEFAULT_LAYOUT)
    return TruthModel(params, env, aero, x0=x0, config=cfg)
