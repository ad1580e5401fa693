"""A panel of the paper: its scenes, the outcome the paper states, and how a reproduction of it is
measured, judged and drawn.

A panel's verdict comes from its criteria (:class:`Check`), each a sign, an ordering, an
alternation or a trend read off the measured numbers: "reproduced" when every criterion holds,
"not reproduced" when no core criterion holds (the panel's defining claim), "partly" otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

VERDICTS = ("reproduced", "partly", "not reproduced")
DISCUSSION_DIR = Path(__file__).resolve().parent / "discussion"


class ReproduceError(ValueError):
    """Bad input to a reproduction: an unknown panel, a missing scene file (one line, exit status 2)."""


class MeasureError(ValueError):
    """The runs of a panel do not hold what its measurement needs (a run missing from a sweep)."""


@dataclass
class PanelRun:
    """One run of a panel. scene: the scene file it comes from (name under the scenes folder);
    name: the run name; params: what the run's scene sets, in the physics' words (see
    :func:`lcewarp.reproduce.runs.scene_parameters`: intensity mW/cm^2, light_from, theta deg,
    size um, temperature degC, spacing um, delta deg, light_on [[start, end]] s, ...); result: the
    run's :class:`lcewarp.runner.Result` (or anything with time (T,) s, tip (T, P, 3) um, twist
    (T, P) deg, structure_names and rest_centers (P, 2) um); arms: for a jointed shape, the arm-end
    trajectories (:func:`lcewarp.reproduce.runs.arm_trajectories`), else None; status: "ran",
    "resumed", "reused" or "failed: <why>"."""

    scene: str
    name: str
    params: dict
    result: object = None
    arms: dict | None = None
    status: str = ""

    @property
    def time(self) -> np.ndarray:
        return np.asarray(self.result.time, dtype=np.float64)

    @property
    def tip(self) -> np.ndarray:
        return np.asarray(self.result.tip, dtype=np.float64)

    @property
    def twist(self) -> np.ndarray:
        return np.asarray(self.result.twist, dtype=np.float64)

    @property
    def rest_centers(self) -> np.ndarray:
        return np.asarray(self.result.rest_centers, dtype=np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class Check:
    """One criterion of a panel: what it states, whether it holds, the numbers behind it; core
    criteria carry the panel's defining claim."""

    name: str
    ok: bool
    detail: str = ""
    core: bool = True


def decide(checks: list[Check]) -> tuple[str, str]:
    """(verdict, one-line reason) from a panel's criteria (see the module docstring)."""
    if not checks:
        return "not reproduced", "no criterion could be evaluated"
    failed = [c for c in checks if not c.ok]
    if not failed:
        return "reproduced", f"all {len(checks)} criteria hold"
    shown = "; ".join(f"{c.name} ({c.detail})" if c.detail else c.name for c in failed)
    core = [c for c in checks if c.core]
    if core and not any(c.ok for c in core):
        return "not reproduced", f"fails: {shown}"
    return "partly", f"{len(checks) - len(failed)} of {len(checks)} criteria hold; fails: {shown}"


def read_discussion(panel_id: str, folder: Path = DISCUSSION_DIR) -> str:
    """The discussion of a panel: the text of discussion/<panel>.md, or "" if there is none."""
    path = Path(folder) / f"{panel_id}.md"
    return path.read_text(encoding="utf-8").strip() if path.is_file() else ""


@dataclass(frozen=True)
class Panel:
    """A panel of the paper. id: e.g. "fig3ab"; figure: e.g. "Fig. 3a-b"; scenes: its scene files
    (names under the scenes folder; a sweep file expands into its runs); outcome: what the paper
    shows, in our words; measure(runs) -> {name: number | text | list}; checks(measures) -> the
    criteria; plot(runs, path) draws the figure; discussion: what was tried and why a difference
    remains (discussion/<id>.md when present)."""

    id: str
    figure: str
    scenes: tuple
    outcome: str
    measure: Callable
    checks: Callable
    plot: Callable
    discussion: str | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.discussion is None:
            object.__setattr__(self, "discussion", read_discussion(self.id))

    def verdict(self, measures: dict) -> tuple[str, str]:
        """("reproduced" | "partly" | "not reproduced", one-line reason) of measured numbers."""
        return decide(self.checks(measures))
