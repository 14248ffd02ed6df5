"""Scenario figures (PNG, matplotlib Agg backend).

Every figure has a title naming the scenario and the wing layout it flew; values that span
decades (density, drag, pointing and rate errors, disturbance torque) are on log axes; the
thresholds are drawn (150 km re-entry, settle threshold, target a, voltage envelope,
wheel-speed and dipole limits); vector panels have x/y/z legends.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: the stop altitude of docs/model.md section 9 (re-entry), drawn when a run has no config
REENTRY_KM = 150.0


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _num(v: Any) -> float:
    """A cell as a float (None, empty or non-numeric: NaN)."""
    try:
        return float(v) if v is not None and v != "" else math.nan
    except (TypeError, ValueError):
        return math.nan


def _col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([_num(r.get(key)) for r in rows])


def _positive(y: np.ndarray) -> np.ndarray:
    """``y`` with non-positive values as NaN (for log axes)."""
    y = np.array(y, dtype=float)
    y[~(y > 0)] = np.nan
    return y


def _layout_label(cfg: dict[str, Any] | None) -> str:
    if cfg is None:
        return ""
    from .config import layout_of

    return f"layout {layout_of(cfg)}"


def _title(base: str, cfg: dict[str, Any] | None, extra: str = "") -> str:
    parts = [p for p in (_layout_label(cfg), extra) if p]
    return base + (f" ({', '.join(parts)})" if parts else "")


def _save(fig: Any, path: Path) -> str:
    plt = _plt()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _hline(ax: Any, y: float, label: str, color: str = "k") -> None:
    ax.axhline(y, color=color, ls="--", lw=0.8, label=label)


def _attitude(rows: list[dict[str, Any]], out: Path, cfg: dict[str, Any] | None,
              sid: str) -> list[str]:
    plt = _plt()
    t = _col(rows, "t_s")
    thr = float(cfg["scenario"]["settle_threshold_deg"]) if cfg else 1.0
    preset = cfg["control"]["attitude_preset"] if cfg else ""
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].semilogy(t, _positive(_col(rows, "q_err_deg")), lw=0.8, label="|q err|")
    _hline(ax[0], thr, f"settle threshold {thr:g} deg", "r")
    ax[0].set_ylabel("attitude error to VNB [deg]")
    ax[0].legend(fontsize=7)
    ax[1].semilogy(t, _positive(_col(rows, "omega_err_dps")), lw=0.8)
    ax[1].set_ylabel("|ω err| [deg/s]")
    ax[2].plot(t, _col(rows, "alpha_deg"), lw=0.8, label="α")
    ax[2].plot(t, _col(rows, "beta_deg"), lw=0.8, label="β")
    ax[2].set_ylabel("wind angles [deg]")
    ax[2].legend(fontsize=7)
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3, which="both")
    ax[0].set_title(_title(f"{sid} attitude", cfg, f"preset {preset}" if preset else ""))
    names = [_save(fig, out / "attitude.png")]

    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for i in range(1, 5):
        ax[0].plot(t, _col(rows, f"wheel_rpm_{i}"), lw=0.8, label=f"RW{i}")
    if cfg is not None:
        from .config import spacecraft_of

        p = spacecraft_of(cfg)
        for s in (1, -1):
            ax[0].axhline(s * p.wheel_speed_max_rpm, color="r", ls="--", lw=0.8,
                          label="speed limit" if s > 0 else None)
            ax[1].axhline(s * p.dipole_max_Am2, color="r", ls="--", lw=0.8,
                          label="dipole limit" if s > 0 else None)
    ax[0].set_ylabel("wheel speed [rpm]")
    ax[0].legend(ncol=5, fontsize=7)
    for c in "xyz":
        ax[1].plot(t, _col(rows, f"dipole_Am2_{c}"), lw=0.8, label=c)
        ax[2].plot(t, _col(rows, f"tau_rw_Nm_{c}") * 1e3, lw=0.8, label=c)
    ax[1].set_ylabel("dipole m_B [A m²]")
    ax[2].set_ylabel("wheel torque τ_RW,B [mN m]")
    ax[1].legend(ncol=4, fontsize=7)
    ax[2].legend(ncol=3, fontsize=7)
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].set_title(_title(f"{sid} actuators", cfg))
    names.append(_save(fig, out / "actuators.png"))
    return names


def _decay(rows: list[dict[str, Any]], out: Path, cfg: dict[str, Any] | None,
           sid: str) -> list[str]:
    plt = _plt()
    d = _col(rows, "t_s") / 86400.0
    stop = float(cfg["campaign"]["stop_alt_km"]) if cfg else REENTRY_KM
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].plot(d, _col(rows, "alt_mean_km"), lw=0.9, label="orbit-mean altitude")
    _hline(ax[0], stop, f"re-entry {stop:g} km", "r")
    ax[0].set_ylabel("mean altitude [km]")
    ax[0].legend(fontsize=7)
    ax[1].semilogy(d, _positive(_col(rows, "rho_kgm3")), lw=0.8)
    ax[1].set_ylabel("ρ [kg/m³]")
    ax[2].semilogy(d, _positive(_col(rows, "drag_N")), lw=0.8)
    ax[2].set_ylabel("drag [N]")
    ax[2].set_xlabel("t [days]")
    for a in ax:
        a.grid(alpha=0.3, which="both")
    ax[0].set_title(_title(f"{sid} unpropelled decay", cfg))
    return [_save(fig, out / "decay.png")]


def _maintenance(rows: list[dict[str, Any]], results: dict[str, Any], out: Path,
                 cfg: dict[str, Any] | None, sid: str) -> list[str]:
    plt = _plt()
    keys = [("a_km", "mean a [km]", False), ("e", "mean e", False),
            ("voltage_V", "φ [V]", False), ("mdot_ugs", "ṁ [µg/s]", False),
            ("drag_N", "drag [N]", True), ("thrust_N", "thrust [N]", True),
            ("power_abep_W", "P_ABEP [W]", False), ("power_sa_W", "P_SA [W]", False)]
    fig, axes = plt.subplots(len(keys), 1, figsize=(8, 15), sharex=True)
    for diss in (0, 1):
        sub = [r for r in rows if int(r["dissociation"]) == diss]
        if not sub:
            continue
        d = _col(sub, "t_s") / 86400.0
        for ax, (k, lab, logy) in zip(axes, keys, strict=True):
            y = _col(sub, k)
            ax.plot(d, _positive(y) if logy else y, lw=0.8,
                    label="full dissociation" if diss else "no dissociation")
            ax.set_ylabel(lab, fontsize=8)
            if logy:
                ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
    if "a_target_km" in results:
        _hline(axes[0], float(results["a_target_km"]), "target a", "r")
    if cfg is not None:
        from .config import spacecraft_of

        p = spacecraft_of(cfg)
        axes[2].axhline(p.voltage_min_V, color="r", ls=":", lw=0.8, label="φ envelope")
        axes[2].axhline(p.voltage_max_V, color="r", ls=":", lw=0.8)
        axes[1].axhline(cfg["control"]["e_target"], color="r", ls="--", lw=0.8,
                        label="target e")
        axes[2].legend(fontsize=7)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [days]")
    law = cfg["control"]["law_elements"] if cfg else ""
    axes[0].set_title(_title(f"{sid} orbit maintenance", cfg,
                             f"law on {law} elements" if law else ""))
    return [_save(fig, out / "maintenance.png")]


def grid_failed(r: dict[str, Any]) -> bool:
    """Whether control failed at an S2 grid point (wheel saturation or a failed task)."""
    return r.get("status", "ok") != "ok" or bool(r.get("wheel_saturation"))


def _grid_attitude(rows: list[dict[str, Any]], out: Path, cfg: dict[str, Any] | None,
                   sid: str) -> list[str]:
    """The paper's Fig. 6: altitude × CoG offset maps, blank where control failed."""
    plt = _plt()
    from matplotlib.colors import LogNorm, Normalize

    alts = sorted({float(r["alt_km"]) for r in rows})
    cogs = sorted({float(r["cog_y_m"]) for r in rows})
    panels = [("mean_disturbance_torque_Nm", "mean |τ_dist| [N m]", True),
              ("mean_actuator_power_W", "mean actuator power [W]", True),
              ("pointing_rms_deg", "rms pointing error [deg]", True)]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    for ax, (key, lab, logc) in zip(axes, panels, strict=True):
        z = np.full((len(cogs), len(alts)), np.nan)
        failed = np.zeros_like(z, dtype=bool)
        present = np.zeros_like(z, dtype=bool)
        for r in rows:
            i, j = cogs.index(float(r["cog_y_m"])), alts.index(float(r["alt_km"]))
            present[i, j] = True
            if grid_failed(r):
                failed[i, j] = True
                continue
            z[i, j] = _num(r.get(key))
        ok = z[np.isfinite(z) & (z > 0)] if logc else z[np.isfinite(z)]
        norm: Any = None
        if ok.size:
            lo, hi = float(ok.min()), float(ok.max())
            if logc:
                norm = LogNorm(lo / 1.5 if hi / lo < 1.5 else lo, hi * 1.5 if hi / lo < 1.5
                               else hi)
            else:
                norm = Normalize(lo, hi if hi > lo else lo + 1.0)
        im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto",
                       cmap="viridis", norm=norm,
                       extent=(-0.5, len(alts) - 0.5, -0.5, len(cogs) - 0.5))
        box = {"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.75, "lw": 0}
        for i in range(len(cogs)):
            for j in range(len(alts)):
                if failed[i, j]:
                    ax.text(j, i, "failed\n(wheel saturation)", ha="center", va="center",
                            fontsize=7, color="r")
                elif np.isfinite(z[i, j]):
                    ax.text(j, i, f"{z[i, j]:.2g}", ha="center", va="center", fontsize=7,
                            bbox=box)
                elif present[i, j]:  # e.g. the rms after settling of a point never settled
                    ax.text(j, i, "not settled", ha="center", va="center", fontsize=7)
                else:
                    ax.text(j, i, "not run", ha="center", va="center", fontsize=7,
                            color="0.5")
        ax.set_xticks(range(len(alts)), [f"{a:g}" for a in alts])
        ax.set_yticks(range(len(cogs)), [f"{c * 100:g}" for c in cogs])
        ax.set_xlabel("mean altitude [km]")
        ax.set_ylabel("CoG offset along y_B [cm]")
        ax.set_title(lab, fontsize=9)
        if ok.size:
            fig.colorbar(im, ax=ax, fraction=0.046)
    dur = ""
    if cfg is not None:
        d_s = float(cfg["scenario"]["duration_s"])
        dur = f"{d_s / 3600:.3g} h each" if d_s >= 3600 else f"{d_s:g} s each"
    fig.suptitle(_title(f"{sid} disturbance and actuator effort vs altitude and CoG offset",
                        cfg, f"{dur}; blank: control failed" if dur
                        else "blank: control failed"), fontsize=10)
    return [_save(fig, out / "cog_sweep.png")]


def _requirements(rows: list[dict[str, Any]], out: Path, cfg: dict[str, Any] | None,
                  sid: str) -> list[str]:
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
    if cfg is not None:
        from .config import spacecraft_of

        p = spacecraft_of(cfg)
        axes[0, 0].axhline(p.P_max_W, color="r", ls="--", lw=0.8, label="P_max solar")
        axes[1, 1].axhline(p.voltage_max_V, color="r", ls=":", lw=0.8, label="φ_max")
    axes[0, 0].set_ylabel("P for drag compensation [W]")
    axes[0, 0].legend(title="η_c η_T", fontsize=7)
    for ec in eta_c:
        s = pick(eta_prod=eta_p[0], eta_c=ec, r_itk=r_itk[0])
        axes[0, 1].semilogy(_col(s, "alt_km"), _col(s, "mdot_ugs"), label=f"{ec:g}")
        (ln,) = axes[1, 1].plot(_col(s, "alt_km"), _col(s, "voltage_nodiss_V"),
                                label=f"{ec:g}")
        axes[1, 1].plot(_col(s, "alt_km"), _col(s, "voltage_diss_V"), "--",
                        color=ln.get_color())
    axes[0, 1].set_ylabel("ṁ_thr [µg/s]")
    axes[0, 1].legend(title="η_c", fontsize=7)
    axes[1, 1].set_ylabel("φ for drag compensation [V] (-- dissociated)")
    axes[1, 1].set_yscale("log")
    axes[1, 1].legend(title="η_c", fontsize=7)
    for ri in r_itk:
        s = pick(eta_prod=eta_p[0], eta_c=eta_c[0], r_itk=ri)
        axes[1, 0].semilogy(_col(s, "alt_km"), _col(s, "n_thr_m3"), label=f"{ri:g}")
    axes[1, 0].set_ylabel("n_n in thruster [m⁻³]")
    axes[1, 0].legend(title="r_itk", fontsize=7)
    for a in axes.flat:
        a.set_xlabel("mean altitude [km]")
        a.grid(alpha=0.3, which="both")
    fig.suptitle(_title(f"{sid} propulsion requirements vs altitude", cfg))
    return [_save(fig, out / "requirements.png")]


def detail_figure(rows: list[dict[str, Any]], out: Path, cfg: dict[str, Any] | None,
                  sid: str, period_s: float) -> str:
    """The paper's Fig. 8: mass flow, voltage, drag and thrust over the detail orbits
    (each case from its own hand-over time: the averaged steps of the two cases end at
    different times)."""
    plt = _plt()
    keys = [("mdot_ugs", "ṁ_thr [µg/s]", 1.0), ("voltage_V", "φ [V]", 1.0),
            ("drag_N", "drag [mN]", 1e3), ("thrust_N", "thrust [mN]", 1e3)]
    fig, axes = plt.subplots(len(keys), 1, figsize=(8, 9), sharex=True)
    phi = _col(rows, "voltage_V")
    starts = []
    for diss in (0, 1):
        sub = [r for r in rows if int(r.get("dissociation", 0)) == diss]
        if not sub:
            continue
        t = _col(sub, "t_s")
        starts.append(f"{t[0] / 86400:.2f}")
        x = (t - t[0]) / period_s
        for ax, (k, lab, scale) in zip(axes, keys, strict=True):
            ax.plot(x, _col(sub, k) * scale, lw=0.9,
                    label="full dissociation" if diss else "no dissociation")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
    if cfg is not None and np.isfinite(phi).any():
        from .config import spacecraft_of

        p = spacecraft_of(cfg)
        lo, hi = float(np.nanmin(phi)), float(np.nanmax(phi))
        pad = max(20.0, 0.1 * (hi - lo))
        # the envelope is drawn where the voltage comes near it; the axis follows the data
        for lim in (p.voltage_min_V, p.voltage_max_V):
            if lo - pad <= lim <= hi + pad:
                axes[1].axhline(lim, color="r", ls=":", lw=0.8, label="φ envelope")
        axes[1].set_ylim(lo - pad, hi + pad)
    for a in axes[:2]:
        a.legend(fontsize=7)
    axes[-1].set_xlabel(f"orbits after the hand-over (day {' / '.join(starts)})")
    law = cfg["control"]["law_elements"] if cfg else ""
    axes[0].set_title(_title(f"{sid} detail window, full-fidelity Cowell", cfg,
                             f"law on {law} elements" if law else ""))
    return _save(fig, out / "detail.png")


def make_figures(kind: str, rows: list[dict[str, Any]], results: dict[str, Any],
                 out: Path, cfg: dict[str, Any] | None = None) -> list[str]:
    """Write the figures of a scenario kind into ``out``; returns the file names."""
    if not rows:
        return []
    sid = (cfg["scenario"]["id"] if cfg else "") or {
        "attitude": "S1", "grid_attitude": "S2", "decay": "S3", "maintenance": "S4",
        "requirements": "S5"}.get(kind, kind)
    if kind == "attitude":
        return _attitude(rows, out, cfg, sid)
    if kind == "decay":
        return _decay(rows, out, cfg, sid)
    if kind == "maintenance":
        return _maintenance(rows, results, out, cfg, sid)
    if kind == "grid_attitude":
        return _grid_attitude(rows, out, cfg, sid)
    if kind == "requirements":
        return _requirements(rows, out, cfg, sid)
    return []

