"""Fault campaign: the plan, its scenario file, the verdicts, and the closed loop.

The pure parts are checked against independent references: the scenario file against
the project's scenario loader and fault-schedule parser, the watchdog numbering against
the FSW's own ``GncConfig.from_harness``, the verdicts against hand-built telemetry with
known answers. The closed-loop test runs a short campaign through ``vleo-hil up`` and
asserts the FSW check that must catch each fault.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from icd.events import FswEvent, event
from sim_server.faults import KINDS, Fault
from testbed import fault_campaign as fc
from testbed.scenarios.config import fault_schedule, load_scenario
from vleo_hil.harness import load_harness
from vleo_hil.messages import Mode


@pytest.fixture(scope="module")
def harness():
    return load_harness(None)


# --------------------------------------------------------------------------- plan


def test_plan_follows_one_fault_after_another(harness) -> None:
    items = fc.plan_campaign(harness, None, fault_s=20.0, recover_s=40.0, settle_s=50.0)
    kinds = [it.kind for it in items]
    assert kinds == [k for k in KINDS if k in kinds]  # vocabulary order
    assert len(kinds) == len(KINDS)  # the default harness has a target for every kind
    for i, it in enumerate(items):
        assert it.onset_s == 50.0 + 60.0 * i
        assert it.end_s == it.onset_s + 20.0
        assert it.window_end_s == it.onset_s + 60.0
        for f in it.faults:
            assert f.start_ns == round(it.onset_s * 1e9)
            assert f.duration_ns == 20 * 10**9
    # windows do not overlap
    assert all(a.window_end_s <= b.onset_s for a, b in itertools.pairwise(items))


def test_plan_blinds_every_star_tracker(harness) -> None:
    (it,) = fc.plan_campaign(harness, ["st_blind"])
    trackers = [d.name for d in harness.devices.values() if d.kind == "twinkle"]
    assert len(trackers) == 2
    assert [f.target for f in it.faults] == trackers
    assert it.target == "+".join(trackers)
    assert len({f.fault_id for f in it.faults}) == 2


def test_plan_refuses_bad_kinds_and_times(harness) -> None:
    with pytest.raises(fc.CampaignError, match="unknown fault kind 'gyro_melt'"):
        fc.plan_campaign(harness, ["sensor_off", "gyro_melt"])
    with pytest.raises(fc.CampaignError, match="given twice"):
        fc.plan_campaign(harness, ["wheel_off", "wheel_off"])
    with pytest.raises(fc.CampaignError, match="fault_s"):
        fc.plan_campaign(harness, ["wheel_off"], fault_s=0.0)
    with pytest.raises(fc.CampaignError, match="recover_s"):
        fc.plan_campaign(harness, ["wheel_off"], recover_s=math.nan)


def test_scenario_file_loads_as_the_plan(harness, tmp_path: Path) -> None:
    items = fc.plan_campaign(harness, None, 30.0, 90.0, 60.0)
    text = fc.scenario_toml(items, items[-1].window_end_s, seed=7)
    p = tmp_path / "campaign.toml"
    p.write_text(text)
    cfg = load_scenario(p)  # the loader `up --scenario` uses
    assert cfg["orbit"]["attitude0"] == "vnb"
    assert cfg["scenario"]["duration_s"] == items[-1].window_end_s
    assert cfg["scenario"]["seed"] == 7
    assert cfg["environment"]["gravity_kind"] == "j2"
    sched = fault_schedule(cfg)
    sched.check_targets(harness)
    want = sorted((f for it in items for f in it.faults), key=lambda f: (f.start_ns, f.fault_id))
    got = sorted(sched.faults, key=lambda f: (f.start_ns, f.fault_id))
    assert [(f.kind, f.target, f.start_ns, f.duration_ns, f.params, f.fault_id) for f in got] \
        == [(f.kind, f.target, f.start_ns, f.duration_ns, f.params, f.fault_id) for f in want]
    full = load_scenario(_write(tmp_path / "full.toml",
                                fc.scenario_toml(items, 100.0, fidelity="full")))
    assert full["environment"]["gravity_kind"] == "egm2008"


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_watchdog_keys_match_the_fsw(harness) -> None:
    from fsw.gnc import GncConfig

    keys = {k for k, _ in GncConfig.from_harness(harness).timeouts_ns}
    wd = fc.watchdog_devices(harness)
    assert set(wd) == keys
    assert wd["gyro"] == "gyro" and wd["star2"] == "star_tracker_2"
    assert wd["wheel1"] == "wheel_1" and wd["mag"] == "magnetometer"


def test_verdict_thresholds_from_the_fsw() -> None:
    from scipy.stats import chi2

    v = fc.Verdicts.from_fsw()
    assert v.nis_gate == pytest.approx(chi2.ppf(0.9999, 3))  # 21.11
    assert v.pointing_ok_deg == 1.0


# --------------------------------------------------------------------------- verdicts


def test_parse_event_lines() -> None:
    lines = ["[fsw] fsw: t = 61.3 s: gyro failed (silent)",
             "[up] t =    25.9/300 s sim     1.0 s wall  RTF   25.7x",
             "fsw: t = 62.0 s: mode NOMINAL -> SAFE (gyro failed)"]
    assert fc.parse_event_lines(lines) == [(61.3, "gyro failed (silent)"),
                                           (62.0, "mode NOMINAL -> SAFE (gyro failed)")]


def _mode(a: str, b: str, why: str) -> FswEvent:
    return event("mode_change", from_mode=a, to_mode=b, reason=why)


def _obs(harness, t_end: float = 200.0) -> tuple[fc.Observations, np.ndarray]:
    """Telemetry of a loop that is nominal except where a test changes it."""
    t = np.arange(0.0, t_end, 1.0)
    n = len(harness.devices)
    full = float((1 << n) - 1)
    arch = {c: (t.copy(), np.zeros_like(t)) for c in fc.ARCHIVE_CHANNELS}
    arch["fsw.mode"] = (t.copy(), np.full_like(t, float(Mode.NOMINAL)))
    arch["fsw.device_ok_mask"] = (t.copy(), np.full_like(t, full))
    arch["nav.attitude_source"] = (t.copy(), np.ones_like(t))
    arch["nav.nis_star_tracker"] = (t.copy(), np.full_like(t, 3.0))
    truth = [{"t_s": float(x), "q_err_deg": 0.05, "a_mean_km": 6621.0,
              "r_ECI_m_x": 6.621e6, "r_ECI_m_y": 0.0, "r_ECI_m_z": 0.0} for x in t]
    arch["orbit.rx_m"] = (t.copy(), np.full_like(t, 6.621e6 + 3.0))
    arch["orbit.ry_m"] = (t.copy(), np.full_like(t, 4.0))
    arch["orbit.rz_m"] = (t.copy(), np.zeros_like(t))
    events = [(0.0, _mode("ACQUIRE", "NOMINAL", "VNB acquired"))]
    return fc.Observations(events, arch, truth, tuple(harness.devices),
                           fc.watchdog_devices(harness)), t


def test_detections_name_the_check_and_its_delay(harness) -> None:
    obs, t = _obs(harness)
    v = fc.Verdicts()
    assert fc.detections(obs, 1.0, 200.0, v) == []  # a nominal loop: nothing fires
    obs.events += [(60.4, event("device_silent", device="gyro")),
                   (61.0, _mode("NOMINAL", "SAFE", "gyro failed")),
                   (80.2, event("device_recovered", device="gyro")),
                   (95.0, _mode("SAFE", "ACQUIRE", "rates damped, estimator healthy")),
                   (110.0, event("device_silent", device="wheel3"))]
    i_gyro = list(harness.devices).index("gyro")
    mask = obs.archive["fsw.device_ok_mask"][1]
    mask[(t >= 61) & (t < 80)] -= 1 << i_gyro
    src = obs.archive["nav.attitude_source"][1]
    src[(t >= 70) & (t < 75)] = 2.0
    nis = obs.archive["nav.nis_star_tracker"][1]
    nis[t == 66] = 50.0  # one sample above the gate: chance, not a detection
    flags = obs.archive["abep.fault_flags"][1]
    flags[(t >= 90) & (t < 93)] = 1.0
    rej = obs.archive["fsw.rejected_frames"][1]
    rej[t >= 100] = 7.0
    det = {d.check: d.t_s for d in fc.detections(obs, 60.0, 120.0, v)}
    assert det == {"watchdog gyro": 60.4, "mode NOMINAL->SAFE": 61.0,
                   "attitude source -> sun": 70.0, "mode SAFE->ACQUIRE": 95.0,
                   "PPU fault flag 0x01": 90.0, "frame checks (7 rejected)": 100.0,
                   "wheel failure (wheel3 watchdog)": 110.0}
    # gyro device health not listed separately: its watchdog already names it
    nis[t == 67] = 40.0
    det2 = {d.check: d.t_s for d in fc.detections(obs, 60.0, 120.0, v)}
    assert det2["NIS gate star tracker"] == 66.0
    assert fc.mode_reaction(obs, 60.0, 120.0) == "NOMINAL->SAFE->ACQUIRE"
    # the row's detection: the specific check, not the mode change it causes
    obs.events.insert(0, (60.4, _mode("NOMINAL", "SAFE", "gyro failed")))
    dets = fc.detections(obs, 60.0, 120.0, v)
    assert dets[0].check == "watchdog gyro"  # same time: the check before its consequence
    p = fc.primary(dets)
    assert p is not None and p.check == "watchdog gyro"
    only_mode = [fc.Detection("mode NOMINAL->ACQUIRE", 70.0)]
    assert fc.primary(only_mode) == only_mode[0]
    assert fc.primary([]) is None
    assert fc.mode_reaction(obs, 1.0, 60.0) == "-"
    assert fc.mode_reaction(obs, 0.0, 60.0) == "ACQUIRE->NOMINAL"
    # the FSW's actuator tracking checks, by their event lines
    obs.events += [(130.0, event("wheel_off_track", device="wheel2", dh_Nms=0.01,
                                 expected_Nms=1e-5, dt_s=1.0)),
                   (140.0, event("mtq_axis_failed", axis="y", reported_Am2=0.0,
                                 commanded_Am2=0.21))]
    det3 = {d.check: d.t_s for d in fc.detections(obs, 125.0, 150.0, v)}
    assert det3 == {"wheel tracking (wheel2)": 130.0, "dipole tracking (mtq y)": 140.0}


def test_recovery_time_and_excursions(harness) -> None:
    obs, _ = _obs(harness)
    v = fc.Verdicts(hold_s=10.0)
    # fault over [60, 90): SAFE until 100, ACQUIRE until 130, pointing back below 1 deg
    # from 125: recovered at 130, 40 s after the end of the fault
    obs.events += [(62.0, _mode("NOMINAL", "SAFE", "gyro failed")),
                   (100.0, _mode("SAFE", "ACQUIRE", "rates damped, estimator healthy")),
                   (130.0, _mode("ACQUIRE", "NOMINAL", "VNB acquired"))]
    assert obs.mode_at(61.9) == Mode.NOMINAL and obs.mode_at(62.0) == Mode.SAFE
    assert obs.mode_at(129.0) == Mode.ACQUIRE and obs.mode_at(130.0) == Mode.NOMINAL
    for r in obs.truth:
        if 61 <= r["t_s"] < 125:
            r["q_err_deg"] = 12.0 - 0.1 * (r["t_s"] - 61)
        if 70 <= r["t_s"] < 80:
            r["a_mean_km"] = 6621.0 - 0.025
    assert fc.recovery_s(obs, 90.0, 200.0, v) == pytest.approx(40.0)
    assert fc.recovery_s(obs, 90.0, 135.0, v) is None  # not held for 10 s in the window
    # back for a while, then lost again (140..145): the recovery is the last good stretch
    for r in obs.truth:
        if 140 <= r["t_s"] < 145:
            r["q_err_deg"] = 1.5
    assert fc.recovery_s(obs, 90.0, 200.0, v) == pytest.approx(55.0)
    ex = fc.excursions(obs, 60.0, 200.0)
    assert ex["max_pointing_deg"] == pytest.approx(12.0)
    assert ex["max_da_mean_m"] == pytest.approx(25.0)
    assert ex["max_nav_pos_err_m"] == pytest.approx(5.0)  # |(3, 4, 0)| m
    # never perturbed: recovered at once
    obs2, _ = _obs(harness)
    assert fc.recovery_s(obs2, 90.0, 200.0, v) == 0.0


def test_outputs_and_table(harness, tmp_path: Path) -> None:
    obs, _ = _obs(harness)
    obs.events.append((60.4, event("device_silent", device="gyro")))
    items = [fc.CampaignItem("sensor_off", (Fault.make("sensor_off", "gyro", 60.0, 30.0),),
                             60.0, 90.0, 180.0)]
    rows = fc.analyse(items, obs, fc.Verdicts(), baseline=(10.0, 60.0))
    assert [r["fault"] for r in rows] == ["baseline", "sensor_off"]
    assert rows[1]["detected_by"] == "watchdog gyro"
    assert rows[1]["delay_s"] == pytest.approx(0.4)
    assert rows[1]["recovered"] is True
    text = fc.format_table(rows)
    assert "watchdog gyro after 0.4 s" in text
    pj, pc = fc.write_outputs(rows, tmp_path, {"via": "test"})
    doc = json.loads(pj.read_text())
    assert doc["via"] == "test" and doc["rows"][1]["target"] == "gyro"
    assert len(pc.read_text().strip().splitlines()) == 3
    assert (tmp_path / "campaign.md").read_text().startswith("| fault |")
    assert "| `sensor_off` | gyro |" in fc.format_markdown(rows)


def test_cli_plan_and_bad_usage(capsys) -> None:
    from testbed.fault_cli import main

    assert main(["campaign", "--plan", "--kinds", "sensor_off,st_blind", "--fault-s", "20"]) == 0
    out = capsys.readouterr().out
    assert "star_tracker_1+star_tracker_2" in out and "2 faults" in out
    assert main(["campaign", "--kinds", "nonsense", "--out", "/nonexistent/x"]) == 2
    assert "unknown fault kind 'nonsense'" in capsys.readouterr().err


# --------------------------------------------------------------------------- closed loop

SHORT_KINDS = ("sensor_off", "st_blind", "wheel_off", "bus_drop", "ppu_trip")
#: the FSW check each fault of the short campaign must trip (ppu_trip: none can, the
#: FSW neither checks nor downlinks the PPU's fault flags; see docs/fault_campaign.md)
EXPECTED_CHECK = {"sensor_off": "watchdog gyro", "st_blind": "attitude source -> sun",
                  "wheel_off": "wheel failure (wheel1 watchdog)",
                  "bus_drop": "frame checks"}


@pytest.mark.long
def test_short_campaign_closed_loop(tmp_path: Path) -> None:
    res = fc.run_campaign(fc.CampaignSettings(
        out=tmp_path, kinds=SHORT_KINDS, fault_s=8.0, recover_s=100.0, settle_s=150.0,
        via="scenario", timeout_s=300.0))
    assert not res.errors, res.errors
    rows = {r["fault"]: r for r in res.rows}
    assert set(SHORT_KINDS) <= set(rows)
    base = rows.get("baseline")
    assert base is not None and base["start_mode"] == "NOMINAL"
    assert base["checks"] == []  # the quiet stretch: no check fires without a fault
    for kind, check in EXPECTED_CHECK.items():
        r = rows[kind]
        hits = [c for c in r["checks"] if c["check"].startswith(check)]
        assert hits, (kind, r["checks"])
        assert 0.0 <= hits[0]["delay_s"] < 8.0, (kind, hits)  # while the fault is active
    for kind in SHORT_KINDS:
        assert rows[kind]["recovered"], (kind, rows[kind])


@pytest.mark.slow
@pytest.mark.timeout(3600)  # 4 runs, 3720 s simulated: ~7 min on the loaded machine
def test_full_campaign_closed_loop(tmp_path: Path) -> None:
    res = fc.run_campaign(fc.CampaignSettings(out=tmp_path, via="scenario", timeout_s=1800.0))
    assert not res.errors, res.errors
    kinds = [r["fault"] for r in res.rows if r["fault"] != "baseline"]
    assert kinds == list(KINDS)
    rows = {r["fault"]: r for r in res.rows}
    for kind, check in {**EXPECTED_CHECK, "mtq_axis_off": "dipole tracking (mtq x)",
                        "wheel_stuck": "wheel tracking (wheel1)"}.items():
        assert any(c["check"].startswith(check) for c in rows[kind]["checks"]), kind


def test_archive_samples_outside_the_run_are_left_out() -> None:
    t = np.array([0.0, 1.0, 2.0, 5.76e8, 3.0])
    arch, bad = fc._in_run({"fsw.mode": (t, np.array([0.0, 2.0, 3.0, 1.0, 3.0]))}, 10.0)
    assert bad == 1
    assert arch["fsw.mode"][0].tolist() == [0.0, 1.0, 2.0, 3.0]
    assert arch["fsw.mode"][1].tolist() == [0.0, 2.0, 3.0, 3.0]


def test_cli_refuses_unknown_isolated_kind(capsys) -> None:
    from testbed.fault_cli import main

    assert main(["campaign", "--kinds", "wheel_off", "--isolate", "bogus",
                 "--out", "/nonexistent/x"]) == 2
    assert "--isolate: unknown fault kind 'bogus'" in capsys.readouterr().err


def test_split_runs_keeps_each_run_short() -> None:
    kinds = [f"k{i}" for i in range(22)]
    runs = fc.split_runs(kinds, 240.0, 120.0, 1500.0)  # 10 faults fit in one run
    assert [len(r) for r in runs] == [8, 7, 7]
    assert [k for r in runs for k in r] == kinds
    assert all(240.0 + 120.0 * len(r) <= 1500.0 for r in runs)
    assert fc.split_runs(kinds[:3], 240.0, 120.0, 1e6) == [kinds[:3]]
    assert fc.split_runs(kinds[:2], 240.0, 120.0, 10.0) == [["k0"], ["k1"]]  # one per run
    assert fc.split_runs([], 240.0, 120.0, 1500.0) == []


def test_campaign_runs_of_the_whole_vocabulary(harness, tmp_path: Path) -> None:
    runs = fc.campaign_runs(harness, fc.CampaignSettings(out=tmp_path))
    names = [name for name, _ in runs]
    assert names[-2:] == ["run_wheel_stuck", "run_bus_corrupt"] or names[-2:] == [
        "run_bus_corrupt", "run_wheel_stuck"]
    assert all(n.startswith("run") for n in names) and len(names) >= 4
    iso = {n: [it.kind for it in items] for n, items in runs[-2:]}
    assert iso == {"run_wheel_stuck": ["wheel_stuck"], "run_bus_corrupt": ["bus_corrupt"]}
    kinds = [it.kind for _, items in runs for it in items]
    assert sorted(kinds) == sorted(KINDS) and len(kinds) == len(KINDS)
    assert all(items[-1].window_end_s <= 1500.0 for _, items in runs)
    assert all(items[0].onset_s == 240.0 for _, items in runs)  # each run settles afresh
    one = fc.campaign_runs(harness, fc.CampaignSettings(
        out=tmp_path, kinds=("wheel_off", "bus_corrupt"), isolate=()))
    assert [(n, [it.kind for it in items]) for n, items in one] == [
        ("run", ["wheel_off", "bus_corrupt"])]
    with pytest.raises(fc.CampaignError, match="--isolate: unknown fault kind 'x'"):
        fc.campaign_runs(harness, fc.CampaignSettings(out=tmp_path, isolate=("x",)))


@pytest.mark.slow
def test_live_injection_campaign(tmp_path: Path) -> None:
    """The same verdicts with the faults injected live over Zenoh (ECI start)."""
    res = fc.run_campaign(fc.CampaignSettings(
        out=tmp_path, kinds=("sensor_off", "wheel_off"), fault_s=10.0, recover_s=80.0,
        settle_s=240.0, via="inject", timeout_s=280.0))
    assert not res.errors, res.errors
    rows = {r["fault"]: r for r in res.rows}
    for kind in ("sensor_off", "wheel_off"):
        r = rows[kind]
        # the window starts at the tick the simulator acknowledged (at or after the plan)
        assert r["onset_s"] >= 240.0 + 90.0 * ("sensor_off", "wheel_off").index(kind)
        assert any(c["check"].startswith(EXPECTED_CHECK[kind]) for c in r["checks"]), r
