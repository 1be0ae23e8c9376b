"""Connected components of occupied voxels: keys, neighbour pairs, bulk union-find, and the
cutting of long clusters (walls) into tiles."""

from __future__ import annotations

import numpy as np

from backend.perception._arrays import _ALL, _ANY, _INT64_MAX, _INT64_MIN, _column_bounds


def half_neighbourhood(reach: int) -> np.ndarray:
    """Offsets (K, 3) to the voxels within Chebyshev distance ``reach``, one of each ± pair
    (the other half is the same pairs seen from the other side): 13 for reach 1 (the
    26-neighbourhood), 62 for reach 2."""
    r = range(-reach, reach + 1)
    return np.array(
        [(dx, dy, dz) for dx in r for dy in r for dz in r if (dx, dy, dz) > (0, 0, 0)],
        dtype=np.int64,
    )


_KEY_BITS = 21  # per axis: voxel indices in ±2^20 (±52 km at 5 cm)
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
_PAIR_BATCH = 2_000_000  # neighbour queries searched in one call (16 MB of keys)


def voxel_keys(ijk: np.ndarray) -> np.ndarray:
    """One int64 per voxel index triple (N, 3); sorting keys sorts by x, then y, then z."""
    v = ijk.astype(np.int64, copy=False) + _KEY_OFFSET
    return (v[:, 0] << (2 * _KEY_BITS)) | (v[:, 1] << _KEY_BITS) | v[:, 2]


_DELTAS: dict[int, np.ndarray] = {}


def _neighbour_deltas(reach: int) -> np.ndarray:
    """Key offsets of :func:`half_neighbourhood` (computed once per reach)."""
    deltas = _DELTAS.get(reach)
    if deltas is None:
        deltas = voxel_keys(half_neighbourhood(reach)) - voxel_keys(np.zeros((1, 3), np.int64))
        deltas.flags.writeable = False
        _DELTAS[reach] = deltas
    return deltas


def _unique_inverse(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sorted distinct keys, index of each key's distinct value, one member of each): what
    ``np.unique(keys, return_inverse=True)`` gives, from one argsort and a diff (fewer calls)."""
    n = len(keys)
    order = keys.argsort()
    sorted_keys = keys[order]
    new = np.empty(n, bool)
    new[:1] = True
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=new[1:])
    first = new.nonzero()[0]
    inverse = np.empty(n, np.intp)
    inverse[order] = new.cumsum() - 1
    return sorted_keys[first], inverse, order[first]


def neighbour_pairs(sorted_keys: np.ndarray, reach: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b) of voxels within Chebyshev distance ``reach``, each pair once.

    ``sorted_keys`` are the voxels' :func:`voxel_keys` in ascending order.  One binary search
    per neighbour offset: 13 (reach 1: touching, the 26-neighbourhood) or 62 (reach 2: one
    empty voxel may lie between) × O(M log M).
    """
    m = len(sorted_keys)
    if m < 2:
        empty = np.empty(0, np.int64)
        return empty, empty
    # The key is linear in the indices, so a neighbour's key is key + a constant per offset.
    deltas = _neighbour_deltas(reach)
    if m * len(deltas) <= _PAIR_BATCH:
        # Small sets: every offset in one search (per-call overhead dominates there).
        wanted = (sorted_keys[None, :] + deltas[:, None]).ravel()
        pos = np.searchsorted(sorted_keys, wanted)
        np.minimum(pos, m - 1, out=pos)
        found = (sorted_keys[pos] == wanted).nonzero()[0]
        return found % m, pos[found]
    firsts, seconds = [], []
    for delta in deltas:  # large sets: one search per offset keeps memory flat
        wanted = sorted_keys + delta  # sorted, like the keys: cache-friendly searches
        pos = np.minimum(np.searchsorted(sorted_keys, wanted), m - 1)
        found = sorted_keys[pos] == wanted
        firsts.append(np.flatnonzero(found))
        seconds.append(pos[found])
    return np.concatenate(firsts), np.concatenate(seconds)


def cluster_voxels(ijk: np.ndarray, cell_voxels: int = 1) -> np.ndarray:
    """Obstacle label (0 … C−1) of each voxel (M, 3): voxels in touching cells of
    ``cell_voxels`` voxels on a side share a label."""
    return _cluster_voxels(ijk, cell_voxels)[0]


def _cluster_voxels(ijk: np.ndarray, cell_voxels: int) -> tuple[np.ndarray, int]:
    """(:func:`cluster_voxels` labels, number of labels)."""
    cells = np.floor_divide(ijk, cell_voxels) if cell_voxels > 1 else ijk
    grid = _dense_cells(cells)
    if grid is None:
        cell_keys, cell_of_voxel, _ = _unique_inverse(voxel_keys(cells))
        n_cells = len(cell_keys)
        a, b = neighbour_pairs(cell_keys)
    else:
        n_cells, cell_of_voxel, a, b = grid
    labels, n = _connected_components(n_cells, a, b)
    return labels[cell_of_voxel], n


_HALF_26 = half_neighbourhood(1)
_DENSE_CELLS_PER_CELL = 64  # a grid look-up table instead of sorting + searching, up to this size


def _dense_cells(cells: np.ndarray):
    """(number of distinct cells, cell of each row, neighbour pairs a, b) of cell triples (M, 3),
    cells numbered in key order, found in a look-up table over the cells' bounding box (one
    empty layer around it, so a neighbour never wraps to another row) — or None when that
    box has more than ``_DENSE_CELLS_PER_CELL`` entries a row."""
    m = len(cells)
    if m < 2:
        return None
    lo, hi = _column_bounds(cells)
    lo -= 1
    dims = hi - lo + 2
    ny, nz = int(dims[1]), int(dims[2])
    box = int(dims[0]) * ny * nz
    if box > _DENSE_CELLS_PER_CELL * m:
        return None
    rel = cells - lo
    lin = rel[:, 0] * (ny * nz)
    lin += rel[:, 1] * nz
    lin += rel[:, 2]
    mark = np.zeros(box, bool)
    mark[lin] = True
    occupied = mark.nonzero()[0]  # ascending: the cells in key order
    n = len(occupied)
    lut = np.full(box, -1, np.int32 if n < 1 << 31 else np.int64)
    lut[occupied] = np.arange(n)
    offsets = _HALF_26 @ np.array([ny * nz, nz, 1])
    neighbour = lut[occupied[None, :] + offsets[:, None]].ravel()
    found = (neighbour >= 0).nonzero()[0]
    return n, lut[lin].astype(np.intp), found % n, neighbour[found].astype(np.intp)


def split_large_clusters(label: np.ndarray, ijk: np.ndarray, tile_voxels: int) -> np.ndarray:
    """Relabel voxels so that no cluster spans more than ``tile_voxels`` in x or y: clusters
    that do are cut along a grid of that pitch (others keep their label).  Labels come back
    dense, 0 … K−1."""
    if len(label) == 0 or tile_voxels < 1:
        return label
    return _split_large_clusters(label, int(label.max()) + 1, ijk, tile_voxels)[0]


def _split_large_clusters(
    label: np.ndarray, n: int, ijk: np.ndarray, tile_voxels: int
) -> tuple[np.ndarray, int]:
    """:func:`split_large_clusters` of dense labels 0 … n−1 (all used): (labels, count)."""
    ij = ijk[:, :2]
    large_cluster = np.zeros(n, bool)
    for axis in (0, 1):  # 1-D ufunc.at: several times faster than on (M, 2) rows
        lo = np.full(n, _INT64_MAX)
        hi = np.full(n, _INT64_MIN)
        np.minimum.at(lo, label, ij[:, axis])
        np.maximum.at(hi, label, ij[:, axis])
        hi -= lo
        large_cluster |= hi >= tile_voxels  # extent hi − lo + 1 > tile
    if not _ANY(large_cluster):
        return label, n  # dense already: what the relabelling below would give back
    large = large_cluster[label]
    # Voxels of large clusters take their tile (x, y) on the grid; the others (0, 0).  The
    # new labels are the ranks of (label, tile x, tile y).
    key = label.astype(np.int64, copy=True)
    for axis in (0, 1):
        tile = np.floor_divide(ij[:, axis], tile_voxels)
        tile *= large
        tile_lo = int(tile.min())
        span = int(tile.max()) - tile_lo + 1
        tile -= tile_lo
        key *= span
        key += tile
    bound = int(key.max()) + 1
    if bound <= 4 * len(key) + 1024:  # small key space: ranks by marking, no sort
        rank = np.zeros(bound, np.int64)
        rank[key] = 1
        np.cumsum(rank, out=rank)
        return rank[key] - 1, int(rank[-1])
    distinct, dense, _ = _unique_inverse(key)
    return dense, len(distinct)


def connected_components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Component label (0 … C−1, in order of each component's smallest member) for n nodes.

    Union-find done in bulk: every round hooks the root of each edge's larger root onto the
    smaller one (``np.minimum.at``), then compresses paths by pointer jumping until every node
    points at its root.  Rounds end when both ends of every edge share a root — typically
    a handful; bounded by ``n`` in the worst case.
    """
    return _connected_components(n, a, b)[0]


def _connected_components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
    """(:func:`connected_components` labels, number of components)."""
    parent = np.arange(n, dtype=np.int64)
    if n == 0 or len(a) == 0:
        return parent, n
    for _ in range(n):
        ra, rb = parent[a], parent[b]
        differ = ra != rb
        if not _ANY(differ):
            break
        ra, rb = ra[differ], rb[differ]
        np.minimum.at(
            parent, np.maximum(ra, rb), np.minimum(ra, rb)
        )  # hook roots: the smaller index wins, so no cycles
        while True:  # compress: point every node at its root
            grand = parent[parent]
            if _ALL(grand == parent):
                break
            parent = grand
    # A node's parent is never above it, so each root is its component's smallest member and
    # the roots' ranks number the components in that order (as np.unique(parent) would).
    root = parent == np.arange(n)
    rank = root.cumsum()
    return rank[parent] - 1, int(rank[-1])
