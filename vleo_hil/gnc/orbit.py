"""Orbit geometry shared by the flight software and the truth simulator (pure functions).

* Osculating Keplerian elements from an ECI state and back, robust at e -> 0 (the
  argument of latitude ``u = ω + ν`` is always defined; for e below ``E_SMALL`` the
  argument of perigee is set to 0 and ν = u) and at i -> 0 or π (the node is then taken
  on the ECI x axis, RAAN = 0, and angles are measured from it about the orbit normal).
* First-order J2 osculating-to-mean corrections of the semi-major axis (Brouwer/Kozai)
  and, for near-circular orbits, of the eccentricity vector (Eckstein-Ustinov form).
* The VNB frame of docs/model.md (5)-(7): x = v/|v|, y = r×v/|r×v|, z = x×y (away from the
  Earth on a circular orbit), its angular velocity, and the attitude error and rate of
  the body relative to VNB (docs/model.md section 2 and (36)-(37)).

Quaternions follow :mod:`vleo_hil.gnc.quat` (scalar first, Hamilton, passive ``q_A2B``).
Derivations: docs/fsw_algorithms.md section 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc import quat

FloatArray = NDArray[np.float64]

#: Earth gravitational parameter [m^3/s^2] (WGS-84 / EGM2008 value used by the FSW).
MU_EARTH_m3ps2 = 3.986004418e14
#: Second zonal harmonic J2 = -√5·C̄20 of EGM2008 [-].
J2_EARTH = 1.08262668e-3
#: Reference radius of the J2 coefficient [m] (EGM2008).
R_EARTH_m = 6378136.3
#: Below this eccentricity the argument of perigee is undefined and set to 0.
E_SMALL = 1e-11
#: Below this |sin i| (relative) the node is undefined and RAAN is set to 0.
SIN_I_SMALL = 1e-11

_TWO_PI = 2.0 * math.pi


def norm3(a: FloatArray) -> float:
    """Euclidean norm of a short vector (faster than ``np.linalg.norm`` for 3-4 elements)."""
    return math.sqrt(float(a @ a))


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product of two 3-vectors (a fast replacement for ``np.cross``)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True, slots=True)
class OrbitalElements:
    """Osculating Keplerian elements (angles in rad, wrapped to [0, 2π); i in [0, π]).

    ``arglat_rad`` = argp + ν is the argument of latitude, the well-defined angle on
    near-circular orbits; ``argp_rad`` is 0 when e < ``E_SMALL`` and ``raan_rad`` is 0
    when the orbit is (nearly) equatorial.
    """

    a_m: float
    e: float
    i_rad: float
    raan_rad: float
    argp_rad: float
    nu_rad: float
    arglat_rad: float


def _vec3(x: FloatArray, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"{name}: expected a 3-vector, got shape {a.shape}")
    if not math.isfinite(a.sum()):
        raise ValueError(f"{name}: non-finite component in {a!r}")
    return a


def _wrap(x: float) -> float:
    y = math.fmod(x, _TWO_PI)
    return y + _TWO_PI if y < 0.0 else y


def _check_mu(mu: float) -> None:
    if not (math.isfinite(mu) and mu > 0.0):
        raise ValueError(f"mu: gravitational parameter must be positive, got {mu!r}")


def elements_from_state(
    r_ECI_m: FloatArray, v_ECI_mps: FloatArray, mu: float = MU_EARTH_m3ps2
) -> OrbitalElements:
    """Osculating elements of the ECI state (``r`` [m], ``v`` [m/s], ``mu`` [m^3/s^2]).

    Only bound (elliptic) orbits are accepted; a parabolic/hyperbolic or rectilinear
    state raises ``ValueError``.
    """
    _check_mu(mu)
    r = _vec3(r_ECI_m, "r_ECI_m")
    v = _vec3(v_ECI_mps, "v_ECI_mps")
    rn = norm3(r)
    if rn == 0.0:
        raise ValueError("r_ECI_m: zero position vector")
    h = cross3(r, v)
    hn = norm3(h)
    if hn <= 1e-12 * rn * max(norm3(v), 1e-300):
        raise ValueError("state is rectilinear (r parallel to v); elements undefined")
    energy = 0.5 * float(v @ v) - mu / rn
    if energy >= 0.0:
        raise ValueError(f"state is not a bound orbit (specific energy {energy:.6g} J/kg >= 0)")
    a = -mu / (2.0 * energy)
    e_vec = ((float(v @ v) - mu / rn) * r - float(r @ v) * v) / mu
    e = norm3(e_vec)
    h_hat = h / hn
    i = math.atan2(math.hypot(h_hat[0], h_hat[1]), h_hat[2])
    n_vec = np.array([-h_hat[1], h_hat[0], 0.0])  # ẑ × ĥ, the ascending-node direction
    n_norm = norm3(n_vec)
    if n_norm > SIN_I_SMALL:
        n_hat = n_vec / n_norm
        raan = math.atan2(n_hat[1], n_hat[0])
    else:
        n_hat = np.array([1.0, 0.0, 0.0])
        raan = 0.0
    m_hat = cross3(h_hat, n_hat)  # in-plane, 90 deg ahead of the node
    u = math.atan2(float(r @ m_hat), float(r @ n_hat))
    argp = math.atan2(float(e_vec @ m_hat), float(e_vec @ n_hat)) if e > E_SMALL else 0.0
    return OrbitalElements(
        a_m=a,
        e=e,
        i_rad=i,
        raan_rad=_wrap(raan),
        argp_rad=_wrap(argp),
        nu_rad=_wrap(u - argp),
        arglat_rad=_wrap(u),
    )


def state_from_elements(
    el: OrbitalElements, mu: float = MU_EARTH_m3ps2
) -> tuple[FloatArray, FloatArray]:
    """ECI position [m] and velocity [m/s] of the elements ``el`` (uses ``arglat_rad``).

    The true anomaly used is ``arglat_rad - argp_rad``, so the argument of latitude
    fully fixes the position on near-circular orbits.
    """
    _check_mu(mu)
    if not (math.isfinite(el.a_m) and el.a_m > 0.0):
        raise ValueError(f"a_m: semi-major axis must be positive, got {el.a_m!r}")
    if not (0.0 <= el.e < 1.0):
        raise ValueError(f"e: eccentricity must be in [0, 1), got {el.e!r}")
    p = el.a_m * (1.0 - el.e * el.e)
    u = el.arglat_rad
    nu = u - el.argp_rad
    rn = p / (1.0 + el.e * math.cos(nu))
    cO, sO = math.cos(el.raan_rad), math.sin(el.raan_rad)
    ci, si = math.cos(el.i_rad), math.sin(el.i_rad)
    n_hat = np.array([cO, sO, 0.0])
    h_hat = np.array([sO * si, -cO * si, ci])
    m_hat = cross3(h_hat, n_hat)
    r = rn * (math.cos(u) * n_hat + math.sin(u) * m_hat)
    k = math.sqrt(mu / p)
    v = k * (
        -(math.sin(u) + el.e * math.sin(el.argp_rad)) * n_hat
        + (math.cos(u) + el.e * math.cos(el.argp_rad)) * m_hat
    )
    return r, v


def mean_semi_major_axis(
    r_ECI_m: FloatArray,
    v_ECI_mps: FloatArray,
    mu: float = MU_EARTH_m3ps2,
    J2: float = J2_EARTH,
    R_m: float = R_EARTH_m,
    elements: OrbitalElements | None = None,
) -> float:
    """Mean semi-major axis [m]: osculating a minus its first-order J2 short-period part.

    Brouwer (1959) / Kozai (1959) first order, evaluated with the osculating elements
    (the error is of order J2²·a, a few metres in LEO)::

        a_osc − a_mean = (J2 R²/(2a)) [ (3cos²i − 1)((a/r)³ − (1−e²)^(−3/2))
                                         + 3 sin²i (a/r)³ cos 2u ]

    with u the argument of latitude. See docs/fsw_algorithms.md section 1.2.
    ``elements``: the osculating elements of the same state, if already computed.
    """
    r = _vec3(r_ECI_m, "r_ECI_m")
    el = elements_from_state(r, v_ECI_mps, mu) if elements is None else elements
    a = el.a_m
    rn = norm3(r)
    ar3 = (a / rn) ** 3
    eta3 = (1.0 - el.e * el.e) ** -1.5
    ci2 = math.cos(el.i_rad) ** 2
    da = (J2 * R_m * R_m / (2.0 * a)) * (
        (3.0 * ci2 - 1.0) * (ar3 - eta3) + 3.0 * (1.0 - ci2) * ar3 * math.cos(2.0 * el.arglat_rad)
    )
    return a - da


def mean_eccentricity_vector(
    r_ECI_m: FloatArray,
    v_ECI_mps: FloatArray,
    mu: float = MU_EARTH_m3ps2,
    J2: float = J2_EARTH,
    R_m: float = R_EARTH_m,
    elements: OrbitalElements | None = None,
) -> tuple[float, float]:
    """Mean eccentricity vector (e cos ω, e sin ω) of a near-circular orbit (e ≲ 0.01).

    Osculating components minus their first-order J2 short-period terms (the
    near-circular form of Eckstein-Ustinov / Kozai), with k = (3/2) J2 (R/a)² and u the
    argument of latitude::

        Δ(e cos ω) = k [(1 − 5/4 sin²i) cos u + 7/12 sin²i cos 3u]
        Δ(e sin ω) = k [(1 − 7/4 sin²i) sin u + 7/12 sin²i sin 3u]

    On the reference SSO the osculating e of an osculating-circular orbit swings to
    2.1e-3 twice an orbit; this removes all but ~1e-5. See docs/fsw_algorithms.md 1.2.
    """
    el = elements_from_state(r_ECI_m, v_ECI_mps, mu) if elements is None else elements
    k = 1.5 * J2 * (R_m / el.a_m) ** 2
    s2 = math.sin(el.i_rad) ** 2
    u = el.arglat_rad
    ex = el.e * math.cos(el.argp_rad) - k * ((1.0 - 1.25 * s2) * math.cos(u)
                                             + 7.0 / 12.0 * s2 * math.cos(3.0 * u))
    ey = el.e * math.sin(el.argp_rad) - k * ((1.0 - 1.75 * s2) * math.sin(u)
                                             + 7.0 / 12.0 * s2 * math.sin(3.0 * u))
    return ex, ey


def C_ECI2VNB(r_ECI_m: FloatArray, v_ECI_mps: FloatArray) -> FloatArray:
    """DCM ``C_VN`` (ECI -> VNB, ``v_VNB = C @ v_ECI``); its rows are the VNB axes in ECI.

    (5)-(7): x = v/|v|, y = r×v/|r×v|, z = x×y.
    """
    r = _vec3(r_ECI_m, "r_ECI_m")
    v = _vec3(v_ECI_mps, "v_ECI_mps")
    vn = norm3(v)
    h = cross3(r, v)
    hn = norm3(h)
    if vn == 0.0 or hn <= 1e-12 * vn * norm3(r):
        raise ValueError("VNB frame undefined: zero velocity or r parallel to v")
    x = v / vn  # (5)
    y = h / hn  # (6)
    z = cross3(x, y)  # (7)
    return np.vstack((x, y, z))


def q_ECI2VNB(r_ECI_m: FloatArray, v_ECI_mps: FloatArray) -> FloatArray:
    """Quaternion ``q_ECI2VNB`` of the VNB frame (scalar first, passive)."""
    return quat.from_dcm(C_ECI2VNB(r_ECI_m, v_ECI_mps))


def omega_VN_ECI(
    r_ECI_m: FloatArray,
    v_ECI_mps: FloatArray,
    a_ECI_mps2: FloatArray | None = None,
    mu: float = MU_EARTH_m3ps2,
) -> FloatArray:
    """Angular velocity [rad/s] of VNB w.r.t. ECI, in ECI axes.

    ``a_ECI_mps2`` is the inertial acceleration (default: two-body ``−μ r/|r|³``). With
    ê_i the VNB axes and ė_i their time derivatives: ω = ê_x (ė_y·ê_z) + ê_y (ė_z·ê_x)
    + ê_z (ė_x·ê_y). On a circular two-body orbit this is n·ê_y (orbit rate about the
    orbit normal).
    """
    r = _vec3(r_ECI_m, "r_ECI_m")
    v = _vec3(v_ECI_mps, "v_ECI_mps")
    if a_ECI_mps2 is None:
        rn = norm3(r)
        acc = -mu * r / rn**3
    else:
        acc = _vec3(a_ECI_mps2, "a_ECI_mps2")
    C = C_ECI2VNB(r, v)
    x, y, z = C[0], C[1], C[2]
    vn = norm3(v)
    h = cross3(r, v)
    hn = norm3(h)
    xd = (acc - x * float(x @ acc)) / vn
    hd = cross3(r, acc)
    yd = (hd - y * float(y @ hd)) / hn
    zd = cross3(xd, y) + cross3(x, yd)
    return x * float(yd @ z) + y * float(zd @ x) + z * float(xd @ y)


def attitude_error(
    q_ECI2B: FloatArray,
    omega_BN_B_radps: FloatArray,
    r_ECI_m: FloatArray,
    v_ECI_mps: FloatArray,
    a_ECI_mps2: FloatArray | None = None,
    mu: float = MU_EARTH_m3ps2,
) -> tuple[FloatArray, FloatArray]:
    """Attitude and rate of the body relative to VNB (docs/model.md (36)-(37)).

    Returns ``q_VNB2B = q_ECI2VNB* ∘ q_ECI2B`` (scalar part made non-negative) and
    ``omega_BV_B = omega_BN_B − C_BN omega_VN_N`` [rad/s].
    """
    q = np.asarray(q_ECI2B, dtype=float)
    if q.shape != (4,) or not math.isfinite(q.sum()):
        raise ValueError(f"q_ECI2B: expected a finite 4-vector, got {q!r}")
    w = _vec3(omega_BN_B_radps, "omega_BN_B_radps")
    q_vnb = q_ECI2VNB(r_ECI_m, v_ECI_mps)
    q_err = quat.normalize(quat.multiply(quat.conjugate(q_vnb), q))
    w_vn_n = omega_VN_ECI(r_ECI_m, v_ECI_mps, a_ECI_mps2, mu)
    return q_err, w - quat.to_dcm(q) @ w_vn_n
