"""Geometric multigrid preconditioner for the Newton systems of voxel structures.

Voxel meshes nest: merging 2x2x2 cells gives a coarse voxel mesh of the same structures (a coarse
cell exists where any of its fine cells does). Levels are tied by trilinear interpolation P from
coarse to fine nodes; each coarse operator is the Galerkin product P^T A P of the next finer one.
Their sparsity is that of the coarse voxel mesh; their values are computed on the device
(kernels/mechanics/multigrid.py galerkin_rows) and recomputed after every stiffness assembly
(:meth:`refresh`), since
a coarse operator that lags the fine one (activation stiffens and softens the body) over-corrects
and makes the V-cycle indefinite. The coarsest level's dense inverses and the smoothers'
eigenvalue bounds are kept from the build: they tolerate the drift.
One application is a symmetric V-cycle: Chebyshev smoothing on the block-Jacobi-scaled operator
(the same polynomial before and after), restriction P^T of the residual, the coarse correction, prolongation; on the
coarsest level every structure is solved exactly with a dense inverse (structures are
independent). Within one Newton step it is a fixed, symmetric, positive definite operator, so PCG
stays valid (the solver falls back to block Jacobi for the step if PCG meets r.z <= 0 anyway).

It replaces the O(stiffness condition) iteration counts of block Jacobi on slender posts (hundreds
to thousands of PCG iterations per Newton step) by a few tens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from lcewarp.device import launch_rows
from lcewarp.geometry.voxel import HEX_CORNERS, StructureCells, build_hex_mesh
from lcewarp.kernels.mechanics import coarsening, linalg, multigrid
from lcewarp.topology import stored_blocks


def structure_cells(mesh, s: int):
    """(cells, origin, voxel) of structure s of a voxel HexMesh (rebuilt from its hexes)."""
    e0, e1 = mesh.element_offsets[s], mesh.element_offsets[s + 1]
    n0, n1 = mesh.node_offsets[s], mesh.node_offsets[s + 1]
    v = float(mesh.voxel_sizes[s])
    origin = mesh.rest_positions[n0:n1].min(axis=0)
    corner = mesh.rest_positions[mesh.hexes[e0:e1, 0]]
    ijk = np.round((corner - origin) / v).astype(np.int64)
    if np.abs(corner - (origin + ijk * v)).max() > 1e-6 * v:
        raise ValueError("structure is not a voxel grid")
    cells = np.zeros(ijk.max(axis=0) + 1, dtype=bool)
    cells[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    return cells, origin, v, ijk


def coarsen(mesh, fixed: np.ndarray):
    """Coarse HexMesh (voxel x 2), its constrained components, the prolongation (parents
    (N_fine, 8) coarse node indices, weights (N_fine, 8)), and the fine elements of every coarse
    cell (children (E_coarse, 8): the fine hex in the octant at local corner o, or -1).

    Structures are coarsened one by one (they share no nodes), each distinct one once: the posts
    of an array share their cells, constraints and numbering."""
    structures, local, cache = [], [], {}
    for s in range(mesh.structure_count):
        cells, origin, v, ijk = structure_cells(mesh, s)
        n0, n1 = mesh.node_offsets[s], mesh.node_offsets[s + 1]
        e0, e1 = mesh.element_offsets[s], mesh.element_offsets[s + 1]
        hexes = mesh.hexes[e0:e1] - n0
        key = (v, cells.shape, ijk.tobytes(), fixed[n0:n1].tobytes(), hexes.tobytes())
        if key not in cache:
            cache[key] = _coarsen_structure(cells, ijk, hexes, mesh.rest_positions[n0:n1] - origin, fixed[n0:n1], v)
        d = mesh.director[e0]
        structures.append(
            StructureCells(cache[key][0], origin, 2 * v, d, clamp="none", name=mesh.names[s] if mesh.names else f"s{s}")
        )
        local.append(cache[key])
    cmesh = build_hex_mesh(structures)
    parents = np.empty((mesh.node_count, 8), dtype=np.int32)
    weights = np.empty((mesh.node_count, 8), dtype=np.float64)
    cfixed = np.empty((cmesh.node_count, 3), dtype=bool)
    children = np.empty((cmesh.element_count, 8), dtype=np.int32)
    for s, (_, s_children, s_parents, s_weights, s_cfixed) in enumerate(local):
        n0, n1 = mesh.node_offsets[s], mesh.node_offsets[s + 1]
        cn0, cn1 = cmesh.node_offsets[s], cmesh.node_offsets[s + 1]
        ce0, ce1 = cmesh.element_offsets[s], cmesh.element_offsets[s + 1]
        parents[n0:n1] = s_parents + cn0
        weights[n0:n1] = s_weights
        cfixed[cn0:cn1] = s_cfixed
        children[ce0:ce1] = np.where(s_children >= 0, s_children + mesh.element_offsets[s], -1)
    return cmesh, cfixed, parents, weights, children


def _coarsen_structure(cells, ijk, hexes, rest, fixed, v: float):
    """coarsen() of one structure, in its own numbering: its coarse cells, children (E_c, 8) fine
    elements, parents (n, 8) coarse nodes, weights (n, 8), the coarse constrained components.
    rest: its rest positions from its lower corner, um; fixed (n, 3); hexes (E, 8) local."""
    shape = (np.array(cells.shape) + 1) // 2
    coarse = np.zeros(shape, dtype=bool)
    coarse[ijk[:, 0] // 2, ijk[:, 1] // 2, ijk[:, 2] // 2] = True
    cmesh = build_hex_mesh([StructureCells(coarse, np.zeros(3), 2 * v, np.array([0.0, 0.0, 1.0]), clamp="none")])
    octant_of_bits = np.zeros(8, dtype=np.int64)
    octant_of_bits[HEX_CORNERS @ np.array([1, 2, 4])] = np.arange(8)
    lookup = np.full(coarse.size, -1, dtype=np.int64)
    cijk = np.argwhere(coarse)  # same C order as build_hex_mesh's hexes
    lookup[np.ravel_multi_index(cijk.T, coarse.shape)] = np.arange(len(cijk))
    children = np.full((cmesh.element_count, 8), -1, dtype=np.int32)
    children[
        lookup[np.ravel_multi_index((ijk // 2).T, coarse.shape)], octant_of_bits[(ijk % 2) @ np.array([1, 2, 4])]
    ] = np.arange(len(hexes))
    # Parent coarse cell of each fine node: that of the first fine hex it belongs to.
    n = len(rest)
    owner = np.full(n, -1, dtype=np.int64)
    owner[hexes.reshape(-1)[::-1]] = np.repeat(np.arange(len(hexes)), 8)[::-1]
    ch = lookup[np.ravel_multi_index((ijk[owner] // 2).T, coarse.shape)]
    corners = cmesh.hexes[ch]  # (n, 8)
    c0 = cmesh.rest_positions[corners[:, 0]]
    # Fine nodes sit at 0, 1/2 or 1 of a coarse cell: snap, so that far corners get an exact
    # zero weight (round-off "1e-16" weights would fill the Galerkin products in).
    xi = np.round(2.0 * (rest - c0) / (2 * v)) / 2.0
    w = np.prod(np.where(HEX_CORNERS[None, :, :] == 1, xi[:, None, :], 1.0 - xi[:, None, :]), axis=2)
    # A coarse component is constrained where it coincides with a constrained fine node, and
    # on the base plane of a base-clamped structure (its overhanging base nodes too).
    cfixed = np.zeros((cmesh.node_count, 3), dtype=bool)
    zmin = rest[:, 2].min()
    base = np.isclose(rest[:, 2], zmin)
    if fixed[base].all() and not fixed[~base].any():
        cfixed[np.isclose(cmesh.rest_positions[:, 2], zmin)] = True
    rows, cols = np.nonzero(np.isclose(w, 1.0))
    cfixed[corners[rows, cols]] |= fixed[rows]
    # Coarse nodes no fine node interpolates from (beyond the fine body) carry no stiffness in
    # the Galerkin operator: constrain them so every coarse operator stays invertible.
    referenced = np.zeros(cmesh.node_count, dtype=bool)
    referenced[corners[w > 1e-12]] = True
    cfixed[~referenced] = True
    return coarse, children, corners.astype(np.int32), w, cfixed


def transpose_blocks(row_length: np.ndarray, columns: np.ndarray, node_offsets=None) -> np.ndarray:
    """For each block index k of a symmetric slot-major pattern (lcewarp.topology), holding (i, j),
    the block index of (j, i); unused slots point to themselves. node_offsets (S + 1,): the node
    ranges of structures that no block couples (default: one); each distinct structure pattern is
    worked out once and placed at the offsets of all that share it."""
    n = len(row_length)
    width = len(columns) // n if n else 0
    by_slot = np.asarray(columns).reshape(width, n)
    offsets = np.asarray(node_offsets if node_offsets is not None else [0, n], dtype=np.int64)
    groups: dict = {}  # local pattern -> (slot, row, transposed slot, transposed row; node offsets)
    for s in range(len(offsets) - 1):
        n0, n1 = int(offsets[s]), int(offsets[s + 1])
        lengths, local = row_length[n0:n1], by_slot[:, n0:n1] - n0
        key = (n1 - n0, hash(lengths.tobytes()), hash(local.tobytes()))
        if key not in groups:
            groups[key] = (_local_transpose(lengths, local), [])
        groups[key][1].append(n0)
    transpose = np.arange(len(columns), dtype=np.int64)
    for (slot, row, t_slot, t_row), starts in groups.values():
        n0 = np.array(starts, dtype=np.int64)[:, None]
        transpose[(slot * n + row + n0).ravel()] = (t_slot * n + t_row + n0).ravel()
    return transpose.astype(np.int32)


def _local_transpose(row_length: np.ndarray, by_slot: np.ndarray):
    """(slot, row) of every stored block of one structure's pattern (columns by_slot (W, n), local)
    and (slot, row) of its transpose. The stored blocks taken row by row are sorted by (row,
    column), so one binary search finds every transpose."""
    n = len(row_length)
    stored, rows = stored_blocks(row_length)
    cols = by_slot.reshape(-1)[stored].astype(np.int64)
    keys = rows.astype(np.int64) * n + cols
    wanted = cols * n + rows
    found = np.minimum(np.searchsorted(keys, wanted), len(keys) - 1)
    if not np.array_equal(keys[found], wanted):
        raise ValueError("block pattern is not symmetric")
    return stored // n, rows, stored[found] // n, cols


def transpose_prolongation(parents: np.ndarray, weights: np.ndarray, coarse_count: int):
    """P^T by rows (coarse nodes): offsets (coarse_count + 1,) int32, fine node and weight of each
    entry (fine nodes ascending within a row), from P by rows: parents, weights (fine, 8)."""
    fine = np.repeat(np.arange(len(parents), dtype=np.int32), parents.shape[1])
    coarse, w = parents.ravel(), weights.ravel()
    keep = (coarse >= 0) & (w != 0.0)
    fine, coarse, w = fine[keep], coarse[keep], w[keep]
    order = np.argsort(coarse, kind="stable")  # fine ascends already: stable keeps it within a row
    offsets = np.zeros(coarse_count + 1, dtype=np.int32)
    offsets[1:] = np.cumsum(np.bincount(coarse, minlength=coarse_count))
    return offsets, fine[order].astype(np.int32), w[order].astype(np.float64)


@dataclass
class Level:
    model: object  # the level's Model (mesh, constraints); for k > 0 a coarse voxel model
    row_length: object = None  # Galerkin operator P^T A P of the finer level (k > 0), slot-major blocks
    columns: object = None
    values: object = None
    inverse: object = None  # block-Jacobi inverse (k > 0)
    parents: object = None  # prolongation from the next coarser level to this one
    weights: object = None
    restriction: tuple = ()  # P^T by coarse node: (offsets, fine node, weight), see multigrid.restrict
    rhs: object = None  # restricted right-hand side (k > 0)
    r: object = None  # residual after pre-smoothing (kept apart from rhs: post-smoothing needs both)
    e: object = None
    tmp: object = None
    d: object = None
    diag: object = None  # index of each row's diagonal block (k > 0)
    children: object = None  # (k > 0) the finer level's elements in each of this level's cells
    transpose: object = None  # (k > 0) block index of (j, i) for each stored block (i, j)


class MultigridPreconditioner:
    """V-cycle preconditioner for an :class:`EquilibriumSolver` (see module docstring).

    sweeps, coarse_sweeps: degree of the Chebyshev (block-Jacobi preconditioned) smoother before and
    after each coarse correction on the fine level and on the coarse levels (a coarse level costs
    1/8 of the one above it, and smoothing it harder cuts the PCG iterations; measured on the
    peers' post, Newton from rest, PCG iterations of the plain / locking-free element: 2/2 -> 78 / 84,
    3/3 -> 59 / 65, 3/6 -> 48 / 56, 4/4 -> 53 / 59; on the CPU all take 0.95-1.15 s, and on a
    large array the fewest fine-level products (3/6) win);
    max_coarse_nodes: coarsen until every structure has at most this many nodes (its dense inverse
    then costs (3 n)^2 per application). Coarse operators are Galerkin products P^T A P of the fine
    stiffness, refreshed by the solver after each assembly (rediscretizing the mean-dilatation
    element on coarse cells gives a softer operator whose correction overshoots).
    galerkin: how the first coarse operator is formed. "blocks": P^T A P from the stored fine
    blocks (kernels/mechanics/multigrid.py galerkin_rows: a thread per coarse row gathers the fine
    blocks it receives; the block-route timing below is of a scatter of every fine block into up to
    64 coarse blocks with atomic adds). "elements": from the fine elements' Gauss point terms, a
    coarse cell at a time (kernels/mechanics/coarsening.py coarse_cell_stiffness: the same operator
    to round-off, as much arithmetic as the fine element stiffness, 8x the block route's, but 1/40
    of its atomic adds; H100, 100 posts: the whole assembly 27 ms, 39 ms with blocks on the faster H200).
    "auto": elements on CUDA, where the atomics bound the block route, blocks on the CPU, where
    atomics are plain adds. Deeper levels always use the blocks of the level above.
    """

    def __init__(
        self,
        solver,
        sweeps: int = 3,
        coarse_sweeps: int = 6,
        max_coarse_nodes: int = 120,
        max_levels: int = 8,
        galerkin: str = "auto",
    ):
        from lcewarp.model import Model

        if galerkin not in ("auto", "blocks", "elements"):
            raise ValueError(f"galerkin must be 'auto', 'blocks' or 'elements', got {galerkin!r}")
        self.solver = solver
        if galerkin == "auto":
            galerkin = "elements" if wp.get_device(solver.model.device).is_cuda else "blocks"
        self.galerkin = galerkin
        self.sweeps = sweeps
        self.coarse_sweeps = coarse_sweeps
        fine = solver.model
        device = fine.device
        self._zero_shift = wp.zeros(1, dtype=wp.float64, device=device)
        self.levels = [Level(fine)]
        mesh, fixed = fine.mesh, fine.fixed_mask
        while len(self.levels) < max_levels:
            if np.diff(mesh.node_offsets).max() <= max_coarse_nodes:
                break
            cmesh, cfixed, parents, weights, children = coarsen(mesh, fixed)
            if cmesh.node_count >= mesh.node_count:
                break
            # The coarse mesh's own node-to-node pattern holds P^T A P: a fine node interpolates
            # only from corners of a coarse cell containing it, and two fine nodes of one fine hex
            # lie in one coarse cell, so coupled coarse nodes share a coarse cell.
            cmodel = Model(cmesh, fine.material, device=device, fixed=cfixed)
            prev = self.levels[-1]
            prev.parents = wp.array(parents, dtype=wp.int32, device=device)
            prev.weights = wp.array(weights, dtype=wp.float64, device=device)
            prev.restriction = tuple(
                wp.array(a, device=device) for a in transpose_prolongation(parents, weights, cmesh.node_count)
            )
            with wp.ScopedDevice(device):
                lv = Level(
                    cmodel,
                    cmodel.row_length,
                    cmodel.columns,
                    wp.zeros(cmodel.block_count, dtype=solver.values.dtype),
                    wp.zeros(cmesh.node_count, dtype=wp.mat33d),
                    diag=cmodel.diag_index,
                    children=wp.array(children, dtype=wp.int32),
                    transpose=wp.array(
                        transpose_blocks(cmodel.row_length.numpy(), cmodel.columns.numpy(), cmesh.node_offsets),
                        dtype=wp.int32,
                    ),
                )
            self.levels.append(lv)
            mesh, fixed = cmesh, cfixed
        for lv in self.levels:
            n = lv.model.node_count
            with wp.ScopedDevice(device):
                lv.rhs, lv.r, lv.e, lv.tmp, lv.d = (wp.zeros(n, dtype=wp.vec3d) for _ in range(5))
        self._galerkin(range(1, len(self.levels)))
        # The smoother needs lambda_max(D^-1 A) per level (~8 here: the mean-dilatation coupling).
        self.lambda_max = [self._lambda_max(k) for k in range(len(self.levels) - 1)]
        self._coarsest_inverse(self.levels[-1])

    def refresh(self) -> None:
        """Recompute the Galerkin operators (and their block-Jacobi inverses) of the levels the
        V-cycle smooths on from the solver's current stiffness; device only, allocation free."""
        self._galerkin(range(1, len(self.levels) - 1))

    def _galerkin(self, levels) -> None:
        """values of each level k in `levels` (ascending) = P^T A_(k-1) P, then its block-Jacobi inverse."""
        for k in levels:
            fine, lv = self.levels[k - 1], self.levels[k]
            dev = lv.model.device
            lv.values.zero_()
            if k == 1 and self.galerkin == "elements":
                m, cm, solver = fine.model, lv.model, self.solver
                wp.launch(
                    coarsening.coarse_cell_stiffness,
                    dim=cm.element_count * 36,
                    inputs=[
                        m.director,
                        m.hexes,
                        m.fixed,
                        solver.material_params,
                        solver.gauss_terms,
                        lv.children,
                        cm.hexes,
                        cm.fixed,
                        cm.element_blocks,
                    ],
                    outputs=[lv.values],
                    device=dev,
                )
            else:
                values = self.solver.values if k == 1 else fine.values
                # A coarse row is ~20x a fine row's work: worth a thread from 64 rows on.
                launch_rows(
                    multigrid.galerkin_rows,
                    lv.model.node_count,
                    [
                        *fine.restriction,
                        fine.model.row_length,
                        fine.model.columns,
                        values,
                        fine.model.fixed,
                        fine.parents,
                        fine.weights,
                        lv.model.fixed,
                        lv.row_length,
                        lv.columns,
                    ],
                    [lv.values],
                    dev,
                    min_rows=64,
                    lanes=multigrid.galerkin_rows_lanes,
                )
                launch_rows(
                    multigrid.mirror_lower_blocks,
                    lv.model.node_count,
                    [lv.row_length, lv.columns, lv.transpose],
                    [lv.values],
                    dev,
                    lanes=multigrid.mirror_lower_blocks_lanes,
                )
            wp.launch(
                linalg.block_jacobi_inverse,
                dim=lv.model.node_count,
                inputs=[lv.values, lv.diag, lv.model.fixed, self._zero_shift],
                outputs=[lv.inverse],
                device=dev,
            )

    def _coarsest_inverse(self, lv: Level) -> None:
        """Dense inverse of every structure's operator on the coarsest level (host, once)."""
        m = lv.model
        if lv.values is None:  # a single level: the fine stiffness itself
            lengths, cols, vals = m.row_length.numpy(), m.columns.numpy(), self.solver.values.numpy()
        else:
            lengths, cols, vals = lv.row_length.numpy(), lv.columns.numpy(), lv.values.numpy()
        stored, rows = stored_blocks(lengths)
        cols, vals = cols[stored], vals[stored]
        offsets = m.mesh.node_offsets
        counts = np.diff(offsets).astype(np.int32)
        size = 3 * int(counts.max())
        S = m.mesh.structure_count
        s_of = m.mesh.structure_of_node[rows]
        li, lj = rows - offsets[s_of], cols - offsets[s_of]
        K = np.zeros((S, size, size))
        K.reshape(S, size // 3, 3, size // 3, 3)[s_of, li, :, lj, :] = vals  # every 3x3 block at once
        # Constrained components and the padding of smaller structures: identity rows, then zeroed.
        dof = np.arange(size)
        free = np.zeros((S, size), dtype=bool)
        node_dof_s = np.repeat(m.mesh.structure_of_node, 3)
        local = np.arange(3 * m.node_count) - 3 * offsets[node_dof_s]
        free[node_dof_s, local] = ~m.fixed_mask.reshape(-1)
        K *= free[:, :, None] & free[:, None, :]
        K[:, dof, dof] += ~free
        inv = np.linalg.inv(K) * (free[:, :, None] & free[:, None, :])
        dev = m.device
        self.dense_inverse = wp.array(inv, dtype=wp.float64, device=dev)
        self.dense_start = wp.array(offsets[:-1].astype(np.int32), dtype=wp.int32, device=dev)
        self.dense_count = wp.array(counts, dtype=wp.int32, device=dev)

    def _lambda_max(self, k: int, iterations: int = 40) -> float:
        """Largest eigenvalue of D^-1 A on level k by power iteration (x 1.3: an underestimate
        would make the Chebyshev smoother, hence the preconditioner, indefinite). The iterate is
        normalized on the device; only the last norm comes to the host."""
        lv, solver = self.levels[k], self.solver
        m = lv.model
        rng = np.random.default_rng(7)
        x_host = rng.standard_normal((m.node_count, 3)) * (~m.fixed_mask)
        x = wp.array(x_host / max(np.linalg.norm(x_host), 1e-300), dtype=wp.vec3d, device=m.device)
        norm_sq = wp.zeros(1, dtype=wp.float64, device=m.device)
        for _ in range(iterations):
            self._matvec(k, x, lv.tmp)
            wp.launch(
                linalg.apply_block_diagonal,
                dim=m.node_count,
                inputs=[self._inverse(k), lv.tmp],
                outputs=[lv.e],
                device=m.device,
            )
            solver._dot(lv.e, lv.e, norm_sq)
            wp.launch(linalg.normalize, dim=m.node_count, inputs=[lv.e, norm_sq], outputs=[x], device=m.device)
        return 1.3 * float(np.sqrt(norm_sq.numpy()[0]))  # |D^-1 A x| for the unit x of the last iteration

    @property
    def level_sizes(self) -> list[int]:
        return [lv.model.node_count for lv in self.levels]

    def _matvec(self, k: int, x, y) -> None:
        lv = self.levels[k]
        if k == 0:
            self.solver.hessian_product(x, y)
            return
        m = lv.model
        launch_rows(
            linalg.bsr_mv_free,
            m.node_count,
            [lv.row_length, lv.columns, lv.values, x, m.fixed, self._zero_shift],
            [y],
            m.device,
            lanes=linalg.bsr_mv_free_lanes,
        )

    def _inverse(self, k: int):
        return self.solver.block_inverse if k == 0 else self.levels[k].inverse

    def apply(self, r, z) -> None:
        """z = M^-1 r (one V-cycle)."""
        self._vcycle(0, r, z)

    def _operator(self, k: int) -> list:
        """(row_length, columns, values, fixed, shift) of level k's operator, as the fused
        smoothing and residual kernels take them (level 0: the solver's shifted stiffness)."""
        lv = self.levels[k]
        if k == 0:
            m = lv.model
            return [m.row_length, m.columns, self.solver.values, m.fixed, self.solver.shift]
        return [lv.row_length, lv.columns, lv.values, lv.model.fixed, self._zero_shift]

    def _sweeps(self, k: int) -> int:
        return self.sweeps if k == 0 else self.coarse_sweeps

    def _smooth(self, k: int, rhs, e, from_zero: bool) -> None:
        """Chebyshev smoothing of degree `sweeps` (level 0) or `coarse_sweeps` on D^-1 A over
        [lambda_max / 30, lambda_max]: a fixed polynomial (symmetric), far stronger per matrix
        product than damped Jacobi when lambda_max(D^-1 A) is large, as the mean-dilatation
        coupling makes it.

        Each step is one kernel with its matrix product, reading e from one buffer and writing the
        other (lv.tmp and e in turn). The smoothed e ends in `e`: from zero, the first step writes
        whichever buffer makes the parity come out so; otherwise the caller leaves the start in
        lv.tmp when the degree is odd (_vcycle's prolongation does)."""
        lv = self.levels[k]
        m = lv.model
        n, dev = m.node_count, m.device
        inv = self._inverse(k)
        op = self._operator(k)
        lam_max = self.lambda_max[k]
        lam_min = lam_max / 30.0
        theta, delta = 0.5 * (lam_max + lam_min), 0.5 * (lam_max - lam_min)
        sigma = theta / delta
        rho = 1.0 / sigma
        degree = self._sweeps(k)
        if from_zero:
            steps = degree - 1
            current = e if steps % 2 == 0 else lv.tmp
            launch_rows(multigrid.chebyshev_first, n, [rhs, inv, wp.float64(1.0 / theta)], [lv.d, current], dev)
        else:
            steps = degree
            current = e if steps % 2 == 0 else lv.tmp
            # a = 0: the stale (finite) direction in lv.d drops out.
            other = lv.tmp if current is e else e
            launch_rows(
                multigrid.chebyshev_step,
                n,
                op + [rhs, inv, wp.float64(0.0), wp.float64(1.0 / theta), current],
                [lv.d, other],
                dev,
                lanes=multigrid.chebyshev_step_lanes,
            )
            current, steps = other, steps - 1
        for _ in range(steps):
            other = lv.tmp if current is e else e
            rho_new = 1.0 / (2.0 * sigma - rho)
            launch_rows(
                multigrid.chebyshev_step,
                n,
                op + [rhs, inv, wp.float64(rho_new * rho), wp.float64(2.0 * rho_new / delta), current],
                [lv.d, other],
                dev,
                lanes=multigrid.chebyshev_step_lanes,
            )
            current, rho = other, rho_new
        assert current is e

    def _vcycle(self, k: int, rhs, e) -> None:
        lv = self.levels[k]
        m = lv.model
        n, dev = m.node_count, m.device
        if k == len(self.levels) - 1:
            # A row costs 3 x 3 n_s products (~25x a fine row's): worth a thread from 1,024 rows on.
            launch_rows(
                multigrid.dense_block_solve,
                n,
                [rhs, self.dense_inverse, self.dense_start, self.dense_count, m.structure_of_node],
                [e],
                dev,
                min_rows=1024,
                lanes=multigrid.dense_block_solve_lanes,
            )
            return
        self._smooth(k, rhs, e, from_zero=True)
        launch_rows(
            multigrid.residual_free, n, self._operator(k) + [rhs, e], [lv.r], dev, lanes=multigrid.residual_free_lanes
        )
        coarse = self.levels[k + 1]
        launch_rows(
            multigrid.restrict,
            coarse.model.node_count,
            [*lv.restriction, lv.r, coarse.model.fixed],
            [coarse.rhs],
            dev,
            lanes=multigrid.restrict_lanes,
        )
        self._vcycle(k + 1, coarse.rhs, coarse.e)
        # The post-smoothing starts from e + P e_coarse, in lv.tmp when its degree is odd (see _smooth).
        start = lv.tmp if self._sweeps(k) % 2 == 1 else e
        launch_rows(multigrid.prolong_add, n, [coarse.e, lv.parents, lv.weights, m.fixed, e], [start], dev)
        self._smooth(k, rhs, e, from_zero=False)
