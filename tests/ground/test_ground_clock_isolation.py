"""ground/ reads the host clock only through ground/wallclock.py (which uses
vleo_hil.clock); the FSW side never reads it."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_CLOCK = re.compile(r"^\s*(import time|from time import)|time\.(time|monotonic|perf_counter)"
                    r"\(|datetime\.(now|utcnow|today)\(|date\.today\(", re.M)


def _offenders(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(ROOT)) for p in paths if _CLOCK.search(p.read_text())]


def test_ground_reads_the_host_clock_only_through_vleo_hil_clock() -> None:
    files = list((ROOT / "ground").rglob("*.py"))
    assert files and _offenders(files) == []
    assert _offenders([ROOT / "vleo_hil" / "clock.py"])  # the pattern does match
    assert "from vleo_hil.clock import" in (ROOT / "ground" / "wallclock.py").read_text()


def test_fsw_comms_never_reads_the_clock() -> None:
    # icd/mavlink_vleo_hil.py is pymavlink's generated code (its own signing timestamps)
    icd = [p for p in (ROOT / "icd").rglob("*.py") if p.name != "mavlink_vleo_hil.py"]
    assert _offenders(list((ROOT / "fsw" / "comms").rglob("*.py")) + icd) == []
    code = ("import sys, fsw.comms.link; "
            "print(sorted(m for m in sys.modules if m.startswith(('ground', 'icd'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=60).stdout
    mods = ast.literal_eval(out)  # a printed list of module names
    assert "ground.wallclock" not in mods and "ground.station" not in mods
    assert "icd.dialect" in mods and "icd.teledict" in mods
