"""The text of the title card, the end card and the contact sheet of a run.

Plain ASCII plus the middle dot: Pillow's built-in font has no superscripts or dashes.
"""

from __future__ import annotations

from planner.heuristics import METHOD_LABELS
from twin.runlog import RunData

METHODS = {**METHOD_LABELS, "sdf": "SDF-Pack (SDF-Min)"}


def _container(run: RunData) -> str:
    c = run.run.get("container", {})
    sides = [float(c.get(k, 0.0)) * 100 for k in ("width", "depth", "height")]
    return " x ".join(f"{s:g}" for s in sides) + " cm"


def title_lines(run: RunData) -> list[str]:
    """Method, order, objects and container of the run (the first line is the heading)."""
    cfg = run.run.get("config", {})
    method = str(cfg.get("method", "?"))
    objects = len(run.run.get("sequence", []))
    limit = cfg.get("max_objects")
    packing = f"{objects}-object sequence" + (f", up to {limit} packed" if limit else "")
    source = run.run.get("objects_spec", "builtin")
    return [METHODS.get(method, method),
            f"{cfg.get('order', '?')} order · buffer {cfg.get('buffer_size', '?')}",
            f"{packing} ({source} objects)",
            f"container {_container(run)} · {run.run.get('mode', '?')} mode"]


def end_lines(run: RunData) -> list[str]:
    """The run's metrics: packed volume, compactness, objects and drift."""
    m = run.metrics
    lines = ["Result",
             f"packed volume {float(m.get('packed_volume', 0.0)) * 1e6:,.0f} cm3",
             f"compactness {float(m.get('compactness', 0.0)):.3f}",
             f"objects {int(m.get('count', 0))} packed · {int(m.get('failed', 0))} failed"]
    if "drift_median" in m:
        lines.append(f"drift {float(m['drift_median']) * 1e3:.1f} mm median · "
                     f"{float(m.get('drift_max', 0.0)) * 1e3:.1f} mm max")
    return lines


def step_label(run: RunData, index: int, volume: float) -> str:
    """A contact-sheet tile's label: the step, its object and the volume packed after it."""
    step = run.steps[index] if 0 <= index < len(run.steps) else {}
    name = (step.get("placement") or {}).get("object_name") or "no placement"
    return f"step {index}: {name}\n{volume * 1e6:,.0f} cm3 packed"


def sheet_title(run: RunData) -> str:
    """One line over a contact sheet."""
    head, order, packing, container = title_lines(run)
    return f"{head} · {order} · {packing} · {container}"


def packed_volumes(run: RunData) -> list[float]:
    """Volume [m^3] packed after each step (successful placements' object volumes)."""
    objects, volume, volumes = run.run.get("objects", {}), 0.0, []
    for step in run.steps:
        name = (step.get("placement") or {}).get("object_name")
        if step.get("success") and name in objects:
            volume += float(objects[name].get("volume", 0.0))
        volumes.append(volume)
    return volumes
