"""Speed of the truth dynamics, side by side with Basilisk (not a test).

Prints
  (a) the cost of one environment evaluation, one gravity evaluation and one attitude step;
  (b) simulated seconds per wall second at a 0.1 s attitude step with the full environment
      (target 5,000x real time on one core), for the default and a faster update scheme;
  (c) orbit-only propagation over 30 days at 120x120 (target under 60 s);
  (d) Basilisk (bsk) with the same set-up (EGM2008 120x120 spherical harmonics, rigid
      body, gravity gradient, RK4 at 0.1 s, same duration) and the ratio ours/Basilisk;
  (e) with --profile, the cProfile top entries of (b);
  (f) with --accuracy, the position error of the hold scheme against the full field at
      every RK4 stage over one orbit.

Usage:  .venv/bin/python benchmarks/bench_dynamics.py [--hours 1] [--repeat 3] [--days 30]
        [--quick]
        [--no-basilisk] [--profile] [--accuracy]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim_server.dynamics import rigid_body as rb  # noqa: E402
from sim_server.dynamics.integrators import propagate_orbit  # noqa: E402
from sim_server.params import SpacecraftParams  # noqa: E402
from sim_server.truth import (  # noqa: E402
    ActuatorCommands,
    TruthConfig,
    TruthModel,
    make_orbit_accel,
)
from vleo_hil.gnc.quat import conjugate as quat_conj  # noqa: E402
from vleo_hil.gnc.quat import multiply as quat_mul  # noqa: E402

EPOCH = datetime(2012, 4, 18, tzinfo=UTC)
MU = 3.986004415e14


# --------------------------------------------------------------------------- environment
@dataclass
class _GravSample:
    a_grav_ECI_mps2: np.ndarray
    rho_kgm3: float
    n_m3: np.ndarray
    species_mass_kg: np.ndarray
    wind_ECI_mps: np.ndarray
    v_rel_ECI_mps: np.ndarray
    B_ECI_T: np.ndarray
    r_sun_ECI_m: np.ndarray
    eclipse_factor: float


class _GravityOnlyEnv:
    """Fallback until sim_server.environment.Environment lands: 120x120 gravity only."""

    def __init__(self) -> None:
        from sim_server.environment.gravity import GravityModel
        from vleo_hil.gnc.frames import TimeScales

        self.grav = GravityModel.from_settings("egm2008", 120, 120)
        self.ts = TimeScales(EPOCH)

    def gravity_only(self, t_ns: int, r: np.ndarray) -> np.ndarray:
        return self.grav.acceleration_ECI(r, self.ts.C_ECI2ECEF(t_ns))

    def evaluate(self, t_ns: int, r: np.ndarray, v: np.ndarray) -> _GravSample:
        return _GravSample(self.gravity_only(t_ns, r), 0.0, np.zeros(8), np.ones(8) * 1e-26,
                           np.zeros(3), v.copy(), np.zeros(3), np.array([0, -1.5e11, 0.0]), 1.0)


def build_env(duration_s: float = 31 * 86400.0) -> tuple[Any, str]:
    """The full environment if available, else the gravity-only fallback."""
    try:
        from sim_server.environment import Environment, EnvironmentConfig

        cfg = EnvironmentConfig(epoch_utc=EPOCH, duration_s=duration_s, gravity_kind="egm2008",
                                gravity_degree=120, gravity_order=120, sun_model="de421",
                                atmosphere=True, corotating=True, msis_update_interval_s=0.0)
        return Environment(cfg), ("full (EGM2008 120x120 + NRLMSISE-00 at every call + "
                                  "IGRF-14 + DE421 interpolated 60 s)")
    except ImportError as exc:
        return _GravityOnlyEnv(), f"FALLBACK gravity 120x120 only ({exc})"


def build_aero() -> tuple[Any, str]:
    try:
        from sim_server.aero import AeroTable

        return AeroTable.load(), "sim_server.aero.AeroTable"
    except (ImportError, AttributeError) as exc:
        from sim_server.dynamics.flat_plate import FlatPlateAero

        return FlatPlateAero(), f"flat-plate placeholder ({exc})"


def initial_state() -> np.ndarray:
    """docs/model.md section 9: a = 6621 km, e = 0, i = 96.5 deg, RAAN 296.4 deg, ν = 0; VNB."""
    a, inc, raan = 6621.0e3, math.radians(96.5), math.radians(296.4)
    n_node = np.array([math.cos(raan), math.sin(raan), 0.0])
    h_hat = np.array([math.sin(raan) * math.sin(inc), -math.cos(raan) * math.sin(inc),
                      math.cos(inc)])
    r = a * n_node
    v = math.sqrt(MU / a) * np.cross(h_hat, n_node)
    try:
        from vleo_hil.gnc.orbit import q_ECI2VNB

        q = q_ECI2VNB(r, v)
    except ImportError:
        q = np.array([1.0, 0, 0, 0])
    return rb.make_state(r, v, q, np.zeros(3))


# --------------------------------------------------------------------------- measurements
SCHEMES = {
    "default (gravity 1 s, env 10 s, aero 1 s)": TruthConfig(),
    "env 1 s  (gravity 1 s, env 1 s, aero 1 s)": TruthConfig(env_dt_s=1.0),
    "env 5 s  (gravity 1 s, env 5 s, aero 1 s)": TruthConfig(env_dt_s=5.0),
    "aero every step (gravity 1 s, env 10 s, aero 0.1 s)": TruthConfig(aero_dt_s=0.0),
    "gravity 2 s (gravity 2 s, env 10 s, aero 1 s)": TruthConfig(gravity_dt_s=2.0),
}


def time_per_call(fn: Any, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def run_truth(env: Any, aero: Any, config: TruthConfig, sim_s: float, dt: float = 0.1
              ) -> tuple[float, TruthModel]:
    tm = TruthModel(SpacecraftParams(), env, aero, x0=initial_state(), config=config)
    cmd = ActuatorCommands(wheel_mode=(1, 1, 1, 1), wheel_torque_Nm=(1e-5, -1e-5, 0, 0),
                           dipole_B_Am2=(0.01, 0, 0), thruster_enable=True)
    tm.step(dt, cmd)
    n = round(sim_s / dt)
    t0 = time.perf_counter()
    for _ in range(n):
        tm.step(dt, cmd)
    return time.perf_counter() - t0, tm


def run_truth_controlled(env: Any, aero: Any, config: TruthConfig, sim_s: float,
                         dt: float = 0.1) -> TruthModel:
    """Like :func:`run_truth` but holding VNB with a PD law at 1 Hz (body-torque command),
    so that runs of different schemes stay comparable (a free body tumbles chaotically)."""
    from vleo_hil.gnc.orbit import attitude_error, omega_VN_ECI

    x0 = initial_state()
    x0[10:13] = rb.dcm_from_quat(x0[6:10]) @ omega_VN_ECI(x0[0:3], x0[3:6])
    tm = TruthModel(SpacecraftParams(), env, aero, x0=x0, config=config)
    kp, kd = 4e-3, 0.05  # N m, N m s: about 0.1 rad/s bandwidth, damping 0.7 on 0.45 kg m²
    for k in range(round(sim_s / dt)):
        if k % round(1.0 / dt) == 0:
            x = tm.state
            q_err, w_err = attitude_error(x[6:10], x[10:13], x[0:3], x[3:6])
            tau = -kp * q_err[1:] - kd * w_err
            cmd = ActuatorCommands(body_torque_B_Nm=tuple(tau), thruster_enable=True)
        tm.step(dt, cmd)
    return tm


def basilisk_run(sim_s: float, dt: float = 0.1, degree: int = 120) -> float | None:
    """Wall time of Basilisk: spacecraft + EGM2008 SH gravity + gravity gradient, RK4 at dt."""
    try:
        from Basilisk.simulation import GravityGradientEffector, spacecraft
        from Basilisk.utilities import SimulationBaseClass, macros, simIncludeGravBody
    except ImportError as exc:
        print(f"  Basilisk not available: {exc}")
        return None
    from sim_server.environment.gravity import load_gfc

    gfc = load_gfc(max_degree=degree)
    with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as fh:
        fh.write(f"{gfc.R_m},{gfc.GM_m3ps2},0.0,{degree},{degree},1,0,0\n")
        for n in range(degree + 1):
            for m in range(n + 1):
                fh.write(f"{n},{m},{gfc.C[n, m]:.15e},{gfc.S[n, m]:.15e},0,0\n")
        path = fh.name
    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(dt)))
    sc = spacecraft.Spacecraft()
    sc.ModelTag = "sc"
    sc.hub.mHub = 14.0
    sc.hub.IHubPntBc_B = [[0.466, 0, 0], [0, 0.432, 0], [0, 0, 0.139]]
    x0 = initial_state()
    sc.hub.r_CN_NInit = x0[0:3].tolist()
    sc.hub.v_CN_NInit = x0[3:6].tolist()
    sc.hub.omega_BN_BInit = [[0.001], [0.0], [0.0]]
    sim.AddModelToTask("task", sc)
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth()
    earth.isCentralBody = True
    earth.useSphericalHarmonicsGravityModel(path, degree)
    grav.addBodiesTo(sc)
    gg = GravityGradientEffector.GravityGradientEffector()
    gg.ModelTag = "gg"
    gg.addPlanetName(earth.planetName)
    sc.addDynamicEffector(gg)
    sim.AddModelToTask("task", gg)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(dt))
    sim.ExecuteSimulation()
    t0 = time.perf_counter()
    sim.ConfigureStopTime(macros.sec2nano(dt + sim_s))
    sim.ExecuteSimulation()
    wall = time.perf_counter() - t0
    Path(path).unlink(missing_ok=True)
    return wall


def accuracy(env: Any, aero: Any) -> None:
    """(f): error of each scheme against the reference over one orbit."""
    # 1000 s: the PD law holds VNB until the aero pitch torque (about 3e-5 N m with the
    # panel-method table) saturates the wheels after about 20 min (no desaturation here);
    # past that the runs tumble and differ chaotically.
    T = 1000.0
    print("\n(f) scheme error vs the reference (full gravity at every RK4 stage, env every"
          f" 1 s, aero every step), {T:.0f} s, VNB held by a PD law")
    ref = run_truth_controlled(
        env, aero, TruthConfig(gravity_every_stage=True, env_dt_s=1.0, aero_dt_s=0.0), T)
    o_ref = ref.output()
    for name, cfg in SCHEMES.items():
        tm = run_truth_controlled(env, aero, cfg, T)
        o = tm.output()
        dq = 2.0 * math.degrees(math.asin(min(1.0, float(np.linalg.norm(
            (quat_mul(quat_conj(o_ref.q_ECI2B), o.q_ECI2B))[1:])))))
        print(f"  {name:52s} |dr| {np.linalg.norm(o.r_ECI_m - o_ref.r_ECI_m):.2e} m, "
              f"|dv| {np.linalg.norm(o.v_ECI_mps - o_ref.v_ECI_mps):.2e} m/s, "
              f"att {dq:.1e} deg, |dB| {np.linalg.norm(o.B_ECI_T - o_ref.B_ECI_T):.1e} T, "
              f"drho {o.rho_kgm3 / o_ref.rho_kgm3 - 1:+.1e}, "
              f"dH {np.linalg.norm(o.H_ECI_Nms - o_ref.H_ECI_Nms):.1e} N m s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours for (b)/(d)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs per case in (b)/(d); the fastest counts (the machine is shared)")
    ap.add_argument("--days", type=float, default=30.0, help="simulated days for (c)")
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument("--no-basilisk", action="store_true")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--accuracy", action="store_true")
    ap.add_argument("--accuracy-only", action="store_true", help="only (f)")
    args = ap.parse_args()
    if args.quick:
        args.hours, args.days = 0.1, 1.0
    sim_s = args.hours * 3600.0

    env, env_name = build_env()
    aero, aero_name = build_aero()
    print(f"environment: {env_name}\naero: {aero_name}")
    if args.accuracy_only:
        accuracy(env, aero)
        return
    x0 = initial_state()

    # (a) costs
    print("\n(a) cost per call")
    t_env = time_per_call(lambda: env.evaluate(0, x0[0:3], x0[3:6]), 200)
    t_grav = time_per_call(lambda: env.gravity_only(0, x0[0:3]), 2000)
    u = np.zeros(rb.N_U)
    p = rb.pack_params(SpacecraftParams())
    t_core = time_per_call(lambda: rb.rk4_step_core(x0, u, p, 0.1), 20000)
    u_B = x0[3:6]
    t_aero = time_per_call(lambda: aero.force_torque(u_B, 1e-10, np.zeros(3)), 2000)
    print(f"  env.evaluate (full environment)   {t_env * 1e6:9.1f} us")
    print(f"  env.gravity_only (120x120 + rot)  {t_grav * 1e6:9.1f} us")
    print(f"  aero.force_torque                 {t_aero * 1e6:9.1f} us")
    print(f"  RK4 attitude step, numba core     {t_core * 1e6:9.2f} us")
    bare = TruthConfig(gravity_dt_s=60.0, env_dt_s=60.0, aero_dt_s=60.0)
    w, _ = run_truth(env, aero, bare, 600.0)
    print(f"  TruthModel.step, updates each 60 s {w / 6000 * 1e6:8.2f} us")

    # (b) throughput
    print(f"\n(b) 0.1 s attitude step, full environment, {args.hours:g} h simulated, "
          f"best of {args.repeat}")
    ours = {}
    for name, cfg in SCHEMES.items():
        wall = min(run_truth(env, aero, cfg, sim_s)[0] for _ in range(args.repeat))
        ours[name] = sim_s / wall
        step_us = wall / round(sim_s / 0.1) * 1e6
        print(f"  {name:52s} {sim_s / wall:9.0f}x real time  ({step_us:6.1f} us/step)")
    tm = TruthModel(SpacecraftParams(), env, aero, x0=initial_state(), config=TruthConfig())
    cmd = ActuatorCommands(wheel_mode=(1, 1, 1, 1), wheel_torque_Nm=(1e-5, -1e-5, 0, 0),
                           dipole_B_Am2=(0.01, 0, 0), thruster_enable=True)
    tm.advance(1.0, 0.1, cmd)
    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        for _ in range(round(sim_s)):  # commands change every second, like the 1 Hz FSW
            tm.advance(1.0, 0.1, cmd)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    ours["advance() 1 s at a time, default scheme"] = sim_s / wall
    print(f"  {'advance() 1 s at a time, default scheme':52s} {sim_s / wall:9.0f}x real time")
    ref_s = min(60.0, sim_s)
    wall, _ = run_truth(env, aero, TruthConfig(gravity_every_stage=True), ref_s)
    print(f"  {'reference: full gravity at every RK4 stage':52s} {ref_s / wall:9.0f}x real time")
    print("  target: 5000x")

    # (c) orbit-only
    print(f"\n(c) orbit-only propagation, EGM2008 120x120, {args.days:g} days (DOP853)")
    accel = make_orbit_accel(env)
    t_end = args.days * 86400.0
    t0 = time.perf_counter()
    r, _v, stats = propagate_orbit(accel, 0.0, x0[0:3], x0[3:6], np.array([t_end]),
                                  rtol=1e-11, atol_m=1e-4)
    wall_c = time.perf_counter() - t0
    print(f"  wall {wall_c:.1f} s, {stats.n_accepted} steps, {stats.n_rejected} rejected, "
          f"{stats.n_rhs} gravity evaluations, last step {stats.last_h_s:.0f} s "
          f"(rtol 1e-11); target < 60 s")
    print(f"  final |r| - a0 = {np.linalg.norm(r[0]) - 6621e3:.0f} m")

    # (d) Basilisk
    if not args.no_basilisk:
        print(f"\n(d) Basilisk {args.hours:g} h, same set-up (SH 120x120, rigid body, gravity "
              "gradient, RK4 0.1 s)")
        runs = [basilisk_run(sim_s) for _ in range(args.repeat)]
        bw = None if None in runs else min(w for w in runs if w is not None)
        if bw is not None:
            print(f"  Basilisk {sim_s / bw:9.0f}x real time")
            for name, rate in ours.items():
                print(f"  ratio ours/Basilisk, {name:52s} {rate / (sim_s / bw):6.2f}")

    if args.profile:
        print("\n(e) profile of (b), default scheme")
        pr = cProfile.Profile()
        pr.enable()
        run_truth(env, aero, TruthConfig(), min(sim_s, 1800.0))
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(15)
        print(s.getvalue())

    if args.accuracy:
        accuracy(env, aero)


if __name__ == "__main__":
    main()
