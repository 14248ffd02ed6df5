"""Closed-loop consistency of the EKF and the MEKF against an in-test truth simulation.

The truth here is written independently of fsw.nav: two-body + J2 (own formula) with
RK4 sub-steps, a piecewise-constant random acceleration and angular acceleration per
step, torque-free Euler equations, a first-order Gauss-Markov gyro bias, and noisy
measurements per docs/model.md section 1 (σ = 3σ/3) as interpreted in fsw/nav/params.py.
One hour at 1 Hz.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.stats import chi2

from fsw.nav.filter import NavInputs, error_covariance, init_state, nav_step
from fsw.nav.params import NavParams
from vleo_hil.gnc import orbit, quat

P = NavParams()
DT = 1.0
N = 3600
MU, J2, RE = 3.986004418e14, 1.08262668e-3, 6378136.3
I_B = np.array([0.466, 0.432, 0.139])
OMEGA_E = 7.2921159e-5


def _accel(r: np.ndarray) -> np.ndarray:
    rn = math.sqrt(r @ r)
    zr2 = (r[2] / rn) ** 2
    c = 1.5 * J2 * MU * RE**2 / rn**5
    return -MU * r / rn**3 + c * r * np.array([5 * zr2 - 1, 5 * zr2 - 1, 5 * zr2 - 3])


def _exp(phi: np.ndarray) -> np.ndarray:
    return quat.from_axis_angle(phi, float(np.linalg.norm(phi))) if np.any(phi) else quat.IDENTITY


@dataclass
class Truth:
    x: np.ndarray  # (N+1, 16)
    gyro: np.ndarray
    st: list[list[np.ndarray]]
    sun_q: np.ndarray
    gps: np.ndarray
    C: np.ndarray


def _simulate(seed: int, p: NavParams = P, h_B: np.ndarray | None = None) -> Truth:
    """The truth run; with ``p.disturbance_tau_s`` a Gauss-Markov disturbance torque acts
    (appended to the state), and ``h_B`` is a constant wheel momentum in body axes."""
    rng = np.random.default_rng(seed)
    n_x = p.n_state
    h_w = np.zeros(3) if h_B is None else h_B
    el = orbit.OrbitalElements(6621e3, 0.0005, math.radians(96.5), math.radians(296.4),
                               0.0, 0.0, 0.0)
    r, v = orbit.state_from_elements(el)
    q = quat.normalize(rng.normal(size=4))
    w = rng.normal(size=3)
    w *= 1.2e-3 / np.linalg.norm(w)
    sig_b = P.sigma_bias_drift * math.sqrt(P.tau_bias_s / 2)
    b = rng.normal(size=3) * sig_b
    fb = 1 - DT / P.tau_bias_s
    sig_d = np.asarray(p.sigma_disturbance_Nm)
    fd = math.exp(-DT / p.disturbance_tau_s) if p.disturbance_tau_s else 0.0
    d = rng.normal(size=3) * sig_d if n_x == 19 else np.zeros(3)
    xs = np.empty((N + 1, n_x))
    xs[0] = np.concatenate((r, v, q, w, b, d))[:n_x]
    gyro = np.empty((N + 1, 3))
    sun_q = np.empty((N + 1, 4))
    gps = np.empty((N + 1, 3))
    Cs = np.empty((N + 1, 3, 3))
    st: list[list[np.ndarray]] = []
    mounts = [np.array(m) for m in P.q_B2S_st]
    for k in range(N + 1):
        if k > 0:
            a_rand = rng.normal(size=3) * P.sigma_accel_mps2
            h = DT / 2
            for _ in range(2):  # RK4, two sub-steps
                f = lambda rr, vv, a=a_rand: (vv, _accel(rr) + a)  # noqa: E731
                k1 = f(r, v)
                k2 = f(r + h / 2 * k1[0], v + h / 2 * k1[1])
                k3 = f(r + h / 2 * k2[0], v + h / 2 * k2[1])
                k4 = f(r + h * k3[0], v + h * k3[1])
                r = r + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            alpha = rng.normal(size=3) * p.sigma_alpha_radps2
            w_new = w + (alpha + (d - np.cross(w, I_B * w + h_w)) / I_B) * DT
            q = quat.multiply(q, _exp(0.5 * (w + w_new) * DT))
            q /= np.linalg.norm(q)
            w = w_new
            b = fb * b + rng.normal(size=3) * P.sigma_bias_drift * math.sqrt(DT)
            if n_x == 19:
                d = fd * d + rng.normal(size=3) * sig_d * math.sqrt(1 - fd**2)
        xs[k] = np.concatenate((r, v, q, w, b, d))[:n_x]
        gyro[k] = w + b + rng.normal(size=3) * P.sigma_gyro_radps
        st.append([quat.multiply(quat.multiply(q, mt), _exp(rng.normal(size=3) * P.sigma_st_rad))
                   for mt in mounts])
        sun_q[k] = quat.multiply(q, _exp(rng.normal(size=3) * P.sigma_ss_rad))
        th = 0.3 + OMEGA_E * k * DT
        C = np.array([[math.cos(th), math.sin(th), 0], [-math.sin(th), math.cos(th), 0],
                      [0, 0, 1.0]])
        Cs[k] = C
        gps[k] = C @ r + rng.normal(size=3) * P.sigma_gps_m
    return Truth(xs, gyro, st, sun_q, gps, Cs)


SIG0 = np.array([10.0] * 3 + [0.1] * 3 + [math.radians(0.5)] * 3 + [1e-3] * 3
                + [P.sigma_bias_drift * math.sqrt(P.tau_bias_s / 2)] * 3)


def _err(xt: np.ndarray, xh: np.ndarray) -> np.ndarray:
    dq = quat.multiply(quat.conjugate(xh[6:10] / np.linalg.norm(xh[6:10])), xt[6:10])
    dq = dq if dq[0] >= 0 else -dq
    return np.concatenate((xt[0:6] - xh[0:6], 2 * dq[1:], xt[10:] - xh[10:]))


@dataclass
class Run:
    err: np.ndarray  # (N, 15 or 18), steps 1..N
    nees: np.ndarray
    sigma: np.ndarray
    source: list[str]
    qnorm: np.ndarray
    nis_gps: np.ndarray


def _run(truth: Truth, kind: str, st_off: tuple[int, int] | None = None,
         seed: int = 99, p: NavParams = P, h_B: np.ndarray | None = None) -> Run:
    rng = np.random.default_rng(seed)
    x0 = truth.x[0][:p.n_state].copy()
    sig0 = np.concatenate((SIG0, p.sigma_disturbance_Nm)) if x0.size == 19 else SIG0
    d = rng.normal(size=sig0.size) * sig0
    x0[0:6] += d[0:6]
    x0[6:10] = quat.multiply(x0[6:10], _exp(d[6:9]))
    x0[10:] += d[9:]
    s = init_state(kind, x0, sig0)
    errs, nees, sig, src, qn, nisg = [], [], [], [], [], []
    for k in range(1, N + 1):
        st_ok = st_off is None or not (st_off[0] <= k < st_off[1])
        inp = NavInputs(omega_B_radps=truth.gyro[k],
                        q_ECI2S_st=tuple(truth.st[k]) if st_ok else (None, None),
                        q_ECI2B_sun=truth.sun_q[k], r_ECEF_gps_m=truth.gps[k],
                        C_ECI2ECEF=truth.C[k], h_B_Nms=h_B)
        s, out = nav_step(s, inp, p)
        e = _err(truth.x[k][:s.x.size], s.x)
        Pe = error_covariance(s)
        errs.append(e)
        nees.append(float(e @ np.linalg.solve(Pe, e)))
        sig.append(out.sigma_err)
        src.append(out.attitude_source)
        qn.append(out.q_norm_before)
        nisg.append(out.nis[3])
    return Run(np.array(errs), np.array(nees), np.array(sig), src, np.array(qn),
               np.array(nisg))


@pytest.fixture(scope="module")
def truth() -> Truth:
    return _simulate(seed=2026)


@pytest.fixture(scope="module", params=["ekf", "mekf"])
def nominal(request: pytest.FixtureRequest, truth: Truth) -> tuple[str, Run]:
    return request.param, _run(truth, request.param)


def _nees_bounds(n_samples: int, dof: int) -> tuple[float, float]:
    return (chi2.ppf(0.025, n_samples * dof) / n_samples,
            chi2.ppf(0.975, n_samples * dof) / n_samples)


def test_nees_within_chi2_bounds(nominal: tuple[str, Run]) -> None:
    kind, run = nominal
    # samples every 60 s after a 10-minute transient: the errors are correlated in
    # time, so the 1 Hz samples are decimated to roughly independent ones
    nees = run.nees[600::60]
    lo, hi = _nees_bounds(nees.size, 15)
    avg = float(nees.mean())
    print(f"{kind}: time-averaged NEES {avg:.2f} (95% [{lo:.2f}, {hi:.2f}], n={nees.size})")
    assert lo <= avg <= hi


def test_accuracy_vs_sensor_specs(nominal: tuple[str, Run]) -> None:
    kind, run = nominal
    e = run.err[600:]
    att_rms_deg = math.degrees(math.sqrt(np.mean(np.sum(e[:, 6:9] ** 2, axis=1)) / 3))
    pos_rms_m = math.sqrt(np.mean(np.sum(e[:, 0:3] ** 2, axis=1)) / 3)
    pos_max_m = float(np.max(np.linalg.norm(e[:, 0:3], axis=1)))
    print(f"{kind}: attitude rms/axis {att_rms_deg * 3600:.1f} arcsec, position rms/axis "
          f"{pos_rms_m:.2f} m, max {pos_max_m:.2f} m")
    sigma_st_deg = 0.03 / 3
    # well inside the star-tracker accuracy (3σ 0.03 deg): below its 1σ per axis
    assert att_rms_deg < 0.75 * sigma_st_deg
    assert pos_rms_m < 4.5 / 3  # inside the GPS accuracy (1σ per axis)
    assert pos_max_m < 4.5  # and inside its 3σ
    # the filter's own σ agrees with the actual error (within 30 %)
    ratio = math.sqrt(np.mean(e[:, 6:9] ** 2)) / math.sqrt(np.mean(run.sigma[600:, 6:9] ** 2))
    assert 0.7 < ratio < 1.3


def test_gps_nis_mean(nominal: tuple[str, Run]) -> None:
    _, run = nominal
    nis = run.nis_gps[600:]
    lo, hi = _nees_bounds(nis.size, 3)
    assert lo <= nis.mean() <= hi


def test_normalisation_behaviour(nominal: tuple[str, Run]) -> None:
    kind, run = nominal
    dev = np.abs(run.qnorm - 1)
    print(f"{kind}: max | |q| - 1 | before normalisation {dev.max():.3g}")
    if kind == "mekf":
        assert dev.max() < 1e-14
    else:
        assert dev[:60].max() > 1e-9  # the additive update leaves the unit sphere


def test_star_tracker_loss_sun_fallback(truth: Truth) -> None:
    off = (1200, 2400)
    for kind in ("ekf", "mekf"):
        run = _run(truth, kind, st_off=off)
        att_deg = np.degrees(np.linalg.norm(run.err[:, 6:9], axis=1))
        before = att_deg[600:off[0] - 1]
        during = att_deg[off[0] + 60 - 1:off[1] - 1]
        after = att_deg[off[1] + 60 - 1:]
        assert all(s == "sun" for s in run.source[off[0] - 1:off[1] - 1])
        assert all(s == "star_tracker" for s in run.source[off[1] - 1:])
        print(f"{kind}: attitude error rms before {np.sqrt(np.mean(before**2)):.4f} deg, "
              f"on sun sensors {np.sqrt(np.mean(during**2)):.4f} deg "
              f"(max {during.max():.4f}), after {np.sqrt(np.mean(after**2)):.4f} deg")
        assert np.sqrt(np.mean(during**2)) > 3 * np.sqrt(np.mean(before**2))  # larger
        assert during.max() < 2.0  # bounded by the sun sensor's 3σ
        # recovered: back to the nominal accuracy, well inside the star-tracker 1σ
        assert np.sqrt(np.mean(after**2)) < 1.5 * np.sqrt(np.mean(before**2))
        assert np.sqrt(np.mean(after**2)) / math.sqrt(3) < 0.01  # per axis < σ_st
        # consistent also on the fallback: attitude NEES (3 dof) of the outage period
        e = run.err[off[0] + 60 - 1:off[1] - 1:30, 6:9]
        s = run.sigma[off[0] + 60 - 1:off[1] - 1:30, 6:9]
        lo, hi = _nees_bounds(e.shape[0], 3)
        assert lo / 1.5 <= np.mean(np.sum((e / s) ** 2, axis=1)) <= hi * 1.5


def test_large_initial_attitude_error_mekf_converges_faster(truth: Truth) -> None:
    # the additive update linearises the quaternion in R^4 and leaves the unit sphere;
    # the multiplicative reset does not: from 60 deg the MEKF is much closer after 1 s
    p = dataclasses.replace(P, gate_probability=None)
    first: dict[str, list[float]] = {"ekf": [], "mekf": []}
    for seed in range(3):
        rng = np.random.default_rng(seed)
        ax = rng.normal(size=3)
        x0 = truth.x[0].copy()
        x0[6:10] = quat.multiply(x0[6:10], quat.from_axis_angle(ax, math.radians(60)))
        sig = SIG0.copy()
        sig[6:9] = math.radians(60)
        for kind in ("ekf", "mekf"):
            s = init_state(kind, x0, sig)
            errs = []
            for k in range(1, 61):
                inp = NavInputs(omega_B_radps=truth.gyro[k], q_ECI2S_st=tuple(truth.st[k]),
                                r_ECEF_gps_m=truth.gps[k], C_ECI2ECEF=truth.C[k])
                s, _ = nav_step(s, inp, p)
                errs.append(math.degrees(float(np.linalg.norm(_err(truth.x[k], s.x)[6:9]))))
            first[kind].append(errs[0])
            assert errs[-1] < 0.05  # both converge within a minute
    print(f"error after the first update from 60 deg: EKF {np.mean(first['ekf']):.2f} deg, "
          f"MEKF {np.mean(first['mekf']):.2f} deg")
    assert np.mean(first["mekf"]) < 0.5 * np.mean(first["ekf"])


def test_paper_euler_translation_is_not_usable_at_1hz(truth: Truth) -> None:
    # (23)-(24) as printed drop ½aΔt² (4.4 m per step): with the default process noise the
    # Euler filter is inconsistent by orders of magnitude while RK4 is not (gating off)
    rms = {}
    for trans in ("rk4", "euler"):
        p = dataclasses.replace(P, translational=trans, gate_probability=None)
        s = init_state("ekf", truth.x[0], SIG0)
        e = []
        for k in range(1, 301):
            inp = NavInputs(omega_B_radps=truth.gyro[k], q_ECI2S_st=tuple(truth.st[k]),
                            r_ECEF_gps_m=truth.gps[k], C_ECI2ECEF=truth.C[k])
            s, _ = nav_step(s, inp, p)
            e.append(truth.x[k, 0:3] - s.x[0:3])
        rms[trans] = float(np.sqrt(np.mean(np.array(e)[100:] ** 2)))
    print(f"position rms per axis, 100-300 s: RK4 {rms['rk4']:.2f} m, "
          f"paper Euler {rms['euler']:.1f} m")
    assert rms["rk4"] < 1.0
    assert rms["euler"] > 10.0


def test_commanded_torque_input_keeps_gyro_consistent(truth: Truth) -> None:
    # a bang-bang slew torque (1e-3 N m per axis): with the commanded torque fed to the
    # prediction the gyro innovations stay small; without it they are gated out
    rng = np.random.default_rng(5)
    q = truth.x[0, 6:10].copy()
    w = np.zeros(3)
    mounts = [np.array(mt) for mt in P.q_B2S_st]
    steps = 120
    taus, gyro, sts, qs = [], [], [], []
    for k in range(1, steps + 1):
        tau = 1e-3 * np.sign(math.sin(2 * math.pi * (k - 0.5) / 60.0)) * np.ones(3)
        w_new = w + (tau - np.cross(w, I_B * w)) / I_B * DT
        q = quat.multiply(q, _exp(0.5 * (w + w_new) * DT))
        w = w_new
        taus.append(tau)
        qs.append(q.copy())
        gyro.append(w + rng.normal(size=3) * P.sigma_gyro_radps)
        sts.append(tuple(quat.multiply(quat.multiply(q, mt), _exp(rng.normal(size=3)
                                                                   * P.sigma_st_rad))
                         for mt in mounts))
    p = dataclasses.replace(P, inertia_kgm2=tuple(I_B))
    x0 = truth.x[0].copy()
    x0[10:16] = 0.0
    sig = SIG0.copy()
    sig[9:15] = 1e-4
    for use_tau in (True, False):
        s = init_state("mekf", x0, sig)
        err = []
        for k in range(steps):
            inp = NavInputs(omega_B_radps=gyro[k], q_ECI2S_st=sts[k],
                            tau_B_Nm=taus[k] if use_tau else None)
            s, _ = nav_step(s, inp, p)
            dq = quat.multiply(quat.conjugate(s.x[6:10]), qs[k])
            err.append(math.degrees(quat.angle_rad(dq)))
        if use_tau:
            assert s.rejected[0] == 0
            assert max(err) < 0.02
        else:
            assert s.rejected[0] > steps // 2  # rate changes look like gyro outliers


#: a disturbed truth: Gauss-Markov disturbance torque (correlation 600 s) far above the
#: white angular acceleration, and a constant wheel momentum for the gyroscopic term
P_DIST = dataclasses.replace(P, sigma_alpha_radps2=1e-6, disturbance_tau_s=600.0,
                             sigma_disturbance_Nm=(2e-6, 5e-6, 1e-6))
H_B = np.array([4e-3, -7e-3, 1.1e-2])


def test_disturbance_state_consistent_on_a_disturbed_truth() -> None:
    truth = _simulate(seed=2027, p=P_DIST, h_B=H_B)
    run = _run(truth, "mekf", p=P_DIST, h_B=H_B)
    nees = run.nees[600::60]
    lo, hi = _nees_bounds(nees.size, 18)
    print(f"MEKF + disturbance: NEES {nees.mean():.2f} (18 dof, 95% [{lo:.2f}, {hi:.2f}])")
    assert lo <= nees.mean() <= hi
    # the disturbance torque is estimated to within its own σ (and far inside its prior)
    e_d = run.err[600:, 15:18]
    s_d = run.sigma[600:, 15:18]
    ratio = np.sqrt(np.mean(e_d**2, axis=0) / np.mean(s_d**2, axis=0))
    assert np.all((ratio > 0.6) & (ratio < 1.4))
    assert np.all(np.sqrt(np.mean(e_d**2, axis=0)) < 0.3 * np.asarray(P_DIST.sigma_disturbance_Nm))
    # without the state, the same torque is an unmodelled bias: the 16-state filter with
    # the same white σ_α is optimistic far beyond its bound
    p16 = dataclasses.replace(P_DIST, disturbance_tau_s=None)
    run16 = _run(truth, "mekf", p=p16, h_B=H_B)
    _, hi15 = _nees_bounds(nees.size, 15)
    print(f"16-state MEKF on the same truth: NEES {run16.nees[600::60].mean():.1f}")
    assert run16.nees[600::60].mean() > 3 * hi15
