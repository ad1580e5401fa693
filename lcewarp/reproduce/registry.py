"""The panels of the paper that ``lcewarp reproduce`` knows, in the paper's order, and the choice
of panels by id (an unknown id is refused naming the known ones and the nearest)."""

from __future__ import annotations

import difflib

from lcewarp.reproduce import arrays, shapes, single
from lcewarp.reproduce.panel import Panel, ReproduceError

PANELS: dict[str, Panel] = {p.id: p for p in (*single.PANELS, *arrays.PANELS, *shapes.PANELS)}


def panel_ids() -> list[str]:
    return list(PANELS)


def select(ids=None) -> list[Panel]:
    """The panels of ``ids`` (None or empty: all), in the paper's order, each once;
    ReproduceError for an unknown id (the known ones listed, the nearest suggested)."""
    if not ids:
        return list(PANELS.values())
    unknown = [i for i in ids if i not in PANELS]
    if unknown:
        guesses = difflib.get_close_matches(unknown[0], PANELS, n=1, cutoff=0.5)
        hint = f"did you mean {guesses[0]}? " if guesses else ""
        raise ReproduceError(f"unknown panel {unknown[0]!r}: {hint}known panels: {', '.join(PANELS)}")
    chosen = set(ids)
    return [p for p in PANELS.values() if p.id in chosen]
