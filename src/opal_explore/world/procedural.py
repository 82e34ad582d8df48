"""Procedural office buildings: rooms along a corridor, doorways, furniture, one or two storeys.

Layout (per storey): a corridor runs along x across the building (along its north wall when
the building is too shallow for rooms on both sides); the bands beside it are split along x
into rooms 3-6 m wide, and a band deeper than 7 m into two rows. Every room
has a door (an inner-row room onto the corridor, an outer-row room onto the room in front of
it), some neighbours get an extra door between them, so every room is reachable. Two storeys
share the corridor and a hall reserved in the south band: above it the slab between the
storeys has an opening at least 3 m x 3 m (``stairwell``: an enclosed room with a door;
``atrium``: a wider hall open to the corridor on both storeys), through which the drone flies
up. Furniture (tables with 4 cm tops on legs, boxes, shelves along walls) keeps clear of every
doorway and of the opening. The ground slab's top lies on the box bottom and the box top
closes the building (a ceiling is optional). Everything is built from axis-aligned boxes with
per-face colours: every room's floor has its own colour, walls, slabs and furniture others.
Deterministic for a seed.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from opal_explore.errors import OpalInputError

if TYPE_CHECKING:
    import trimesh  # imported where a mesh is built: it costs half a second at start-up

WALL_COLORS = ((232, 228, 218), (220, 228, 236))  # per storey
SLAB_COLOR = (128, 128, 128)
CORRIDOR_FLOOR_COLOR = (160, 160, 160)
CEILING_COLOR = (245, 245, 245)
FURNITURE_COLORS = {"table": (139, 94, 60), "box": (84, 106, 140), "shelf": (96, 70, 48)}
ROOM_MIN_M = 3.0  # room width along the corridor, between wall centre lines
ROOM_MAX_M = 6.0
MIN_SIDE_M = 2 * ROOM_MIN_M  # a building's side holds two rooms at least
TWO_ROWS_FROM_M = 7.0  # a band at least this deep holds two rows of rooms
DOOR_MARGIN_M = 0.25  # from a door's edge to the face of the next perpendicular wall
DOOR_KEEP_OUT_M = 1.3  # furniture stays this far (depth) from a doorway, both sides
FURNITURE_GAP_M = 0.5  # free gap kept between furniture items


@dataclass
class Room:
    id: int
    storey: int
    kind: str  # "room", "corridor" or "hall"
    rect: tuple[float, float, float, float]  # x0, y0, x1, y1 of the clear floor, world m
    floor_z: float  # top of the floor, m
    color: tuple[int, int, int]


@dataclass
class Door:
    storey: int
    rooms: tuple[int, int]  # the two room ids it connects
    axis: int  # 0: the wall runs along x (the door spans x), 1: along y
    center: tuple[float, float]  # world xy on the wall's centre line
    width_m: float
    height_m: float  # above the floor; an open hall side is as high as the storey


@dataclass
class BuildingSpec:
    name: str
    mesh: trimesh.Trimesh  # per-face colours
    bounds_min: np.ndarray  # (3,)
    bounds_max: np.ndarray  # (3,)
    starts: np.ndarray  # (K, 3): one corridor start per storey, 1 m above its floor
    storeys: int
    storey_height_m: float
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    opening: tuple[float, float, float, float] | None = None  # slab opening x0, y0, x1, y1
    params: dict = field(default_factory=dict)


class _Boxes:
    """Axis-aligned boxes with a colour each, turned into one coloured triangle mesh."""

    def __init__(self) -> None:
        self.lo: list[tuple[float, float, float]] = []
        self.hi: list[tuple[float, float, float]] = []
        self.rgb: list[tuple[int, int, int]] = []

    def add(self, lo, hi, rgb) -> None:
        lo = tuple(float(v) for v in lo)
        hi = tuple(float(v) for v in hi)
        if all(h - lo_ > 1e-9 for lo_, h in zip(lo, hi, strict=True)):
            self.lo.append(lo)
            self.hi.append(hi)
            self.rgb.append(tuple(int(c) for c in rgb))

    def mesh(self, shift: np.ndarray) -> trimesh.Trimesh:
        import trimesh

        unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
        tv = np.asarray(unit.vertices) + 0.5  # unit cube [0, 1]^3
        tf = np.asarray(unit.faces)
        lo = np.asarray(self.lo) + shift
        hi = np.asarray(self.hi) + shift
        verts = lo[:, None, :] + tv[None, :, :] * (hi - lo)[:, None, :]
        faces = tf[None, :, :] + 8 * np.arange(len(lo))[:, None, None]
        colors = np.repeat(np.asarray(self.rgb, dtype=np.uint8), len(tf), axis=0)
        face_colors = np.concatenate([colors, np.full((len(colors), 1), 255, np.uint8)], axis=1)
        return trimesh.Trimesh(verts.reshape(-1, 3), faces.reshape(-1, 3), face_colors=face_colors,
                               process=False)


def _room_colors(n: int, rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """``n`` distinct saturated colours (golden-ratio hue steps)."""
    h0 = rng.random()
    out = []
    for i in range(n):
        h = (h0 + 0.6180339887 * i) % 1.0
        s = 0.45 + 0.25 * ((i // 7) % 2)
        v = 0.9 - 0.2 * ((i // 3) % 2)
        out.append(tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(h, s, v)))
    return out


def _split(a: float, b: float, rng: np.random.Generator) -> list[float]:
    """Wall centre lines a < x_1 < ... < b cutting [a, b] into rooms ROOM_MIN..ROOM_MAX wide."""
    xs = [a]
    x = a
    while b - x > ROOM_MAX_M:
        x += rng.uniform(ROOM_MIN_M, min(ROOM_MAX_M, b - x - ROOM_MIN_M))
        xs.append(x)
    xs.append(b)
    return xs


@dataclass
class _Wall:
    axis: int  # 0: runs along x at y = at; 1: runs along y at x = at
    at: float
    s0: float
    s1: float
    z0: float
    z1: float
    doors: list[tuple[float, float, float]] = field(default_factory=list)  # (d0, d1, top z)


class _Builder:
    def __init__(self, seed: int, size_m, storeys: int, connector: str, storey_height_m: float,
                 wall_thickness_m: float, door_width_m: float, door_height_m: float,
                 slab_thickness_m: float, corridor_width_m: float, furniture: bool,
                 ceiling: bool) -> None:
        self.rng = np.random.default_rng(seed)
        self.W, self.D = float(size_m[0]), float(size_m[1])
        self.storeys = storeys
        self.connector = connector
        self.H = storey_height_m
        self.t = wall_thickness_m
        self.door_w = door_width_m
        self.door_h = door_height_m
        self.slab = slab_thickness_m
        self.cw = corridor_width_m
        self.furniture = furniture
        self.ceiling = ceiling
        self.boxes = _Boxes()
        self.rooms: list[Room] = []
        self.doors: list[Door] = []
        self.walls: list[_Wall] = []
        self.keep_out: dict[int, list[tuple[float, float, float, float]]] = {}
        self.opening: tuple[float, float, float, float] | None = None
        self.colors = _room_colors(64, self.rng)

    # -- rooms and doors ------------------------------------------------------------------
    def room(self, storey: int, kind: str, cell: tuple[float, float, float, float]) -> Room:
        """A room from its cell (wall centre lines); its rect is the clear floor."""
        h = 0.5 * self.t
        x0, y0, x1, y1 = cell
        color = CORRIDOR_FLOOR_COLOR if kind == "corridor" else self.colors[len(self.rooms) % 64]
        r = Room(len(self.rooms), storey, kind, (x0 + h, y0 + h, x1 - h, y1 - h), storey * self.H, color)
        self.rooms.append(r)
        self.keep_out[r.id] = []
        return r

    def door(self, wall: _Wall, a: Room, b: Room, lo: float, hi: float,
             width: float | None = None, full_height: bool = False) -> None:
        """A door on ``wall`` somewhere in [lo, hi] (its centre-line span), between rooms a, b."""
        w = width if width is not None else self.door_w + self.rng.uniform(0.0, 0.3)
        margin = 0.5 * self.t + DOOR_MARGIN_M + 0.5 * w
        c0, c1 = lo + margin, hi - margin
        c = 0.5 * (lo + hi) if c1 <= c0 else self.rng.uniform(c0, c1)
        floor = a.floor_z
        top = floor + (self.H if full_height else self.door_h)
        wall.doors.append((c - 0.5 * w, c + 0.5 * w, top))
        center = (c, wall.at) if wall.axis == 0 else (wall.at, c)
        self.doors.append(Door(a.storey, (a.id, b.id), wall.axis, center, w, top - floor))
        for r in (a, b):  # furniture keeps out of a strip across the doorway
            d0, d1 = c - 0.5 * w - 0.4, c + 0.5 * w + 0.4
            k = DOOR_KEEP_OUT_M
            if wall.axis == 0:
                self.keep_out[r.id].append((d0, wall.at - k, d1, wall.at + k))
            else:
                self.keep_out[r.id].append((wall.at - k, d0, wall.at + k, d1))

    def wall(self, axis: int, at: float, s0: float, s1: float, storey: int) -> _Wall:
        w = _Wall(axis, at, s0, s1, storey * self.H, (storey + 1) * self.H)
        self.walls.append(w)
        return w

    # -- layout ---------------------------------------------------------------------------
    def layout(self) -> None:
        t, W, D = self.t, self.W, self.D
        h = 0.5 * t
        yc = 0.5 * D + self.rng.uniform(-0.05, 0.05) * D
        ys = yc - 0.5 * self.cw - h  # south corridor wall centre line
        yn = yc + 0.5 * self.cw + h  # north corridor wall centre line
        single_sided = ys - t < ROOM_MIN_M or D - t - yn < ROOM_MIN_M
        if single_sided:  # a shallow building: the corridor runs along the north wall
            yn = D - h
            ys = yn - self.cw - t
            if ys - t < ROOM_MIN_M:
                raise OpalInputError(f"building depth {D} m is too small for rooms along a corridor "
                                     f"(needs at least {ROOM_MIN_M + self.cw + 3 * t:.1f} m)")
        hall = None
        if self.storeys > 1:
            hw = self.rng.uniform(5.0, 6.5) if self.connector == "atrium" else self.rng.uniform(3.6, 4.2)
            span = W - t
            hw = min(hw, span)
            if hw < 3.0 + t + 0.1:
                raise OpalInputError(f"building width {W} m is too small for a {self.connector}")
            rest = span - hw
            if rest >= 2 * ROOM_MIN_M:
                hx0 = h + self.rng.uniform(ROOM_MIN_M, rest - ROOM_MIN_M)
            elif rest >= ROOM_MIN_M:
                hx0 = h
            else:  # no room beside the hall: the hall takes the whole band
                hx0, hw = h, span
            hall = (hx0, min(hx0 + hw, W - h))
            self.opening = (hall[0] + h, h + h, hall[1] - h, ys - h)
        for s in range(self.storeys):
            corridor = self.room(s, "corridor", (h, ys, W - h, yn))
            self.band(s, corridor, h, ys, toward_corridor=+1, hall=hall)
            if not single_sided:
                self.band(s, corridor, yn, D - h, toward_corridor=-1, hall=None)

    def band(self, s: int, corridor: Room, y0: float, y1: float, toward_corridor: int,
             hall: tuple[float, float] | None) -> None:
        """Rooms of one band [y0, y1] (cell centre lines); ``toward_corridor`` is +1 when the
        corridor lies at y1, -1 when it lies at y0."""
        h = 0.5 * self.t
        W = self.W
        segments = [(h, W - h)]
        if hall is not None:
            segments = [(a, b) for a, b in ((h, hall[0]), (hall[1], W - h)) if b - a > 1e-6]
        xs_all: list[list[float]] = [_split(a, b, self.rng) for a, b in segments]
        y_corr = y1 if toward_corridor > 0 else y0
        depth = y1 - y0
        two_rows = depth >= TWO_ROWS_FROM_M
        y_row = 0.5 * (y0 + y1) + self.rng.uniform(-0.5, 0.5) if two_rows else None
        if hall is not None:
            hall_room = self.room(s, "hall", (hall[0], y0, hall[1], y1))
            cw = self.wall(0, y_corr, hall[0] - h, hall[1] + h, s)
            if self.connector == "atrium":
                self.door(cw, hall_room, corridor, hall[0], hall[1],
                          width=hall[1] - hall[0] - self.t - 2 * 0.1, full_height=True)
            else:
                self.door(cw, hall_room, corridor, hall[0], hall[1])
            for x in hall:
                self.wall(1, x, y0 - h, y1 + h, s)
        for xs in xs_all:
            row_rooms: list[tuple[Room, Room | None]] = []
            for a, b in zip(xs[:-1], xs[1:], strict=True):
                if two_rows:
                    near = (a, y_row, b, y1) if toward_corridor > 0 else (a, y0, b, y_row)
                    far = (a, y0, b, y_row) if toward_corridor > 0 else (a, y_row, b, y1)
                    inner = self.room(s, "room", near)
                    outer = self.room(s, "room", far)
                    rw = self.wall(0, y_row, a - h, b + h, s)
                    self.door(rw, outer, inner, a, b)
                else:
                    inner = self.room(s, "room", (a, y0, b, y1))
                    outer = None
                cw = self.wall(0, y_corr, a - h, b + h, s)
                self.door(cw, inner, corridor, a, b)
                row_rooms.append((inner, outer))
            for x in xs[1:-1]:  # the ends are outer or hall walls
                self.wall(1, x, y0 - h, y1 + h, s)
            for i in range(len(row_rooms) - 1):  # extra doors between neighbours: loops
                x = xs[i + 1]
                for k, (lo, hi) in enumerate(self._row_spans(y0, y1, y_row, toward_corridor)):
                    left = row_rooms[i][k]
                    right = row_rooms[i + 1][k]
                    if left is not None and right is not None and self.rng.random() < 0.3:
                        self.door(self._find_wall(1, x, lo, hi, s), left, right, lo, hi)

    @staticmethod
    def _row_spans(y0: float, y1: float, y_row: float | None, toward: int) -> list[tuple[float, float]]:
        if y_row is None:
            return [(y0, y1)]
        return [(y_row, y1), (y0, y_row)] if toward > 0 else [(y0, y_row), (y_row, y1)]

    def _find_wall(self, axis: int, at: float, lo: float, hi: float, s: int) -> _Wall:
        for w in self.walls:
            if w.axis == axis and abs(w.at - at) < 1e-9 and w.z0 == s * self.H and w.s0 <= lo and hi <= w.s1:
                return w
        raise AssertionError("no wall for a door")  # pragma: no cover - layout invariant

    # -- geometry -------------------------------------------------------------------------
    def build_walls(self) -> None:
        t, h = self.t, 0.5 * self.t
        top = self.storeys * self.H
        wc = WALL_COLORS[0]
        self.boxes.add((0, 0, 0), (self.W, t, top), wc)  # outer walls, full height
        self.boxes.add((0, self.D - t, 0), (self.W, self.D, top), wc)
        self.boxes.add((0, 0, 0), (t, self.D, top), wc)
        self.boxes.add((self.W - t, 0, 0), (self.W, self.D, top), wc)
        for w in self.walls:
            color = WALL_COLORS[int(round(w.z0 / self.H)) % len(WALL_COLORS)]
            cuts = sorted(w.doors)
            s = w.s0
            pieces = []
            for d0, d1, dtop in cuts:
                pieces.append((s, d0, w.z0, w.z1))
                pieces.append((d0, d1, dtop, w.z1))  # lintel (empty for an open hall side)
                s = d1
            pieces.append((s, w.s1, w.z0, w.z1))
            for a, b, z0, z1 in pieces:
                if w.axis == 0:
                    self.boxes.add((a, w.at - h, z0), (b, w.at + h, z1), color)
                else:
                    self.boxes.add((w.at - h, a, z0), (w.at + h, b, z1), color)

    def build_slabs(self) -> None:
        self.boxes.add((0, 0, -0.1), (self.W, self.D, 0.0), SLAB_COLOR)  # top on the box bottom
        for s in range(1, self.storeys):
            z0, z1 = s * self.H - self.slab, s * self.H
            if self.opening is None:
                self.boxes.add((0, 0, z0), (self.W, self.D, z1), SLAB_COLOR)
                continue
            ox0, oy0, ox1, oy1 = self.opening
            self.boxes.add((0, 0, z0), (self.W, oy0, z1), SLAB_COLOR)
            self.boxes.add((0, oy1, z0), (self.W, self.D, z1), SLAB_COLOR)
            self.boxes.add((0, oy0, z0), (ox0, oy1, z1), SLAB_COLOR)
            self.boxes.add((ox1, oy0, z0), (self.W, oy1, z1), SLAB_COLOR)
        if self.ceiling:
            top = self.storeys * self.H
            self.boxes.add((0, 0, top), (self.W, self.D, top + 0.1), CEILING_COLOR)
        for r in self.rooms:  # coloured floor finish, 2 cm, inside the floor voxel layer
            if r.kind == "hall" and r.storey > 0:
                continue  # this hall's floor is the opening
            x0, y0, x1, y1 = r.rect
            self.boxes.add((x0, y0, r.floor_z), (x1, y1, r.floor_z + 0.02), r.color)

    def build_furniture(self) -> None:
        for r in self.rooms:
            if r.kind != "room":
                continue
            x0, y0, x1, y1 = r.rect
            area = (x1 - x0) * (y1 - y0)
            n_items = int(self.rng.integers(1, 2 + min(3, int(area // 8))))
            placed: list[tuple[float, float, float, float]] = []
            for _ in range(n_items):
                kind = self.rng.choice(["table", "box", "shelf"], p=[0.45, 0.3, 0.25])
                fp = self._place(kind, r, placed)
                if fp is not None:
                    placed.append(fp)

    def _place(self, kind: str, r: Room, placed) -> tuple[float, float, float, float] | None:
        x0, y0, x1, y1 = r.rect
        z = r.floor_z
        for _ in range(40):
            if kind == "table":
                w, d = self.rng.uniform(1.0, 1.6), self.rng.uniform(0.6, 0.8)
                if self.rng.random() < 0.5:
                    w, d = d, w
                m = 0.3
                fx = self.rng.uniform(x0 + m, x1 - m - w) if x1 - x0 > w + 2 * m else None
                fy = self.rng.uniform(y0 + m, y1 - m - d) if y1 - y0 > d + 2 * m else None
            elif kind == "box":
                w, d = self.rng.uniform(0.4, 0.9), self.rng.uniform(0.4, 0.9)
                m = 0.02
                fx = self.rng.uniform(x0 + m, x1 - m - w)
                fy = self.rng.uniform(y0 + m, y1 - m - d)
            else:  # shelf against one of the four walls
                length, depth = self.rng.uniform(0.8, 1.6), self.rng.uniform(0.35, 0.45)
                side = int(self.rng.integers(4))
                g = 0.02
                if side in (0, 1):
                    w, d = length, depth
                    fx = self.rng.uniform(x0 + g, x1 - g - w)
                    fy = y0 + g if side == 0 else y1 - g - d
                else:
                    w, d = depth, length
                    fy = self.rng.uniform(y0 + g, y1 - g - d)
                    fx = x0 + g if side == 2 else x1 - g - w
            if fx is None or fy is None:
                return None
            fp = (fx, fy, fx + w, fy + d)
            if any(_overlap(fp, k) for k in self.keep_out[r.id]):
                continue
            if any(_overlap(_grow(fp, FURNITURE_GAP_M), p) for p in placed):
                continue
            if self.opening is not None and _overlap(_grow(fp, 0.3), self.opening):
                continue
            self._furniture_boxes(kind, fp, z)
            return fp
        return None

    def _furniture_boxes(self, kind: str, fp, z: float) -> None:
        fx0, fy0, fx1, fy1 = fp
        color = FURNITURE_COLORS[kind]
        if kind == "table":
            top_z = z + self.rng.uniform(0.72, 0.76)
            self.boxes.add((fx0, fy0, top_z - 0.04), (fx1, fy1, top_z), color)  # 4 cm top
            leg, inset = 0.05, 0.05
            for lx in (fx0 + inset, fx1 - inset - leg):
                for ly in (fy0 + inset, fy1 - inset - leg):
                    self.boxes.add((lx, ly, z), (lx + leg, ly + leg, top_z - 0.04), color)
        elif kind == "box":
            self.boxes.add((fx0, fy0, z), (fx1, fy1, z + self.rng.uniform(0.4, 1.1)), color)
        else:
            self.boxes.add((fx0, fy0, z), (fx1, fy1, z + self.rng.uniform(1.5, 2.0)), color)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _grow(r, m: float):
    return (r[0] - m, r[1] - m, r[2] + m, r[3] + m)


def generate_building(seed: int, size_m: tuple[float, float] = (20.0, 16.0), storeys: int = 1,
                      connector: str = "stairwell", storey_height_m: float = 3.0,
                      wall_thickness_m: float = 0.12, door_width_m: float = 1.1,
                      door_height_m: float = 2.1, slab_thickness_m: float = 0.2,
                      corridor_width_m: float = 1.8, furniture: bool = True,
                      ceiling: bool = False, name: str | None = None) -> BuildingSpec:
    """A seeded office building centred on the origin; see the module docstring for the layout.

    ``door_width_m`` is the narrowest doorway (each is up to 0.3 m wider); 1.1 m keeps at
    least 0.9 m of free voxels at 0.1 m resolution.
    """
    if storeys not in (1, 2):
        raise OpalInputError(f"storeys must be 1 or 2, got {storeys!r}")
    if connector not in ("stairwell", "atrium"):
        raise OpalInputError(f"connector must be 'stairwell' or 'atrium', got {connector!r}")
    if len(size_m) != 2 or min(size_m) < MIN_SIDE_M:
        raise OpalInputError(f"size_m must be (x, y) of at least {MIN_SIDE_M} m, got {size_m!r}")
    if door_width_m < 0.9 or door_height_m < 2.0 or door_height_m > storey_height_m - slab_thickness_m:
        raise OpalInputError("doorways must be at least 0.9 m wide and 2.0 m high, below the slab")
    b = _Builder(seed, size_m, storeys, connector, storey_height_m, wall_thickness_m, door_width_m,
                 door_height_m, slab_thickness_m, corridor_width_m, furniture, ceiling)
    b.layout()
    b.build_walls()
    b.build_slabs()
    if furniture:
        b.build_furniture()
    shift = np.array([-0.5 * b.W, -0.5 * b.D, 0.0])
    mesh = b.boxes.mesh(shift)
    starts = []
    for r in b.rooms:  # one start per storey, in the corridor, away from the opening
        if r.kind == "corridor":
            x0, y0, x1, y1 = r.rect
            xs = (x0 + 0.25 * (x1 - x0), x1 - 0.25 * (x1 - x0))
            x = xs[0]
            if b.opening is not None:
                mid = 0.5 * (b.opening[0] + b.opening[2])
                x = max(xs, key=lambda v: abs(v - mid))
            starts.append((round(x + shift[0], 2), round(0.5 * (y0 + y1) + shift[1], 2),
                           round(r.floor_z + 1.0, 2)))
    for r in b.rooms:
        x0, y0, x1, y1 = r.rect
        r.rect = (x0 + shift[0], y0 + shift[1], x1 + shift[0], y1 + shift[1])
    for d in b.doors:
        d.center = (d.center[0] + shift[0], d.center[1] + shift[1])
    opening = None
    if b.opening is not None:
        ox0, oy0, ox1, oy1 = b.opening
        opening = (float(ox0 + shift[0]), float(oy0 + shift[1]), float(ox1 + shift[0]),
                   float(oy1 + shift[1]))
    params = dict(seed=seed, size_m=[float(v) for v in size_m], storeys=storeys, connector=connector,
                  storey_height_m=storey_height_m, wall_thickness_m=wall_thickness_m,
                  door_width_m=door_width_m, door_height_m=door_height_m,
                  slab_thickness_m=slab_thickness_m, corridor_width_m=corridor_width_m,
                  furniture=furniture, ceiling=ceiling)
    return BuildingSpec(
        name=name or f"building-s{seed}",
        mesh=mesh,
        bounds_min=np.array([shift[0], shift[1], 0.0]),
        bounds_max=np.array([-shift[0], -shift[1], storeys * storey_height_m]),
        starts=np.asarray(starts, dtype=np.float64),
        storeys=storeys,
        storey_height_m=storey_height_m,
        rooms=b.rooms,
        doors=b.doors,
        opening=opening,
        params=params,
    )


def write_scene(spec: BuildingSpec, out_dir: str | Path, fmt: str = "ply") -> Path:
    """Write the building's mesh (``ply`` or ``glb``, both keep colours) and a scene YAML in the
    shared format beside it; returns the YAML path."""
    if fmt not in ("ply", "glb"):
        raise OpalInputError(f"scene format must be 'ply' or 'glb', got {fmt!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mesh_path = out / f"{spec.name}.{fmt}"
    mesh_path.write_bytes(spec.mesh.export(file_type=fmt))
    desc = {
        "name": spec.name,
        "source": mesh_path.name,
        "world_from_source": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                              [0.0, 0.0, 0.0, 1.0]],
        "bounds": {"min": [round(float(v), 6) for v in spec.bounds_min],
                   "max": [round(float(v), 6) for v in spec.bounds_max]},
        "starts": [[round(float(v), 6) for v in s] for s in spec.starts],
    }
    header = (f"# Procedural building {spec.name} (opal_explore.world.procedural), "
              f"parameters: {spec.params}\n")
    yaml_path = out / f"{spec.name}.yaml"
    yaml_path.write_text(header + yaml.safe_dump(desc, sort_keys=False, default_flow_style=None))
    return yaml_path
