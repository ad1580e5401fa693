"""HDF5 results (layout: LAYOUT.md beside this file), written frame by frame in SWMR mode.

Every frame is flushed, so a crash loses at most the frame in flight and a reader can open the
file while the run writes it. ``time`` is extended last in each frame: a frame counts as written
once its time is there. A small ``checkpoint`` group holds the full state of the last frames
(positions, trans fraction, and the solved shape before it with its time, which the next
equilibrium solve extrapolates from) in two slots written alternately, each slot's time last, so
that whenever a writer dies one slot is complete and an interrupted run resumes exactly.

The compressed series are deflated chunk by chunk on a pool of threads (:func:`write_deflated`);
the frame is written before the run steps on, so that every frame made before a kill is kept.
"""

from __future__ import annotations

import json
import os
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

# HDF5 object versions every file of the project is written with: the lowest that SWMR allows
# (1.10) up to 1.14, so that readers built on HDF5 1.10-1.14 (ParaView/VTK, MATLAB, HDFView,
# h5py < 3.16) open what a newer library writes. "latest" would let HDF5 2.0 write a layout
# message those readers cannot decode.
LIBVER = ("v110", "v114")
FORMAT_VERSION = 4  # 2: two checkpoint slots; 3: the shape history in each slot; 4: and the run log
CHECKPOINT_SLOTS = 2
LOG_BYTES = 1 << 16
FIELD_SHAPES = {"positions": (3,), "trans_fraction": (), "intensity": ()}


@dataclass
class Frame:
    """One recorded instant. time s; tip (P, 3) um; twist (P,) deg; surface_positions (S, 3) um;
    surface_trans_fraction (S,); light_on (L,); positions (N, 3) and trans_fraction (N,) of all
    nodes: the checkpoint, None in a frame that carries none; fields: name -> (N, ...) per-node
    arrays; shape_history: None or (t0 s, t1 s, positions at t0 (N, 3)), the two last solved shapes
    (the one at t1 is positions; t0 NaN and no positions if only that one was held)."""

    time: float
    tip: np.ndarray
    twist: np.ndarray
    surface_positions: np.ndarray
    surface_trans_fraction: np.ndarray
    light_on: np.ndarray
    positions: np.ndarray | None = None
    trans_fraction: np.ndarray | None = None
    fields: dict = field(default_factory=dict)
    shape_history: tuple | None = None
    log: dict | None = None  # the run log up to this frame, with a checkpoint (None: none kept)


@dataclass
class ResultHeader:
    """What is fixed for a run: mesh, structures, lights and metadata (root attributes)."""

    rest_positions: np.ndarray
    hexes: np.ndarray
    structure_of_node: np.ndarray
    structure_names: list
    rest_centers: np.ndarray
    surface_nodes: np.ndarray
    surface_quads: np.ndarray
    structure_of_quad: np.ndarray
    light_directions: np.ndarray
    light_intensities: np.ndarray
    light_names: list
    light_on_intervals: list
    fields: list
    attrs: dict


def _chunk(shape, itemsize, target=1 << 20):
    """One frame per chunk along T: every flushed frame writes its own chunks once. (Several frames
    per chunk would recompress and reallocate the chunk at every flush and bloat the file.)"""
    per_frame = int(np.prod(shape)) * itemsize
    if shape and per_frame > target:  # a very large frame: split it along the node axis
        rows = max(1, target // max(per_frame // shape[0], 1))
        return (1, min(rows, shape[0]), *shape[1:])
    return (1, *shape)


def write_deflated(dataset, k: int, values: np.ndarray, pool) -> None:
    """dataset[k] = values for a dataset chunked one row (frame) at a time with HDF5's shuffle and
    gzip filters: each chunk shuffled and deflated on a thread of ``pool`` (zlib and numpy's copies
    release the GIL, so a frame's chunks compress on all cores) and written as stored, the bytes
    HDF5's own filters decode (an edge chunk padded with zeros to its full extent, as HDF5 stores
    it)."""
    rows, item, level = dataset.chunks[1], values.dtype.itemsize, dataset.compression_opts
    starts = range(0, values.shape[0], rows)

    def deflate(start: int) -> bytes:
        piece = values[start : start + rows]
        if len(piece) < rows:
            piece = np.concatenate([piece, np.zeros((rows - len(piece), *piece.shape[1:]), dtype=piece.dtype)])
        shuffled = np.ascontiguousarray(piece).view(np.uint8).reshape(-1, item).T  # byte j of every value together
        return zlib.compress(shuffled.tobytes(), level)

    tail = (0,) * (dataset.ndim - 2)
    for start, data in zip(starts, pool.map(deflate, starts)):
        dataset.id.write_direct_chunk((k, start, *tail), data)


def create_file(path: str | Path) -> h5py.File:
    """A new HDF5 file (replacing any at path), written with the project's object versions."""
    return h5py.File(path, "w", libver=LIBVER)


def open_for_reading(path: str | Path) -> h5py.File:
    """Open a result for reading, also while a run writes it or after its writer was killed."""
    return h5py.File(path, "r", swmr=True)


def open_for_append(path: str | Path) -> h5py.File:
    """Open a result for appending. A writer killed mid-run (kill -9, power loss) leaves the SWMR
    "open for write" flag set, and HDF5 then refuses to open it for writing again (what the
    ``h5clear`` tool would fix); the file is still readable, so its content, datasets with their
    chunking and compression, is copied into a fresh file that replaces it."""
    path = Path(path)
    try:
        return h5py.File(path, "a", libver=LIBVER)
    except OSError:
        fresh = path.with_name(path.name + ".recovering")
        with open_for_reading(path) as src, create_file(fresh) as dst:
            for key, value in src.attrs.items():
                dst.attrs[key] = value
            for name in src:
                src.copy(src[name], dst, name=name)
        fresh.replace(path)
        return h5py.File(path, "a", libver=LIBVER)


class ResultWriter:
    """Creates (or, with resume, reopens) a result file and appends frames."""

    def __init__(
        self, path: str | Path, header: ResultHeader | None = None, resume: bool = False, frames: int | None = None
    ):
        self.path = Path(path)
        if resume:
            self.file = open_for_append(self.path)
            self.frames = int(self.file["time"].shape[0]) if frames is None else frames
            self._truncate(self.frames)
            self.fields = [n for n in FIELD_SHAPES if f"fields/{n}" in self.file]
            self.previous_wall_time = float(self.file["status/wall_time"][0])
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = create_file(self.path)
            self._create(header)
            self.frames = 0
            self.fields = list(header.fields)
            self.previous_wall_time = 0.0
        self.file.swmr_mode = True
        self._pool = None  # the threads that deflate the frames' chunks, started at the first frame

    def _create(self, h: ResultHeader) -> None:
        f = self.file
        f.attrs.update({"format": "lcewarp-result", "format_version": FORMAT_VERSION, "source": "simulation"})
        for k, v in h.attrs.items():
            f.attrs[k] = v
        f["rest_positions"] = h.rest_positions
        f["hexes"] = h.hexes.astype(np.int32)
        f["structure_of_node"] = h.structure_of_node.astype(np.int32)
        f["structure_names"] = np.array(h.structure_names, dtype=h5py.string_dtype())
        f["rest_centers"] = h.rest_centers
        f["surface_nodes"] = h.surface_nodes.astype(np.int32)
        f["surface_quads"] = h.surface_quads.astype(np.int32)
        f["structure_of_quad"] = h.structure_of_quad.astype(np.int32)
        g = f.create_group("lights")
        g["direction"] = np.asarray(h.light_directions, dtype=np.float64).reshape(-1, 3)
        g["intensity"] = np.asarray(h.light_intensities, dtype=np.float64)
        g["names"] = np.array(h.light_names, dtype=h5py.string_dtype())
        for k, on in enumerate(h.light_on_intervals):
            if on is not None:
                g[f"on_intervals_{k}"] = np.asarray(on, dtype=np.float64).reshape(-1, 2)
        P, S, L, N = len(h.structure_names), len(h.surface_nodes), len(h.light_names), len(h.rest_positions)
        series = {
            "time": ((), np.float64),
            "tip": ((P, 3), np.float64),
            "twist": ((P,), np.float64),
            "surface_positions": ((S, 3), np.float32),
            "surface_trans_fraction": ((S,), np.float32),
            "light_on": ((L,), np.int8),
        }
        series.update({f"fields/{n}": ((N, *FIELD_SHAPES[n]), np.float64) for n in h.fields})
        for name, (shape, dtype) in series.items():
            # A scene without lights has (T, 0) light_on: HDF5 chunks need positive sizes, and a
            # chunk may not exceed a fixed maximum, so an empty axis is left unlimited.
            f.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *(s if s else None for s in shape)),
                dtype=dtype,
                chunks=tuple(max(1, c) for c in _chunk(shape, np.dtype(dtype).itemsize)),
                compression="gzip" if shape else None,
                compression_opts=1 if shape else None,
                shuffle=bool(shape),
            )
        c = f.create_group("checkpoint")
        c.create_dataset("positions", shape=(CHECKPOINT_SLOTS, N, 3), dtype=np.float64)
        c.create_dataset("trans_fraction", shape=(CHECKPOINT_SLOTS, N), dtype=np.float64)
        c.create_dataset("previous_positions", shape=(CHECKPOINT_SLOTS, N, 3), dtype=np.float64)
        c.create_dataset("history_time", data=np.full((CHECKPOINT_SLOTS, 2), np.nan))  # (t0, t1); NaN: no history
        c.create_dataset("log", shape=(CHECKPOINT_SLOTS, LOG_BYTES), dtype=np.uint8)  # the run log at the slot's frame
        c.create_dataset("time", data=np.full(CHECKPOINT_SLOTS, -np.inf))  # -inf: slot not written yet
        s = f.create_group("status")
        s.create_dataset("complete", data=np.zeros(1, dtype=np.int8))
        s.create_dataset("wall_time", data=np.zeros(1, dtype=np.float64))
        # Run log (JSON text, utf-8, zero padded): fixed size because SWMR forbids new objects.
        s.create_dataset("log", data=np.zeros(LOG_BYTES, dtype=np.uint8))

    def _series(self):
        names = ["time", "tip", "twist", "surface_positions", "surface_trans_fraction", "light_on"]
        return names + [f"fields/{n}" for n in FIELD_SHAPES if f"fields/{n}" in self.file]

    def _truncate(self, frames: int) -> None:
        """Drop anything written beyond the last complete frame (a crash mid-frame)."""
        for name in self._series():
            if self.file[name].shape[0] != frames:
                self.file[name].resize(frames, axis=0)

    def append(self, frame: Frame) -> None:
        f, k = self.file, self.frames
        values = {
            "tip": frame.tip,
            "twist": frame.twist,
            "surface_positions": frame.surface_positions,
            "surface_trans_fraction": frame.surface_trans_fraction,
            "light_on": frame.light_on,
        }
        values.update({f"fields/{n}": frame.fields[n] for n in self.fields})
        for name, v in values.items():
            d = f[name]
            d.resize(k + 1, axis=0)
            if d.compression == "gzip" and d.shuffle and d.ndim >= 2 and len(v):
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(os.cpu_count() or 1, thread_name_prefix="lcewarp-deflate")
                write_deflated(d, k, np.asarray(v, dtype=d.dtype), self._pool)
            else:
                d[k] = v
        t = f["time"]
        t.resize(k + 1, axis=0)
        t[k] = frame.time
        f.flush()
        self.frames = k + 1
        if frame.positions is not None:
            self._checkpoint(frame)

    def _checkpoint(self, frame: Frame) -> None:
        f = self.file
        # The checkpoint goes after its frame, into the older of its two slots, that slot's time
        # after its state: a writer killed anywhere leaves the newer slot whole (its time marks
        # it); resuming drops the frames written after it and recomputes them.
        slot = int(np.argmin(f["checkpoint/time"][...]))
        where = slot if f["checkpoint/positions"].ndim == 3 else Ellipsis  # format 1 files: one slot
        f["checkpoint/positions"][where] = frame.positions
        f["checkpoint/trans_fraction"][where] = frame.trans_fraction
        if "checkpoint/history_time" in f:  # format 3
            history = frame.shape_history
            f["checkpoint/history_time"][slot] = (history[0], history[1]) if history is not None else (np.nan, np.nan)
            if history is not None and history[2] is not None:
                f["checkpoint/previous_positions"][slot] = history[2]
        if "checkpoint/log" in f and frame.log is not None:  # format 4
            f["checkpoint/log"][slot] = log_bytes(frame.log)
        f.flush()
        f["checkpoint/time"][slot] = frame.time
        f.flush()

    def close(self, complete: bool, wall_time: float, log: dict | None = None) -> None:
        """Mark the file complete or not; wall_time (s) is this writer's, added to the time of the
        runs it resumed; log is the whole run's (the resumed run's log continues the stored one)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.file["status/complete"][0] = int(complete)
        self.file["status/wall_time"][0] = self.previous_wall_time + wall_time
        if log is not None and "status/log" in self.file:
            self.file["status/log"][...] = log_bytes(log)
        self.file.flush()
        self.file.close()


@dataclass
class Checkpoint:
    """The state a result file can be resumed from. time s (of the last frame it covers);
    positions (N, 3) um; trans_fraction (N,); frames: frames up to it; scene: the TOML text the run
    was written for; shape_history: as Frame.shape_history (None if not stored: format 1 and 2
    files, or none yet); log: the run log so far (dict); wall_time: the wall time so far, s."""

    time: float
    positions: np.ndarray
    trans_fraction: np.ndarray
    frames: int
    scene: str
    shape_history: tuple | None
    log: dict
    wall_time: float


def read_checkpoint(path: str | Path) -> Checkpoint:
    """The newest complete checkpoint of a result file (ValueError if none was written)."""
    with open_for_reading(path) as f:
        times = f["time"][...]
        slot, checkpoint_time = checkpoint_slot(f)
        tolerance = 1e-12 * max(1.0, abs(checkpoint_time))
        frames = int(np.count_nonzero(times <= checkpoint_time + tolerance)) if len(times) else 0
        if frames == 0 or slot < 0:
            raise ValueError(f"{path}: no frame was written; nothing to resume from")
        single = f["checkpoint/positions"].ndim == 2  # format 1: one slot
        history = None
        if "checkpoint/history_time" in f:
            t0, t1 = f["checkpoint/history_time"][slot]
            if np.isfinite(t1):  # t0 NaN: only the shape at t1 (the checkpoint's own) was held
                history = (float(t0), float(t1), f["checkpoint/previous_positions"][slot] if np.isfinite(t0) else None)
        return Checkpoint(
            time=float(times[frames - 1]),
            positions=f["checkpoint/positions"][...] if single else f["checkpoint/positions"][slot],
            trans_fraction=f["checkpoint/trans_fraction"][...] if single else f["checkpoint/trans_fraction"][slot],
            frames=frames,
            scene=str(f.attrs["scene"]),
            shape_history=history,
            log=_read_log(f, slot),
            wall_time=float(f["status/wall_time"][0]),
        )


def log_bytes(log: dict) -> np.ndarray:
    """A run log as the zero-padded UTF-8 JSON of LOG_BYTES a result stores."""
    text = json.dumps(log).encode()[: LOG_BYTES - 1]
    buf = np.zeros(LOG_BYTES, dtype=np.uint8)
    buf[: len(text)] = np.frombuffer(text, dtype=np.uint8)
    return buf


def _read_log(f: h5py.File, slot: int | None = None) -> dict:
    """The run log of a result (status/log), or the one kept with checkpoint slot (format 4)."""
    if slot is not None and "checkpoint/log" in f:
        raw = f["checkpoint/log"][slot].tobytes().rstrip(b"\0")
    else:
        raw = f["status/log"][...].tobytes().rstrip(b"\0") if "status/log" in f else b""
    return json.loads(raw) if raw else {}


def result_status(path: str | Path) -> tuple[bool, int, str]:
    """(complete, frames written, scene TOML text) of a result file."""
    with open_for_reading(path) as f:
        return bool(f["status/complete"][0]), int(f["time"].shape[0]), str(f.attrs.get("scene", ""))


def checkpoint_slot(f: h5py.File) -> tuple[int, float]:
    """(slot, time s) of the newest complete checkpoint of an open result, (-1, -inf) if none."""
    times = f["checkpoint/time"][...]
    slot = int(np.argmax(times))
    return (slot, float(times[slot])) if np.isfinite(times[slot]) else (-1, -np.inf)


def read_result(path: str | Path) -> dict:
    """All datasets of a result as numpy arrays, plus 'attrs' and 'effects' (parsed JSON)."""
    out = {}
    with open_for_reading(path) as f:
        frames = int(f["time"].shape[0])

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                data = obj[...] if obj.ndim == 0 or obj.maxshape[0] is not None else obj[:frames]
                out[name] = data

        f.visititems(visit)
        out["attrs"] = dict(f.attrs)
        out["effects"] = json.loads(f.attrs.get("effects", "{}"))
        out["log"] = _read_log(f)
    return out
