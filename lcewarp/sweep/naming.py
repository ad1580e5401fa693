"""How a sweep writes values: as TOML source text (its ``--set`` overrides), in run names, and in
the cells of its summary table; and the rules a run name follows."""

from __future__ import annotations

import json
import math
import re

PLACEHOLDER = re.compile(r"\{([^{}]*)\}")  # {sweep}, {index} or {<key>} in a name template
_NOT_IN_NAME = re.compile(r"[^A-Za-z0-9_.+-]+")  # what simulation.name (and file names) may not hold
MAX_NAME = 200  # characters of a run name (file names are limited to 255 bytes)


def toml_literal(v) -> str:
    """A value as TOML source text (what ``--set KEY=VALUE`` parses back to the same value)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else ("nan" if math.isnan(v) else repr(v))
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_literal(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"not a TOML value: {v!r}")


def _name_text(v) -> str:
    """A value as it appears in a run name: floats in shortest round-trip form (15.8, 1.0)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return toml_literal(v)
    if isinstance(v, list):
        return ",".join(_name_text(x) for x in v)
    if isinstance(v, dict):
        return ",".join(f"{k}={_name_text(x)}" for k, x in v.items())
    return str(v)


def sanitize_name(text: str) -> str:
    """Characters a run name (simulation.name, a file name) may not hold become '_'."""
    return _NOT_IN_NAME.sub("_", text).strip("_")


def run_name(name: str, template: str | None, index: int, values: dict) -> str:
    """The name of run ``index`` of sweep ``name``: ``<name>__<key>_<value>__...`` in the order of
    the keys, or the template filled in; what a name may not hold becomes '_'."""
    if template is None:
        text = name + "".join(f"__{k}={_name_text(v)}" for k, v in values.items())
    else:
        fill = {"sweep": name, "index": str(index), **{k: _name_text(v) for k, v in values.items()}}
        text = PLACEHOLDER.sub(lambda m: fill[m.group(1)], template)
    return sanitize_name(text)


def param_text(v) -> str:
    """A parameter value in a table cell: numbers and strings as they are, compound values as JSON."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, str)):
        return repr(v) if isinstance(v, float) else str(v)
    return json.dumps(v)


def name_problems(runs) -> list[str]:
    """One line per run whose name is empty, too long or taken by an earlier run."""
    problems, seen = [], {}
    for run in runs:
        if not run.name:
            problems.append(f"  run {run.index} ({run.label()}): name_template gives an empty name")
        elif len(run.name) > MAX_NAME:
            problems.append(
                f"  run {run.index} ({run.label()}): the name has {len(run.name)} characters (at most {MAX_NAME}); "
                "set a shorter sweep.name_template"
            )
        elif run.name in seen:
            problems.append(
                f"  runs {seen[run.name].index} and {run.index} are both named {run.name!r} "
                f"({seen[run.name].label()} / {run.label()}); add the distinguishing keys to sweep.name_template"
            )
        seen.setdefault(run.name, run)
    return problems
