"""OctoMap's binary tree files (``.bt``), written from voxel indices: what octovis and octomap_server open.

The format (OctoMap ``AbstractOccupancyOcTree::writeBinaryConst`` and ``OcTreeBaseImpl::writeBinaryNode``):
a text header (``# Octomap OcTree binary file``, comment lines, ``id OcTree``, ``size <nodes>``,
``res <metres>``, ``data``), then the tree depth first from the root, two bytes per inner node: 2 bits per
child, children 0-3 in the first byte and 4-7 in the second, child i in bits 2i (low) and 2i+1 (high):
``00`` no child (unknown), ``10`` (high bit) an occupied leaf, ``01`` (low bit) a free leaf, ``11`` an inner
node, whose own two bytes follow after its parent's, in child order. A binary tree holds no probabilities: a
leaf is occupied or free (OctoMap reads them back at its clamping bounds).

Keys (OctoMap ``coordToKey``): 16 levels, key = voxel index + 32768 on each axis, so voxel (i, j, k) of a grid
of resolution r covers [i r, (i + 1) r) exactly as :mod:`rescuemap.geometry.grid` does; child index at depth d is bit
(15 - d) of x, y, z as bits 0, 1, 2. Like OctoMap's own ``writeBinary`` (max-likelihood, then ``prune``), eight
leaf siblings of one state are merged into their parent, level by level; the root is never a leaf.

:func:`read_bt` reads such files back (ours or OctoMap's) as leaves: cubes of 1, 2, 4 ... voxels.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.atomic import write_bytes_atomic
from rescuemap.checks import check_array, check_positive
from rescuemap.errors import ArrayError, ConfigError, MapFormatError

__all__ = ["BT_HEADER", "TREE_DEPTH", "BtTree", "bt_bytes", "morton_codes", "read_bt", "write_bt"]

BT_HEADER = "# Octomap OcTree binary file"
TREE_DEPTH = 16
KEY_OFFSET = 1 << (TREE_DEPTH - 1)
_I64 = NDArray[np.int64]


def morton_codes(ijk: ArrayLike) -> _I64:
    """Path codes (n,) of voxel indices (n, 3): 3 bits per level, the root's child in the top bits.

    Sorting the codes orders the leaves as a depth-first walk of the octree visits them.

    Raises:
        ArrayError: ``ijk`` is not (n, 3) integers, or holds an index outside OctoMap's key range
            [-32768, 32767].
    """
    a = check_array("voxel indices", ijk, (None, 3), dtype=np.int64)
    if a.size and not (np.all(a >= -KEY_OFFSET) and np.all(a < KEY_OFFSET)):
        raise ArrayError(f"voxel indices must lie within [-{KEY_OFFSET}, {KEY_OFFSET - 1}] for an OctoMap tree "
                         f"(got {int(a.min())} .. {int(a.max())})")  # fmt: skip
    key = a + KEY_OFFSET
    code = np.zeros(a.shape[0], np.int64)
    for bit in range(TREE_DEPTH - 1, -1, -1):
        child = ((key[:, 0] >> bit) & 1) | (((key[:, 1] >> bit) & 1) << 1) | (((key[:, 2] >> bit) & 1) << 2)
        code = (code << 3) | child
    return code


def _prune(codes: _I64, occupied: NDArray[np.bool_]) -> tuple[list[tuple[_I64, NDArray[np.bool_]]], list[_I64]]:
    """Leaves and inner nodes per depth (0..16) after merging uniform complete sibling sets.

    Returns ``leaves[d] = (codes, occupied)`` and ``inner[d] = codes`` where a code at depth d has 3 d bits.
    """
    leaves: list[tuple[_I64, NDArray[np.bool_]]] = [(np.zeros(0, np.int64), np.zeros(0, bool))] * (TREE_DEPTH + 1)
    inner: list[_I64] = [np.zeros(0, np.int64)] * (TREE_DEPTH + 1)
    lc, ls = codes, occupied
    ic = np.zeros(0, np.int64)
    for d in range(TREE_DEPTH, 0, -1):
        # Nodes at depth d: leaves (lc, ls) and inner nodes ic. Their parents are at depth d - 1.
        lp = lc >> 3
        ip = ic >> 3
        parents, inv = np.unique(np.concatenate([lp, ip]), return_inverse=True)
        n_all = np.bincount(inv, minlength=parents.size)
        n_leaf = np.bincount(inv[: lp.size], minlength=parents.size)
        n_occ = np.bincount(inv[: lp.size], weights=ls.astype(np.float64), minlength=parents.size)
        uniform = (n_all == 8) & (n_leaf == 8) & ((n_occ == 0) | (n_occ == 8))
        if d == 1:
            uniform[:] = False  # the root stays an inner node
        merged = uniform[inv[: lp.size]]
        leaves[d] = (lc[~merged], ls[~merged])
        inner[d] = ic
        lc = parents[uniform]
        ls = n_occ[uniform] == 8
        ic = parents[~uniform]
    inner[0] = ic
    return leaves, inner


def bt_bytes(ijk: ArrayLike, occupied: ArrayLike, resolution_m: float) -> bytes:
    """The ``.bt`` file of voxels ``ijk`` (n, 3) (indices on the grid of ``resolution_m``), each occupied or free.

    Each voxel must appear once.

    Raises:
        ConfigError: ``resolution_m`` is not a finite number > 0.
        ArrayError: ``ijk`` is not (n, 3) integers within OctoMap's key range (:func:`morton_codes`),
            ``occupied`` is not one flag per voxel, or a voxel appears more than once.
    """
    resolution_m = check_positive("resolution_m", resolution_m)  # a float: numpy's repr would spoil the header
    occ = check_array("occupancy flags", occupied, (None,), dtype=np.bool_)
    codes = morton_codes(ijk)
    if codes.size != occ.size:
        raise ArrayError(f"{codes.size} voxels but {occ.size} occupancy flags")
    order = np.argsort(codes, kind="stable")
    codes, occ = codes[order], occ[order]
    if codes.size > 1 and not np.all(np.diff(codes) > 0):
        raise ArrayError("a voxel appears more than once")
    if codes.size == 0:
        body = b""
        size = 0
    else:
        leaves, inner = _prune(codes, occ)
        # Every node below the root tells its parent what it is, in 2 bits at 2 * (child index).
        words: dict[int, _I64] = {}
        for d in range(TREE_DEPTH + 1):
            words[d] = np.zeros(inner[d].size, np.int64)
        for d in range(1, TREE_DEPTH + 1):
            lc, ls = leaves[d]
            for nodes, value in ((lc, np.where(ls, 2, 1)), (inner[d], np.full(inner[d].size, 3))):
                if nodes.size == 0:
                    continue
                pos = np.searchsorted(inner[d - 1], nodes >> 3)
                np.add.at(words[d - 1], pos, value.astype(np.int64) << (2 * (nodes & 7)))
        # Depth-first order: by the code padded to full depth, a parent before its first child.
        padded = np.concatenate([inner[d] << (3 * (TREE_DEPTH - d)) for d in range(TREE_DEPTH + 1)])
        depth = np.concatenate([np.full(inner[d].size, d) for d in range(TREE_DEPTH + 1)])
        w = np.concatenate([words[d] for d in range(TREE_DEPTH + 1)])
        walk = np.lexsort((depth, padded))
        body = w[walk].astype("<u2").tobytes()
        size = int(sum(inner[d].size + leaves[d][0].size for d in range(TREE_DEPTH + 1)))
    header = (
        f"{BT_HEADER}\n# (feel free to add / change comments, but leave the first line as it is!)\n#\n"
        f"# written by rescuemap\nid OcTree\nsize {size}\nres {resolution_m!r}\ndata\n"
    )
    return header.encode("ascii") + body


def write_bt(path: str | os.PathLike[str], ijk: ArrayLike, occupied: ArrayLike, resolution_m: float) -> Path:
    """Write :func:`bt_bytes` to ``path`` atomically; returns the path.

    Raises:
        ConfigError: ``resolution_m`` is not a finite number > 0.
        ArrayError: bad voxels or flags, as for :func:`bt_bytes`.
    """
    target = Path(path)
    write_bytes_atomic(target, bt_bytes(ijk, occupied, resolution_m))
    return target


@kernel
def _walk(words: NDArray[np.uint16], codes: _I64, depths: _I64, occ: NDArray[np.bool_]) -> tuple[int, int, int]:
    """Walk a binary tree body depth first: fill the leaves; return (leaves, nodes, words used) or (-1, ...)."""
    stack_code = np.zeros(TREE_DEPTH + 1, np.int64)
    stack_word = np.zeros(TREE_DEPTH + 1, np.int64)
    stack_child = np.zeros(TREE_DEPTH + 1, np.int64)
    stack_code[0] = 0
    stack_word[0] = words[0]
    top = 0
    pos = 1
    leaves = 0
    nodes = 1
    while top >= 0:
        c = stack_child[top]
        if c == 8:
            top -= 1
            continue
        stack_child[top] = c + 1
        bits = (stack_word[top] >> (2 * c)) & 3
        if bits == 0:
            continue
        code = (stack_code[top] << 3) | c
        nodes += 1
        if bits == 3:
            if top + 1 >= TREE_DEPTH or pos >= words.size:
                return -1, nodes, pos
            top += 1
            stack_code[top] = code
            stack_word[top] = words[pos]
            stack_child[top] = 0
            pos += 1
        else:
            if leaves >= codes.size:
                return -1, nodes, pos
            codes[leaves] = code
            depths[leaves] = top + 1
            occ[leaves] = bits == 2
            leaves += 1
    return leaves, nodes, pos


@dataclass(frozen=True)
class BtTree:
    """The leaves of a ``.bt`` file: each a cube of ``size`` (n,) voxels from voxel index ``corner`` (n, 3)."""

    resolution_m: float
    corner: _I64
    size: _I64
    occupied: NDArray[np.bool_]

    @property
    def voxel_count(self) -> int:
        return int(np.sum(self.size.astype(np.float64) ** 3))

    def voxels(self, limit: int = 50_000_000) -> tuple[_I64, NDArray[np.bool_]]:
        """Every voxel of every leaf: indices (m, 3) and occupancy (m,).

        Raises:
            ConfigError: the leaves cover more than ``limit`` voxels (a guard against expanding a coarse
                tree into more memory than intended).
        """
        if self.voxel_count > limit:
            raise ConfigError(f"the tree's leaves cover {self.voxel_count:,} voxels, more than {limit:,}")
        ijk, occ = [], []
        for s in np.unique(self.size).tolist():
            sel = self.size == s
            r = np.arange(s)
            offs = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
            ijk.append((self.corner[sel][:, None, :] + offs[None]).reshape(-1, 3))
            occ.append(np.repeat(self.occupied[sel], offs.shape[0]))
        if not ijk:
            return np.zeros((0, 3), np.int64), np.zeros(0, bool)
        return np.concatenate(ijk), np.concatenate(occ)


def read_bt(path: str | os.PathLike[str]) -> BtTree:
    """Read an OctoMap binary tree (ours or OctoMap's).

    Raises:
        MapFormatError: the file cannot be read, is not an OctoMap binary tree, has a malformed header, or its
            tree is truncated or corrupt (a size its data cannot hold is refused before anything is allocated);
            the message names the file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise MapFormatError(f"{p}: cannot read ({err})") from err
    if not raw.startswith(BT_HEADER.encode()):
        raise MapFormatError(f"{p}: not an OctoMap binary file (first line is not {BT_HEADER!r})")
    pos, tree_id, size, res = 0, None, None, None
    while True:
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise MapFormatError(f"{p}: header ends before its 'data' line")
        words = raw[pos:nl].decode("ascii", errors="replace").split()
        pos = nl + 1
        if not words or words[0].startswith("#"):
            continue
        try:
            if words[0] == "data":
                break
            if words[0] == "id":
                tree_id = words[1]
            elif words[0] == "size":
                size = int(words[1])
            elif words[0] == "res":
                res = float(words[1])
        except (IndexError, ValueError) as err:
            raise MapFormatError(f"{p}: malformed header line {' '.join(words)!r}") from err
    if tree_id != "OcTree" or size is None or res is None or not (0 < res < math.inf) or size < 0:
        raise MapFormatError(f"{p}: header needs id OcTree, size >= 0 and res > 0 (got {tree_id}, {size}, {res})")
    body = np.frombuffer(raw[pos : pos + (len(raw) - pos) // 2 * 2], "<u2")
    # Each 16-bit word describes the 8 children of one node: a size beyond that is a lie, refused unallocated.
    if size > 1 + 8 * body.size:
        raise MapFormatError(f"{p}: truncated or corrupt tree (header says {size} nodes, {body.size} words of "
                             f"tree data hold at most {1 + 8 * body.size})")  # fmt: skip
    if size == 0:
        z = np.zeros(0, np.int64)
        return BtTree(res, np.zeros((0, 3), np.int64), z, np.zeros(0, bool))
    if body.size == 0:
        raise MapFormatError(f"{p}: truncated: {size} nodes announced, no tree data")
    codes = np.zeros(size, np.int64)
    depths = np.zeros(size, np.int64)
    occ = np.zeros(size, bool)
    leaves, nodes, _ = _walk(np.ascontiguousarray(body), codes, depths, occ)
    if leaves < 0 or nodes != size:
        raise MapFormatError(f"{p}: truncated or corrupt tree ({nodes} nodes read, header says {size})")
    codes, depths, occ = codes[:leaves], depths[:leaves], occ[:leaves]
    padded = codes << (3 * (TREE_DEPTH - depths))
    key = np.zeros((leaves, 3), np.int64)
    for level in range(TREE_DEPTH):
        child = (padded >> (3 * (TREE_DEPTH - 1 - level))) & 7
        for axis in range(3):
            key[:, axis] |= ((child >> axis) & 1) << (TREE_DEPTH - 1 - level)
    return BtTree(res, key - KEY_OFFSET, np.int64(1) << (TREE_DEPTH - depths), occ)
