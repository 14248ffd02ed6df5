"""The vleo-hil MAVLink 2 dialect: XML derived from the dictionary, Python from mavgen.

``ground/vleo_hil.xml`` includes ``common.xml`` (so every standard
message works) and adds the custom messages of :data:`ground.teledict.CUSTOM_MESSAGES`
(ids 42100-42199, MAVLink 2 only) and the vleo-hil ``MAV_CMD`` entries.
The XML is rendered by :func:`render_xml` from the dictionary; the committed
file is checked against it by the tests (``python -m ground.dialect`` rewrites it).

:func:`load` runs pymavlink's mavgen on that XML (with the ``common.xml``,
``standard.xml`` and ``minimal.xml`` that ship inside pymavlink, so no network is
needed) into a cache directory keyed by the hash of the inputs, and imports the
generated module. The cache directory is ``$VLEO_HIL_CACHE/mavlink`` or
``~/.cache/vleo-hil/mavlink``. Code is imported from it only when the module file
and its directory are ours and writable by nobody else (:func:`_trusted`); when the
cache cannot be used (read-only home, a directory of another user) the module is
generated into a fresh private temporary directory (``mkdtemp``, 0700) for this
process: never a predictable shared path, never a module this process did not
write or check.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import stat
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType
from xml.sax.saxutils import escape

from ground import teledict as td

XML_PATH = Path(__file__).with_name("vleo_hil.xml")
DIALECT_NAME = "vleo_hil"
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
_lock = threading.Lock()
_module: ModuleType | None = None


def _custom_fields(m: td.CustomMessage) -> list[tuple[str, str, str, str]]:
    fields: list[tuple[str, str, str, str]] = [
        ("uint64_t", "t_ns", "ns", "Sample time, simulation ns since the run epoch")]
    fields += list(m.extra_fields)
    for c in td.CHANNELS:
        if c.mav_msg == m.name and c.mav_field not in {f[1] for f in fields}:
            fields.append((c.mav_type, c.mav_field, "" if c.unit == "-" else c.unit,
                           f"{c.description} [{c.name}]"))
    return fields


#: The dialect's own number (``<dialect>``); common.xml and the other dialects shipped
#: with pymavlink use 0-2 (a test checks them all).
DIALECT_NUMBER = 42


def render_xml() -> str:
    """The dialect XML derived from :mod:`ground.teledict`."""
    lines = ['<?xml version="1.0"?>', "<mavlink>",
             "  <!-- vleo-hil dialect. GENERATED from ground/teledict.py by",
             "       `python -m ground.dialect`; do not edit by hand. -->",
             f"  <!-- message id range {td.MSG_ID_FIRST} - {td.MSG_ID_LAST} "
             "(42000-42001 are icarous.xml) -->",
             "  <include>common.xml</include>", "  <version>3</version>",
             f"  <dialect>{DIALECT_NUMBER}</dialect>", "  <enums>",
             '    <enum name="MAV_CMD">']
    for c in td.COMMANDS:
        if c.standard:
            continue
        lines.append(f'      <entry value="{c.mav_cmd}" name="VLEO_CMD_{c.name}" '
                     f'hasLocation="false" isDestination="false">')
        lines.append(f"        <description>{escape(c.description)}"
                     f"{' (hazardous)' if c.hazardous else ''}</description>")
        for i, p in enumerate(c.params, start=1):
            unit = f' units="{escape(p.unit)}"' if p.unit != "-" else ""
            lines.append(f'        <param index="{i}" label="{escape(p.name)}"{unit} '
                         f'minValue="{p.lo:g}" maxValue="{p.hi:g}">{escape(p.description)}'
                         "</param>")
        for i in range(len(c.params) + 1, 8):
            lines.append(f'        <param index="{i}" reserved="true" default="0"/>')
        lines.append("      </entry>")
    lines += ["    </enum>", "  </enums>", "  <messages>"]
    for m in td.CUSTOM_MESSAGES:
        lines.append(f'    <message id="{m.msg_id}" name="{m.name}">')
        lines.append(f"      <description>{escape(m.description)}</description>")
        for typ, name, units, desc in _custom_fields(m):
            u = f' units="{escape(units)}"' if units else ""
            lines.append(f'      <field type="{typ}" name="{name}"{u}>{escape(desc)}</field>')
        lines.append("    </message>")
    lines += ["  </messages>", "</mavlink>", ""]
    return "\n".join(lines)


def write_xml(path: Path = XML_PATH) -> None:
    """Regenerate the committed dialect XML from the dictionary."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_xml(), encoding="utf-8")


def _pymavlink_dialects_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def cache_dir() -> Path:
    """Where generated dialect modules are kept."""
    base = os.environ.get("VLEO_HIL_CACHE")
    root = Path(base) if base else Path.home() / ".cache" / "vleo-hil"
    return root / "mavlink"


def _input_hash() -> str:
    h = hashlib.sha256()
    h.update(XML_PATH.read_bytes())
    src = _pymavlink_dialects_dir()
    for name in _INCLUDES:
        h.update((src / name).read_bytes())
    import pymavlink

    h.update(str(getattr(pymavlink, "__version__", "")).encode())
    return h.hexdigest()[:16]


def generate(out_dir: Path) -> Path:
    """Run mavgen (MAVLink 2, Python 3, validated) on the dialect; return the .py path."""
    from pymavlink.generator import mavgen

    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        work = Path(tmp)
        shutil.copy(XML_PATH, work / f"{DIALECT_NAME}.xml")
        src = _pymavlink_dialects_dir()
        for name in _INCLUDES:
            shutil.copy(src / name, work / name)
        out_base = work / DIALECT_NAME
        opts = mavgen.Opts(str(out_base), wire_protocol="2.0", language="Python3",
                           validate=True, strict_units=False)
        with contextlib.redirect_stdout(io.StringIO()) as log:
            ok = mavgen.mavgen(opts, [str(work / f"{DIALECT_NAME}.xml")])
        py = work / f"{DIALECT_NAME}.py"
        if ok is False or not py.exists():
            raise RuntimeError(f"mavgen failed on {XML_PATH}:\n{log.getvalue()}")
        final = out_dir / f"{DIALECT_NAME}.py"
        os.chmod(py, 0o644)  # whatever the umask: writable by us only (see _trusted)
        os.replace(py, final)  # atomic: concurrent processes never see half a file
    return final


def _trusted(path: Path) -> bool:
    """``path`` is ours, no symlink, and closed to writes by group and others."""
    try:
        st = path.lstat()
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & 0o022 and not stat.S_ISLNK(st.st_mode)


def _cache_ok(d: Path, py: Path) -> bool:
    """The module, its directory and the cache directory are :func:`_trusted`: nobody
    else can have put code there."""
    return all(_trusted(p) for p in (d.parent, d, py)) and stat.S_ISREG(py.lstat().st_mode)


def _import(py: Path, name: str) -> ModuleType:
    modname = f"_vleo_hil_mavlink_{name}"
    spec = importlib.util.spec_from_file_location(modname, py)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise RuntimeError(f"cannot import generated dialect {py}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)
    return mod


def load() -> ModuleType:
    """The generated dialect module (generated on first use, then cached)."""
    global _module
    with _lock:
        if _module is not None:
            return _module
        h = _input_hash()
        d = cache_dir() / h
        py = d / f"{DIALECT_NAME}.py"
        try:
            if not py.exists():
                generate(d)
            usable = _cache_ok(d, py)
        except OSError:  # read-only or missing home
            usable = False
        if not usable:
            # a fresh private directory of this process (mkdtemp: 0700, unpredictable)
            d = Path(tempfile.mkdtemp(prefix="vleo-hil-mavlink-")) / h
            py = generate(d)
        _module = _import(py, d.name)
        return _module


if __name__ == "__main__":  # pragma: no cover
    write_xml()
    print(f"wrote {XML_PATH}")
