"""The vleo-hil MAVLink 2 dialect: XML derived from the dictionary, Python from mavgen.

``icd/vleo_hil.xml`` includes ``common.xml`` (so every standard
message works) and adds the custom messages of :data:`icd.teledict.CUSTOM_MESSAGES`
(ids 42100-42199, MAVLink 2 only) and the vleo-hil ``MAV_CMD`` entries.
The XML is rendered by :func:`render_xml` from the dictionary.

The Python module pymavlink's mavgen makes from that XML (with the ``common.xml``,
``standard.xml`` and ``minimal.xml`` that ship inside pymavlink) is checked in as
``icd/mavlink_vleo_hil.py``, so neither the OBC nor the ground runs mavgen; the tests
check that both committed files match what the dictionary and mavgen give now.
``python -m icd.dialect`` rewrites both after a dictionary change.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import shutil
import tempfile
from pathlib import Path
from types import ModuleType
from xml.sax.saxutils import escape

from icd import teledict as td

XML_PATH = Path(__file__).with_name("vleo_hil.xml")
DIALECT_NAME = "vleo_hil"
#: the committed mavgen output (module icd.mavlink_vleo_hil)
MODULE_NAME = "mavlink_vleo_hil"
MODULE_PATH = Path(__file__).with_name(f"{MODULE_NAME}.py")
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")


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
    """The dialect XML derived from :mod:`icd.teledict`."""
    lines = ['<?xml version="1.0"?>', "<mavlink>",
             "  <!-- vleo-hil dialect. GENERATED from icd/teledict.py by",
             "       `python -m icd.dialect`; do not edit by hand. -->",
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
        os.chmod(py, 0o644)  # whatever the umask: writable by us only
        os.replace(py, final)  # atomic: concurrent processes never see half a file
    return final


def write_module(path: Path = MODULE_PATH) -> None:
    """Regenerate the committed dialect module from the committed XML (runs mavgen)."""
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy(generate(Path(tmp)), path)


def load() -> ModuleType:
    """The generated dialect module (the committed ``icd.mavlink_vleo_hil``)."""
    return importlib.import_module(f"icd.{MODULE_NAME}")


if __name__ == "__main__":  # pragma: no cover
    write_xml()
    write_module()
    print(f"wrote {XML_PATH} and {MODULE_PATH}")
