"""USD animation of a run: the structures' deformed boundaries coloured by cis fraction, and the lights.

One animated stage per run, authored with usd-core (``pxr``) directly:

* ``/World/Structures/<name>``: one ``UsdGeom.Mesh`` per structure (its boundary quads, with its
  own local point indexing). Topology (``faceVertexCounts``, all 4, and ``faceVertexIndices``) is
  written once; ``points`` (um), ``extent`` (um) and ``primvars:displayColor`` (vertex
  interpolation) are time-sampled, one sample per recorded frame. The colour is linear in the cis
  fraction 1 - n_t, from blue (n_t = 1, all trans) to yellow (n_t = 0, all cis), the map of the
  study (:func:`lcewarp.record.plots.cis_rgb`). The custom attribute ``lcewarp:surfaceNode``
  (int[]) maps each mesh point to its index in the result's ``surface_nodes``.
* ``/World/Lights/<name>``: one ``UsdLux.DistantLight`` per light, rotated so that its local -Z
  axis (the way a distant light shines) is the stored propagation direction; ``inputs:intensity``
  is time-sampled (see :data:`LIGHT_INTENSITY_PER_MW_CM2`) and 0 while the light is off.
* ``/World/Camera`` (optional): a ``UsdGeom.Camera`` looking obliquely down at the bounding box
  of every recorded frame.

Stage metadata: metersPerUnit = 1e-6 (lengths in micrometres), upAxis = Z, one time code per frame
index (startTimeCode 0, endTimeCode = the last frame index) and timeCodesPerSecond =
framesPerSecond = 1 / frame_every, so that a player runs the animation in real time.

Memory: authored time samples stay in memory until they are saved. For crate files (``.usdc``,
``.usd``) the writer saves incrementally whenever the pending samples exceed ``flush_bytes``; crate
saves append only the new samples and the saved ones are then read back lazily from the file, so
memory stays bounded and a run that stops early still leaves a playable file up to the last save.
Text files (``.usda``) keep every sample in memory until :meth:`UsdStageWriter.close` (and are
slow to write and read for large scenes): :func:`write_usd` picks ``.usda`` only for small results.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import h5py
import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, Vt

from lcewarp.record.plots import cis_rgb, frame_count, read_attr_str, read_strings

# inputs:intensity of a DistantLight = LIGHT_INTENSITY_PER_MW_CM2 * irradiance (mW/cm^2) while the
# light is on, 0 while off. USD light intensity is a renderer-relative quantity without physical
# units, so the map is a plain scale; 1 keeps the numbers equal to the study's mW/cm^2. The nominal
# irradiance is also stored unscaled as ``lcewarp:irradiance_mW_cm2`` on each light.
LIGHT_INTENSITY_PER_MW_CM2 = 1.0

# Above this estimated text size write_usd chooses the binary crate format: usda of a large run is
# slow to write and to load, and cannot be saved incrementally.
USDA_MAX_BYTES = 32 * 2**20

# Pending time-sample bytes after which a crate stage is saved (incremental append).
DEFAULT_FLUSH_BYTES = 512 * 2**20

_CRATE_SUFFIXES = (".usdc", ".usd")
_SUFFIXES = (".usda",) + _CRATE_SUFFIXES


def prim_name(name: str, taken: set[str]) -> str:
    """A valid, unique USD prim name for a structure or light name (``taken`` is updated)."""
    base = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "unnamed"
    if not (base[0].isalpha() or base[0] == "_"):
        base = "_" + base
    candidate, k = base, 1
    while candidate in taken or not Tf.IsValidIdentifier(candidate):
        k += 1
        candidate = f"{base}_{k}"
    taken.add(candidate)
    return candidate


def rotation_from_minus_z(direction) -> Gf.Quatf:
    """Unit quaternion rotating the local -Z axis onto ``direction`` (3,), which need not be unit.

    For unit a = -Z and b: q = (1 + a.b, a x b) normalised (half-angle form); b = +Z, where the
    axis is undefined, is a half turn about +X.
    """
    b = np.asarray(direction, dtype=np.float64).reshape(3)
    norm = np.linalg.norm(b)
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"light direction must be a non-zero finite vector, got {b.tolist()}")
    b = b / norm
    w = 1.0 - b[2]  # 1 + (-Z).b
    if w < 1e-9:
        return Gf.Quatf(0.0, Gf.Vec3f(1.0, 0.0, 0.0))
    q = np.array([w, b[1], -b[0], 0.0])  # (-Z) x b = (b_y, -b_x, 0)
    q /= np.linalg.norm(q)
    return Gf.Quatf(float(q[0]), Gf.Vec3f(float(q[1]), float(q[2]), float(q[3])))


def _camera_transform(lo: np.ndarray, hi: np.ndarray, vertical_fov_deg: float):
    """(transform Gf.Matrix4d, eye distance um, radius um) of a camera that sees the box [lo, hi]
    (um) obliquely: 35 deg above the horizon, from the -y side, 30 deg round towards +x."""
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    elevation, azimuth = math.radians(35.0), math.radians(-60.0)
    toward_eye = np.array(
        [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation)]
    )
    # Distance at which the bounding sphere fills the vertical field of view, with a 10 % margin.
    distance = 1.1 * radius / math.sin(0.5 * math.radians(vertical_fov_deg))
    eye = center + distance * toward_eye
    z_cam = toward_eye  # a USD camera looks along its local -Z
    x_cam = np.cross([0.0, 0.0, 1.0], z_cam)
    x_cam /= np.linalg.norm(x_cam)
    y_cam = np.cross(z_cam, x_cam)
    # Row-vector convention: rows are the images of the local axes, the last row the translation.
    m = Gf.Matrix4d(
        *x_cam.tolist(), 0.0,
        *y_cam.tolist(), 0.0,
        *z_cam.tolist(), 0.0,
        *eye.tolist(), 1.0,
    )  # fmt: skip
    return m, distance, radius


def _checked_surface(path: Path, surface_quads, structure_of_quad, structure_names, surface_nodes_count, frame_every_s):
    """The writer's inputs as arrays, or ValueError naming what is wrong."""
    if path.suffix not in _SUFFIXES:
        raise ValueError(f"USD path must end in {', '.join(_SUFFIXES)}, got {path.name!r}")
    if not (np.isfinite(frame_every_s) and frame_every_s > 0.0):
        raise ValueError(f"frame_every_s must be positive, got {frame_every_s}")
    quads = np.asarray(surface_quads, dtype=np.int64)
    owner = np.asarray(structure_of_quad, dtype=np.int64)
    names = [str(n) for n in structure_names]
    S, P = int(surface_nodes_count), len(names)
    if quads.ndim != 2 or quads.shape[1] != 4 or len(quads) == 0:
        raise ValueError(f"surface_quads must be (B, 4) with B > 0, got {quads.shape}")
    if owner.shape != (len(quads),):
        raise ValueError(f"structure_of_quad must be ({len(quads)},), got {owner.shape}")
    if quads.size and (quads.min() < 0 or quads.max() >= S):
        raise ValueError(f"surface_quads index outside 0..{S - 1}")
    if owner.size and (owner.min() < 0 or owner.max() >= P):
        raise ValueError(f"structure_of_quad outside 0..{P - 1}")
    return quads, owner, names


class UsdStageWriter:
    """Animated USD stage of one run, fed frame by frame (by the simulator or by :func:`write_usd`).

    Parameters
    ----------
    path: output file, ``.usda`` (text), ``.usdc`` or ``.usd`` (binary crate).
    surface_quads: (B, 4) int, boundary quads as indices into the S surface nodes, outward and
        counter-clockwise seen from outside (right-handed, USD's default orientation).
    structure_of_quad: (B,) int, structure index of each quad.
    structure_names: (P,) names; prims are named after them (sanitised, made unique).
    surface_nodes_count: S, the length of the per-frame surface arrays.
    lights: list of dicts with ``direction`` (3,) propagation direction, ``intensity`` mW/cm^2 and
        ``name``.
    frame_every_s: s between recorded frames; sets timeCodesPerSecond = framesPerSecond.
    intensity_scale: USD intensity per mW/cm^2 (default :data:`LIGHT_INTENSITY_PER_MW_CM2`).
    camera: add ``/World/Camera`` framing everything recorded.
    flush_bytes: crate formats only: save incrementally once this many bytes of samples are pending.
    metadata: JSON-serialisable dict stored in the root layer's customLayerData under
        ``lcewarp:metadata`` (scene name, source file, ...).

    Time code = frame index. A structure whose points (or trans fractions) are not all finite at a
    frame gets no points (or colour) sample there, so players interpolate over lost frames.
    """

    def __init__(
        self,
        path,
        surface_quads,
        structure_of_quad,
        structure_names,
        surface_nodes_count: int,
        lights,
        frame_every_s: float,
        *,
        intensity_scale: float = LIGHT_INTENSITY_PER_MW_CM2,
        camera: bool = True,
        flush_bytes: int = DEFAULT_FLUSH_BYTES,
        metadata: dict | None = None,
    ):
        self.path = Path(path)
        quads, owner, names = _checked_surface(
            self.path, surface_quads, structure_of_quad, structure_names, surface_nodes_count, frame_every_s
        )
        S, P = int(surface_nodes_count), len(names)
        self.surface_nodes_count = S
        self.frame_every_s = float(frame_every_s)
        self.intensity_scale = float(intensity_scale)
        self.flush_bytes = int(flush_bytes)
        self._crate = self.path.suffix in _CRATE_SUFFIXES
        local, quad_order, quad_starts, starts = self._index_points(quads, owner, S, P)
        self.stage = self._create_stage(metadata)
        self._define_meshes(names, local, quad_order, quad_starts, starts)
        self._define_lights(lights)
        M = len(self._gather)
        self._points_buffer = np.empty((M, 3), dtype=np.float32)
        self._colors_buffer = np.empty((M, 3), dtype=np.float32)
        self._trans_buffer = np.empty(M, dtype=np.float32)
        self._camera = UsdGeom.Camera.Define(self.stage, "/World/Camera") if camera else None
        self._lo = np.full(3, np.inf)
        self._hi = np.full(3, -np.inf)
        self._last_code = None
        self._pending_bytes = 0
        self.frames_written = 0
        self.closed = False

    def _index_points(self, quads, owner, S: int, P: int):
        """Local point indexing per structure: the surface nodes its quads use, ascending. One
        (structure, node) key per used pair, sorted by structure then node, so each structure's
        nodes are one contiguous run of ``_gather`` and a frame needs a single gather. Returns
        the quads' local corner indices, the quads ordered by structure with each structure's
        start, and each structure's start in ``_gather``."""
        keys = np.unique((owner[:, None] * S + quads).reshape(-1))
        key_structure = keys // S
        self._gather = (keys % S).astype(np.int64)
        counts = np.bincount(key_structure, minlength=P)
        starts = np.concatenate([[0], np.cumsum(counts)])
        local = np.searchsorted(keys, owner[:, None] * S + quads) - starts[owner][:, None]
        quad_order = np.argsort(owner, kind="stable")
        quad_starts = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=P))])
        # Structures without boundary quads (none in a valid mesh) get no prim.
        self._meshed = np.nonzero(counts > 0)[0]
        self._starts = starts[self._meshed]
        self._ends = starts[self._meshed + 1]
        return local, quad_order, quad_starts, starts

    def _create_stage(self, metadata: dict | None) -> Usd.Stage:
        """The stage: um, Z up, one time code per frame, the run's metadata in the root layer."""
        self._layer = self._create_layer()
        stage = Usd.Stage.Open(self._layer)
        UsdGeom.SetStageMetersPerUnit(stage, 1e-6)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(0.0)
        stage.SetTimeCodesPerSecond(1.0 / self.frame_every_s)
        stage.SetFramesPerSecond(1.0 / self.frame_every_s)
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        self._layer.customLayerData = {
            "lcewarp:format": "lcewarp-usd",
            "lcewarp:frame_every_s": self.frame_every_s,
            "lcewarp:light_intensity_per_mW_cm2": self.intensity_scale,
            "lcewarp:metadata": json.dumps(metadata or {}),
        }
        self._time_attr = world.GetPrim().CreateAttribute("lcewarp:time_s", Sdf.ValueTypeNames.Double, custom=True)
        return stage

    def _define_meshes(self, names, local, quad_order, quad_starts, starts) -> None:
        """One Mesh prim per structure under /World/Structures, its quads fixed, points per frame."""
        stage = self.stage
        UsdGeom.Scope.Define(stage, "/World/Structures")
        taken: set[str] = set()
        self.mesh_paths: list[Sdf.Path] = []
        self._points_paths, self._color_paths, self._extent_paths = [], [], []
        for s in self._meshed:
            mesh = UsdGeom.Mesh.Define(stage, f"/World/Structures/{prim_name(names[s], taken)}")
            mine = quad_order[quad_starts[s] : quad_starts[s + 1]]
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mine), 4, dtype=np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(local[mine].reshape(-1).astype(np.int32)))
            # Voxel boundaries are polyhedra: no subdivision smoothing of the cube corners.
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
            prim = mesh.GetPrim()
            prim.SetCustomDataByKey("lcewarp:structure_name", names[s])
            prim.SetCustomDataByKey("lcewarp:structure_index", int(s))
            prim.CreateAttribute("lcewarp:surfaceNode", Sdf.ValueTypeNames.IntArray, custom=True).Set(
                Vt.IntArray.FromNumpy(self._gather[starts[s] : starts[s + 1]].astype(np.int32))
            )
            color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
            self.mesh_paths.append(prim.GetPath())
            self._points_paths.append(mesh.CreatePointsAttr().GetPath())
            self._color_paths.append(color.GetAttr().GetPath())
            self._extent_paths.append(mesh.CreateExtentAttr().GetPath())

    def _define_lights(self, lights) -> None:
        """One DistantLight per light under /World/Lights, its intensity switched per frame."""
        UsdGeom.Scope.Define(self.stage, "/World/Lights")
        taken: set[str] = set()
        self._light_paths, self._light_intensity = [], []
        for k, light in enumerate(lights):
            name = str(light.get("name", f"light{k}"))
            irradiance = float(light["intensity"])
            lux = UsdLux.DistantLight.Define(self.stage, f"/World/Lights/{prim_name(name, taken)}")
            UsdGeom.Xformable(lux).AddOrientOp(UsdGeom.XformOp.PrecisionFloat).Set(
                rotation_from_minus_z(light["direction"])
            )
            lux.GetPrim().CreateAttribute("lcewarp:irradiance_mW_cm2", Sdf.ValueTypeNames.Double, custom=True).Set(
                irradiance
            )
            lux.GetPrim().SetCustomDataByKey("lcewarp:light_name", name)
            self._light_paths.append(lux.CreateIntensityAttr().GetPath())
            self._light_intensity.append(irradiance * self.intensity_scale)
        self._light_intensity = np.asarray(self._light_intensity, dtype=np.float64)

    def _create_layer(self) -> Sdf.Layer:
        """A new layer at ``path``; an anonymous one (exported at close) when a layer with that
        identifier is still open in this process, which Sdf.Layer.CreateNew refuses."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._export = False
        if Sdf.Layer.Find(str(self.path.absolute())) is None:
            try:
                return Sdf.Layer.CreateNew(str(self.path.absolute()))
            except Tf.ErrorException:
                pass
        self._export = True
        return Sdf.Layer.CreateAnonymous(self.path.stem + self.path.suffix)

    def add_frame(self, frame_index: int, time_s: float, surface_positions, surface_trans_fraction, light_on) -> None:
        """Author one frame at time code ``frame_index``.

        surface_positions (S, 3) float32 um; surface_trans_fraction (S,) float32 n_t;
        light_on (L,) int, nonzero where the light is on; time_s (s) is stored in ``lcewarp:time_s``.
        """
        if self.closed:
            raise RuntimeError("UsdStageWriter is closed")
        S = self.surface_nodes_count
        positions = np.asarray(surface_positions)
        trans = np.asarray(surface_trans_fraction)
        on = np.asarray(light_on).reshape(-1)
        if positions.shape != (S, 3) or trans.shape != (S,):
            raise ValueError(f"surface arrays must be ({S}, 3) and ({S},), got {positions.shape} and {trans.shape}")
        if on.shape != (len(self._light_paths),):
            raise ValueError(f"light_on must be ({len(self._light_paths)},), got {on.shape}")
        code = float(frame_index)

        # np.take (not fancy indexing, ~4x slower here) gathers each structure's points into one
        # contiguous run, which Vt arrays are then copied from without further reshuffling.
        # The buffers are reused frame after frame: fresh 10-MB arrays would cost page faults.
        positions = positions.astype(np.float32, copy=False)
        trans = trans.astype(np.float32, copy=False)
        points = np.take(positions, self._gather, axis=0, out=self._points_buffer, mode="clip")
        n_t = np.take(trans, self._gather, out=self._trans_buffer, mode="clip")
        colors = cis_rgb(n_t, out=self._colors_buffer)
        starts, ends = self._starts, self._ends
        points_ok = colors_ok = np.ones(len(starts), dtype=bool)
        if not np.isfinite(points).all():  # the flat test is cheap; find the lost structures only then
            points_ok = np.logical_and.reduceat(np.isfinite(points).all(axis=1), starts)
        if not np.isfinite(n_t).all():
            colors_ok = np.logical_and.reduceat(np.isfinite(n_t), starts)
        extents = np.stack(
            [np.minimum.reduceat(points, starts, axis=0), np.maximum.reduceat(points, starts, axis=0)], axis=1
        )  # (K, 2, 3) um: min and max corner per structure
        if points_ok.any():
            good = extents[points_ok]
            self._lo = np.minimum(self._lo, good[:, 0].min(axis=0))
            self._hi = np.maximum(self._hi, good[:, 1].max(axis=0))
        intensity = np.where(on != 0, self._light_intensity, 0.0)

        layer = self._layer
        # One change notification for the whole frame instead of one per sample; the Sdf-level
        # SetTimeSample skips Usd's per-call edit-target resolution (specs exist already).
        with Sdf.ChangeBlock():
            for k in range(len(starts)):
                a, b = starts[k], ends[k]
                if points_ok[k]:
                    layer.SetTimeSample(self._points_paths[k], code, Vt.Vec3fArray.FromNumpy(points[a:b]))
                    layer.SetTimeSample(self._extent_paths[k], code, Vt.Vec3fArray.FromNumpy(extents[k]))
                if colors_ok[k]:
                    layer.SetTimeSample(self._color_paths[k], code, Vt.Vec3fArray.FromNumpy(colors[a:b]))
            for path, value in zip(self._light_paths, intensity):
                layer.SetTimeSample(path, code, float(value))
            layer.SetTimeSample(self._time_attr.GetPath(), code, float(time_s))
        self._last_code = code if self._last_code is None else max(self._last_code, code)
        self.frames_written += 1
        self._pending_bytes += points.nbytes + colors.nbytes
        if self._crate and not self._export and self._pending_bytes >= self.flush_bytes:
            self.flush()

    def _finish_metadata(self) -> None:
        if self._last_code is not None:
            self.stage.SetEndTimeCode(self._last_code)
        if self._camera is not None and np.all(np.isfinite(self._lo)):
            camera = self._camera
            camera.CreateProjectionAttr(UsdGeom.Tokens.perspective)
            focal, vertical_aperture = 35.0, 20.955
            camera.CreateFocalLengthAttr(focal)
            camera.CreateHorizontalApertureAttr(20.955 * 16.0 / 9.0)
            camera.CreateVerticalApertureAttr(vertical_aperture)
            fov = math.degrees(2.0 * math.atan(0.5 * vertical_aperture / focal))
            transform, distance, radius = _camera_transform(self._lo, self._hi, fov)
            xformable = UsdGeom.Xformable(camera)
            ops = xformable.GetOrderedXformOps()
            op = ops[0] if ops else xformable.AddTransformOp()
            op.Set(transform)
            camera.CreateClippingRangeAttr(
                Gf.Vec2f(max(distance - 2.0 * radius, 1e-3 * distance), distance + 2.0 * radius)
            )

    def flush(self) -> None:
        """Save what is authored so far (crate files append only the new samples)."""
        self._finish_metadata()
        if not self._export:
            self._layer.Save()
        self._pending_bytes = 0

    def close(self) -> Path:
        """Write the end time code and the camera, save, and return the path."""
        if self.closed:
            return self.path
        self._finish_metadata()
        if self._export:
            self._layer.Export(str(self.path.absolute()))
            # A stale layer of the previous file at this path would otherwise shadow the new one.
            stale = Sdf.Layer.Find(str(self.path.absolute()))
            if stale is not None:
                stale.Reload(True)
        else:
            self._layer.Save()
        self.closed = True
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_lights(f: h5py.File) -> list[dict]:
    """Lights of a result file as dicts (direction (3,), intensity mW/cm^2, name); [] without any."""
    if "lights" not in f or "direction" not in f["lights"]:
        return []
    g = f["lights"]
    directions = np.asarray(g["direction"][()], dtype=np.float64).reshape(-1, 3)
    intensity = np.asarray(g["intensity"][()], dtype=np.float64).reshape(-1)
    names = read_strings(g["names"]) if "names" in g else [f"light{k}" for k in range(len(directions))]
    return [
        {"direction": directions[k], "intensity": float(intensity[k]), "name": names[k]} for k in range(len(directions))
    ]


def write_usd(h5_path, usd_path=None, frame_stride: int = 1, **writer_options) -> Path:
    """USD animation of a result file; returns the path written.

    usd_path: default ``<stem>.usda`` beside the .h5 when the text would stay under
    :data:`USDA_MAX_BYTES`, else ``<stem>.usdc``; an explicit ``.usda``/``.usdc``/``.usd`` is
    honoured. frame_stride: keep every k-th frame (time codes stay frame indices, so playback
    remains real time). writer_options go to :class:`UsdStageWriter`.
    """
    h5_path = Path(h5_path)
    if frame_stride < 1:
        raise ValueError(f"frame_stride must be >= 1, got {frame_stride}")
    with h5py.File(h5_path, "r", swmr=True) as f:
        T = frame_count(f)
        positions = f["surface_positions"]
        trans = f["surface_trans_fraction"]
        S = positions.shape[1]
        frames = np.arange(0, T, frame_stride)
        if usd_path is None:
            # ~13 characters per float in usda, 6 floats per point and frame (points, colour).
            text_bytes = len(frames) * S * 6 * 13
            usd_path = h5_path.with_suffix(".usda" if text_bytes <= USDA_MAX_BYTES else ".usdc")
        frame_every = float(f.attrs.get("frame_every", 0.0))
        if not frame_every > 0.0:
            time = f["time"][: max(T, 2)]
            frame_every = float(np.median(np.diff(time))) if len(time) > 1 else 1.0
        light_on = f["light_on"][:T] if "light_on" in f else np.zeros((T, 0), dtype=np.int8)
        metadata = {"name": read_attr_str(f.attrs, "name"), "source": str(h5_path.name), "frame_stride": frame_stride}
        writer = UsdStageWriter(
            usd_path,
            f["surface_quads"][()],
            f["structure_of_quad"][()],
            read_strings(f["structure_names"]),
            S,
            read_lights(f),
            frame_every,
            metadata=metadata,
            **writer_options,
        )
        time = f["time"][:T]
        # Read blocks of frames: one HDF5 hyperslab per block instead of one per frame.
        block = max(1, int(64 * 2**20 // max(1, S * 16)))
        with writer:
            for b0 in range(0, len(frames), block):
                sel = frames[b0 : b0 + block]
                window = slice(int(sel[0]), int(sel[-1]) + 1, frame_stride)
                pos_block = positions[window]
                nt_block = trans[window]
                for j, t in enumerate(sel):
                    writer.add_frame(int(t), float(time[t]), pos_block[j], nt_block[j], light_on[t])
    return writer.path
