"""Point clouds: a small PCD reader/writer and the rasterisation of points into closed surfaces.

A benchmark cloud samples its surfaces every 0.07-0.1 m, about one point per 0.1 m voxel, so
marking only each point's voxel leaves holes that rays and the drone would pass through.
Such a *sparse* cloud (spacing above half a voxel) has each point splatted into every voxel
within half the point spacing of it, and the result is closed morphologically (3x3x3 cube),
which fills gaps of up to two voxels in a surface while keeping doorways and corridors open.

A *dense* cloud (spacing at most half a voxel: two or more points per voxel edge) puts a point
in every voxel its surfaces cross, so each point marks its own voxel only and nothing is
closed: a gap in the cloud that empties a voxel stays open, as the scan has it (a closing would
also close real gaps up to two voxels wide). Rays walked voxel by voxel do not pass such a
surface (tests/test_world_pointcloud.py checks walls at several angles).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec

_PCD_TYPES = {"F": "f", "I": "i", "U": "u"}
EPS_VOXEL = 1e-4  # as in voxelize: points on the box boundary land in the boundary voxel
DENSE_SPACING_VOXELS = 0.5  # spacing (in voxels) up to which a cloud is dense: own voxels, no closing
RASTER_VERSION = "points-2"  # part of a cloud's voxel cache key: bump when the rasterisation changes


# ----------------------------------------------------------------------------- PCD files

@njit(cache=True, nogil=True)
def _lzf_decompress(src, out) -> int:
    """LZF (liblzf) decompression of ``src`` into ``out``; returns bytes written, -1 if corrupt."""
    ip = 0
    op = 0
    n_in = src.shape[0]
    n_out = out.shape[0]
    while ip < n_in:
        ctrl = int(src[ip])
        ip += 1
        if ctrl < 32:  # a literal run of ctrl + 1 bytes
            length = ctrl + 1
            if ip + length > n_in or op + length > n_out:
                return -1
            for q in range(length):
                out[op + q] = src[ip + q]
            op += length
            ip += length
        else:  # a back reference
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n_in:
                    return -1
                length += int(src[ip])
                ip += 1
            if ip >= n_in:
                return -1
            ref -= int(src[ip])
            ip += 1
            length += 2
            if ref < 0 or op + length > n_out:
                return -1
            for _ in range(length):
                out[op] = out[ref]
                op += 1
                ref += 1
    return op


def _pcd_header(data: bytes, where: str) -> tuple[dict[str, list[str]], int]:
    """Header fields (upper-case keys) and the byte offset where the data starts."""
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise OpalInputError(f"{where}: PCD header has no DATA line")
        line = data[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            return header, pos


def _header_ints(header: dict[str, list[str]], key: str, where: str) -> list[int]:
    try:
        return [int(v) for v in header[key]]
    except ValueError as exc:
        raise OpalInputError(f"{where}: PCD {key} must be integers, got {' '.join(header[key])}") from exc


def read_pcd(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (N, 3) float64 and colours (N, 3) uint8 or None of a .pcd file.

    Reads the header fields FIELDS/SIZE/TYPE/COUNT/WIDTH/HEIGHT/POINTS/DATA and the three data
    encodings ``ascii``, ``binary`` and ``binary_compressed`` (LZF, field-major).
    Colour comes from a packed ``rgb``/``rgba`` field or from ``r g b`` fields.
    """
    path = Path(path)
    where = f"point cloud {path}"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise OpalInputError(f"{where} cannot be read: {exc.strerror or exc}") from exc
    header, start = _pcd_header(data, where)
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in header:
            raise OpalInputError(f"{where}: PCD header has no {key} line")
    fields = header["FIELDS"]
    sizes = _header_ints(header, "SIZE", where)
    types = [t.upper() for t in header["TYPE"]]
    counts = _header_ints(header, "COUNT", where) if "COUNT" in header else [1] * len(fields)
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise OpalInputError(f"{where}: PCD FIELDS, SIZE, TYPE and COUNT have different lengths")
    for name in ("x", "y", "z"):
        if name not in fields:
            raise OpalInputError(f"{where}: PCD has no field {name!r} (fields: {' '.join(fields)})")
    width = _header_ints(header, "WIDTH", where)[0] if "WIDTH" in header else None
    height = _header_ints(header, "HEIGHT", where)[0] if "HEIGHT" in header else 1
    if "POINTS" in header:
        n_points = _header_ints(header, "POINTS", where)[0]
    elif width is not None:
        n_points = width * height
    else:
        raise OpalInputError(f"{where}: PCD header has neither POINTS nor WIDTH")
    if n_points < 0:
        raise OpalInputError(f"{where}: PCD POINTS must not be negative")
    descr = []
    names_seen: dict[str, int] = {}
    for name, size, typ, count in zip(fields, sizes, types, counts, strict=True):
        if typ not in _PCD_TYPES or (typ == "F" and size not in (4, 8)) or size not in (1, 2, 4, 8):
            raise OpalInputError(f"{where}: PCD field {name!r} has unsupported TYPE {typ} SIZE {size}")
        unique = name if name not in names_seen else f"{name}__{names_seen[name]}"  # PCL pads with "_"
        names_seen[name] = names_seen.get(name, 0) + 1
        dt = np.dtype(f"<{_PCD_TYPES[typ]}{size}")
        descr.append((unique, dt, (count,)) if count > 1 else (unique, dt))
    row = np.dtype(descr)
    mode = header["DATA"][0].lower() if header["DATA"] else ""
    cols: dict[str, np.ndarray] = {}
    if mode == "ascii":
        text = data[start:].decode("ascii", errors="replace")
        try:
            values = np.array(text.split(), dtype=np.float64)
        except ValueError as exc:
            raise OpalInputError(f"{where}: PCD ascii data holds a non-number ({exc})") from exc
        per_row = sum(counts)
        if values.size != n_points * per_row:
            raise OpalInputError(
                f"{where}: PCD ascii data has {values.size} values, expected {n_points} points x {per_row}")
        table = values.reshape(n_points, per_row)
        col = 0
        for (unique, *_), typ, count in zip(descr, types, counts, strict=True):
            v = table[:, col] if count == 1 else table[:, col:col + count]
            if unique in ("rgb", "rgba") and typ == "F":
                v = v.astype(np.float32).view(np.uint32)  # the float's bits are the packed colour
            cols[unique] = v
            col += count
    elif mode == "binary":
        need = n_points * row.itemsize
        if len(data) - start < need:
            raise OpalInputError(
                f"{where}: PCD binary data is truncated ({len(data) - start} bytes, expected {need})")
        arr = np.frombuffer(data, dtype=row, count=n_points, offset=start)
        cols = {name: arr[name] for name in row.names}
    elif mode == "binary_compressed":
        if len(data) - start < 8:
            raise OpalInputError(f"{where}: PCD binary_compressed data is truncated")
        comp_size, raw_size = np.frombuffer(data, dtype="<u4", count=2, offset=start)
        src = np.frombuffer(data, dtype=np.uint8, count=min(int(comp_size), len(data) - start - 8),
                            offset=start + 8)
        raw = np.empty(int(raw_size), dtype=np.uint8)
        if int(raw_size) != n_points * row.itemsize or _lzf_decompress(src, raw) != int(raw_size):
            raise OpalInputError(f"{where}: PCD binary_compressed data is corrupt or truncated")
        off = 0
        for (unique, *_), size, count, typ in zip(descr, sizes, counts, types, strict=True):
            nbytes = n_points * size * count
            dt = np.dtype(f"<{_PCD_TYPES[typ]}{size}")
            v = np.frombuffer(raw[off:off + nbytes].tobytes(), dtype=dt)
            cols[unique] = v if count == 1 else v.reshape(n_points, count)
            off += nbytes
    else:
        raise OpalInputError(f"{where}: PCD DATA {mode!r} unknown (ascii, binary, binary_compressed)")
    points = np.stack([np.asarray(cols[c], dtype=np.float64) for c in ("x", "y", "z")], axis=1)
    return points, _pcd_colors(cols)


def _pcd_colors(cols: dict[str, np.ndarray]) -> np.ndarray | None:
    for name in ("rgb", "rgba"):
        if name in cols and cols[name].ndim == 1:
            v = cols[name]
            packed = v.view(np.uint32) if v.dtype == np.float32 else v.astype(np.uint32)
            return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255],
                            axis=1).astype(np.uint8)
    if all(c in cols for c in ("r", "g", "b")):
        rgb = np.stack([np.asarray(cols[c], dtype=np.float64) for c in ("r", "g", "b")], axis=1)
        if rgb.size and rgb.max() <= 1.0 and np.issubdtype(cols["r"].dtype, np.floating):
            rgb = rgb * 255.0
        return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    return None


def write_pcd(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None,
              data: str = "binary") -> Path:
    """Write points (N, 3) (and uint8 colours as a packed ``rgb`` float) as a PCD v0.7 file.

    ``data`` is ``ascii``, ``binary`` or ``binary_compressed`` (stored as LZF literal runs,
    which every LZF reader accepts).
    """
    path = Path(path)
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    n = len(pts)
    fields = ["x", "y", "z"] + (["rgb"] if colors is not None else [])
    cols = [pts[:, 0], pts[:, 1], pts[:, 2]]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint32)[:, :3]
        cols.append(((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32).view(np.float32))
    head = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(['4'] * len(fields))}\n"
        f"TYPE {' '.join(['F'] * len(fields))}\nCOUNT {' '.join(['1'] * len(fields))}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    if data == "ascii":
        lines = [" ".join(repr(float(col[i])) for col in cols) for i in range(n)]
        body = ("\n".join(lines) + "\n").encode()
    elif data == "binary":
        body = np.stack(cols, axis=1).astype("<f4").tobytes()
    elif data == "binary_compressed":
        raw = b"".join(col.astype("<f4").tobytes() for col in cols)
        chunks = []
        for i in range(0, len(raw), 32):
            piece = raw[i:i + 32]
            chunks.append(bytes([len(piece) - 1]) + piece)
        comp = b"".join(chunks)
        body = np.array([len(comp), len(raw)], dtype="<u4").tobytes() + comp
    else:
        raise OpalInputError(f"PCD data encoding {data!r} unknown (ascii, binary, binary_compressed)")
    path.write_bytes(head.encode() + body)
    return path


# ----------------------------------------------------------------------------- rasterisation

# A cloud's spacing is estimated from this many points (seeded), each with its nearest distinct
# neighbour among the nearest SPACING_NEIGHBOURS - 1 others (duplicates are skipped). Part of the
# rasterisation (RASTER_VERSION), so not a mission setting.
SPACING_SAMPLE_POINTS = 20000
SPACING_NEIGHBOURS = 4


def estimate_spacing(points: np.ndarray, sample: int = SPACING_SAMPLE_POINTS, seed: int = 0) -> float:
    """Median distance from a point to its nearest distinct neighbour, m (0 for < 2 points)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return 0.0
    # scipy's imports are lazy here: this module loads with every scene
    from scipy.spatial import cKDTree

    tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(pts), size=min(sample, len(pts)), replace=False)
    dist, _ = tree.query(pts[idx], k=min(SPACING_NEIGHBOURS, len(pts)))
    d = dist[:, 1:]
    d = d[d > 1e-9]
    return float(np.median(d)) if d.size else 0.0


@njit(cache=True, nogil=True)
def _splat_points(pu, half_u: float, nx: int, ny: int, nz: int, occ, prgb, has_rgb: bool,
                  rgb, colored) -> None:
    """Mark every voxel within ``half_u`` (voxel units, per axis) of each point (voxel units)."""
    eps = EPS_VOXEL
    for p in range(pu.shape[0]):
        x, y, z = pu[p, 0], pu[p, 1], pu[p, 2]
        i0 = max(int(np.floor(x - half_u - eps)), 0)
        i1 = min(int(np.floor(x + half_u + eps)), nx - 1)
        j0 = max(int(np.floor(y - half_u - eps)), 0)
        j1 = min(int(np.floor(y + half_u + eps)), ny - 1)
        k0 = max(int(np.floor(z - half_u - eps)), 0)
        k1 = min(int(np.floor(z + half_u + eps)), nz - 1)
        if i0 > i1 or j0 > j1 or k0 > k1:
            continue  # the splat misses the box
        io = min(max(int(np.floor(x)), 0), nx - 1)  # the point's own voxel (clamped into the box)
        jo = min(max(int(np.floor(y)), 0), ny - 1)
        ko = min(max(int(np.floor(z)), 0), nz - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    f = (i * ny + j) * nz + k
                    occ[f] = 1
                    if has_rgb:
                        own = i == io and j == jo and k == ko
                        if own or colored[f] == 0:
                            rgb[f, 0] = prgb[p, 0]
                            rgb[f, 1] = prgb[p, 1]
                            rgb[f, 2] = prgb[p, 2]
                            colored[f] = 2 if own else 1


@njit(cache=True, nogil=True)
def _fill_colors(flat_new, nx: int, ny: int, nz: int, rgb, colored) -> None:
    """Give voxels added by the closing the colour of a coloured 26-neighbour."""
    for f in flat_new:
        k = f % nz
        j = (f // nz) % ny
        i = f // (ny * nz)
        done = False
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    a, b, c = i + di, j + dj, k + dk
                    if done or a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz:
                        continue
                    g = (a * ny + b) * nz + c
                    if colored[g] > 0:
                        rgb[f, 0] = rgb[g, 0]
                        rgb[f, 1] = rgb[g, 1]
                        rgb[f, 2] = rgb[g, 2]
                        done = True


def rasterize_points(points: np.ndarray, grid: GridSpec, colors: np.ndarray | None = None,
                     spacing_m: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Occupancy (bool, grid.shape) of a surface point cloud, and colours if given.

    ``spacing_m`` is the cloud's point spacing (estimated when None). A dense cloud (spacing at
    most ``DENSE_SPACING_VOXELS`` voxels) marks each point's own voxel; a sparser one splats
    each point into the voxels within half the spacing (at most one voxel), then is closed.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    spacing = estimate_spacing(pts) if spacing_m is None else float(spacing_m)
    dense = spacing <= DENSE_SPACING_VOXELS * grid.resolution * (1 + 1e-6)
    half_u = 0.0 if dense else min(0.5 * spacing, grid.resolution) / grid.resolution
    nx, ny, nz = grid.shape
    pu = np.ascontiguousarray((pts - grid.origin_array) / grid.resolution)
    occ = np.zeros(grid.size, dtype=np.uint8)
    has_rgb = colors is not None
    prgb = np.ascontiguousarray(np.asarray(colors)[:, :3], dtype=np.uint8) if has_rgb else np.zeros(
        (1, 3), np.uint8)
    rgb = np.zeros((grid.size if has_rgb else 1, 3), dtype=np.uint8)
    colored = np.zeros(grid.size if has_rgb else 1, dtype=np.uint8)
    _splat_points(pu, half_u, nx, ny, nz, occ, prgb, has_rgb, rgb, colored)
    splat = occ.astype(bool).reshape(grid.shape)
    closed = splat if dense else close_surface(splat)
    out_colors = None
    if has_rgb:
        new = np.flatnonzero((closed & ~splat).ravel())
        _fill_colors(new, nx, ny, nz, rgb, colored)
        out_colors = rgb.reshape(*grid.shape, 3)
    return closed, out_colors


def close_surface(occupied: np.ndarray) -> np.ndarray:
    """Morphological closing with a 3x3x3 cube; the box faces are padded by replication, so
    surfaces on the boundary close too, and the result always contains the input."""
    pad = 2
    padded = np.pad(occupied, pad, mode="edge")
    from scipy import ndimage

    closed = ndimage.binary_closing(padded, structure=np.ones((3, 3, 3), bool))
    closed = closed[pad:-pad, pad:-pad, pad:-pad]
    return closed | occupied
