"""The dual-arm cooperative workspace (step 7): where both arms, placed in the torso frame T, reach.

Each arm's occupancy grids live in its own base frame B (centred on its shoulder). Both are resampled
onto one grid in T (cell centres mapped through X_BT = X_TB^-1) and intersected: per-layer 2-D cells
give the cooperative area of each layer, 3-D voxels its volume. The arms' bases must be pure
translations of T (true for arm.md: shoulders at y = +-0.20 m), so that layers in B are layers in T.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgegrasp.arm.spec import ArmSpec
from edgegrasp.workspace.analysis import WorkspaceAnalysis


@dataclass(frozen=True)
class VoxelGrid:
    """Boolean occupancy on a regular grid: cell (i, j, k) spans origin + [i, i+1) * size, etc."""

    origin_m: np.ndarray  # (3,) corner of cell (0, 0, 0) in the grid's frame
    size_m: float
    occupied: np.ndarray  # (nx, ny, nz) bool

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Occupancy at points p (n, 3) in the grid's frame -> (n,) bool (False outside the grid)."""
        idx = np.floor((np.asarray(p, dtype=float) - self.origin_m) / self.size_m).astype(np.int64)
        shape = np.array(self.occupied.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=1)
        out = np.zeros(len(idx), dtype=bool)
        i = idx[inside]
        out[inside] = self.occupied[i[:, 0], i[:, 1], i[:, 2]]
        return out


def arm_voxels(analysis: WorkspaceAnalysis) -> VoxelGrid:
    """The arm's 3-D occupancy in its base frame B."""
    g = analysis.grids
    return VoxelGrid(g.centre_m - g.half_extent_m, analysis.config.voxel_m, analysis.extrema.voxels)


@dataclass(frozen=True)
class DualResult:
    """Cooperative workspace in T: per-layer area (m^2), volume (m^3), and its voxel grid."""

    layer_z_edges_m: np.ndarray  # (layers + 1,) in T
    area_m2: np.ndarray  # (layers,) cooperative area per layer
    area_right_m2: np.ndarray  # (layers,) each arm's own grid area per layer, for scale
    area_left_m2: np.ndarray
    volume_m3: float
    voxels_T: VoxelGrid
    cells_T: np.ndarray  # (layers, nx, ny) bool cooperative cells
    reach_right_T: np.ndarray  # (nx, ny) bool: cells the right arm reaches in any layer
    reach_left_T: np.ndarray  # (nx, ny) bool
    cells_origin_T_m: np.ndarray  # (2,) x, y of cell (0, 0)
    cell_m: float


def _check_translation_only(spec: ArmSpec) -> None:
    if not np.allclose(spec.X_TB[:3, :3], np.eye(3), atol=1e-12):
        raise ValueError("dual-arm analysis needs arm bases that are pure translations of the torso frame")


def _resample(src_origin: np.ndarray, size: float, occ: np.ndarray, centres: list[np.ndarray]) -> np.ndarray:
    """Look up occ (cells of `size` from src_origin) at the outer product of per-axis centre coordinates."""
    idx = [np.floor((c - o) / size + 1e-9).astype(np.int64) for c, o in zip(centres, src_origin, strict=True)]
    valid = [(i >= 0) & (i < n) for i, n in zip(idx, occ.shape, strict=True)]
    clipped = [np.clip(i, 0, n - 1) for i, n in zip(idx, occ.shape, strict=True)]
    out = occ[np.ix_(*clipped)]
    mask = valid[0][:, None] & valid[1][None, :]
    if len(centres) == 3:
        mask = mask[:, :, None] & valid[2][None, None, :]
    return out & mask  # type: ignore[no-any-return]


def cooperative(
    right: WorkspaceAnalysis, left: WorkspaceAnalysis, right_spec: ArmSpec, left_spec: ArmSpec
) -> DualResult:
    """Intersect the two arms' occupancy in T."""
    for spec in (right_spec, left_spec):
        _check_translation_only(spec)
    gr, gl = right.grids, left.grids
    if (gr.layers, gr.half_extent_m, right.config.grid_cell_m, right.config.voxel_m) != (
        gl.layers,
        gl.half_extent_m,
        left.config.grid_cell_m,
        left.config.voxel_m,
    ):
        raise ValueError("dual-arm analysis needs both arms analysed with the same layers and grid sizes")
    t_r, t_l = right_spec.X_TB[:3, 3], left_spec.X_TB[:3, 3]
    if abs((gr.centre_m + t_r)[2] - (gl.centre_m + t_l)[2]) > 1e-12:
        raise ValueError("dual-arm layers need both shoulders at the same height in T")
    lo = np.minimum(gr.centre_m + t_r, gl.centre_m + t_l) - gr.half_extent_m
    hi = np.maximum(gr.centre_m + t_r, gl.centre_m + t_l) + gr.half_extent_m

    def axes(size: float, dims: int) -> list[np.ndarray]:
        return [lo[a] + (np.arange(int(np.ceil((hi[a] - lo[a]) / size))) + 0.5) * size for a in range(dims)]

    # 3-D voxels
    v = right.config.voxel_m
    centres = axes(v, 3)
    occ = []
    for an, t in ((right, t_r), (left, t_l)):
        g = an.grids
        occ.append(
            _resample(g.centre_m - g.half_extent_m, v, an.extrema.voxels, [c - t[a] for a, c in enumerate(centres)])
        )
    coop_vox = occ[0] & occ[1]
    # per-layer 2-D cells
    cell = right.config.grid_cell_m
    cxy = axes(cell, 2)
    cells = []
    for an, t in ((right, t_r), (left, t_l)):
        g = an.grids
        o = (g.centre_m - g.half_extent_m)[:2]
        cells.append(
            np.stack([_resample(o, cell, layer, [cxy[0] - t[0], cxy[1] - t[1]]) for layer in an.extrema.cells])
        )
    coop_cells = cells[0] & cells[1]
    area = coop_cells.sum(axis=(1, 2)) * cell * cell
    return DualResult(
        layer_z_edges_m=gr.z_edges_m + t_r[2],
        area_m2=area.astype(float),
        area_right_m2=right.extrema.cells.sum(axis=(1, 2)) * cell * cell,
        area_left_m2=left.extrema.cells.sum(axis=(1, 2)) * cell * cell,
        volume_m3=float(coop_vox.sum()) * v**3,
        voxels_T=VoxelGrid(lo.copy(), v, coop_vox),
        cells_T=coop_cells,
        reach_right_T=np.any(cells[0], axis=0),
        reach_left_T=np.any(cells[1], axis=0),
        cells_origin_T_m=lo[:2].copy(),
        cell_m=cell,
    )
