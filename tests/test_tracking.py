"""Tests of ``lcewarp track`` / ``lcewarp compare`` on synthetic microscope videos.

Every video here is rendered with numpy from a known motion: posts are drawn with
anti-aliased edges (8 x 8 supersampling per pixel), then the image gets uneven
illumination (a gain and an offset varying over the frame), Gaussian blur (the optics) and
Gaussian noise (the camera). The tracker must recover the centre within 0.3 px and the
rotation within 0.5 deg, number several posts consistently, and mark -- not guess -- posts
that go missing or leave the field of view.

Conventions as in :mod:`lcewarp.tracking`: image (col, row) px with rows down; physical
x right, y up; rotation counter-clockwise as displayed positive, deg.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
import pytest

pytest.importorskip("skimage")
iio = pytest.importorskip("imageio.v3")
h5py = pytest.importorskip("h5py")

from hdf5_readers import objects_hdf5_1_14_cannot_open, record_writes  # noqa: E402
from skimage.filters import gaussian  # noqa: E402

from lcewarp import tracking  # noqa: E402
from lcewarp.cli import track as tracking_cli  # noqa: E402

POSITION_TOLERANCE_PX = 0.3
ROTATION_TOLERANCE_DEG = 0.5


# ---------------------------------------------------------------------------------------
# Synthetic microscope frames
# ---------------------------------------------------------------------------------------


def render_frame(
    shape,
    posts,
    *,
    rng,
    supersample=8,
    background=0.2,
    foreground=0.8,
    blur_px=1.5,
    noise=0.03,
    uneven=True,
):
    """One top-view frame (float, ~0..1) of posts on a background.

    ``posts``: iterable of ``(kind, col, row, size_px, rotation_deg)`` with ``kind`` "square"
    (``size_px`` = half-edge) or "circle" (``size_px`` = radius); centre in image
    coordinates (px), rotation counter-clockwise as displayed (deg). Coverage of each pixel
    is the fraction of its ``supersample**2`` sub-samples inside the shape, computed only
    in the shape's bounding box. Uneven illumination: gain 1 + 0.25 x - 0.15 y^2 and offset
    0.08 y (x, y in [-1, 1] over the frame) -- a 50 % contrast change across the field.
    """
    height, width = shape
    coverage = np.zeros(shape)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    for kind, col, row, size, rotation in posts:
        extent = size * math.sqrt(2) + 2
        r0, r1 = max(int(math.floor(row - extent)), 0), min(int(math.ceil(row + extent)) + 1, height)
        c0, c1 = max(int(math.floor(col - extent)), 0), min(int(math.ceil(col + extent)) + 1, width)
        if r0 >= r1 or c0 >= c1:
            continue
        rows = (np.arange(r0, r1)[:, None] + offsets[None, :]).ravel()
        cols = (np.arange(c0, c1)[:, None] + offsets[None, :]).ravel()
        x = cols[None, :] - col
        y = -(rows[:, None] - row)  # y up
        theta = math.radians(rotation)
        u = math.cos(theta) * x + math.sin(theta) * y
        v = -math.sin(theta) * x + math.cos(theta) * y
        inside = np.maximum(np.abs(u), np.abs(v)) <= size if kind == "square" else np.hypot(x, y) <= size
        cover = inside.reshape(r1 - r0, supersample, c1 - c0, supersample).mean(axis=(1, 3))
        coverage[r0:r1, c0:c1] = np.maximum(coverage[r0:r1, c0:c1], cover)
    image = background + (foreground - background) * coverage
    if uneven:
        y_frame = np.linspace(-1, 1, height)[:, None]
        x_frame = np.linspace(-1, 1, width)[None, :]
        image = image * (1 + 0.25 * x_frame - 0.15 * y_frame**2) + 0.08 * y_frame
    if blur_px > 0:
        image = gaussian(image, blur_px, preserve_range=True)
    if noise > 0:
        image = image + rng.normal(0.0, noise, image.shape)
    return image


def render_video(shape, motions, n_frames, seed=0, **kwargs):
    """Frames and ground truth for posts moving as ``motions[p](frame) -> (kind, col, row, size, rot)``
    (``None``: the post is absent in that frame). Truth is ``(T, P, 3)``: col, row (px), rotation
    (deg), NaN where absent."""
    rng = np.random.default_rng(seed)
    frames, truth = [], np.full((n_frames, len(motions), 3), np.nan)
    for f in range(n_frames):
        posts = []
        for p, motion in enumerate(motions):
            state = motion(f)
            if state is None:
                continue
            posts.append(state)
            truth[f, p] = state[1], state[2], state[4]
        frames.append(render_frame(shape, posts, rng=rng, **kwargs))
    return frames, truth


def to_uint16(frames):
    """Quantise float frames (~0..1) to a 16-bit camera image."""
    return [np.clip(np.round(frame * 50000 + 5000), 0, 65535).astype(np.uint16) for frame in frames]


def position_errors_px(result, truth, post, frames=slice(None)):
    """Distance (px) between tracked and true centres of one post over the chosen frames."""
    return np.hypot(*(result.center_px[frames, post] - truth[frames, post, :2]).T)


def twist_errors_deg(result, truth, post, frames=slice(None)):
    """Tracked twist minus true twist (deg), twist relative to the post's first frame."""
    true_twist = truth[:, post, 2] - truth[0, post, 2]
    return (result.twist[:, post] - true_twist)[frames]


def make_parser():
    parser = argparse.ArgumentParser(prog="lcewarp")
    subparsers = parser.add_subparsers(dest="command", required=True)
    tracking_cli.register(subparsers)
    return parser


def run_cli(argv):
    args = make_parser().parse_args([str(a) for a in argv])
    return args.func(args)


# ---------------------------------------------------------------------------------------
# Shape fits on exact boundaries
# ---------------------------------------------------------------------------------------


def square_outline_xy(center, half_edge, rotation_deg, n_per_edge=40):
    t = np.linspace(-half_edge, half_edge, n_per_edge, endpoint=False)
    edges = [
        np.column_stack([t, np.full_like(t, -half_edge)]),
        np.column_stack([np.full_like(t, half_edge), t]),
        np.column_stack([-t, np.full_like(t, half_edge)]),
        np.column_stack([np.full_like(t, -half_edge), -t]),
    ]
    local = np.concatenate(edges)
    theta = math.radians(rotation_deg)
    rotation = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    return local @ rotation.T + np.asarray(center)


def test_fit_square_on_exact_outline_and_quarter_turn_unwrapping():
    points = square_outline_xy((12.3, -40.7), 9.5, 30.0)
    fit = tracking.fit_square(points)
    assert fit.converged
    np.testing.assert_allclose(fit.center_xy, [12.3, -40.7], atol=1e-6)
    assert fit.half_edge == pytest.approx(9.5, abs=1e-6)
    assert fit.rotation_deg == pytest.approx(30.0, abs=1e-6)
    assert fit.rms_px < 1e-6
    # Seen alone a square at 30 deg equals one at 120 deg: with the previous frame at 80 deg,
    # the continuous choice is 120 deg.
    previous = tracking.SquareFit(np.array([12.3, -40.7]), 9.5, 80.0, 0.0, True)
    assert tracking.fit_square(points, initial=previous).rotation_deg == pytest.approx(120.0, abs=1e-6)
    # Without a previous frame the representative lies in [-45, 45).
    assert tracking.fit_square(square_outline_xy((0, 0), 9.5, 70.0)).rotation_deg == pytest.approx(-20.0, abs=1e-6)


def test_fit_circle_on_exact_outline():
    angles = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    points = np.column_stack([3.0 + 11.0 * np.cos(angles), -7.5 + 11.0 * np.sin(angles)])
    fit = tracking.fit_circle(points)
    np.testing.assert_allclose(fit.center_xy, [3.0, -7.5], atol=1e-8)
    assert fit.radius == pytest.approx(11.0, abs=1e-8)


def test_counter_clockwise_in_the_image_is_positive_twist():
    """A square turned counter-clockwise as displayed (rows down) has a positive twist."""
    rng = np.random.default_rng(3)
    frames = [
        render_frame((80, 80), [("square", 40.0, 40.0, 12.0, angle)], rng=rng, noise=0.0, uneven=False)
        for angle in (0.0, 10.0)
    ]
    # Independent check of the rendering: turning counter-clockwise as displayed lifts the
    # right-hand corner of the top edge above it (to smaller row indices). Row 27 lies above
    # the unrotated top edge (row 28), so only that corner lights it, right of the centre.
    above_top_edge = frames[1][27] - frames[1][27].min()
    assert np.average(np.arange(80), weights=above_top_edge) > 41.0
    result = tracking.track_posts(frames, tracking.TrackParameters(um_per_px=1.0, fps=1.0))
    assert result.twist[1, 0] == pytest.approx(10.0, abs=ROTATION_TOLERANCE_DEG)


# ---------------------------------------------------------------------------------------
# Tracking accuracy on noisy synthetic videos
# ---------------------------------------------------------------------------------------


def test_square_translating_and_rotating_with_noise_blur_and_uneven_illumination():
    """Sub-pixel translation and a rotation through 45 deg (checks the unwrapping)."""
    n_frames = 30

    def motion(f):
        return ("square", 60.3 + 0.37 * f, 64.7 - 0.21 * f + 2.0 * math.sin(f / 5.0), 14.0, 2.0 * f)

    frames, truth = render_video((128, 140), [motion], n_frames, seed=1, noise=0.03, blur_px=1.5)
    um_per_px, fps = 0.65, 12.5
    result = tracking.track_posts(frames, tracking.TrackParameters(post="square", um_per_px=um_per_px, fps=fps))

    assert result.n_posts == 1 and not result.lost.any()
    assert np.max(position_errors_px(result, truth, 0)) < POSITION_TOLERANCE_PX
    assert np.max(np.abs(twist_errors_deg(result, truth, 0))) < ROTATION_TOLERANCE_DEG
    assert result.twist[-1, 0] == pytest.approx(58.0, abs=ROTATION_TOLERANCE_DEG)  # not folded back by 90 deg
    # tip in um, right-handed with y up: image rows growing means y falling.
    expected_tip_x = (truth[:, 0, 0] - truth[0, 0, 0]) * um_per_px
    expected_tip_y = -(truth[:, 0, 1] - truth[0, 0, 1]) * um_per_px
    np.testing.assert_allclose(result.tip[:, 0, 0], expected_tip_x, atol=2 * POSITION_TOLERANCE_PX * um_per_px)
    np.testing.assert_allclose(result.tip[:, 0, 1], expected_tip_y, atol=2 * POSITION_TOLERANCE_PX * um_per_px)
    np.testing.assert_array_equal(result.tip[:, 0, 2], 0.0)
    np.testing.assert_allclose(result.time, np.arange(n_frames) / fps)
    np.testing.assert_allclose(
        result.rest_centers[0], [truth[0, 0, 0] * um_per_px, -truth[0, 0, 1] * um_per_px], atol=0.3 * um_per_px
    )
    np.testing.assert_allclose(result.size_um[:, 0], 28.0 * um_per_px, rtol=0.02)


def test_several_posts_are_numbered_row_by_row_and_keep_their_numbers():
    """Four posts in a 2 x 2 grid, each with its own motion; numbered top-left, top-right,
    bottom-left, bottom-right and followed through the video."""
    n_frames = 16

    def post(col0, row0, dcol, drow, spin):
        return lambda f: ("square", col0 + dcol * f, row0 + drow * f, 13.0, spin * f)

    motions = [
        post(44.2, 41.6, 0.31, 0.12, 1.5),
        post(116.8, 38.9, -0.22, 0.27, -2.0),
        post(40.5, 118.3, 0.18, -0.33, 0.8),
        post(119.1, 121.7, -0.27, -0.16, -1.1),
    ]
    frames, truth = render_video((160, 160), motions, n_frames, seed=2, noise=0.02, blur_px=1.3)
    result = tracking.track_posts(frames, tracking.TrackParameters(um_per_px=1.0, fps=1.0))

    assert result.n_posts == 4 and not result.lost.any()
    for p in range(4):
        assert np.max(position_errors_px(result, truth, p)) < POSITION_TOLERANCE_PX, p
        assert np.max(np.abs(twist_errors_deg(result, truth, p))) < ROTATION_TOLERANCE_DEG, p


def test_circular_posts():
    """Circles: centre within 0.3 px; their rotation is not observable, so twist is NaN."""
    n_frames = 14
    motions = [
        lambda f: ("circle", 45.3 + 0.41 * f, 50.2 + 0.13 * f, 13.0, 0.0),
        lambda f: ("circle", 110.6 - 0.23 * f, 75.8 - 0.37 * f, 10.0, 0.0),
    ]
    frames, truth = render_video((128, 160), motions, n_frames, seed=4, noise=0.03, blur_px=1.5)
    result = tracking.track_posts(frames, tracking.TrackParameters(post="circle", um_per_px=0.5, fps=2.0))
    assert result.n_posts == 2 and not result.lost.any()
    for p in range(2):
        assert np.max(position_errors_px(result, truth, p)) < POSITION_TOLERANCE_PX
    assert np.all(np.isnan(result.twist))
    np.testing.assert_allclose(result.size_um[:, 0], 13.0, rtol=0.03)  # diameter 26 px * 0.5 um/px


def test_missing_post_is_marked_lost_and_keeps_its_number():
    """Post 1 vanishes in frames 5-8 (e.g. out of focus), and frame 11 is empty; those frames
    are marked lost with NaN values, and post 1 keeps its number when it is back."""
    n_frames = 14
    vanished = set(range(5, 9))
    empty_frame = 11
    motions = [
        lambda f: None if f == empty_frame else ("square", 40.0 + 0.3 * f, 50.0, 13.0, 1.0 * f),
        lambda f: (
            None if f in vanished or f == empty_frame else ("square", 105.0 - 0.2 * f, 70.0 + 0.25 * f, 13.0, -1.0 * f)
        ),
    ]
    frames, truth = render_video((120, 150), motions, n_frames, seed=5, noise=0.02, blur_px=1.5)
    result = tracking.track_posts(frames, tracking.TrackParameters(um_per_px=1.0, fps=1.0))

    assert result.n_posts == 2
    expected_lost = np.zeros((n_frames, 2), bool)
    expected_lost[sorted(vanished), 1] = True
    expected_lost[empty_frame, :] = True
    np.testing.assert_array_equal(result.lost, expected_lost)
    assert np.all(result.lost_reason[expected_lost] == tracking.MISSING)
    assert np.all(np.isnan(result.tip[expected_lost])) and np.all(np.isnan(result.twist[expected_lost]))
    tracked = ~expected_lost[:, 1]
    assert np.max(position_errors_px(result, truth, 1, tracked)) < POSITION_TOLERANCE_PX
    assert np.max(np.abs(twist_errors_deg(result, truth, 1, tracked))) < ROTATION_TOLERANCE_DEG


def test_post_leaving_the_frame_is_reported_not_fitted():
    """Post 1 drifts out through the right edge: once it touches the border it is reported
    OUT_OF_FRAME (a cut post would bias the fit), also after it is gone, and its remnant
    never becomes a new post."""
    n_frames = 16
    width, half_edge, speed = 140, 10.0, 3.0

    def leaving(f):
        return ("square", 100.0 + speed * f, 60.0, half_edge, 0.0)

    motions = [lambda f: ("square", 40.0, 58.0 + 0.2 * f, 12.0, 0.5 * f), leaving]
    frames, truth = render_video((120, width), motions, n_frames, seed=6, noise=0.03, blur_px=1.5)
    result = tracking.track_posts(frames, tracking.TrackParameters(um_per_px=1.0, fps=1.0))

    assert result.n_posts == 2
    assert not result.lost[:, 0].any()
    right_edge = truth[:, 1, 0] + half_edge
    clearly_inside = right_edge + 4 * 1.5 < width - 3
    clearly_touching = right_edge > width - 1
    assert clearly_inside.any() and clearly_touching.any()
    assert not result.lost[clearly_inside, 1].any()
    assert np.all(result.lost_reason[clearly_touching, 1] == tracking.OUT_OF_FRAME)
    # Once lost it stays reported as out of frame, never as merely missing.
    first_lost = int(np.flatnonzero(result.lost[:, 1])[0])
    assert np.all(result.lost_reason[first_lost:, 1] == tracking.OUT_OF_FRAME)
    assert np.max(position_errors_px(result, truth, 1, ~result.lost[:, 1])) < POSITION_TOLERANCE_PX


# ---------------------------------------------------------------------------------------
# Files and the command line
# ---------------------------------------------------------------------------------------


def _two_post_video(n_frames=12, seed=7, shape=(112, 144)):
    motions = [
        lambda f: ("square", 38.4 + 0.35 * f, 52.1 + 0.1 * f, 13.0, 1.2 * f),
        lambda f: ("square", 104.7 - 0.15 * f, 58.3 - 0.3 * f, 13.0, -0.9 * f),
    ]
    return render_video(shape, motions, n_frames, seed=seed, noise=0.02, blur_px=1.5)


def test_tiff_stack_through_track_command_writes_the_simulation_layout(tmp_path):
    frames, truth = _two_post_video()
    video = tmp_path / "posts.tif"
    iio.imwrite(video, np.stack(to_uint16(frames)))
    output, plot = tmp_path / "posts_track.h5", tmp_path / "posts_track.png"
    um_per_px, fps = 0.8, 20.0

    assert (
        run_cli(
            [
                "track",
                video,
                "--post",
                "square",
                "--um-per-px",
                um_per_px,
                "--fps",
                fps,
                "-o",
                output,
                "--plot",
                plot,
                "-q",
            ]
        )
        == 0
    )

    assert plot.stat().st_size > 1000
    with h5py.File(output, "r") as h5:
        assert h5.attrs["source"] == "track"
        assert h5.attrs["post"] == "square"
        assert h5.attrs["um_per_px"] == um_per_px and h5.attrs["fps"] == fps
        assert not h5.attrs["tip_z_measured"]
        assert "lcewarp" in h5.attrs["command_line"] and "--um-per-px 0.8" in h5.attrs["command_line"]
        assert json.loads(h5.attrs["parameters"])["post"] == "square"
        assert isinstance(h5.attrs["lcewarp_version"], str)
        time, tip, twist = h5["time"][()], h5["tip"][()], h5["twist"][()]
        lost, rest = h5["lost"][()], h5["rest_centers"][()]
        assert time.dtype == tip.dtype == twist.dtype == np.float64
        assert time.shape == (12,) and tip.shape == (12, 2, 3) and twist.shape == (12, 2)
        assert lost.shape == (12, 2) and lost.dtype == bool and rest.shape == (2, 2)
        assert h5["tip"].attrs["units"] == "um" and h5["twist"].attrs["units"] == "deg"
    np.testing.assert_allclose(time, np.arange(12) / fps)
    assert not lost.any()
    for p in range(2):
        expected = np.column_stack([truth[:, p, 0] - truth[0, p, 0], -(truth[:, p, 1] - truth[0, p, 1])]) * um_per_px
        assert np.max(np.hypot(*(tip[:, p, :2] - expected).T)) < 2 * POSITION_TOLERANCE_PX * um_per_px
        assert np.max(np.abs(twist[:, p] - (truth[:, p, 2] - truth[0, p, 2]))) < ROTATION_TOLERANCE_DEG


def test_png_folder_is_read_in_natural_order_and_roi_keeps_full_frame_coordinates(tmp_path):
    frames, truth = _two_post_video()
    folder = tmp_path / "frames"
    folder.mkdir()
    for index, frame in enumerate(to_uint16(frames)):
        iio.imwrite(folder / f"frame_{index}.png", frame)  # frame_10 must come after frame_9
    output = tmp_path / "roi.h5"
    # ROI around the right post only.
    assert (
        run_cli(
            ["track", folder, "--um-per-px", 1, "--fps", 1, "--roi", 70, 20, 70, 80, "-o", output, "--no-plot", "-q"]
        )
        == 0
    )
    with h5py.File(output, "r") as h5:
        center_px, rest = h5["center_px"][()], h5["rest_centers"][()]
        assert "--roi 70 20 70 80" in h5.attrs["command_line"]
    assert center_px.shape == (12, 1, 2)
    assert np.max(np.hypot(*(center_px[:, 0] - truth[:, 1, :2]).T)) < POSITION_TOLERANCE_PX
    np.testing.assert_allclose(rest[0], [truth[0, 1, 0], -truth[0, 1, 1]], atol=POSITION_TOLERANCE_PX)


def test_mp4_round_trip(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    frames, truth = _two_post_video(shape=(112, 144))  # multiples of 16: ffmpeg does not resize
    video = tmp_path / "posts.mp4"
    frames_8bit = [np.clip(np.round(frame * 220 + 15), 0, 255).astype(np.uint8) for frame in frames]
    try:
        iio.imwrite(video, np.stack(frames_8bit), fps=10, codec="libx264", quality=10, macro_block_size=16)
    except Exception as err:  # no ffmpeg binary or codec on this machine
        pytest.skip(f"cannot write mp4 here: {err}")
    output = tmp_path / "posts.h5"
    assert (
        run_cli(["track", video, "--um-per-px", 1, "--fps", 10, "--channel", "green", "-o", output, "--no-plot", "-q"])
        == 0
    )
    with h5py.File(output, "r") as h5:
        center_px, twist, lost = h5["center_px"][()], h5["twist"][()], h5["lost"][()]
    assert center_px.shape == (12, 2, 2) and not lost.any()
    # Lossy compression: looser than the 0.3 px / 0.5 deg of the uncompressed cases.
    for p in range(2):
        assert np.max(np.hypot(*(center_px[:, p] - truth[:, p, :2]).T)) < 0.5
        assert np.max(np.abs(twist[:, p] - (truth[:, p, 2] - truth[0, p, 2]))) < 1.0


def _write_trajectory(path, time, tip_xy, twist=None, source="simulation", lost=None):
    tip = np.zeros(tip_xy.shape[:2] + (3,))
    tip[..., :2] = tip_xy
    tip[..., 2] = 0.3 * tip_xy[..., 0]  # a simulation has a z displacement; compare ignores it
    with h5py.File(path, "w") as h5:
        h5.attrs["source"] = source
        h5["time"] = time
        h5["tip"] = tip
        h5["twist"] = twist if twist is not None else np.zeros(tip_xy.shape[:2])
        if lost is not None:
            h5["lost"] = lost


def _bending(time_s):
    """A simulated bending response to light switched on at t = 0 (um): rise, overshoot, settle."""
    x = 6.0 * (1.0 - np.exp(-time_s / 1.5)) + 1.5 * np.sin(time_s)
    y = -2.0 * (1.0 - np.exp(-time_s / 0.8))
    return np.stack([x, y], axis=-1)[:, None, :]


def test_compare_fits_the_time_scale_and_reports_zero_rms_for_identical_runs(tmp_path, capsys):
    k_true = 2.7
    sim_time = np.linspace(0.0, 10.0, 1001)
    sim_path = tmp_path / "sim.h5"
    _write_trajectory(sim_path, sim_time, _bending(sim_time))
    exp_time = np.arange(0.0, 25.0, 0.25)  # 4 fps, inside 10 s * k_true
    exp_tip = _bending(exp_time / k_true)
    lost = np.zeros((exp_time.size, 1), bool)
    lost[40:44] = True
    exp_tip[40:44] = np.nan
    track_path = tmp_path / "track.h5"
    _write_trajectory(
        track_path, exp_time, exp_tip, twist=np.full((exp_time.size, 1), np.nan), source="track", lost=lost
    )

    numbers = tmp_path / "fit.json"
    plot = tmp_path / "overlay.png"
    assert run_cli(["compare", sim_path, track_path, "--time-scale", "fit", "--json", numbers, "--plot", plot]) == 0
    fitted = json.loads(numbers.read_text())
    assert fitted["time_scale"] == pytest.approx(k_true, rel=1e-3)
    assert fitted["rms_um"] < 0.01
    assert fitted["n_samples"] == exp_time.size - 4  # lost samples are left out
    assert plot.stat().st_size > 1000
    assert "RMS" in capsys.readouterr().out

    # A wrong, given time scale shows as a large RMS.
    wrong = tracking.compare_files(sim_path, track_path, time_scale=1.0)
    assert not wrong.time_scale_fitted and wrong.rms_um > 1.0

    # The same trajectory on both sides: k = 1 and RMS 0, given or fitted.
    identical = tracking.compare_files(sim_path, sim_path)
    assert identical.time_scale == 1.0 and identical.rms_um == pytest.approx(0.0, abs=1e-12)
    refit = tracking.compare_files(sim_path, sim_path, time_scale="fit")
    assert refit.time_scale == pytest.approx(1.0, rel=1e-4) and refit.rms_um < 1e-3


def test_track_then_compare_with_the_generating_motion(tmp_path):
    """End to end: the tracked file of a known motion compares with the motion at ~0 um."""
    frames, truth = _two_post_video()
    video = tmp_path / "posts.tif"
    iio.imwrite(video, np.stack(to_uint16(frames)))
    track_path = tmp_path / "posts.h5"
    assert run_cli(["track", video, "--um-per-px", 0.5, "--fps", 4, "-o", track_path, "--no-plot", "-q"]) == 0
    sim_time = np.arange(12) / 4.0 / 2.0  # the "simulation" ran twice as fast
    sim_tip = np.stack([truth[:, :, 0] - truth[0, :, 0], -(truth[:, :, 1] - truth[0, :, 1])], axis=-1) * 0.5
    sim_path = tmp_path / "sim.h5"
    _write_trajectory(sim_path, sim_time, sim_tip)
    result = tracking.compare_files(sim_path, track_path, time_scale=2.0)
    assert result.n_samples == 24
    assert result.rms_um < POSITION_TOLERANCE_PX * 0.5


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--um-per-px", "0", "--fps", "10"], "--um-per-px"),
        (["--um-per-px", "-0.5", "--fps", "10"], "--um-per-px"),
        (["--um-per-px", "nan", "--fps", "10"], "--um-per-px"),
        (["--um-per-px", "1", "--fps", "0"], "--fps"),
        (["--um-per-px", "1", "--fps", "fast"], "--fps"),
        (["--um-per-px", "1", "--fps", "10", "--roi", "0", "0", "0", "20"], "--roi"),
        (["--um-per-px", "1", "--fps", "10", "--roi", "-5", "0", "20", "20"], "--roi"),
        (["--um-per-px", "1", "--fps", "10", "--roi", "0", "0", "20"], "--roi"),
        (["--um-per-px", "1"], "--fps"),
    ],
)
def test_track_rejects_bad_options(tmp_path, capsys, argv, option):
    video = tmp_path / "video.tif"
    video.write_bytes(b"")
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", video, *argv])
    assert exit_info.value.code == 2
    assert option in capsys.readouterr().err


def test_track_reports_missing_input_and_roi_outside_the_frame(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", tmp_path / "nope.mp4", "--um-per-px", 1, "--fps", 1])
    assert exit_info.value.code == 2
    assert "does not exist" in capsys.readouterr().err

    frames, _ = _two_post_video(n_frames=2)
    video = tmp_path / "small.tif"
    iio.imwrite(video, np.stack(to_uint16(frames)))
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", video, "--um-per-px", 1, "--fps", 1, "--roi", 100, 0, 60, 50, "-o", tmp_path / "x.h5"])
    message = str(exit_info.value.code)
    assert "roi" in message and "exceeds the frame of 144 x 112 px" in message


@pytest.mark.parametrize(
    "extra, option",
    [
        (["--time-scale", "-2"], "--time-scale"),
        (["--time-scale", "often"], "--time-scale"),
        (["--time-scale", "fit", "--time-scale-range", "5", "1"], "--time-scale-range"),
        (["--pair", "0-1"], "--pair"),
        (["--min-overlap", "1.5"], "--min-overlap"),
    ],
)
def test_compare_rejects_bad_options(tmp_path, capsys, extra, option):
    path = tmp_path / "a.h5"
    _write_trajectory(path, np.arange(5.0), np.zeros((5, 1, 2)))
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["compare", path, path, *extra])
    assert exit_info.value.code == 2
    assert option in capsys.readouterr().err


def test_compare_reports_missing_file_and_bad_pair(tmp_path, capsys):
    path = tmp_path / "a.h5"
    _write_trajectory(path, np.arange(5.0), np.zeros((5, 1, 2)))
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["compare", tmp_path / "missing.h5", path])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["compare", path, path, "--pair", "3:0", "--no-plot"])
    assert "sim post 3 out of range" in str(exit_info.value.code)


def test_missing_imaging_extra_names_the_install_command(tmp_path, monkeypatch):
    frames, _ = _two_post_video(n_frames=1)
    video = tmp_path / "one.tif"
    iio.imwrite(video, np.stack(to_uint16(frames)))
    monkeypatch.setitem(sys.modules, "skimage.filters", None)  # makes the import fail
    with pytest.raises(tracking.MissingTrackDependency, match=r"pip install lcewarp\[track\]"):
        tracking.detect_posts(frames[0])
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", video, "--um-per-px", 1, "--fps", 1, "-o", tmp_path / "x.h5"])
    assert "pip install lcewarp[track]" in str(exit_info.value.code)


def test_dark_posts_in_bright_field():
    """Bright-field videos show posts darker than the background: --polarity dark."""
    motions = [lambda f: ("square", 50.4 + 0.3 * f, 47.8 - 0.2 * f, 14.0, 1.5 * f)]
    frames, truth = render_video(
        (96, 112), motions, 6, seed=8, noise=0.02, blur_px=1.5, background=0.8, foreground=0.25
    )
    result = tracking.track_posts(frames, tracking.TrackParameters(polarity="dark"))
    assert result.n_posts == 1 and not result.lost.any()
    assert np.max(position_errors_px(result, truth, 0)) < POSITION_TOLERANCE_PX
    assert np.max(np.abs(twist_errors_deg(result, truth, 0))) < ROTATION_TOLERANCE_DEG


def test_video_without_posts_exits_with_a_message(tmp_path, capsys):
    rng = np.random.default_rng(9)
    frames = [render_frame((64, 64), [], rng=rng) for _ in range(3)]
    video = tmp_path / "empty.tif"
    iio.imwrite(video, np.stack(to_uint16(frames)))
    output = tmp_path / "empty.h5"
    assert run_cli(["track", video, "--um-per-px", 1, "--fps", 1, "-o", output]) == 1
    assert "no post found" in capsys.readouterr().err
    assert not output.exists()


def test_unreadable_video_is_reported(tmp_path):
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"this is not a video")
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", video, "--um-per-px", 1, "--fps", 1])
    assert "cannot read" in str(exit_info.value.code) and "broken.mp4" in str(exit_info.value.code)


def test_frames_of_different_sizes_are_rejected(tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    iio.imwrite(folder / "a_1.png", np.zeros((40, 50), np.uint8))
    iio.imwrite(folder / "a_2.png", np.zeros((40, 60), np.uint8))
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["track", folder, "--um-per-px", 1, "--fps", 1])
    assert "frame 1 is 60 x 40 px, the first was 50 x 40 px" in str(exit_info.value.code)


def test_compare_needs_no_imaging_extra(tmp_path):
    """compare only reads HDF5: it must work where scikit-image and imageio are absent."""
    import subprocess

    path = tmp_path / "a.h5"
    _write_trajectory(path, np.arange(5.0), np.ones((5, 1, 2)))
    code = (
        "import sys; sys.modules.update({'skimage': None, 'imageio': None, 'imageio.v3': None});"
        "from lcewarp import tracking;"
        f"print(tracking.compare_files({str(path)!r}, {str(path)!r}).rms_um)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert float(done.stdout) == 0.0


def test_tracking_result_holds_no_hdf5_object_newer_than_1_14(tmp_path, monkeypatch):
    """ParaView and HDF5-1.14 tools open the tracking file: it is written with object versions
    bounded to 1.14, and VTK's own HDF5 (1.14) opens every group, dataset and attribute in it."""
    frames, _ = _two_post_video(n_frames=3)
    result = tracking.track_posts(frames, tracking.TrackParameters(um_per_px=0.5, fps=2.0))
    path = tmp_path / "posts_track.h5"
    writes = record_writes(monkeypatch)
    tracking.write_track_h5(path, result, command_line="lcewarp track posts.tif", source="posts.tif")
    assert [name for name, _ in writes] == [str(path)]
    assert all(high <= h5py.h5f.LIBVER_V114 for _, (low, high) in writes), writes
    assert objects_hdf5_1_14_cannot_open(path) == []


def test_the_hdf5_1_14_reader_refuses_what_only_newer_libraries_read(tmp_path):
    """The check above can fail: in their newest versions (libver "latest" under HDF5 2.0), a
    boolean attribute (as a tracking file holds) and the filters of a compressed dataset (as a
    simulation result holds) do not open in HDF5 1.14."""
    if h5py.version.hdf5_version_tuple < (2, 0):
        pytest.skip(f"h5py's HDF5 {h5py.version.hdf5_version} writes nothing that 1.14 cannot read")
    path = tmp_path / "latest.h5"
    with h5py.File(path, "w", libver="latest") as h5:
        h5.attrs["tip_z_measured"] = False
        h5.create_dataset("tip", shape=(0, 3), maxshape=(None, 3), dtype=np.float64, chunks=(1, 3), compression="gzip")
    assert objects_hdf5_1_14_cannot_open(path) == ["/@tip_z_measured", "/tip"]
