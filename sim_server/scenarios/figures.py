"""Scenario figures (PNG, matplotlib Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r.get(key) is not None else np.nan for r in rows])


def _lines(path: Path, x: np.ndarray, series: list[tuple[str, np.ndarray]], xlabel: str,
           title: str, logy: bool = False) -> str:
    plt = _plt()
    n = len(series)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), sharex=True, squeeze=False)
    for ax, (label, y) in zip(axes[:, 0], series, strict=True):
        ax.plot(x, y, lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if logy:
            ax.set_yscale("log")
    axes[-1, 0].set_xlabel(xlabel)
    axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def make_figures(kind: str, rows: list[dict[str, Any]], results: dict[str, Any],
                 out: Path) -> list[str]:
    """Write the figures of a scenario kind into ``out``; returns the file names."""
    if not rows:
        return []
    names: list[str] = []
    if kind == "attitude":
        t = _col(rows, "t_s")
        names.append(_lines(out / "attitude.png", t, [
            ("q err [deg]", _col(rows, "q_err_deg")),
            ("ω err [deg/s]", _col(rows, "omega_err_dps")),
            ("α [deg]", _col(rows, "alpha_deg")), ("β [deg]", _col(rows, "beta_deg"))],
            "t [s]", "S1 attitude acquisition"))
        plt = _plt()
        fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for i in range(1, 5):
            ax[0].plot(t, _col(rows, f"wheel_rpm_{i}"), lw=0.8, label=f"RW{i}")
        ax[0].set_ylabel("wheel [rpm]")
        ax[0].legend(ncol=4, fontsize=7)
        for c in "xyz":
            ax[1].plot(t, _col(rows, f"dipole_Am2_{c}"), lw=0.8, label=c)
            ax[2].plot(t, _col(rows, f"tau_rw_Nm_{c}"), lw=0.8, label=c)
        ax[1].set_ylabel("dipole [A m²]")
        ax[2].set_ylabel("τ_RW [N m]")
        ax[2].set_xlabel("t [s]")
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "actuators.png", dpi=110)
        plt.close(fig)
        names.append("actuators.png")
    elif kind == "decay":
        d = _col(rows, "t_s") / 86400.0
        names.append(_lines(out / "decay.png", d, [
            ("mean alt [km]", _col(rows, "alt_mean_km")),
            ("ρ [kg/m³]", _col(rows, "rho_kgm3")), ("drag [N]", _col(rows, "drag_N"))],
            "t [days]", "S3 unpropelled decay"))
    elif kind == "maintenance":
        plt = _plt()
        keys = [("a_km", "mean a [km]"), ("e", "mean e"), ("voltage_V", "φ [V]"),
                ("mdot_ugs", "ṁ [µg/s]"), ("drag_N", "D [N]"), ("thrust_N", "T [N]"),
                ("power_abep_W", "P_ABEP [W]"), ("power_sa_W", "P_SA [W]")]
        fig, axes = plt.subplots(len(keys), 1, figsize=(8, 15), sharex=True)
        for diss in (0, 1):
            sub = [r for r in rows if int(r["dissociation"]) == diss]
            if not sub:
                continue
            d = _col(sub, "t_s") / 86400.0
            for ax, (k, lab) in zip(axes, keys, strict=True):
                ax.plot(d, _col(sub, k), lw=0.8,
                        label="full dissociation" if diss else "no dissociation")
                ax.set_ylabel(lab, fontsize=8)
                ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t [days]")
        axes[0].set_title("S4 orbit maintenance")
        fig.tight_layout()
        fig.savefig(out / "maintenance.png", dpi=110)
        plt.close(fig)
        names.append("maintenance.png")
    elif kind == "grid_attitude":
        plt = _plt()
        fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
        alts = sorted({r["alt_km"] for r in rows})
        for alt in alts:
            sub = sorted((r for r in rows if r["alt_km"] == alt), key=lambda r: r["cog_y_m"])
            y = _col(sub, "cog_y_m") * 100
            axes[0].plot(y, _col(sub, "mean_disturbance_torque_Nm"), "o-", label=f"{alt:g} km")
            axes[1].plot(y, _col(sub, "mean_actuator_power_W"), "o-")
            axes[2].plot(y, _col(sub, "pointing_rms_deg"), "o-")
        axes[0].set_ylabel("mean |τ_dist| [N m]")
        axes[1].set_ylabel("mean P_act [W]")
        axes[2].set_ylabel("rms pointing [deg]")
        axes[2].set_xlabel("CoG offset y_B [cm]")
        axes[0].legend()
        for a in axes:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "cog_sweep.png", dpi=110)
        plt.close(fig)
        names.append("cog_sweep.png")
    elif kind == "requirements":
        plt = _plt()
        fig, axes = plt.subplots(2, 2, figsize=(10, 8))
        eta_p = sorted({r["eta_prod"] for r in rows})
        eta_c = sorted({r["eta_c"] for r in rows})
        r_itk = sorted({r["r_itk"] for r in rows})

        def pick(**kw: float) -> list[dict[str, Any]]:
            sel = [r for r in rows if all(r[k] == v for k, v in kw.items())]
            return sorted({r["alt_km"]: r for r in sel}.values(), key=lambda r: r["alt_km"])

        for ep in eta_p:
            s = pick(eta_prod=ep, eta_c=eta_c[0], r_itk=r_itk[0])
            axes[0, 0].semilogy(_col(s, "alt_km"), _col(s, "power_abep_W"), label=f"{ep:g}")
        axes[0, 0].set_ylabel("P for drag compensation [W]")
        axes[0, 0].legend(title="η_c η_T", fontsize=7)
        for ec in eta_c:
            s = pick(eta_prod=eta_p[0], eta_c=ec, r_itk=r_itk[0])
            axes[0, 1].semilogy(_col(s, "alt_km"), _col(s, "mdot_ugs"), label=f"{ec:g}")
            axes[1, 1].plot(_col(s, "alt_km"), _col(s, "voltage_nodiss_V"), label=f"{ec:g}")
            axes[1, 1].plot(_col(s, "alt_km"), _col(s, "voltage_diss_V"), "--")
        axes[0, 1].set_ylabel("ṁ_thr [µg/s]")
        axes[0, 1].legend(title="η_c", fontsize=7)
        axes[1, 1].set_ylabel("φ for drag compensation [V] (-- dissociated)")
        axes[1, 1].set_yscale("log")
        for ri in r_itk:
            s = pick(eta_prod=eta_p[0], eta_c=eta_c[0], r_itk=ri)
            axes[1, 0].semilogy(_col(s, "alt_km"), _col(s, "n_thr_m3"), label=f"{ri:g}")
        axes[1, 0].set_ylabel("n_n in thruster [m⁻³]")
        axes[1, 0].legend(title="r_itk", fontsize=7)
        for a in axes.flat:
            a.set_xlabel("mean altitude [km]")
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "requirements.png", dpi=110)
        plt.close(fig)
        names.append("requirements.png")
    return names
