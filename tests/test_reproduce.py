"""`lcewarp reproduce`: the panel registry, bad input in one line, a small end-to-end reproduction
(runs, report, figures, reuse), and every panel's criteria on synthetic runs whose answer is known
both ways, so that each verdict can fail."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lcewarp import cli
from lcewarp.reproduce import PANELS, Check, PanelRun, ReproduceError, decide, reproduce, select
from lcewarp.reproduce import measures as ms
from lcewarp.reproduce.arrays import defect_classes, unshadowed
from lcewarp.reproduce.panel import read_discussion
from lcewarp.reproduce.report import measures_tables, value_text
from lcewarp.reproduce.runs import light_side, scene_parameters
from lcewarp.scene import load_scene

# The panels and their scene files under scenes/paper/ (the plan the scene files follow).
PLAN = {
    "fig2": ["fig2-facets.toml"],
    "fig3ab": ["fig3ab-dancing.toml"],
    "fig3c": ["fig3c-mirrored.toml"],
    "fig3d": ["fig3d-intensities.toml"],
    "fig3e": ["fig3e-tilts.toml"],
    "fig3f": ["fig3f-edges.toml"],
    "fig3g": ["fig3g-temperature.toml"],
    "fig3h": ["fig3h-onoff.toml", "fig3h-cycling-100x.toml"],
    "fig4a": ["fig4a-pairs.toml"],
    "fig4b": ["fig4b-string.toml"],
    "fig4b-seeded": ["fig4b-string-seeded.toml"],
    "supp29": ["supp29-delta.toml"],
    "fig4c": ["fig4c-square-nearest.toml", "fig4c-square-diagonal.toml"],
    "fig4d": ["fig4d-radial.toml"],
    "fig4e": ["fig4e-defects.toml"],
    "supp30": ["supp30-oblique-strings.toml"],
    "fig5": [f"fig5-{s}.toml" for s in ("v-x", "v-y", "x-centre", "x-arm-end", "t", "l", "palm")],
    "heating": ["heating-post.toml", "heating-x.toml"],
}

POST_SCENE = """[simulation]
name = "{name}"
duration = {duration}
dt = 2.0
voxel = 6.0
device = "cpu"
[[structures]]
type = "post"
size = 30.0
height = 150.0
director = {{ theta = 52.0, phi = 90.0 }}
[[lights]]
direction = [-1.0, 0.0, 0.0]
intensity = 115.0
on = [[0.0, {off}]]
[output]
frame_every = 2.0
"""

MIRROR_SWEEP = """scene = "fig3c-base.toml"
[sweep]
mode = "list"
name_template = "{sweep}__{lights.0.name}"
[sweep.parameters]
"lights.0.name" = ["plus-x", "minus-x"]
"lights.0.direction" = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
"""


def run_cli(argv, capsys):
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as stop:
        status = stop.code
    out = capsys.readouterr()
    return status, out.out, out.err


# -- the registry and bad input ---------------------------------------------------------------


def test_the_registry_holds_every_panel_with_its_scene_files():
    assert {k: list(p.scenes) for k, p in PANELS.items()} == PLAN
    for panel in PANELS.values():
        assert panel.figure and panel.outcome and callable(panel.measure) and callable(panel.checks)
    assert [p.id for p in select(["fig5", "fig2", "fig2"])] == ["fig2", "fig5"]  # the paper's order, once


def test_unknown_panels_are_refused_with_the_nearest_and_the_known_ones(capsys):
    with pytest.raises(ReproduceError, match="unknown panel 'fig3a': did you mean fig3ab"):
        select(["fig3a"])
    status, out, err = run_cli(["reproduce", "fig4x", "--list"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "did you mean fig4" in err and all(p in err for p in PLAN)


def test_a_missing_scene_file_is_one_line(tmp_path, capsys):
    status, _, err = run_cli(["reproduce", "fig2", "--scenes", tmp_path, "--out", tmp_path / "r"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "fig2-facets.toml" in err and "does not exist" in err


def test_list_names_every_panel(capsys):
    status, out, _ = run_cli(["reproduce", "--list"], capsys)
    assert status == 0
    assert [line.split()[0] for line in out.splitlines() if not line.startswith(" ")] == list(PLAN)


# -- a small reproduction end to end ----------------------------------------------------------


def _scenes(folder: Path) -> Path:
    folder.mkdir()
    (folder / "fig3ab-dancing.toml").write_text(POST_SCENE.format(name="fig3ab-dancing", duration=30.0, off=20.0))
    (folder / "fig3c-base.toml").write_text(POST_SCENE.format(name="fig3c-base", duration=300.0, off=150.0))
    (folder / "fig3c-mirrored.toml").write_text(MIRROR_SWEEP)
    return folder


def test_a_reproduction_runs_measures_judges_plots_and_reuses(tmp_path, capsys):
    scenes = _scenes(tmp_path / "scenes")
    report_path = tmp_path / "docs" / "reproduction.md"
    lines = []
    report = reproduce(
        ["fig3c", "fig3ab"],
        device="cpu",
        voxel=10.0,
        out_dir=tmp_path / "res",
        report=report_path,
        scenes_dir=scenes,
        overrides=["simulation.duration=20.0"],
        log=lines.append,
    )
    runs = [r for p in report.panels for r in p.runs]
    assert sorted(r.name for r in runs) == ["fig3ab-dancing", "fig3c-mirrored__minus-x", "fig3c-mirrored__plus-x"]
    assert all(r.result.time[-1] == 20.0 and r.params["voxel"] == 10.0 for r in runs)  # the overrides applied
    assert all((tmp_path / "res" / "10um" / p / f"{r.name}.h5").is_file() for p, r in _where(report))
    assert sum("ran" in line and "frames" in line for line in lines) == 3
    for panel in (report["fig3ab"], report["fig3c"]):
        assert panel.verdict in ("reproduced", "partly", "not reproduced")
        assert (panel.verdict, panel.reason) == panel.panel.verdict(panel.measures)  # it follows from the measures
        assert panel.figure == report_path.parent / "reproduction" / f"{panel.id}.png"
        assert panel.figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The light mirrored in x mirrors the post (a symmetric square post, director in yz): exact physics,
    # to the equilibrium solves' tolerance.
    mirror = report["fig3c"].measures
    assert mirror["mirror mismatch / max |tip|"] < 1e-2
    assert np.sign(mirror["tip x at max |tip| (um)"][0]) == -np.sign(mirror["tip x at max |tip| (um)"][1])
    text = report_path.read_text()
    assert "| [fig3ab](#fig3ab) | Fig. 3a-b |" in text and "reproduction/fig3c.png" in text
    assert "- voxel: 10 um (every run)" in text and report["fig4b"].verdict == "not run"
    again = reproduce(
        ["fig3ab"],
        device="cpu",
        voxel=10.0,
        out_dir=tmp_path / "res",
        report=report_path,
        scenes_dir=scenes,
        overrides=["simulation.duration=20.0"],
        log=lines.append,
    )
    assert all(r.status == "reused" for p in again.panels for r in p.runs)
    assert again.verdicts["fig3c"] == report.verdicts["fig3c"]  # measured from its results on disk
    assert again["fig3ab"].measures == report["fig3ab"].measures


def _where(report):
    return [(p.id, r) for p in report.panels for r in p.runs]


def test_the_command_writes_the_report(tmp_path, capsys):
    scenes = _scenes(tmp_path / "scenes")
    argv = ["reproduce", "fig3ab", "--device", "cpu", "--voxel", "10", "--scenes", scenes]
    argv += ["--out", tmp_path / "res", "--report", tmp_path / "rep.md", "-q"]
    status, out, _ = run_cli(argv, capsys)
    assert status == 0
    assert "[1/1] fig3ab: fig3ab-dancing: ran" in out and "fig3ab " in out
    assert (tmp_path / "rep" / "fig3ab.png").is_file() and "## fig3ab" in (tmp_path / "rep.md").read_text()


# -- what a scene sets, the report's cells, discussions -----------------------------------------


def test_scene_parameters_read_the_light_and_the_array():
    assert [light_side(d) for d in ([-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, -1])] == ["+x", "-x", "+y", "-y"]
    scene = load_scene(
        {
            "structures": [{"type": "array", "layout": "string", "count": 3, "spacing": 78.0, "angle": 90.0}],
            "lights": [{"direction": [0.0, 1.0, 0.0], "intensity": 42.0, "lamp_pair": True}],
        }
    )
    p = scene_parameters(scene)
    assert (p["spacing"], p["count"], p["delta"], p["light_from"], p["theta"]) == (78.0, 3, 0.0, "-y", 0.0)


def test_report_cells_and_tables():
    assert [value_text(v) for v in (math.inf, math.nan, True, 3, 0.123456, "a|b")] == [
        "not within the run",
        "n/a",
        "yes",
        "3",
        "0.1235",
        "a\\|b",
    ]
    lines = measures_tables({"x": [1.0, 2.0], "y": [3, 4], "scalar": 5.0})
    assert lines[:4] == ["| x | y |", "|---|---|", "| 1 | 3 |", "| 2 | 4 |"] and "| scalar | 5 |" in lines


def test_a_discussion_is_read_from_its_markdown_file(tmp_path):
    (tmp_path / "fig4b.md").write_text("The shadowed posts bend to one side.\n")
    assert read_discussion("fig4b", tmp_path) == "The shadowed posts bend to one side."
    assert read_discussion("fig2", tmp_path) == ""


def test_the_verdict_rule():
    yes, no = Check("a", True), Check("b", False)
    assert decide([yes, Check("c", True, core=False)])[0] == "reproduced"
    assert decide([yes, Check("c", False, core=False)])[0] == "partly"
    assert decide([no, Check("c", True, core=False)])[0] == "not reproduced"
    assert decide([no, yes])[0] == "partly" and "b" in decide([no, yes])[1]


def test_shared_measurements():
    assert ms.loop_area(np.array([[0, 0], [1, 0], [1, 1], [0, 1]])) == 1.0
    assert ms.loop_area(np.array([[0, 0], [1, 1], [2, 2], [1, 1], [0, 0]])) == 0.0
    assert ms.alternations([1, -1, 1, 0, -1, -1]) == 2 and ms.pattern_text([1, -1, 0]) == "+-0"
    assert ms.spearman([1, 2, 3, 4], [1, 4, 9, 16]) == pytest.approx(1.0)
    assert ms.spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert ms.rises([1, 2, 3], [1, 2, 3])[0] and not ms.rises([1, 2, 3], [3, 2, 1])[0]
    lines = ms.lines_along(np.array([[50, 0], [0, 0], [0, 50], [50, 50.2], [0, 51]]), [1, 0], tolerance=0.5)
    assert [[int(i) for i in line] for line in lines] == [[1, 0], [2, 3], [4]]


def test_shadows_and_defects_from_the_layout():
    centers = np.array([[-100, 0], [0, 0], [100, 0], [0, 80]], dtype=float)
    assert list(unshadowed(centers, np.array([-1.0, 0.0]), 30.0)) == [True, False, False, True]
    grid = np.array([[50.0 * c, 50.0 * r] for r in range(3) for c in range(4) if (r, c) not in ((1, 1), (2, 0))])
    kind = defect_classes(grid, [1.0, 0.0])
    where = {tuple(c): k for c, k in zip(grid, kind)}
    assert where[(0.0, 50.0)] == 0 and where[(100.0, 50.0)] == 1 and where[(50.0, 100.0)] == 1
    assert where[(150.0, 0.0)] == 2


# -- synthetic runs: every panel's criteria both ways -----------------------------------------

T = np.arange(0.0, 121.0, 2.0)
RAMP = T / T[-1]


def fake(scene, params, tip, twist=None, centers=None, time=T, arms=None, name="run"):
    """A PanelRun of a Result-like record: tip (T, P, 3) um, twist (T, P) deg."""
    tip = np.asarray(tip, dtype=float)
    if tip.ndim == 2:
        tip = tip[:, None, :]
    P = tip.shape[1]
    result = SimpleNamespace(
        time=time,
        tip=tip,
        twist=np.zeros((len(time), P)) if twist is None else np.asarray(twist, dtype=float).reshape(len(time), P),
        structure_names=[f"p{k}" for k in range(P)],
        rest_centers=np.zeros((P, 2)) if centers is None else np.asarray(centers, dtype=float),
        wall_time=0.0,
    )
    base = {"light_direction": (-1.0, 0.0, 0.0), "light_on": None, "light_from": "+x", "voxel": 3.0}
    return PanelRun(scene, name, {**base, **params}, result, arms, "ran")


def verdict(panel_id, runs):
    panel = PANELS[panel_id]
    return panel.verdict(panel.measure(runs))[0]


def tip_along(vector, profile=RAMP):
    return np.outer(profile, np.asarray(vector, dtype=float))


def light(side):
    return {"+x": (-1.0, 0, 0), "-x": (1.0, 0, 0), "+y": (0, -1.0, 0), "-y": (0, 1.0, 0)}[side]


@pytest.mark.parametrize("good", [True, False])
def test_fig2_facets(good):
    s = 1 if good else -1
    cases = {"+x": ((s, -0.5, 0), -2), "-x": ((-s, -0.5, 0), 2 * s), "+y": ((0, 1, 0), 0), "-y": ((0, 0.6, 0), 0)}
    runs = [
        fake("fig2-facets.toml", {"light_from": k, "light_direction": light(k)}, tip_along(v), tip_along([w])[:, 0])
        for k, (v, w) in cases.items()
    ]
    assert verdict("fig2", runs) == ("reproduced" if good else "not reproduced")


def dance(bulge=2.0, twist_peak=30.0):
    t = np.arange(0.0, 301.0, 1.0)
    s = np.clip(t / 150.0, 0, 1)
    back = np.clip(1 - (t - 150.0) / 150.0, 0, 1)
    x = np.where(t <= 150, bulge * np.sin(np.pi * s), 0.0)
    y = np.where(t <= 150, -3.0 * s, -3.0 * back)
    twist = 5.0 * np.exp(-(((t - twist_peak) / 20.0) ** 2))
    return t, np.stack([x, y, np.zeros_like(t)], axis=1), twist


def test_fig3ab_dance():
    t, tip, twist = dance()
    run = fake("fig3ab-dancing.toml", {"light_on": [[0.0, 150.0]]}, tip, twist, time=t)
    assert verdict("fig3ab", [run]) == "reproduced"
    t, tip, twist = dance(bulge=0.0, twist_peak=150.0)  # straight out and back, twist and tip together
    run = fake("fig3ab-dancing.toml", {"light_on": [[0.0, 150.0]]}, tip, twist, time=t)
    assert verdict("fig3ab", [run]) == "not reproduced"


@pytest.mark.parametrize("good", [True, False])
def test_fig3c_mirror(good):
    plus = fake("m", {"light_from": "+x"}, tip_along([1, -2, 0]), tip_along([-3])[:, 0])
    m = -1 if good else 1
    minus = fake(
        "m", {"light_from": "-x", "light_direction": light("-x")}, tip_along([m, -2, 0]), tip_along([-3 * m])[:, 0]
    )
    assert verdict("fig3c", [plus, minus]) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig3d_intensity(good):
    intensities = [1.0, 5.0, 20.0, 100.0]
    amplitudes = [0.1, 0.5, 2.0, 8.0] if good else [8.0, 2.0, 0.5, 0.1]
    bulges = [0.0, 0.1, 0.5, 1.0] if good else [0.0] * 4
    runs = []
    for i, a, b in zip(intensities, amplitudes, bulges):
        t, tip, twist = dance(bulge=b * 3.0)
        runs.append(fake("d", {"intensity": i}, a * tip / 3.0, twist * (0.2 + 0.1 * np.log(i + 1)), time=t))
    assert verdict("fig3d", runs) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig3e_magic_angle(good):
    runs = []
    for theta, seeks in ((45.0, 1.0), (60.0, -1.0 if good else 1.0)):
        for side, toward in (("+x", (1, 0)), ("-x", (-1, 0)), ("+y", (0, 1)), ("-y", (0, -1))):
            v = (0.5 * toward[0], seeks * toward[1] + 0.3 * toward[0], 0)
            runs.append(fake("e", {"theta": theta, "light_from": side, "light_direction": light(side)}, tip_along(v)))
    assert verdict("fig3e", runs) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig3f_edges(good):
    edges = [21.0, 25.0, 28.0, 32.0]
    sizes = [4.0, 3.0, 2.0, 1.0] if good else [1.0, 2.0, 3.0, 4.0]
    runs = [fake("f", {"size": e}, tip_along([a / 2, a, 0])) for e, a in zip(edges, sizes)]
    assert verdict("fig3f", runs) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig3g_temperature(good):
    t = np.arange(0.0, 181.0, 2.0)
    runs = []
    for theta in (45.0, 60.0):
        for temperature, amplitude, decay in ((65.0, 1.0, 60.0), (85.0, 1.5, 40.0), (105.0, 2.0, 20.0)):
            if not good:
                amplitude, decay = 3.0 - amplitude, 80.0 - decay
            size = np.where(t <= 60, amplitude * (1 - np.exp(-t / 10.0)), 0.0)
            size = np.where(t > 60, amplitude * (1 - np.exp(-6.0)) * np.exp(-(t - 60.0) / decay), size)
            params = {"theta": theta, "temperature": temperature, "light_on": [[0.0, 60.0]]}
            runs.append(fake("g", params, np.outer(size, [0.5, 0.8, 0]), time=t))
    assert verdict("fig3g", runs) == ("reproduced" if good else "not reproduced")


def first_order(on, t, tau=20.0):
    """|tip| of a first-order response: towards 1 while lit, towards 0 in the dark (time constant tau s)."""
    x, out = 0.0, []
    for k in range(len(t)):
        if k:
            lit = any(a <= t[k - 1] < b for a, b in on)
            x += (t[k] - t[k - 1]) * ((1.0 - x) if lit else -x) / tau
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("drift", [0.0, 0.02])
def test_fig3h_refractory(drift):
    runs = []
    for off in (5.0, 15.0, 30.0, 60.0):
        on = [[k * (40.0 + off), k * (40.0 + off) + 40.0] for k in range(3)]
        t = np.arange(0.0, 3 * (40.0 + off) + 0.5, 0.5)
        runs.append(fake("fig3h-onoff.toml", {"light_on": on}, np.outer(first_order(on, t), [1, 0, 0]), time=t))
    on = [[100.0 * k, 100.0 * k + 40.0] for k in range(12)]
    t = np.arange(0.0, 1200.5, 0.5)
    growth = 1.0 + drift * t / 100.0
    size = first_order(on, t) * growth
    runs.append(fake("fig3h-cycling-100x.toml", {"light_on": on}, np.outer(size, [1, 0, 0]), time=t))
    assert verdict("fig3h", runs) == ("reproduced" if drift == 0 else "partly")


def string_run(scene, signs, params=None, spacing=78.0, first=(-1.0, 0.0)):
    """A string along x lit along +x: post 0 deflects by first (x, y), post k >= 1 by signs[k - 1] in y."""
    P = len(signs) + 1
    centers = np.array([[spacing * k, 0.0] for k in range(P)])
    tip = np.zeros((len(T), P, 3))
    tip[:, 0, :2] = np.outer(RAMP, first)
    for k, s in enumerate(signs, start=1):
        tip[:, k, :] = np.outer(RAMP, [-0.2, 0.5 * s, 0])
    base = {"light_direction": (1.0, 0.0, 0.0), "angle": 0.0, "spacing": spacing, "delta": 0.0}
    return fake(scene, {**base, **(params or {})}, tip, centers=centers)


def test_fig4b_undulating_string():
    assert verdict("fig4b", [string_run("s", [1, -1, 1, -1, 1, -1, 1, -1, 1])]) == "reproduced"
    assert verdict("fig4b", [string_run("s", [1] * 9)]) == "not reproduced"
    assert verdict("fig4b", [string_run("s", [0] * 9)]) == "not reproduced"
    assert verdict("fig4b", [string_run("s", [1, -1, 1, -1, 1, 1, -1, 1, -1])]) == "partly"


@pytest.mark.parametrize("good", [True, False])
def test_fig4a_pairs(good):
    runs = []
    for spacing, y, x in ((45.0, -0.8, -0.3), (55.0, -0.5, -0.5), (65.0, -0.3, -0.7), (130.0, -0.02, -0.95)):
        y = y if good else 0.0
        d = (math.cos(math.radians(3)), math.sin(math.radians(3)), 0.0)
        run = string_run("p", [1], {"light_direction": d, "delta": 3.0, "spacing": spacing}, spacing)
        run.result.tip[:, 1] = np.outer(RAMP, [x, y, 0])
        runs.append(run)
    assert verdict("fig4a", runs) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_supp29_delta(good):
    wave, flat = [1, -1] * 4 + [1], [1] * 9
    runs = []
    for delta in (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0):
        uniform = (delta == 20.0) == good
        runs.append(string_run("d", flat if uniform else wave, {"delta": delta}))
    assert verdict("supp29", runs) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_supp30_oblique_strings(good):
    runs = []
    for spacing, diff in ((45.0, 0.5), (50.0, 0.2), (55.0, 0.05)):
        run = string_run("o", [1, 1], {"spacing": spacing}, spacing)
        for k in (1, 2):
            run.result.tip[:, k] = run.result.tip[:, 0] * (1.0 - (diff if good else 0.0))
        run.result.twist[:] = np.outer(RAMP, [1.0, 1.0 - diff, 1.0 - diff]) if good else 1.0
        runs.append(run)
    assert verdict("supp30", runs) == ("reproduced" if good else "not reproduced")


def lattice_run(scene, direction, tips):
    centers = np.array([[75.0 * c, 75.0 * r] for r in range(6) for c in range(6)])
    tip = np.stack([np.outer(RAMP, [*tips(c, r), 0]) for c, r in centers / 75.0], axis=1)
    return fake(scene, {"light_direction": direction}, tip, centers=centers)


@pytest.mark.parametrize("good", [True, False])
def test_fig4c_lattices(good):
    def rows(c, r):
        return (-1.0, 0.0) if c == 0 else (-0.1, 0.5 * (-1) ** c if good else 0.5)

    d = (1 / math.sqrt(2), 1 / math.sqrt(2), 0.0)
    near = lattice_run("fig4c-square-nearest.toml", (1.0, 0.0, 0.0), rows)
    diagonal = lattice_run("fig4c-square-diagonal.toml", d, lambda c, r: (-d[0], -d[1]) if good else (-d[0], d[1]))
    assert verdict("fig4c", [near, diagonal]) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig4d_radial(good):
    angles = np.radians(np.arange(0, 360, 60))
    centers = np.vstack([[0.0, 0.0], 100.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)])
    lit = unshadowed(centers, np.array([-1.0, 0.0]), 30.0)
    tip = np.stack([np.outer(RAMP, [-1.0 if good else 1.0, 0, 0] if k else [0.1, 0.3, 0]) for k in lit], axis=1)
    run = fake("r", {"light_direction": (1.0, 0.0, 0.0), "size": 30.0}, tip, centers=centers)
    assert verdict("fig4d", [run]) == ("reproduced" if good else "not reproduced")


@pytest.mark.parametrize("good", [True, False])
def test_fig4e_defects(good):
    centers = np.array([[50.0 * c, 50.0 * r] for r in range(5) for c in range(5) if (r, c) != (2, 2)])
    kind = defect_classes(centers, [1.0, 0.0])
    looks = {0: (-1.0, 0.5), 1: (-0.9, 0.45) if good else (-0.2, 0.1), 2: (-0.2, 0.1)}
    tip = np.stack([np.outer(RAMP, [*looks[k], 0]) for k in kind], axis=1)
    run = fake("e", {"light_direction": (1.0, 0.0, 0.0)}, tip, centers=centers)
    assert verdict("fig4e", [run]) == ("reproduced" if good else "not reproduced")


def arms_of(rest_ends, moves, director=(1.0, 0.0, 0.0), anchored=None):
    """An arms record: arm ends at rest_ends (A, 2) um, displaced by RAMP * moves (A, 3) um."""
    rest_ends = np.asarray(rest_ends, dtype=float)
    ends = RAMP[:, None, None] * np.asarray(moves, dtype=float)[None]
    return {
        "rest_ends": rest_ends,
        "rest_joint": np.zeros(2),
        "ends": ends,
        "joint": np.zeros((len(T), 3)),
        "director": np.asarray(director, dtype=float),
        "anchored": np.zeros(len(rest_ends), bool) if anchored is None else np.asarray(anchored),
    }


def shape_runs(good: bool) -> list:
    """The seven shapes: good, each as the paper describes it; else each the other way (a V
    that opens like the other, X's that grow without turning, arms that only stretch)."""
    s = 1.0 if good else -1.0
    v = [[212.0, 212.0], [212.0, -212.0]]
    x = [[200.0, 0], [0, 200.0], [-200.0, 0], [0, -200.0]]
    t = [[0, -200.0], [200.0, 0], [-200.0, 0]]
    turn = [[-4, 8, 0], [0, 0, 0], [4, -8, 0], [0, 0, 0]] if good else [[4, 0, 0], [0, 0, 0], [-4, 0, 0], [0, 0, 0]]
    arms = {
        "fig5-v-x.toml": arms_of(v, [[0, 5, 0], [0, -5, 0]]),
        "fig5-v-y.toml": arms_of(v, [[0, -5 * s, 0], [0, 5 * s, 0]], (0, 1, 0)),
        "fig5-x-centre.toml": arms_of(x, [[-4 * s, 0, 0], [0, 1, 0], [4 * s, 0, 0], [0, -1, 0]]),
        "fig5-x-arm-end.toml": arms_of(x, turn),
        "fig5-t.toml": arms_of(t, [[0, 0, 10]] * 3 if good else [[0, -5, 0], [5, 0, 0], [-5, 0, 0]]),
        "fig5-l.toml": arms_of([[200.0, 0], [0, 200.0]], [[0, 0, 9], [0, 0, 9]] if good else [[5, 0, 0], [0, 5, 0]]),
        "fig5-palm.toml": arms_of([[0, -200.0], [0, 200.0]], [[0, 0, 0], [0, 0, 10 * s]], anchored=[True, False])
        if good
        else arms_of([[0, -200.0], [0, 200.0]], [[0, 0, 0], [0, 5, 0]], anchored=[True, False]),
    }
    return [fake(scene, {"structure": "jointed"}, np.zeros((len(T), 3)), arms=a) for scene, a in arms.items()]


def test_fig5_shapes():
    assert verdict("fig5", shape_runs(True)) == "reproduced"
    assert verdict("fig5", shape_runs(False)) == "not reproduced"


@pytest.mark.parametrize("good", [True, False])
def test_heating(good):
    post = fake("heating-post.toml", {"phi": 90.0, "size": 30.0}, tip_along([0.0, 2.0, -0.1] if good else [2, 0.2, 0]))
    s = 1.0 if good else -1.0
    x = arms_of(
        [[200.0, 0], [0, 200.0], [-200.0, 0], [0, -200.0]], [[-4 * s, 0, 0], [0, 1, 0], [4 * s, 0, 0], [0, -1, 0]]
    )
    shape = fake("heating-x.toml", {"structure": "jointed"}, np.zeros((len(T), 3)), arms=x)
    assert verdict("heating", [post, shape]) == ("reproduced" if good else "not reproduced")


def test_a_scene_without_light_writes_its_result(tmp_path):
    """The heating panel's scenes have no light: the result file holds (T, 0) light_on."""
    import lcewarp
    from lcewarp.record.hdf5 import open_for_reading
    from lcewarp.runner import Result

    scene = {
        "simulation": {"name": "dark", "duration": 4.0, "dt": 2.0, "voxel": 10.0, "device": "cpu"},
        "structures": [{"type": "post", "director": {"theta": 55.0, "phi": 90.0}}],
        "output": {"frame_every": 2.0, "usd": False, "xdmf": False, "plots": False},
    }
    lcewarp.run(scene, out_dir=tmp_path)
    with open_for_reading(tmp_path / "dark.h5") as f:
        assert f["light_on"].shape == (3, 0)
    assert Result.from_file(tmp_path / "dark.h5").complete
