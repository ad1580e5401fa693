"""Reproducing the paper figure by figure (Li et al., Nature 2022, doi 10.1038/s41586-022-04561-z).

    report = lcewarp.reproduce.reproduce(["fig2", "fig3ab"], device="cuda", voxel=6.0)
    report["fig3ab"].verdict, report["fig3ab"].measures

Every panel (:data:`PANELS`) names its scene files under scenes/paper/, states the paper's
outcome, measures named numbers from its runs' tip (T, P, 3) um and twist (T, P) deg, decides a
verdict from criteria that are signs, orderings, alternations and trends of those numbers
("reproduced", "partly", "not reproduced"), draws a figure and carries a discussion (the text
of lcewarp/reproduce/discussion/<panel>.md, if present). :func:`reproduce` runs the chosen
panels' scenes (sweeps expanded into their runs) one after the other on one device, reusing
finished runs and continuing interrupted ones, and writes the report (docs/reproduction.md) with
the figures beside it (docs/reproduction/<panel>.png).

Modules: :mod:`~lcewarp.reproduce.panel` (Panel, PanelRun, Check, the verdict rule),
:mod:`~lcewarp.reproduce.measures` (shared measurements and their two conventions),
:mod:`~lcewarp.reproduce.single` (Fig. 2-3), :mod:`~lcewarp.reproduce.arrays` (Fig. 4, Supp.
Figs. 29-30), :mod:`~lcewarp.reproduce.shapes` (Fig. 5, heating), :mod:`~lcewarp.reproduce.registry`
(the panels by id), :mod:`~lcewarp.reproduce.runs` (planning and running),
:mod:`~lcewarp.reproduce.figures`, :mod:`~lcewarp.reproduce.report` and
:mod:`~lcewarp.reproduce.api` (:func:`reproduce`).
"""

from lcewarp.reproduce.api import default_scenes_dir, reproduce
from lcewarp.reproduce.panel import VERDICTS, Check, MeasureError, Panel, PanelRun, ReproduceError, decide
from lcewarp.reproduce.registry import PANELS, panel_ids, select
from lcewarp.reproduce.report import NOT_RUN, PanelReport, Report

__all__ = [
    "NOT_RUN",
    "PANELS",
    "VERDICTS",
    "Check",
    "MeasureError",
    "Panel",
    "PanelReport",
    "PanelRun",
    "Report",
    "ReproduceError",
    "decide",
    "default_scenes_dir",
    "panel_ids",
    "reproduce",
    "select",
]
