"""Sweeps and Monte Carlo on Dask (``dask.distributed``).

* :func:`run_grid`: the S2 grid (altitude × CoG offset, one task per point) or the S5
  altitude sweep (one task per altitude), gathered into one table ``grid.csv`` /
  ``grid.parquet``.
* :func:`run_montecarlo`: ``runs`` cases of any scenario, case ``i`` with seed
  ``master_seed + i`` and the dispersions of :func:`.config.apply_dispersion` drawn from
  that seed; every case writes its own run directory ``DIR/case_NNNN`` and one row of
  ``montecarlo.csv`` / ``.parquet`` (seed, dispersed values, result figures, status).
  A failed case is kept in the table with its error and the command that re-runs it
  alone (``scenario run ID --seed N --set scenario.disperse=...``).

By default a :class:`dask.distributed.LocalCluster` of worker processes on 127.0.0.1
with the dashboard off; ``scheduler="tcp://host:8786"`` uses an existing scheduler
(the workers must have this package installed).
"""

from __future__ import annotations

import json
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vleo_hil.clock import WallTimer, host_utc_now

from .results import COLUMNS, KIND_COLUMNS, write_csv
from .setup import Scenario, ScenarioSetup, as_setup


@contextmanager
def dask_client(scheduler: str | None = None, n_workers: int = 2) -> Iterator[Any]:
    """A Dask client: on ``scheduler`` or on a fresh LocalCluster (127.0.0.1, no
    dashboard, one thread per worker process)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    # every socket on the loopback: the scheduler's and workers' HTTP servers (health and
    # metrics routes only; the dashboard itself is off) bind 127.0.0.1 on a free port
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", scheduler_port=0,
                           dashboard_address="127.0.0.1:0",
                           worker_dashboard_address="127.0.0.1:0",
                           scheduler_kwargs={"dashboard": False},
                           silence_logs=40)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested result dicts as ``a.b.c`` columns (lists as JSON text)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, list):
            out[key] = json.dumps(v)
        else:
            out[key] = v
    return out


def _write_table(out: Path, stem: str, rows: list[dict[str, Any]], lead: tuple[str, ...]
                 ) -> None:
    write_csv(out / f"{stem}.csv", rows, tuple(c for c in lead if any(c in r for r in rows)))
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = sorted({k for r in rows for k in r})
        table = pa.table({c: [_pq(r.get(c)) for r in rows] for c in cols})
        pq.write_table(table, out / f"{stem}.parquet")
    except Exception:  # pyarrow type clash on mixed columns: CSV is the reference
        pass


def _pq(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (dict, list)) else v


# ------------------------------------------------------------------ tasks (workers)
def _s2_task(setup: ScenarioSetup, alt_km: float, cog_y_m: float) -> dict[str, Any]:
    from .runner import s2_point

    t0 = WallTimer()
    try:
        row = s2_point(setup, alt_km, cog_y_m)
        row["status"] = "ok"
    except Exception as exc:  # a failed point stays in the table
        row = {"alt_km": alt_km, "cog_y_m": cog_y_m, "status": "failed",
               "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    row["wall_time_s"] = t0.elapsed_s()
    return row


def _s5_task(setup: ScenarioSetup, alt_km: float) -> dict[str, Any]:
    from .requirements import requirements_at_altitude

    try:
        res = requirements_at_altitude(setup.config(), alt_km, setup.params, setup.epoch_utc)
        res["status"] = "ok"
        return res
    except Exception as exc:
        return {"alt_km": alt_km, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}


def _mc_task(setup: ScenarioSetup, case: int, out_dir: str) -> dict[str, Any]:
    from .config import apply_dispersion
    from .runner import run_scenario

    row: dict[str, Any] = {"case": case, "seed": setup.seed}
    t0 = WallTimer()
    try:
        row.update({f"disp.{k}": (json.dumps(v) if isinstance(v, list) else v)
                    for k, v in apply_dispersion(setup.config()).items()})
        summary = run_scenario(setup, out_dir, progress=False)
        row.update(flatten(summary["results"], "res."))
        row["status"] = "ok"
    except Exception as exc:
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_time_s"] = t0.elapsed_s()
    return row


# ------------------------------------------------------------------ drivers
def _gather(client: Any, futs: list[Any], progress: bool, desc: str,
            partial: Path | None = None) -> list[Any]:
    """Results of ``futs`` in submission order, with a tqdm bar over finished tasks;
    each finished row is also appended to ``partial`` (JSON lines), so that a long grid
    stopped early keeps the points it has."""
    from dask.distributed import as_completed

    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(futs), unit="point", desc=desc, dynamic_ncols=True)
    try:
        for fut in as_completed(futs):
            if partial is not None:
                with partial.open("a") as fh:
                    fh.write(json.dumps(fut.result(), default=str) + "\n")
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return list(client.gather(futs))


def run_grid(scenario: Scenario, out_dir: str | Path, scheduler: str | None = None,
             n_workers: int = 2, progress: bool = False) -> list[dict[str, Any]]:
    """S2 or S5 grid of the resolved scenario on Dask (every worker gets the set-up);
    writes ``grid.csv``/``grid.parquet``, the figures and summary.json (``progress``: a
    bar over the finished grid points)."""
    from .figures import make_figures
    from .requirements import grid_rows
    from .results import write_summary

    setup = as_setup(scenario)
    cfg = setup.config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kind = cfg["scenario"]["kind"]
    t0 = WallTimer()
    started = host_utc_now().strftime("%Y-%m-%dT%H:%M:%SZ")
    with dask_client(scheduler, n_workers) as client:
        if kind == "grid_attitude":
            futs = [client.submit(_s2_task, setup, float(a), float(y), pure=False)
                    for a in cfg["sweep"]["alt_km"] for y in cfg["sweep"]["cog_y_m"]]
            table = _gather(client, futs, progress, f"{cfg['scenario']['id'] or 'S2'} grid",
                            out / "grid_partial.jsonl")
        elif kind == "requirements":
            alts = sorted({float(a) for a in cfg["sweep"]["alt_km"]}
                          | {float(a) for a in cfg["sweep"]["impulse_alt_km"]})
            futs = [client.submit(_s5_task, setup, a, pure=False) for a in alts]
            res = _gather(client, futs, progress, f"{cfg['scenario']['id'] or 'S5'} grid")
            ok = [r for r in res if r["status"] == "ok"]
            table = grid_rows(ok, cfg) + [r for r in res if r["status"] != "ok"]
            for r in table:
                r.setdefault("status", "ok")
        else:
            raise ValueError(f"scenario.kind: sweeps exist for S2 (grid_attitude) and S5 "
                             f"(requirements), got {kind!r}; use montecarlo for others")
    _write_table(out, "grid", table, COLUMNS[KIND_COLUMNS[kind]] + ("status",))
    figs = make_figures(kind, table, {}, out, cfg)
    write_summary(out, cfg, {"wall_time_s": t0.elapsed_s(), "rows": len(table),
                              "engine": "dask", "scheduler": scheduler or "LocalCluster",
                              "workers": n_workers, "outputs": ["grid.csv"], "figures": figs,
                              "failed": [r for r in table if r.get("status") != "ok"]},
                   started)
    return table


def rerun_command(cfg: dict[str, Any], seed: int, case_dir: str) -> str:
    """The command line that re-runs one Monte-Carlo case alone."""
    s = cfg["scenario"]
    return (f"vleo-hil scenario run {s['id'] or 'FILE'} --out {case_dir} --seed {seed} "
            f"--duration {s['duration_s']:g} --set scenario.disperse={s['disperse']}")


def run_montecarlo(scenario: Scenario, out_dir: str | Path, runs: int = 8,
                   master_seed: int = 1,
                   disperse: tuple[str, ...] = ("seed", "noise", "cog", "eta", "sw"),
                   scheduler: str | None = None, n_workers: int = 2) -> list[dict[str, Any]]:
    """Monte-Carlo cases on Dask; writes ``montecarlo.csv``/``.parquet`` and summary.json.

    Any extra overrides already in the scenario apply to every case; each case is the
    set-up with its own ``scenario.seed`` and ``scenario.disperse``.
    """
    from .results import write_summary

    setup = as_setup(scenario)
    cfg = setup.config()
    if runs < 1:
        raise ValueError(f"runs: need at least 1, got {runs}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = WallTimer()
    started = host_utc_now().strftime("%Y-%m-%dT%H:%M:%SZ")
    cases = [setup.with_overrides({"scenario.seed": int(master_seed) + i,
                                   "scenario.disperse": ",".join(disperse)})
             for i in range(runs)]
    with dask_client(scheduler, n_workers) as client:
        futs = [client.submit(_mc_task, c, i, str(out / f"case_{i:04d}"), pure=False)
                for i, c in enumerate(cases)]
        table = client.gather(futs)
    for r, c in zip(table, cases, strict=True):
        if r["status"] != "ok":
            r["rerun"] = rerun_command(c.config(), c.seed,
                                       str(out / f"case_{r['case']:04d}"))
    _write_table(out, "montecarlo", table, ("case", "seed", "status"))
    write_summary(out, cfg, {"wall_time_s": t0.elapsed_s(), "runs": runs,
                              "master_seed": master_seed, "disperse": list(disperse),
                              "engine": "dask", "scheduler": scheduler or "LocalCluster",
                              "workers": n_workers, "outputs": ["montecarlo.csv"],
                              "failed": [r for r in table if r["status"] != "ok"]}, started)
    return table
