"""A sweep expanded into its runs: every run's name, values, ``--set`` overrides and output folder,
and the validated scene each run will simulate."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from lcewarp.scene import SceneError, load_scene, scene_to_toml
from lcewarp.sweep.naming import name_problems, run_name, sanitize_name, toml_literal
from lcewarp.sweep.spec import SweepError, SweepFile, read_spec


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: index in expansion order, name, swept values (key -> value), every
    ``--set`` override (fixed, swept, simulation.name) and its output folder."""

    index: int
    name: str
    values: dict
    overrides: tuple
    out_dir: Path

    @property
    def h5(self) -> Path:
        return self.out_dir / f"{self.name}.h5"

    def label(self) -> str:
        return ", ".join(f"{k} = {toml_literal(v)}" for k, v in self.values.items())


@dataclass
class Sweep:
    """A validated, expanded sweep. scene_data: the base scene as parsed TOML (sent to the workers,
    so an edit of the scene file during a sweep cannot change later runs); scene_texts: run name ->
    TOML of its validated scene (what a finished result file must hold)."""

    path: Path
    name: str
    scene_path: Path
    scene_data: dict
    mode: str
    keys: list
    runs: list
    out_dir: Path
    scene_texts: dict = field(default_factory=dict)


def _base_scene(path: Path, spec: SweepFile) -> tuple[Path, dict]:
    """The scene file a sweep names (relative to the sweep file) and its parsed TOML."""
    scene_path = (path.parent / spec.scene).resolve()
    if not scene_path.is_file():
        raise SweepError(
            f"invalid sweep file {path}:\n  scene = {spec.scene!r}: {scene_path} does not exist "
            "(the path is relative to the sweep file)"
        )
    try:
        return scene_path, tomllib.loads(scene_path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"scene file {str(scene_path)!r} is not valid TOML: {err}") from None


def _expand(spec: SweepFile, name: str, out: Path) -> list[SweepRun]:
    """The runs in expansion order: every combination of the values (grid) or value k of every
    key (list); each run's overrides are the fixed ones, its values, then its name."""
    keys = list(spec.sweep.parameters)
    columns = [spec.sweep.parameters[k] for k in keys]
    rows = itertools.product(*columns) if spec.sweep.mode == "grid" else zip(*columns)
    runs = []
    for index, row in enumerate(rows):
        values = dict(zip(keys, row))
        name_of_run = run_name(name, spec.sweep.name_template, index, values)
        swept = tuple(f"{k}={toml_literal(v)}" for k, v in values.items())
        overrides = (*spec.sweep.fixed, *swept, f"simulation.name={toml_literal(name_of_run)}")
        runs.append(SweepRun(index, name_of_run, values, overrides, out / name_of_run))
    return runs


def _scene_texts(path: Path, scene_path: Path, runs: list[SweepRun]) -> dict:
    """Run name -> TOML of its validated scene; raises naming every run whose scene is invalid."""
    texts, problems = {}, []
    for run in runs:
        try:
            texts[run.name] = scene_to_toml(load_scene(scene_path, list(run.overrides)))
        except SceneError as err:
            problems.append(f"  run {run.name} ({run.label()}): {err}".replace("\n", "\n    "))
    if problems:
        raise SweepError(
            f"sweep {path}: {len(problems)} of {len(runs)} run(s) have an invalid scene:\n" + "\n".join(problems)
        )
    return texts


def load_sweep(path: str | Path, out_dir: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file; every run's scene is validated with
    :func:`lcewarp.scene.load_scene` (raises :class:`SweepError` naming the run and the key).
    ``out_dir`` overrides the file's [output] dir."""
    path = Path(path)
    spec = read_spec(path)
    scene_path, scene_data = _base_scene(path, spec)
    name = spec.name or sanitize_name(path.stem)
    out = Path(out_dir or spec.output.dir or Path("results") / name).resolve()
    runs = _expand(spec, name, out)
    if not runs:
        raise SweepError(f"invalid sweep file {path}: the parameters expand into no run")
    problems = name_problems(runs)
    if problems:
        raise SweepError(f"invalid sweep file {path}:\n" + "\n".join(problems))
    texts = _scene_texts(path, scene_path, runs)
    return Sweep(
        path.resolve(), name, scene_path, scene_data, spec.sweep.mode, list(spec.sweep.parameters), runs, out, texts
    )
