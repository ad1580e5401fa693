"""Free-standing jointed shapes: T, L, V, X and palm tree, voxelized, held at one anchor.

Each shape is a flat outline of arms (bars of width ``width``, um) extruded through
``thickness`` (um) along +z, lying on the xy plane from z = 0 to z = thickness. That is how the
study's moulds make every structure (a 2D pattern filled along the mould axis), so a
"vertical director" (T, L) points along z, through the thickness, as in the z-aligned posts; an
in-plane director (V, X: along x or y) lies in the outline's plane; the palm tree's oblique
director tilts from z towards its trunk. No contact with the substrate is modelled: the shape
is held only at its anchor.

Structure frame: (u, v, w) with w = +z, the origin at the shape's joint, u at ``rotation`` deg
from lab +x (counter-clockwise seen from +z); the joint sits at the lab point ``center`` (x, y)
um. Arms, with their index (for ``anchor = "arm_end"``) and ``joint_angle`` (deg):

- X: two straight bars crossing at the joint, at joint_angle to each other (default 90); arms
  0..3 point along u, at joint_angle, along -u and at joint_angle + 180.
- T: a crossbar along u (arms 1: +u, 2: -u) and a stem (arm 0) leaving the joint at joint_angle
  below the crossbar (default 90: the stem along -v, an upright T).
- L: arm 0 along +u, arm 1 at joint_angle (default 90: along +v).
- V: arms 0 and 1 at +-joint_angle / 2 about +u (default 90: arms at +-45 deg, opening towards +u).
- palm: a trunk (arm 0, length ``trunk_length``) down from the joint (the crown) along -v, and
  ``fronds`` fronds (arms 1..fronds) of length ``arm_length`` fanned symmetrically about +v,
  joint_angle apart (default 45), around a round hub of diameter ``width``.

``arm_length`` is measured from the joint to the free end along the arm's centre line. Two arms
meeting at an L or V joint are mitred (their outer edges meet on the bisector), so an L has a
square outer corner and its area is exactly 2 arm_length width.

Voxelization: the grid is aligned with lab x, y (the voxel mesh is axis-aligned), with cell
boundaries through the joint when round(width / voxel) is even and cell centres on it when odd,
so that an unrotated bar of width n voxels is exactly n cells wide; a cell belongs to the shape
when its centre is strictly inside the outline (as for posts). nz = round(thickness / voxel).

Anchors (the nodes within ``anchor_radius`` um of the anchor point are fixed, nothing else):
"centre" the centroid of the outline's cells, "joint" the joint, "arm_end" the centre of the free
end of arm ``anchor_arm``, all on the underside (z = 0); or explicit structure-frame coordinates
(u, v) or (u, v, w) um relative to the joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SHAPES = ("T", "L", "V", "X", "palm")
DEFAULT_JOINT_ANGLE = {"T": 90.0, "L": 90.0, "V": 90.0, "X": 90.0, "palm": 45.0}
ANCHORS = ("centre", "joint", "arm_end")


def _unit(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    return np.array([np.cos(a), np.sin(a)])


def _perp(e: np.ndarray) -> np.ndarray:
    return np.array([-e[1], e[0]])


def _ccw(vertices: np.ndarray) -> np.ndarray:
    """The polygon's vertices ordered counter-clockwise (positive signed area)."""
    x, y = vertices[:, 0], vertices[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return vertices if area > 0 else vertices[::-1]


def _bar(a: np.ndarray, b: np.ndarray, half_width: float) -> np.ndarray:
    """Rectangle (4, 2) of the bar from a to b (um), square ends."""
    n = _perp((b - a) / np.linalg.norm(b - a)) * half_width
    return _ccw(np.array([a - n, b - n, b + n, a + n]))


def _mitred_arm(e: np.ndarray, other: np.ndarray, length: float, half_width: float) -> np.ndarray:
    """Quadrilateral (4, 2) of an arm along unit e from the joint, cut by the bisector of the
    angle between e and the other arm's direction (a mitre joint)."""
    b = e + other
    b /= np.linalg.norm(b)
    m = e - np.dot(e, b) * b  # normal of the bisector line, on this arm's side
    m /= np.linalg.norm(m)
    n = _perp(e)
    # Points s e + o n on the arm's edges (o = +-h) on the bisector line, moved a sliver
    # (1e-6 h) past it so that the two arms overlap there: a cell centre exactly on the
    # bisector belongs to the shape (the strict inside test would drop it from both arms).
    sliver = 1e-6 * half_width

    def s(o):
        return (-sliver - o * np.dot(n, m)) / np.dot(e, m)

    h = half_width
    return _ccw(np.array([s(h) * e + h * n, length * e + h * n, length * e - h * n, s(-h) * e - h * n]))


@dataclass(frozen=True)
class JointedShape:
    """Outline of a jointed shape (see the module docstring for the frames and arms).

    shape: T | L | V | X | palm; arm_length, width, thickness um; joint_angle deg (None = the
    shape's default); fronds: palm fronds; trunk_length um (palm; None = arm_length);
    center: lab (x, y) um of the joint; rotation: deg of u from lab +x.
    """

    shape: str
    arm_length: float
    width: float
    thickness: float
    joint_angle: float | None = None
    fronds: int = 5
    trunk_length: float | None = None
    center: tuple = (0.0, 0.0)
    rotation: float = 0.0

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {self.shape!r}")
        if not (self.arm_length > 0 and self.width > 0 and self.thickness > 0):
            raise ValueError("arm_length, width and thickness must be positive (um)")
        a = self.angle
        if self.shape == "palm":
            if self.fronds < 1:
                raise ValueError("a palm tree needs fronds >= 1")
            if not 0 < a < 180:
                raise ValueError(
                    f"joint_angle (between neighbouring fronds) must lie strictly between 0 and 180 deg (got {a})"
                )
            if (self.fronds - 1) * a > 270.0:
                raise ValueError(f"palm fronds span {(self.fronds - 1) * a} deg: at most 270 deg, clear of the trunk")
        elif not 0 < a < 180:
            raise ValueError(f"joint_angle must lie strictly between 0 and 180 deg for a {self.shape} (got {a})")

    @property
    def angle(self) -> float:
        return DEFAULT_JOINT_ANGLE[self.shape] if self.joint_angle is None else float(self.joint_angle)

    @property
    def trunk(self) -> float:
        return self.arm_length if self.trunk_length is None else float(self.trunk_length)

    # -- outline in the structure frame -------------------------------------------------
    def arm_directions(self) -> np.ndarray:
        """(arms, 2) unit directions, structure frame, in arm order."""
        a = self.angle
        if self.shape == "X":
            return np.array([_unit(0.0), _unit(a), _unit(180.0), _unit(180.0 + a)])
        if self.shape == "T":
            return np.array([_unit(-a), _unit(0.0), _unit(180.0)])
        if self.shape == "L":
            return np.array([_unit(0.0), _unit(a)])
        if self.shape == "V":
            return np.array([_unit(a / 2), _unit(-a / 2)])
        fan = 90.0 + (np.arange(self.fronds) - (self.fronds - 1) / 2.0) * a
        return np.array([_unit(-90.0), *[_unit(f) for f in fan]])

    def arm_lengths(self) -> np.ndarray:
        n = len(self.arm_directions())
        lengths = np.full(n, float(self.arm_length))
        if self.shape == "palm":
            lengths[0] = self.trunk
        return lengths

    def arm_ends(self) -> np.ndarray:
        """(arms, 2) um: centre of each arm's free end, structure frame."""
        return self.arm_directions() * self.arm_lengths()[:, None]

    def pieces(self):
        """(polygons: list of (m, 2) CCW convex polygons, disks: list of (centre (2,), radius)), um."""
        h = self.width / 2.0
        e = self.arm_directions()
        ends = self.arm_ends()
        zero = np.zeros(2)
        if self.shape == "X":
            return [_bar(ends[2], ends[0], h), _bar(ends[3], ends[1], h)], []
        if self.shape == "T":
            return [_bar(ends[2], ends[1], h), _bar(zero, ends[0], h)], []
        if self.shape in ("L", "V"):
            return [_mitred_arm(e[0], e[1], self.arm_length, h), _mitred_arm(e[1], e[0], self.arm_length, h)], []
        return [_bar(zero, end, h) for end in ends], [(zero, h)]

    # -- lab frame ----------------------------------------------------------------------
    def _rotation(self) -> np.ndarray:
        c, s = np.cos(np.radians(self.rotation)), np.sin(np.radians(self.rotation))
        return np.array([[c, -s], [s, c]])

    def to_lab(self, uv: np.ndarray) -> np.ndarray:
        """Structure-frame (..., 2) um -> lab (..., 2) um."""
        return np.asarray(uv, dtype=np.float64) @ self._rotation().T + np.asarray(self.center, dtype=np.float64)

    def vector_to_lab(self, d) -> np.ndarray:
        """A structure-frame 3-vector (a director) in the lab frame (rotation about z)."""
        d = np.asarray(d, dtype=np.float64)
        return np.concatenate([self._rotation() @ d[:2], d[2:3]])

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether lab points (um) lie strictly inside the outline (the shape's footprint)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        uv = (np.stack([x, y], axis=-1) - np.asarray(self.center, dtype=np.float64)) @ self._rotation()
        u, v = uv[..., 0], uv[..., 1]
        eps = 1e-9 * self.width
        inside = np.zeros(np.shape(u), dtype=bool)
        polygons, disks = self.pieces()
        for poly in polygons:  # a few convex pieces, each tested on all points at once
            ok = np.ones(np.shape(u), dtype=bool)
            for a, b in zip(poly, np.roll(poly, -1, axis=0)):
                edge = b - a
                ok &= edge[0] * (v - a[1]) - edge[1] * (u - a[0]) > eps * np.linalg.norm(edge)
            inside |= ok
        for c, r in disks:
            inside |= (u - c[0]) ** 2 + (v - c[1]) ** 2 < (r - eps) ** 2
        return inside

    def bbox(self) -> np.ndarray:
        """(xmin, xmax, ymin, ymax) um of the outline, lab frame."""
        polygons, disks = self.pieces()
        pts = [self.to_lab(p) for p in polygons]
        for c, r in disks:
            pts.append(self.to_lab(c)[None, :] + r * np.array([[-1, -1], [1, 1]]))
        pts = np.concatenate(pts)
        return np.array([pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()])

    # -- voxels -------------------------------------------------------------------------
    def cells(self, voxel: float) -> tuple[np.ndarray, np.ndarray]:
        """(cells (nx, ny, nz) bool, origin (3,) um): the voxelized shape (see the module)."""
        if not voxel > 0:
            raise ValueError("voxel must be positive (um)")
        if voxel > self.width or voxel > self.thickness:
            raise ValueError(
                f"voxel {voxel} um is too coarse for arms {self.width} um wide and {self.thickness} um thick"
            )
        offset = 0.0 if int(round(self.width / voxel)) % 2 == 0 else 0.5 * voxel
        x0, y0 = self.center[0] - offset, self.center[1] - offset  # a cell corner
        box = self.bbox()
        i = np.arange(np.floor((box[0] - x0) / voxel) - 1, np.ceil((box[1] - x0) / voxel) + 1)
        j = np.arange(np.floor((box[2] - y0) / voxel) - 1, np.ceil((box[3] - y0) / voxel) + 1)
        xx, yy = np.meshgrid(x0 + (i + 0.5) * voxel, y0 + (j + 0.5) * voxel, indexing="ij")
        section = self.contains(xx, yy)
        if not section.any():
            raise ValueError(f"voxel {voxel} um is too coarse for this {self.shape} shape: no cell centre inside it")
        ii, jj = np.nonzero(section.any(axis=1))[0], np.nonzero(section.any(axis=0))[0]
        section = section[ii[0] : ii[-1] + 1, jj[0] : jj[-1] + 1]
        nz = max(1, int(round(self.thickness / voxel)))
        origin = np.array([x0 + (i[ii[0]]) * voxel, y0 + (j[jj[0]]) * voxel, 0.0])
        return np.repeat(section[:, :, None], nz, axis=2), origin

    def anchor_point(self, anchor, voxel: float, arm: int = 0) -> np.ndarray:
        """(3,) lab um of a named anchor ("centre", "joint", "arm_end" with arm index) or of
        explicit structure-frame coordinates (u, v) / (u, v, w) relative to the joint."""
        if isinstance(anchor, str):
            if anchor in ("centre", "center"):
                cells, origin = self.cells(voxel)
                ij = np.argwhere(cells[:, :, 0])
                xy = origin[:2] + voxel * (ij.mean(axis=0) + 0.5)
            elif anchor == "joint":
                xy = self.to_lab(np.zeros(2))
            elif anchor == "arm_end":
                ends = self.arm_ends()
                if not 0 <= arm < len(ends):
                    raise ValueError(f"anchor_arm = {arm}: a {self.shape} shape has arms 0..{len(ends) - 1}")
                xy = self.to_lab(ends[arm])
            else:
                raise ValueError(f"anchor must be one of {ANCHORS} or coordinates, got {anchor!r}")
            return np.array([xy[0], xy[1], 0.0])
        p = np.asarray(anchor, dtype=np.float64)
        if p.shape not in ((2,), (3,)):
            raise ValueError(f"anchor coordinates must be (u, v) or (u, v, w) um, got {list(p)}")
        xy = self.to_lab(p[:2])
        return np.array([xy[0], xy[1], p[2] if len(p) == 3 else 0.0])


def jointed_structure(
    shape: JointedShape,
    voxel: float,
    director,
    anchor="centre",
    anchor_radius: float | None = None,
    anchor_arm: int = 0,
    name: str = "jointed",
):
    """A :class:`StructureCells` of the shape held at its anchor (clamp = "anchor").

    director: (3,) structure-frame vector (rotated into the lab here); anchor_radius um
    (default width / 2).
    """
    from .voxel import StructureCells, hold_problem

    cells, origin = shape.cells(voxel)
    point = shape.anchor_point(anchor, voxel, anchor_arm)
    radius = shape.width / 2.0 if anchor_radius is None else float(anchor_radius)
    problem = hold_problem(cells, origin, voxel, "anchor", point, radius)
    if problem:
        raise ValueError(f"{name} (anchor {anchor!r}): {problem}")
    return StructureCells(
        cells,
        origin,
        voxel,
        shape.vector_to_lab(director),
        clamp="anchor",
        name=name,
        anchor_point=point,
        anchor_radius=radius,
    )
