"""Foxglove layouts made for a log: ``harness replay LOG --foxglove-layout FILE``.

A layout names message paths (``/tracking.e[1]``), so one written by hand fits only the logs
whose channels have those fields and widths (``docs/foxglove_layout.json`` once fitted only the
paper law's two-output runs, and drew +ρ without −ρ). ``layout`` builds one from what a log
holds (``read_summary``'s channel field widths, no data read): every output's error with ±ρ
where the law has a band and ±ψ where it has a funnel, every input, one plot per controller
internal, and the event log.

The JSON is Foxglove's layout file (Layouts → Import from file): ``configById`` (panel id
``"<panel type>!<name>"`` -> its settings), ``layout`` (a react-mosaic tree of
``{"direction", "first", "second", "splitPercentage"}`` whose leaves are panel ids),
``globalVariables``, ``userNodes``, ``linkedGlobalVariables``, ``playbackConfig``. A Plot path
``/topic.field[i]`` plots element i of a flat numeric array; ``.@negative`` (one of Foxglove's
path math modifiers) plots its negative, so ∓ρ needs no extra field in the log. ``RosOut`` is
the id of Foxglove's Log panel.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from el_harness import safeout

PATH = re.compile(r"(?P<topic>/\w+)\.(?P<field>\w+)\[(?P<index>\d+)\](?P<modifier>\.@\w+)?")
"""The message paths this module writes (``layout_paths`` parses them back)."""

_PLOT = {"showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
         "showPlotValuesInLegend": False, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240}
"""The settings of every plot panel (Foxglove's own defaults but a floating legend); ``isSynced``
keeps the panels on one time axis."""


def _path(topic: str, field: str, index: int, label: str, negative: bool = False) -> dict:
    value = f"{topic}.{field}[{index}]" + (".@negative" if negative else "")
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(title: str, paths: list[dict]) -> dict:
    return {"title": title, "paths": paths, **_PLOT}


def _elements(topic: str, field: str, width: int, have=()) -> list[dict]:
    """Each element of a field, and of its extremes since the previous message when the log has
    them (``min_<field>``, ``max_<field>``: the envelope of what the log's rate decimates)."""
    out = [_path(topic, field, i, f"{field}[{i}]") for i in range(width)]
    for bound in ("min", "max"):
        if f"{bound}_{field}" in have:
            out += [_path(topic, f"{bound}_{field}", i, f"{bound} {field}[{i}]") for i in range(width)]
    return out


def _extremes_of(name: str, fields) -> bool:
    """Whether ``name`` is the extremes field of another field of the same channel."""
    return name[:4] in ("min_", "max_") and name[4:] in fields


def _column(ids: list[str]):
    """Panels stacked top to bottom in equal heights."""
    if len(ids) == 1:
        return ids[0]
    return {"direction": "column", "splitPercentage": round(100 / len(ids), 3), "first": ids[0],
            "second": _column(ids[1:])}


def layout(fields: dict[str, dict[str, int]]) -> dict:
    """The layout for a log whose data channels have ``fields`` (topic -> field -> width).

    Left: the tracking errors (with ±ρ, ±ψ) above the inputs; right: one plot per field of
    ``/internals`` (ψ drawn with the errors instead) above the event log.
    """
    tracking, control, internals = fields.get("/tracking", {}), fields.get("/control", {}), fields.get("/internals", {})
    panels: dict[str, dict] = {}
    errors = _elements("/tracking", "e", tracking.get("e", 0), tracking)
    title = "Tracking error e"
    if "rho" in tracking:
        errors += [_path("/tracking", "rho", 0, "+rho"), _path("/tracking", "rho", 0, "-rho", negative=True)]
        title += " and band ±rho"
    if "psi" in internals:
        errors += [_path("/internals", "psi", 0, "+psi"), _path("/internals", "psi", 0, "-psi", negative=True)]
        errors += [_path("/internals", f"{b}_psi", 0, f"{b} psi") for b in ("min", "max") if f"{b}_psi" in internals]
        title += " and funnel ±psi"
    panels["Plot!tracking"] = _plot(title, errors)
    panels["Plot!control"] = _plot("Control u", _elements("/control", "u", control.get("u", 0), control))
    right = []
    for name, width in internals.items():
        if name == "psi" or _extremes_of(name, internals):
            continue
        pid = f"Plot!{name}"
        panels[pid] = _plot(name, _elements("/internals", name, width, internals))
        right.append(pid)
    panels["RosOut!events"] = {"title": "Events", "topicToRender": "/events", "searchTerms": [], "minLogLevel": 1}
    right.append("RosOut!events")
    tree = {"direction": "row", "splitPercentage": 60, "first": _column(["Plot!tracking", "Plot!control"]),
            "second": _column(right)}
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1}, "layout": tree}


def layout_paths(data: dict) -> list[str]:
    """Every message path a layout's plot panels draw (what must exist in the log)."""
    return [p["value"] for pid, cfg in data["configById"].items() if pid.startswith("Plot!") for p in cfg["paths"]]


def text(data: dict) -> str:
    return json.dumps(data, indent=2, ensure_ascii=False) + "\n"


def write(log, path, *, force: bool = False) -> Path:
    """Writes the layout for ``log`` to ``path`` (``safeout.write_new``: an existing file only with
    ``force``)."""
    from el_harness.log import read_summary

    fields = {topic: ch["fields"] for topic, ch in read_summary(log)["channels"].items() if ch["fields"]}
    body = text(layout(fields)).encode()
    path = Path(path)
    safeout.write_new(path, lambda fh: fh.write(body), force=force)
    return path
