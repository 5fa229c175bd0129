"""The plain-text table ``prtusd inspect`` prints on a terminal, from the inspection document.

:func:`format_table` turns the document of
:func:`prtusd.tools.inspection.inspect_stage` into aligned text: one row per
mesh (triangles, UV primvar, mode, texture size, bands, channels,
precision, T0/T1/texture/file bytes, state with T1's), the reasons of what
is not fresh, the decisions, the materials and their users, the light, the
cameras, the de-instanced prims and a summary line of the counts and bytes. :func:`decision_lines`
gives one line per recorded decision (``bands 4 (error 0.61 % ≤ 1 %, max
5): <reason>``, in :data:`prtusd.usd.schema.DECISION_ORDER`);
:func:`human_bytes` prints sizes in binary units. It only formats: every
figure and state comes from the document, which ``--json`` prints as it is.
"""

from __future__ import annotations

import os
from typing import Any

from prtusd.usd import schema

# --------------------------------------------------------------------------
# the table


def human_bytes(n: int) -> str:
    """``1536`` → ``"1.5 KiB"`` (binary units, one decimal)."""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{n} B"  # pragma: no cover


def _table(headers: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(str(r[i])) for r in [headers] + rows) for i in range(len(headers))]

    def line(cells):
        parts = [str(c).rjust(w) if i in right else str(c).ljust(w)
                 for i, (c, w) in enumerate(zip(cells, widths))]
        return "  ".join(parts).rstrip()

    return [line(headers)] + [line(r) for r in rows]


def _figure(x, scale: float = 1.0) -> str:
    """A number with 3 significant digits (``0.0061`` → ``0.0061``); anything else as ``str``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    return f"{float(x) * scale:.3g}"


def _decision_figures(name: str, entry: dict[str, Any]) -> list[str]:
    """The figures of one decision entry, as short phrases (the known keys of each decision)."""
    parts = []
    if name == "bands":
        if "error" in entry and "target" in entry:
            try:
                rel = "≤" if float(entry["error"]) <= float(entry["target"]) else ">"
            except (TypeError, ValueError):
                rel = "vs"
            parts.append(f"error {_figure(entry['error'], 100)} % {rel} {_figure(entry['target'], 100)} %")
        elif "error" in entry:
            parts.append(f"error {_figure(entry['error'], 100)} %")
        if "max" in entry:
            parts.append(f"max {_figure(entry['max'])}")
    elif name == "resolution":
        if "area" in entry:
            parts.append(f"area {_figure(entry['area'])}")
        if "density" in entry:
            parts.append(f"density {_figure(entry['density'])}")
    elif name == "samples":
        parts.append("mean rays per texel")
        if "cap" in entry:
            parts.append(f"cap {_figure(entry['cap'])}")
        if "tolerance" in entry:
            parts.append(f"tolerance {_figure(entry['tolerance'])}")
        if "saved" in entry:
            parts.append(f"{_figure(entry['saved'], 100)} % of the cap saved")
    else:
        known = {"value", "reason", "light"}
        parts += [f"{k} {_figure(v)}" for k, v in sorted(entry.items())
                  if k not in known and not isinstance(v, (dict, list))]
    return parts


def decision_lines(decisions: dict[str, Any] | None) -> list[str]:
    """One line per recorded decision: name, value, figures, reason.

    ``bands 4 (error 0.61 % ≤ 1 %, max 5): <reason>``; decisions come in
    :data:`prtusd.usd.schema.DECISION_ORDER`, then any others by name. Entries
    may lack any key (older layers, forced settings); booleans print as
    ``on``/``off``; the ``light`` entry of ``bands`` (an object) is left to
    the JSON document.

    Parameters
    ----------
    decisions : dict or None
        ``TransferRecord.decisions_dict``; None or ``{}`` give no lines.
    """
    if not decisions:
        return []
    names = [n for n in schema.DECISION_ORDER if n in decisions]
    names += sorted(n for n in decisions if n not in schema.DECISION_ORDER)
    lines = []
    for name in names:
        entry = decisions[name]
        if not isinstance(entry, dict):
            lines.append(f"{name} {_figure(entry)}")
            continue
        value = entry.get("value")
        shown = "" if value is None else (" on" if value is True else " off" if value is False
                                          else f" {_figure(value)}")
        parts = _decision_figures(name, entry)
        line = f"{name}{shown}" + (f" ({', '.join(parts)})" if parts else "")
        reason = entry.get("reason")
        lines.append(line + (f": {reason}" if reason else ""))
    return lines


def _color(c) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in c) + ")"


def format_table(doc: dict[str, Any]) -> str:
    """The document of :func:`prtusd.tools.inspection.inspect_stage` as aligned plain text."""
    time = "default time" if doc["time"] is None else f"time {doc['time']:g}"
    out = [f"stage {doc['stage']}  (upAxis {doc['upAxis']}, {doc['metersPerUnit']:g} m/unit, {time})", ""]
    rows, notes = [], []
    for m in doc["meshes"]:
        uv = m["uv"]
        uv_cell = "-" if not uv["primvar"] else (
            f"{uv['primvar']} " + ("ok" if uv["present"] and uv["lengthOk"] else
                                   "missing" if not uv["present"] else "bad length"))
        prt = m["prt"]
        t0 = prt["transfer"] if prt else None
        has_header = t0 is not None and t0["width"] is not None
        rows.append([
            m["path"], str(m["triangles"]), uv_cell,
            prt["mode"] if prt else "-",
            f"{t0['width']}x{t0['height']}" if has_header else "-",
            str(prt["bands"]) if prt else "-",
            str(t0["channels"]) if has_header else "-",
            t0["precision"] if has_header else (prt["precision"] if prt else "-"),
            human_bytes(m["transferBytes"]) if prt else "-",
            human_bytes(m["interreflectionBytes"]) if prt else "-",
            human_bytes(m["textureBytes"]) if prt else "-",
            human_bytes(m["fileBytes"]) if prt else "-",
            m["state"] + ("" if not prt or not prt["interreflection"] else
                          f" (+T1 {prt['interreflection']['state']})"),
        ])
        if m["reason"]:
            notes.append(f"  {m['path']}: {m['state']}: {m['reason']}")
        t1 = prt["interreflection"] if prt else None
        if t1 is not None and t1["reason"]:
            notes.append(f"  {m['path']}: T1 {t1['state']}: {t1['reason']}")
        if prt and prt.get("decisionsError"):
            notes.append(f"  {m['path']}: {prt['decisionsError']}")
    out += _table(["MESH", "TRIS", "UV", "MODE", "TEXTURE", "BANDS", "CH", "PREC", "T0BYTES", "T1BYTES",
                   "TEXBYTES", "FILEBYTES", "STATE"], rows, right={1, 5, 6, 8, 9, 10, 11})
    out += notes
    decided = [(m["path"], decision_lines(m["prt"]["decisions"])) for m in doc["meshes"] if m["prt"]]
    decided = [(path, lines) for path, lines in decided if lines]
    if decided:
        out += ["", "decisions"]
        for path, lines in decided:
            out.append(f"  {path}")
            out += [f"    {line}" for line in lines]

    materials: dict[Any, tuple[dict, list[str]]] = {}
    for m in doc["meshes"]:
        for mat in m["materials"]:
            key = mat["path"] or (mat["source"], tuple(mat["diffuseColor"]))
            materials.setdefault(key, (mat, []))[1].append(m["path"])
    if materials:
        out.append("")
        mrows = [[mat["path"] or f"({mat['source']})", mat["source"],
                  os.path.basename(mat["diffuseTexture"]) if mat["diffuseTexture"] else _color(mat["diffuseColor"]),
                  f"{mat['roughness']:.2f}", f"{mat['metallic']:.2f}", ", ".join(users)]
                 for mat, users in materials.values()]
        out += _table(["MATERIAL", "SOURCE", "DIFFUSE", "ROUGH", "METAL", "USED BY"], mrows, right={3, 4})

    opened = doc.get("openedInstances") or []
    if opened:
        out += ["", "de-instanced (instanceable = false over an instance)"]
        out += [f"  {item['path']}: {item['reason']}" for item in opened]
    kept = doc.get("keptInstances") or []
    if kept:
        out += ["", "kept instanced"]
        out += [f"  {item['path']}: {item['reason']}" for item in kept]

    out.append("")
    dome = doc["dome"]
    if dome["default"]:
        out.append("light   default environment (constant white dome, radiance 1)")
    else:
        tex = dome["texture"] or "constant"
        out.append(f"light   {dome['path']}  texture {tex}  scale {_color(dome['scale'])}")
    for light in doc["otherLights"]:
        state = f"sun by the {light['sunPath']} path" if "sunPath" in light else \
            "read" if light.get("supported") else "not supported, ignored"
        close = light.get("closePrims")
        if close:
            state += f"; close to {', '.join(c['prim'] for c in close[:3])}{' …' if len(close) > 3 else ''}: approximate"
        out.append(f"light   {light['path']}  {light['type']} ({state})")
    for cam in doc["cameras"]:
        out.append(f"camera  {cam['path']}  {cam['projection']} {cam['focalLength']:g} mm"
                   + ("  (primary)" if cam["primary"] else ""))
    if not doc["cameras"]:
        out.append("camera  none")

    c = doc["counts"]
    out += ["", f"{len(doc['meshes'])} meshes: {c['fresh']} fresh, {c['stale']} stale, {c['missing']} missing, "
                f"{c['unbaked']} unbaked; textureBytes {human_bytes(doc['textureBytes'])} "
                f"({doc['textureBytes']}: T0 {doc['transferBytes']}, T1 {doc['interreflectionBytes']}), "
                f"fileBytes {human_bytes(doc['fileBytes'])} ({doc['fileBytes']})"]
    analytic = (doc.get("modeCounts") or {}).get(schema.MODE_ANALYTIC, 0)
    if analytic:
        out[-1] += f"; {analytic} analytic (no texture)"
    t1c = doc.get("interreflectionCounts") or {}
    if any(t1c.values()):
        out[-1] += (f"; inter-reflection (T1): {t1c['fresh']} fresh, {t1c['stale']} stale, "
                    f"{t1c['missing']} missing")
    return "\n".join(out)
