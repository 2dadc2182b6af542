"""Seeded procedural apartments: a floor plan by binary space partition, doors on a spanning tree,
furniture placed with room-type priors and real-world sizes.

``generate_apartment(seed)`` is a pure function of the seed (and the optional split name, which is
only recorded). Everything is snapped to 5 cm so the floor raster of ``CompiledScene`` is exact.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from beyond.sim.builder import WALL_THICKNESS, SceneBuilder
from beyond.sim.scene import Box, Material, Pattern, Scene

GRID = 0.05
AGENT_HEIGHT = 0.88
AGENT_RADIUS = 0.18
MIN_ROOM_SIDE = 2.2
HALLWAY_WIDTH = (1.3, 1.7)
DOOR_WIDTH = (0.9, 1.15)
ROOM_TYPES = ("bedroom", "bathroom", "kitchen", "living_room", "dining_room", "office", "gym", "hallway")


def snap(v: float) -> float:
    return round(round(v / GRID) * GRID, 4)


# ------------------------------------------------------------------------------------------
# Materials
# ------------------------------------------------------------------------------------------
class Palette:
    """Random colours and patterns drawn from the scene's generator."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def colour(self, hue=None, sat=(0.0, 0.8), val=(0.2, 0.95)) -> tuple[int, int, int]:
        h = self.rng.uniform(0, 1) if hue is None else (self.rng.uniform(*hue) % 1.0)
        s, v = self.rng.uniform(*sat), self.rng.uniform(*val)
        r, g, b = colorsys.hsv_to_rgb(h, s, v)
        return (int(r * 255), int(g * 255), int(b * 255))

    def material(self, hue=None, sat=(0.0, 0.8), val=(0.2, 0.95), patterns=None, scale=(0.1, 0.8)) -> Material:
        c1 = self.colour(hue, sat, val)
        # The second colour is a shifted version of the first, so patterns read as texture.
        k = self.rng.uniform(0.6, 0.9) if self.rng.uniform() < 0.5 else self.rng.uniform(1.1, 1.35)
        c2 = tuple(int(min(255, max(0, c * k + self.rng.integers(-20, 21)))) for c in c1)
        pats = patterns if patterns is not None else list(Pattern)
        return Material(c1, c2, int(self.rng.choice(pats)), float(round(self.rng.uniform(*scale), 3)))

    def any(self) -> Material:
        return self.material()

    def wood(self) -> Material:
        return self.material(hue=(0.05, 0.11), sat=(0.3, 0.7), val=(0.25, 0.8), patterns=[Pattern.PLANKS, Pattern.STRIPES, Pattern.NOISE])

    def fabric(self) -> Material:
        return self.material(sat=(0.1, 0.9), val=(0.25, 0.95), patterns=[Pattern.PLAIN, Pattern.NOISE, Pattern.CHECKER, Pattern.STRIPES], scale=(0.05, 0.3))

    def ceramic(self) -> Material:
        return self.material(sat=(0.0, 0.15), val=(0.8, 1.0), patterns=[Pattern.PLAIN, Pattern.NOISE], scale=(0.05, 0.2))

    def metal(self) -> Material:
        return self.material(sat=(0.0, 0.1), val=(0.3, 0.85), patterns=[Pattern.PLAIN, Pattern.NOISE, Pattern.STRIPES], scale=(0.02, 0.1))

    def foliage(self) -> Material:
        return self.material(hue=(0.2, 0.42), sat=(0.4, 0.9), val=(0.2, 0.7), patterns=[Pattern.NOISE, Pattern.CHECKER], scale=(0.03, 0.12))

    def dark(self) -> Material:
        return self.material(sat=(0.0, 0.3), val=(0.03, 0.2), patterns=[Pattern.PLAIN, Pattern.NOISE])


# ------------------------------------------------------------------------------------------
# Floor plan
# ------------------------------------------------------------------------------------------
@dataclass
class PlanRoom:
    rect: tuple[float, float, float, float]
    room_type: str = ""

    @property
    def w(self) -> float:
        return self.rect[2] - self.rect[0]

    @property
    def d(self) -> float:
        return self.rect[3] - self.rect[1]

    @property
    def area(self) -> float:
        return self.w * self.d


@dataclass(frozen=True)
class Door:
    rooms: tuple[int, int]
    axis: str  # "x": the wall is the line x = const; "z": the line z = const
    line: float
    lo: float  # opening along the wall
    hi: float
    height: float


def _split(rect, frac_range, rng, min_side):
    x0, z0, x1, z1 = rect
    w, d = x1 - x0, z1 - z0
    along_x = w >= d if abs(w - d) > 0.5 else rng.uniform() < 0.5
    length = w if along_x else d
    if length < 2 * min_side:
        along_x = not along_x
        length = d if along_x is False else w
        if length < 2 * min_side:
            return None
    lo, hi = max(frac_range[0] * length, min_side), min(frac_range[1] * length, length - min_side)
    if lo > hi:
        return None
    cut = snap((x0 if along_x else z0) + rng.uniform(lo, hi))
    if along_x:
        return (x0, z0, cut, z1), (cut, z0, x1, z1)
    return (x0, z0, x1, cut), (x0, cut, x1, z1)


def _shared_segment(a, b):
    """The wall segment two rectangles share: (axis, line, lo, hi) or None."""
    ax0, az0, ax1, az1 = a
    bx0, bz0, bx1, bz1 = b
    for line_a, line_b, axis in ((ax1, bx0, "x"), (ax0, bx1, "x"), (az1, bz0, "z"), (az0, bz1, "z")):
        if abs(line_a - line_b) < 1e-6:
            lo, hi = (max(az0, bz0), min(az1, bz1)) if axis == "x" else (max(ax0, bx0), min(ax1, bx1))
            if hi - lo > 1e-6:
                return axis, line_a, lo, hi
    return None


@dataclass(frozen=True)
class ApartmentPreset:
    """The size and layout of the generated homes (``PRESETS``)."""

    rooms: tuple[int, int]  # the number of rooms, both ends included (a hallway counts as one)
    room_area: tuple[float, float]  # m2 per room, before the total is clipped to ``area``
    area: tuple[float, float]  # m2, the floor plan's total
    aspect: tuple[float, float]  # the plan's long side over its short side
    hallway_min_rooms: int  # plans with at least this many rooms may have a hallway strip ...
    hallway_probability: float  # ... with this probability
    extra_clutter: int = 0  # up to this many more clutter pieces a room (crates, lamps, plants, shelves)


PRESETS: dict[str, ApartmentPreset] = {
    # Today's homes: 3-10 rooms, 30-250 m2 (5.5 m from start to goal by path on val 20-39).
    "standard": ApartmentPreset((3, 10), (10.0, 22.0), (30.0, 250.0), (1.0, 1.7), 5, 0.6),
    # Closer to the paper's MP3D homes: more rooms off a long corridor, more clutter.
    "large": ApartmentPreset((8, 20), (14.0, 24.0), (150.0, 400.0), (1.3, 2.2), 8, 1.0, extra_clutter=3),
}
EXTRA_CLUTTER = (("crate", "wall"), ("lamp", "corner"), ("plant", "corner"), ("wall_shelf", "mount"),
                 ("crate", "centre"), ("radiator", "wall"))


def preset_named(name: str) -> ApartmentPreset:
    if name not in PRESETS:
        raise ValueError(f"unknown apartment preset {name!r}; expected one of {', '.join(PRESETS)}")
    return PRESETS[name]


def _floor_plan(rng: np.random.Generator, preset: ApartmentPreset = PRESETS["standard"]):
    p = preset
    n_rooms = int(rng.integers(p.rooms[0], p.rooms[1] + 1))
    area = float(np.clip(n_rooms * rng.uniform(*p.room_area), *p.area))
    aspect = rng.uniform(*p.aspect)
    width = snap(np.sqrt(area * aspect))
    depth = snap(area / width)
    rooms: list[PlanRoom] = []
    pending = [(0.0, 0.0, width, depth)]
    if n_rooms >= p.hallway_min_rooms and rng.uniform() < p.hallway_probability:
        # A hallway strip along the long side, rooms on both sides of it.
        hw = snap(rng.uniform(*HALLWAY_WIDTH))
        if width >= depth:
            mid = snap(depth * rng.uniform(0.35, 0.6))
            pending = [(0.0, 0.0, width, mid), (0.0, mid + hw, width, depth + hw)]
            rooms.append(PlanRoom((0.0, mid, width, mid + hw), "hallway"))
            depth += hw
        else:
            mid = snap(width * rng.uniform(0.35, 0.6))
            pending = [(0.0, 0.0, mid, depth), (mid + hw, 0.0, width + hw, depth)]
            rooms.append(PlanRoom((mid, 0.0, mid + hw, depth), "hallway"))
            width += hw
    leaves = list(pending)
    while len(leaves) + len(rooms) < n_rooms:
        order = sorted(range(len(leaves)), key=lambda i: -(leaves[i][2] - leaves[i][0]) * (leaves[i][3] - leaves[i][1]))
        for i in order:
            parts = _split(leaves[i], (0.3, 0.7), rng, MIN_ROOM_SIDE)
            if parts is not None:
                leaves[i:i + 1] = list(parts)
                break
        else:
            break
    rooms += [PlanRoom(tuple(snap(v) for v in r)) for r in leaves]
    return rooms, (0.0, 0.0, width, depth)


def _assign_room_types(rooms: list[PlanRoom], rng: np.random.Generator) -> None:
    free = sorted([i for i, r in enumerate(rooms) if not r.room_type], key=lambda i: -rooms[i].area)
    smallest = free[-1]
    rooms[smallest].room_type = "bathroom"
    rest = [i for i in free if i != smallest]
    rooms[rest[0]].room_type = "living_room"
    rest = rest[1:]
    if rest:
        rooms[rest[-1]].room_type = "bedroom"
        rest = rest[:-1]
    if rest:
        k = int(rng.integers(len(rest)))
        rooms[rest[k]].room_type = "kitchen"
        rest.pop(k)
    extras = ["bedroom", "bathroom", "office", "dining_room", "gym"]
    weights = np.array([3.0, 1.2, 1.2, 1.0, 0.8])
    for i in rest:
        rooms[i].room_type = extras[int(rng.choice(len(extras), p=weights / weights.sum()))]


def _doors(rooms: list[PlanRoom], rng: np.random.Generator) -> list[Door]:
    n = len(rooms)
    edges = []
    for i in range(n):
        for j in range(i + 1, n):
            seg = _shared_segment(rooms[i].rect, rooms[j].rect)
            if seg is not None and seg[3] - seg[2] >= DOOR_WIDTH[0] + 0.5:
                edges.append((i, j, seg))
    # Random spanning tree (Kruskal with random weights); hallways and living rooms are hubs.
    hub = {i for i, r in enumerate(rooms) if r.room_type in ("hallway", "living_room")}
    weights = [rng.uniform() * (0.3 if (i in hub or j in hub) else 1.0) for i, j, _ in edges]
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    chosen = []
    for k in np.argsort(weights):
        i, j, seg = edges[k]
        if find(i) != find(j):
            parent[find(i)] = find(j)
            chosen.append(edges[k])
        elif rng.uniform() < 0.2 and rooms[i].room_type != "bathroom" and rooms[j].room_type != "bathroom":
            chosen.append(edges[k])
    doors = []
    for i, j, (axis, line, lo, hi) in chosen:
        w = snap(rng.uniform(*DOOR_WIDTH))
        w = min(w, snap(hi - lo - 0.5))
        # snap() may round w up past the room left for it: then the door starts at the margin.
        start = snap(rng.uniform(lo + 0.25, max(lo + 0.25, hi - 0.25 - w)))
        doors.append(Door((i, j), axis, line, start, start + w, snap(rng.uniform(2.0, 2.15))))
    return doors


def _connected(n: int, doors: list[Door]) -> bool:
    seen, stack = {0}, [0]
    adj = {i: set() for i in range(n)}
    for d in doors:
        adj[d.rooms[0]].add(d.rooms[1])
        adj[d.rooms[1]].add(d.rooms[0])
    while stack:
        for k in adj[stack.pop()]:
            if k not in seen:
                seen.add(k)
                stack.append(k)
    return len(seen) == n


def _wall_pieces(rooms: list[PlanRoom], doors: list[Door]):
    """Union of room edges per wall line, minus door openings: (axis, line, lo, hi) pieces."""
    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for r in rooms:
        x0, z0, x1, z1 = r.rect
        for axis, line, lo, hi in (("z", z0, x0, x1), ("z", z1, x0, x1), ("x", x0, z0, z1), ("x", x1, z0, z1)):
            lines.setdefault((axis, round(line, 4)), []).append((lo, hi))
    pieces = []
    for (axis, line), ivs in lines.items():
        ivs.sort()
        merged = [list(ivs[0])]
        for lo, hi in ivs[1:]:
            if lo <= merged[-1][1] + 1e-6:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        cuts = sorted((d.lo, d.hi) for d in doors if d.axis == axis and abs(d.line - line) < 1e-6)
        for lo, hi in merged:
            cur = lo
            for clo, chi in cuts:
                if chi <= lo or clo >= hi:
                    continue
                if clo - cur > 1e-6:
                    pieces.append((axis, line, cur, clo))
                cur = max(cur, chi)
            if hi - cur > 1e-6:
                pieces.append((axis, line, cur, hi))
    return pieces


# ------------------------------------------------------------------------------------------
# Furniture
# ------------------------------------------------------------------------------------------
@dataclass
class Part:
    """A box in a furniture piece's local frame: u along the wall, v out from the wall, y up."""

    u0: float
    u1: float
    v0: float
    v1: float
    y0: float
    y1: float
    material: Material
    category: str | None = None  # a sub-object with its own instance (cushion on a sofa, sink on a counter)
    name: str | None = None


@dataclass
class Piece:
    category: str
    name: str
    w: float  # extent along u
    d: float  # extent along v
    parts: list[Part]
    wall_mounted: bool = False


class Furniture:
    """Templates of real-world-sized furniture, as parts in a local frame."""

    def __init__(self, rng: np.random.Generator, palette: Palette):
        self.rng, self.p = rng, palette

    def u(self, lo, hi):
        return float(self.rng.uniform(lo, hi))

    # -- goal categories ---------------------------------------------------------------------
    def bed(self):
        w = self.u(1.4, 1.9) if self.rng.uniform() < 0.7 else self.u(0.9, 1.05)
        d, h = self.u(1.95, 2.15), self.u(0.45, 0.6)
        frame, sheet = self.p.wood(), self.p.fabric()
        parts = [Part(0, w, 0.08, d, 0.0, h - 0.15, frame), Part(0, w, 0.08, d, h - 0.15, h, sheet),
                 Part(0, w, 0.0, 0.08, 0.0, self.u(0.95, 1.25), frame)]
        for k in range(1 if w < 1.2 else 2):
            cw = min(0.6, w / 2 - 0.1)
            c0 = 0.1 + k * (w / 2) if w >= 1.2 else (w - cw) / 2
            if self.rng.uniform() < 0.85:
                parts.append(Part(c0, c0 + cw, 0.12, 0.45, h, h + 0.15, self.p.fabric(), "cushion", "pillow"))
        if self.rng.uniform() < 0.35:
            c0 = self.u(0.1, max(0.11, w - 0.6))
            parts.append(Part(c0, c0 + 0.5, d - 0.7, d - 0.3, h, h + 0.1, self.p.fabric(), "clothes", "clothes_pile"))
        return Piece("bed", "bed", w, d, parts)

    def chest_of_drawers(self):
        w, d, h = self.u(0.7, 1.3), self.u(0.42, 0.55), self.u(0.75, 1.15)
        m = self.p.material(patterns=[Pattern.STRIPES], scale=(0.15, 0.3))
        return Piece("chest_of_drawers", "chest_of_drawers", w, d, [Part(0, w, 0, d, 0, h, m), Part(0.02, w - 0.02, 0, d + 0.02, h - 0.03, h, self.p.wood())])

    def wardrobe(self):
        w, d, h = self.u(0.9, 2.0), self.u(0.55, 0.65), self.u(1.8, 2.2)
        return Piece("cabinet", "wardrobe", w, d, [Part(0, w, 0, d, 0, h, self.p.material(patterns=[Pattern.PLAIN, Pattern.PLANKS, Pattern.STRIPES]))])

    def low_cabinet(self):
        w, d, h = self.u(0.6, 1.8), self.u(0.35, 0.5), self.u(0.5, 0.9)
        return Piece("cabinet", "sideboard", w, d, [Part(0, w, 0, d, 0, h, self.p.any())])

    def wall_cabinet(self, w=None):
        w = w or self.u(0.6, 1.6)
        y0 = self.u(1.4, 1.55)
        return Piece("cabinet", "wall_cabinet", w, 0.35, [Part(0, w, 0, 0.35, y0, y0 + self.u(0.6, 0.75), self.p.any())], True)

    def picture(self):
        w, h = self.u(0.35, 1.3), self.u(0.3, 0.9)
        y0 = self.u(1.1, 2.05 - h) if 2.05 - h > 1.1 else 1.1
        frame = self.p.material(sat=(0, 0.4), val=(0.05, 0.9), patterns=[Pattern.PLAIN])
        art = self.p.material(patterns=[Pattern.NOISE, Pattern.CHECKER, Pattern.STRIPES], scale=(0.05, 0.4))
        return Piece("picture", "picture", w, 0.04, [Part(0, w, 0, 0.03, y0, y0 + h, frame), Part(0.04, w - 0.04, 0.03, 0.04, y0 + 0.04, y0 + h - 0.04, art)], True)

    def tv_wall(self):
        w = self.u(0.8, 1.5)
        h = w * 0.56
        y0 = self.u(1.0, 1.4)
        return Piece("tv_monitor", "tv", w, 0.07, [Part(0, w, 0, 0.07, y0, y0 + h, self.p.dark())], True)

    def toilet(self):
        w, d = self.u(0.38, 0.45), self.u(0.65, 0.75)
        m = self.p.ceramic()
        return Piece("toilet", "toilet", w, d, [Part(0, w, 0, 0.2, 0, self.u(0.75, 0.85), m), Part(0.02, w - 0.02, 0.2, d, 0, 0.42, m)])

    def vanity(self):
        w, d = self.u(0.6, 1.2), self.u(0.45, 0.55)
        top = 0.82
        parts = [Part(0, w, 0, d, 0, top, self.p.any()),
                 Part(w / 2 - 0.22, w / 2 + 0.22, 0.06, min(d - 0.04, 0.42), top, top + 0.1, self.p.ceramic(), "sink", "sink")]
        if self.rng.uniform() < 0.6:
            parts.append(Part(0.05, w - 0.05, 0, 0.02, 1.15, 1.8, self.p.material(sat=(0, 0.1), val=(0.6, 0.9), patterns=[Pattern.PLAIN]), "mirror", "mirror"))
        # The vanity body is a cabinet in Matterport3D's labelling.
        return Piece("cabinet", "vanity", w, d, parts)

    def shower(self):
        w = d = self.u(0.8, 1.0)
        m = self.p.material(sat=(0, 0.4), val=(0.6, 1.0), patterns=[Pattern.CHECKER], scale=(0.1, 0.3))
        return Piece("shower", "shower", w, d, [Part(0, w, 0, d, 0, self.u(1.95, 2.1), m)])

    def bathtub(self):
        w, d = self.u(1.5, 1.8), self.u(0.7, 0.8)
        return Piece("bathtub", "bathtub", w, d, [Part(0, w, 0, d, 0, self.u(0.5, 0.6), self.p.ceramic())])

    def towel(self):
        w, h = self.u(0.3, 0.6), self.u(0.4, 0.8)
        y0 = self.u(0.92, 1.2)
        return Piece("towel", "towel", w, 0.05, [Part(0, w, 0, 0.05, y0, y0 + h, self.p.fabric())], True)

    def counter(self, length):
        top = 0.9
        parts = [Part(0, length, 0, 0.6, 0, top - 0.04, self.p.any()), Part(0, length, 0, 0.62, top - 0.04, top, self.p.material(patterns=[Pattern.NOISE, Pattern.PLAIN]))]
        if length > 1.4:
            s0 = self.u(0.2, length - 0.8)
            parts.append(Part(s0, s0 + 0.55, 0.08, 0.5, top, top + 0.04, self.p.metal(), "sink", "kitchen_sink"))
            if length > 2.2:
                h0 = s0 + 0.75 if s0 + 1.4 < length else self.u(0.05, max(0.06, s0 - 0.7))
                parts.append(Part(h0, h0 + 0.6, 0.02, 0.58, top, top + 0.02, self.p.dark(), "clutter", "stove"))
        return Piece("counter", "counter", length, 0.62, parts)

    def island(self):
        w, d = self.u(1.2, 2.0), self.u(0.7, 1.0)
        return Piece("counter", "island", w, d, [Part(0, w, 0, d, 0, 0.86, self.p.any()), Part(-0.02, w + 0.02, -0.02, d + 0.02, 0.86, 0.9, self.p.material(patterns=[Pattern.NOISE]))])

    def stool(self):
        h = self.u(0.6, 0.75)
        m = self.p.any()
        return Piece("stool", "stool", 0.36, 0.36, [Part(0, 0.36, 0, 0.36, h - 0.05, h, m), Part(0.15, 0.21, 0.15, 0.21, 0.0, h - 0.05, self.p.metal()), Part(0.05, 0.31, 0.05, 0.31, 0.0, 0.03, self.p.metal())])

    def table(self, w=None, d=None, h=None):
        w, d, h = w or self.u(1.1, 1.9), d or self.u(0.75, 1.0), h or self.u(0.72, 0.77)
        m = self.p.material(patterns=[Pattern.PLANKS, Pattern.PLAIN, Pattern.NOISE])
        t = 0.05
        legs = [Part(a, a + t, b, b + t, 0, h - 0.04, m) for a in (0.03, w - 0.03 - t) for b in (0.03, d - 0.03 - t)]
        return Piece("table", "table", w, d, [Part(0, w, 0, d, h - 0.04, h, m)] + legs)

    def chair(self):
        s, h = self.u(0.4, 0.48), self.u(0.42, 0.48)
        m = self.p.any()
        t = 0.04
        legs = [Part(a, a + t, b, b + t, 0, h - 0.04, m) for a in (0.0, s - t) for b in (0.0, s - t)]
        return Piece("chair", "chair", s, s, [Part(0, s, 0, s, h - 0.04, h, m), Part(0, s, 0, 0.05, h, self.u(0.85, 1.0), m)] + legs)

    def sofa(self):
        w, d = self.u(1.6, 2.4), self.u(0.85, 0.95)
        m = self.p.fabric()
        parts = [Part(0, w, 0.2, d, 0, 0.43, m), Part(0, w, 0, 0.2, 0, self.u(0.8, 0.9), m),
                 Part(0, 0.18, 0.2, d, 0.43, 0.62, m), Part(w - 0.18, w, 0.2, d, 0.43, 0.62, m)]
        n_cushions = int(self.rng.integers(0, 4))
        for k in range(n_cushions):
            c0 = 0.25 + k * (w - 0.5) / max(n_cushions, 1)
            parts.append(Part(c0, c0 + 0.4, 0.2, 0.35, 0.43, 0.8, self.p.fabric(), "cushion", "cushion"))
        return Piece("sofa", "sofa", w, d, parts)

    def armchair(self):
        w, d = self.u(0.75, 0.95), self.u(0.75, 0.9)
        m = self.p.fabric()
        return Piece("seating", "armchair", w, d, [Part(0, w, 0.18, d, 0, 0.42, m), Part(0, w, 0, 0.18, 0, 0.85, m), Part(0, 0.15, 0.18, d, 0.42, 0.6, m), Part(w - 0.15, w, 0.18, d, 0.42, 0.6, m)])

    def bench(self):
        w, d = self.u(0.9, 1.5), self.u(0.35, 0.45)
        m = self.p.wood()
        return Piece("seating", "bench", w, d, [Part(0, w, 0, d, 0.4, 0.46, m), Part(0.03, 0.1, 0.03, d - 0.03, 0, 0.4, m), Part(w - 0.1, w - 0.03, 0.03, d - 0.03, 0, 0.4, m)])

    def fireplace(self):
        w, d, h = self.u(1.2, 1.7), self.u(0.4, 0.55), self.u(1.0, 1.25)
        stone = self.p.material(sat=(0, 0.3), val=(0.4, 0.95), patterns=[Pattern.CHECKER, Pattern.NOISE], scale=(0.15, 0.4))
        return Piece("fireplace", "fireplace", w, d, [Part(0, w, 0, d, 0, h, stone), Part(w * 0.25, w * 0.75, d, d + 0.02, 0.1, h * 0.6, self.p.dark()), Part(-0.05, w + 0.05, 0, d + 0.06, h, h + 0.06, self.p.wood())])

    def gym_equipment(self):
        kind = self.rng.integers(3)
        m, frame = self.p.dark(), self.p.metal()
        if kind == 0:  # treadmill
            return Piece("gym_equipment", "treadmill", 0.8, 1.8, [Part(0, 0.8, 0.25, 1.8, 0, 0.22, m), Part(0.05, 0.12, 0.1, 0.25, 0, 1.25, frame), Part(0.68, 0.75, 0.1, 0.25, 0, 1.25, frame), Part(0.05, 0.75, 0.05, 0.3, 1.1, 1.3, m)])
        if kind == 1:  # weight bench with rack
            return Piece("gym_equipment", "weight_bench", 0.6, 1.5, [Part(0.15, 0.45, 0.2, 1.5, 0.35, 0.45, m), Part(0.2, 0.4, 0.3, 1.4, 0, 0.35, frame), Part(0, 0.06, 0, 0.15, 0, 1.2, frame), Part(0.54, 0.6, 0, 0.15, 0, 1.2, frame)])
        return Piece("gym_equipment", "dumbbell_rack", 1.2, 0.45, [Part(0, 1.2, 0, 0.45, 0, 0.1, frame), Part(0.05, 1.15, 0.05, 0.4, 0.1, 0.75, m)])

    def plant(self):
        pot, ph = self.u(0.25, 0.4), self.u(0.25, 0.4)
        fw, fh = pot + self.u(0.1, 0.4), self.u(0.4, 1.2)
        o = (fw - pot) / 2
        return Piece("plant", "plant", fw, fw, [Part(o, o + pot, o, o + pot, 0, ph, self.p.material(patterns=[Pattern.PLAIN, Pattern.STRIPES])), Part(0, fw, 0, fw, ph, ph + fh, self.p.foliage())])

    def clothes_rack(self):
        w = self.u(0.8, 1.2)
        frame = self.p.metal()
        return Piece("clothes", "clothes_rack", w, 0.5, [Part(0, w, 0.05, 0.45, 0.7, 1.55, self.p.fabric()), Part(0, 0.04, 0.23, 0.27, 0, 1.65, frame, "clutter", "rack"), Part(w - 0.04, w, 0.23, 0.27, 0, 1.65, frame, "clutter", "rack")])

    def desk(self):
        return self.table(self.u(1.1, 1.6), self.u(0.6, 0.75), self.u(0.72, 0.76))

    # -- clutter (no goal category) ------------------------------------------------------------
    def bookshelf(self):
        w, d, h = self.u(0.6, 1.6), self.u(0.28, 0.38), self.u(1.6, 2.1)
        return Piece("clutter", "bookshelf", w, d, [Part(0, w, 0, d, 0, h, self.p.material(patterns=[Pattern.STRIPES, Pattern.CHECKER], scale=(0.2, 0.4)))])

    def lamp(self):
        s = self.u(0.3, 0.45)
        top = self.u(1.4, 1.75)
        m = self.p.metal()
        c = s / 2
        return Piece("clutter", "floor_lamp", s, s, [Part(c - 0.14, c + 0.14, c - 0.14, c + 0.14, 0, 0.03, m), Part(c - 0.02, c + 0.02, c - 0.02, c + 0.02, 0.03, top - 0.3, m), Part(0, s, 0, s, top - 0.3, top, self.p.fabric())])

    def crate(self):
        w, d, h = self.u(0.3, 0.7), self.u(0.3, 0.6), self.u(0.25, 0.7)
        return Piece("clutter", "box", w, d, [Part(0, w, 0, d, 0, h, self.p.any())])

    def nightstand(self):
        s, h = self.u(0.4, 0.5), self.u(0.5, 0.6)
        return Piece("clutter", "nightstand", s, s, [Part(0, s, 0, s, 0, h, self.p.wood())])

    def appliance(self):
        if self.rng.uniform() < 0.5:
            return Piece("clutter", "fridge", 0.7, 0.7, [Part(0, 0.7, 0, 0.7, 0, self.u(1.7, 1.95), self.p.ceramic())])
        return Piece("clutter", "washing_machine", 0.6, 0.6, [Part(0, 0.6, 0, 0.6, 0, 0.85, self.p.ceramic())])

    def radiator(self):
        w = self.u(0.6, 1.4)
        return Piece("clutter", "radiator", w, 0.1, [Part(0, w, 0, 0.1, 0.12, 0.7, self.p.material(sat=(0, 0.05), val=(0.8, 1.0), patterns=[Pattern.STRIPES], scale=(0.04, 0.08)))])

    def wall_shelf(self):
        w = self.u(0.5, 1.2)
        y0 = self.u(1.2, 1.8)
        return Piece("clutter", "wall_shelf", w, 0.25, [Part(0, w, 0, 0.25, y0, y0 + 0.04, self.p.wood()), Part(0.05, w * 0.6, 0, 0.2, y0 + 0.04, y0 + 0.25, self.p.any())], True)

    def rug(self):
        return Piece("clutter", "rug", self.u(1.2, 2.5), self.u(0.8, 1.8), [Part(0, 0, 0, 0, 0, 0.01, self.p.fabric())])


# Room priors: (template, probability of at least one, max count, placement) with placement
# "wall" (back against a wall), "centre" (free-standing), "corner", "mount" (on a wall, above 0.9 m).
ROOM_PRIORS: dict[str, list[tuple[str, float, int, str]]] = {
    "bedroom": [("bed", 0.97, 1, "wall"), ("nightstand", 0.6, 2, "wall"), ("wardrobe", 0.6, 1, "wall"),
                ("chest_of_drawers", 0.6, 1, "wall"), ("clothes_rack", 0.25, 1, "wall"), ("picture", 0.7, 3, "mount"),
                ("plant", 0.35, 1, "corner"), ("chair", 0.3, 1, "wall"), ("tv_wall", 0.25, 1, "mount"),
                ("lamp", 0.3, 1, "corner"), ("crate", 0.3, 2, "wall"), ("radiator", 0.3, 1, "wall"), ("rug", 0.3, 1, "centre")],
    "bathroom": [("toilet", 0.95, 1, "wall"), ("vanity", 0.95, 1, "wall"), ("shower", 0.55, 1, "corner"),
                 ("bathtub", 0.5, 1, "wall"), ("towel", 0.85, 3, "mount"), ("picture", 0.2, 1, "mount"),
                 ("plant", 0.2, 1, "corner"), ("appliance", 0.15, 1, "wall"), ("stool", 0.15, 1, "wall")],
    "kitchen": [("counter_run", 0.95, 1, "wall"), ("wall_cabinet", 0.7, 2, "mount"), ("appliance", 0.7, 1, "wall"),
                ("table", 0.5, 1, "centre"), ("island", 0.3, 1, "centre"), ("stool", 0.4, 3, "wall"), ("chair", 0.4, 4, "wall"),
                ("plant", 0.3, 1, "corner"), ("picture", 0.3, 1, "mount"), ("crate", 0.3, 1, "wall"), ("low_cabinet", 0.3, 1, "wall")],
    "living_room": [("sofa", 0.95, 2, "wall"), ("coffee_table", 0.75, 1, "centre"), ("tv_wall", 0.6, 1, "mount"),
                    ("tv_stand", 0.3, 1, "wall"), ("fireplace", 0.3, 1, "wall"), ("armchair", 0.5, 2, "wall"),
                    ("picture", 0.8, 3, "mount"), ("plant", 0.7, 2, "corner"), ("bookshelf", 0.5, 2, "wall"),
                    ("lamp", 0.5, 1, "corner"), ("low_cabinet", 0.4, 1, "wall"), ("counter_run", 0.15, 1, "wall"),
                    ("chair", 0.2, 2, "wall"), ("rug", 0.5, 1, "centre"), ("radiator", 0.3, 1, "wall")],
    "dining_room": [("dining_set", 0.95, 1, "centre"), ("low_cabinet", 0.6, 1, "wall"), ("picture", 0.7, 2, "mount"),
                    ("plant", 0.5, 2, "corner"), ("bench", 0.3, 1, "wall"), ("fireplace", 0.15, 1, "wall"), ("lamp", 0.2, 1, "corner")],
    "office": [("desk_set", 0.95, 1, "wall"), ("bookshelf", 0.7, 2, "wall"), ("low_cabinet", 0.4, 1, "wall"),
               ("chest_of_drawers", 0.3, 1, "wall"), ("picture", 0.5, 2, "mount"), ("plant", 0.5, 1, "corner"),
               ("armchair", 0.3, 1, "wall"), ("crate", 0.4, 2, "wall"), ("wall_shelf", 0.4, 1, "mount")],
    "gym": [("gym_equipment", 0.98, 3, "wall"), ("tv_wall", 0.4, 1, "mount"), ("towel", 0.4, 1, "mount"),
            ("bench", 0.4, 1, "wall"), ("plant", 0.3, 1, "corner"), ("picture", 0.3, 1, "mount"), ("crate", 0.3, 1, "wall")],
    "hallway": [("picture", 0.6, 3, "mount"), ("plant", 0.4, 1, "corner"), ("low_cabinet", 0.35, 1, "wall"),
                ("bench", 0.3, 1, "wall"), ("clothes_rack", 0.2, 1, "wall"), ("chest_of_drawers", 0.2, 1, "wall"),
                ("wall_shelf", 0.3, 1, "mount")],
}


# ------------------------------------------------------------------------------------------
# Placement
# ------------------------------------------------------------------------------------------
class RoomPlacer:
    """Places pieces inside one room's interior, avoiding other pieces and doorway zones."""

    def __init__(self, room_id: int, rect, wall_height: float, doors: list[Door], rng, furniture: Furniture):
        h = WALL_THICKNESS / 2 + 0.01
        x0, z0, x1, z1 = rect
        self.room_id = room_id
        self.inner = (x0 + h, z0 + h, x1 - h, z1 - h)
        self.wall_height = wall_height
        self.rng, self.f = rng, furniture
        self.volumes: list[tuple[np.ndarray, np.ndarray]] = []  # occupied 3-D boxes
        self.keep_clear: list[tuple[float, float, float, float]] = []  # floor rects kept free (doorways)
        self.openings: list[tuple[np.ndarray, np.ndarray]] = []  # door gaps: nothing mounts across them
        for d in doors:
            if d.axis == "x":
                r = (d.line - 0.95, d.lo - 0.25, d.line + 0.95, d.hi + 0.25)
                op = (np.array([d.line - 0.1, 0, d.lo - 0.05]), np.array([d.line + 0.1, wall_height, d.hi + 0.05]))
            else:
                r = (d.lo - 0.25, d.line - 0.95, d.hi + 0.25, d.line + 0.95)
                op = (np.array([d.lo - 0.05, 0, d.line - 0.1]), np.array([d.hi + 0.05, wall_height, d.line + 0.1]))
            self.keep_clear.append(r)
            self.openings.append(op)
        self.placed: list[tuple[Piece, list[tuple[np.ndarray, np.ndarray, Part]]]] = []

    def wall_length(self, side: int) -> float:
        x0, z0, x1, z1 = self.inner
        return (x1 - x0) if side in (0, 1) else (z1 - z0)

    def to_world(self, side: int, offset: float, part: Part, v_base: float = 0.0):
        """Map a local part to a world box on wall ``side`` (0: z=z0, 1: z=z1, 2: x=x0, 3: x=x1)."""
        x0, z0, x1, z1 = self.inner
        u0, u1, v0, v1 = offset + part.u0, offset + part.u1, v_base + part.v0, v_base + part.v1
        if side == 0:
            lo, hi = (x0 + u0, z0 + v0), (x0 + u1, z0 + v1)
        elif side == 1:
            lo, hi = (x1 - u1, z1 - v1), (x1 - u0, z1 - v0)
        elif side == 2:
            lo, hi = (x0 + v0, z1 - u1), (x0 + v1, z1 - u0)
        else:
            lo, hi = (x1 - v1, z0 + u0), (x1 - v0, z0 + u1)
        return np.array([lo[0], part.y0, lo[1]]), np.array([hi[0], part.y1, hi[1]])

    def _fits(self, boxes, piece: Piece) -> bool:
        x0, z0, x1, z1 = self.inner
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        if lo[0] < x0 - 1e-6 or lo[2] < z0 - 1e-6 or hi[0] > x1 + 1e-6 or hi[2] > z1 + 1e-6 or hi[1] > self.wall_height - 0.02:
            return False
        m = 0.03
        for vlo, vhi in self.volumes + self.openings:
            if np.all(lo < vhi + m) and np.all(hi > vlo - m):
                return False
        if lo[1] < AGENT_HEIGHT:
            for cx0, cz0, cx1, cz1 in self.keep_clear:
                if lo[0] < cx1 and hi[0] > cx0 and lo[2] < cz1 and hi[2] > cz0:
                    return False
        return True

    def try_place(self, piece: Piece, placement: str, tries: int = 25) -> bool:
        x0, z0, x1, z1 = self.inner
        for _ in range(tries):
            if placement == "centre":
                span_u, span_v = x1 - x0, z1 - z0
                if piece.w > span_u - 1.2 or piece.d > span_v - 1.2:
                    return False
                u = self.rng.uniform(0.6, span_u - 0.6 - piece.w)
                v = self.rng.uniform(0.6, span_v - 0.6 - piece.d)
                side, offset, v_base = 0, u, v
            else:
                side = int(self.rng.integers(4))
                length = self.wall_length(side)
                if piece.w > length:
                    continue
                if placement == "corner":
                    offset = 0.0 if self.rng.uniform() < 0.5 else length - piece.w
                else:
                    offset = self.rng.uniform(0, length - piece.w)
                v_base = 0.0
            boxes = [(*self.to_world(side, offset, p, v_base), p) for p in piece.parts if p.u1 > p.u0 and p.v1 > p.v0]
            if piece.name == "rug":
                w, d = piece.w, piece.d
                boxes = [(*self.to_world(side, offset, Part(0, w, 0, d, 0, 0.01, piece.parts[0].material), v_base), piece.parts[0])]
            if self._fits(boxes, piece):
                lo = np.min([b[0] for b in boxes], axis=0)
                hi = np.max([b[1] for b in boxes], axis=0)
                if piece.name != "rug":
                    self.volumes.append((lo, hi))
                self.placed.append((piece, boxes))
                return True
        return False

    def remove_last_floor_piece(self) -> bool:
        for k in range(len(self.placed) - 1, -1, -1):
            piece, boxes = self.placed[k]
            if min(b[0][1] for b in boxes) < AGENT_HEIGHT and max(b[1][1] for b in boxes) > 0.05:
                self.placed.pop(k)
                return True
        return False


def _place_room_furniture(placer: RoomPlacer, room_type: str, rng, f: Furniture) -> None:
    for template, prob, max_count, placement in ROOM_PRIORS[room_type]:
        if rng.uniform() >= prob:
            continue
        count = 1 if max_count == 1 else int(rng.integers(1, max_count + 1))
        for _ in range(count):
            if template == "counter_run":
                side = int(rng.integers(4))
                length = min(placer.wall_length(side) - 0.2, rng.uniform(1.8, 4.0))
                if length < 1.0:
                    continue
                piece = f.counter(length)
                boxes = [(*placer.to_world(side, 0.1, p), p) for p in piece.parts]
                if placer._fits(boxes, piece):
                    lo = np.min([b[0] for b in boxes], axis=0)
                    hi = np.max([b[1] for b in boxes], axis=0)
                    placer.volumes.append((lo, hi))
                    placer.placed.append((piece, boxes))
                    if rng.uniform() < 0.7:  # wall cabinets above the counter
                        wc = f.wall_cabinet(min(length, rng.uniform(1.0, 2.5)))
                        wboxes = [(*placer.to_world(side, 0.1, p), p) for p in wc.parts]
                        if placer._fits(wboxes, wc):
                            placer.volumes.append((wboxes[0][0], wboxes[0][1]))
                            placer.placed.append((wc, wboxes))
                else:
                    placer.try_place(piece, "wall")
            elif template == "dining_set":
                table = f.table()
                if placer.try_place(table, "centre"):
                    _surround_with_chairs(placer, rng, f)
            elif template == "desk_set":
                desk = f.desk()
                if placer.try_place(desk, "wall"):
                    _decorate_desk(placer, rng, f)
            elif template == "coffee_table":
                placer.try_place(f.table(f.u(0.8, 1.2), f.u(0.5, 0.7), f.u(0.38, 0.46)), "centre")
            elif template == "tv_stand":
                stand = f.low_cabinet()
                if placer.try_place(stand, "wall"):
                    _tv_on(placer, rng, f)
            else:
                placer.try_place(getattr(f, template)(), placement)


def _surround_with_chairs(placer: RoomPlacer, rng, f: Furniture) -> None:
    piece, boxes = placer.placed[-1]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    n = int(rng.integers(2, 7))
    spots = []
    for k in range(max(1, int((hi[0] - lo[0]) // 0.6))):
        cx = lo[0] + 0.3 + k * 0.6
        spots += [(cx, lo[2] - 0.32), (cx, hi[2] + 0.32)]
    spots += [(lo[0] - 0.32, (lo[2] + hi[2]) / 2), (hi[0] + 0.32, (lo[2] + hi[2]) / 2)]
    rng.shuffle(spots)
    for cx, cz in spots[:n]:
        _place_free(placer, f.chair(), cx, cz)


def _place_free(placer: RoomPlacer, piece: Piece, cx: float, cz: float) -> bool:
    boxes = []
    for p in piece.parts:
        lo = np.array([cx - piece.w / 2 + p.u0, p.y0, cz - piece.d / 2 + p.v0])
        hi = np.array([cx - piece.w / 2 + p.u1, p.y1, cz - piece.d / 2 + p.v1])
        boxes.append((lo, hi, p))
    if not placer._fits(boxes, piece):
        return False
    placer.volumes.append((np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)))
    placer.placed.append((piece, boxes))
    return True


def _decorate_desk(placer: RoomPlacer, rng, f: Furniture) -> None:
    piece, boxes = placer.placed[-1]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    top = hi[1]
    # A monitor near the wall side of the desk: the side touching the room interior's edge.
    x0, z0, x1, z1 = placer.inner
    cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
    w = 0.55
    if abs(lo[2] - z0) < 1e-3:
        m = (np.array([cx - w / 2, top, lo[2] + 0.08]), np.array([cx + w / 2, top + 0.35, lo[2] + 0.12]))
        chair_at = (cx, hi[2] + 0.3)
    elif abs(hi[2] - z1) < 1e-3:
        m = (np.array([cx - w / 2, top, hi[2] - 0.12]), np.array([cx + w / 2, top + 0.35, hi[2] - 0.08]))
        chair_at = (cx, lo[2] - 0.3)
    elif abs(lo[0] - x0) < 1e-3:
        m = (np.array([lo[0] + 0.08, top, cz - w / 2]), np.array([lo[0] + 0.12, top + 0.35, cz + w / 2]))
        chair_at = (hi[0] + 0.3, cz)
    else:
        m = (np.array([hi[0] - 0.12, top, cz - w / 2]), np.array([hi[0] - 0.08, top + 0.35, cz + w / 2]))
        chair_at = (lo[0] - 0.3, cz)
    if rng.uniform() < 0.8:
        mon = Piece("tv_monitor", "monitor", 0, 0, [Part(0, 0, 0, 0, 0, 0, f.p.dark())])
        placer.placed.append((mon, [(m[0], m[1], mon.parts[0])]))
    _place_free(placer, f.chair(), *chair_at)


def _tv_on(placer: RoomPlacer, rng, f: Furniture) -> None:
    piece, boxes = placer.placed[-1]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
    w = min(1.2, max(hi[0] - lo[0], hi[2] - lo[2]) - 0.1)
    h = w * 0.56
    if hi[0] - lo[0] >= hi[2] - lo[2]:
        tv = (np.array([cx - w / 2, hi[1], cz - 0.03]), np.array([cx + w / 2, hi[1] + h, cz + 0.03]))
    else:
        tv = (np.array([cx - 0.03, hi[1], cz - w / 2]), np.array([cx + 0.03, hi[1] + h, cz + w / 2]))
    if tv[1][1] < placer.wall_height - 0.05:
        p = Part(0, 0, 0, 0, 0, 0, f.p.dark())
        placer.placed.append((Piece("tv_monitor", "tv", 0, 0, [p]), [(tv[0], tv[1], p)]))


# ------------------------------------------------------------------------------------------
# Connectivity of the free floor (a coarse check; the exact navigable grid lives in navigation)
# ------------------------------------------------------------------------------------------
def _free_floor_components(bounds, rooms, wall_pieces, placers, res=0.1):
    x0, z0, x1, z1 = bounds
    nx, nz = int(np.ceil((x1 - x0) / res)), int(np.ceil((z1 - z0) / res))
    free = np.zeros((nx, nz), dtype=bool)
    xs = x0 + (np.arange(nx) + 0.5) * res
    zs = z0 + (np.arange(nz) + 0.5) * res
    for r in rooms:
        rx0, rz0, rx1, rz1 = r.rect
        free[np.ix_((xs >= rx0 - 1e-6) & (xs < rx1), (zs >= rz0 - 1e-6) & (zs < rz1))] = True
    inflate = AGENT_RADIUS + 0.03
    rects = []
    for axis, line, lo, hi in wall_pieces:
        h = WALL_THICKNESS / 2
        rects.append((line - h, lo - h, line + h, hi + h) if axis == "x" else (lo - h, line - h, hi + h, line + h))
    for pl in placers:
        for _, boxes in pl.placed:
            for blo, bhi, _ in boxes:
                if blo[1] < AGENT_HEIGHT and bhi[1] > 0.05:
                    rects.append((blo[0], blo[2], bhi[0], bhi[2]))
    for rx0, rz0, rx1, rz1 in rects:
        free[np.ix_((xs > rx0 - inflate) & (xs < rx1 + inflate), (zs > rz0 - inflate) & (zs < rz1 + inflate))] = False
    labels = np.full(free.shape, -1, dtype=np.int32)
    n_labels = 0
    for start in zip(*np.nonzero(free)):
        if labels[start] >= 0:
            continue
        stack = [start]
        labels[start] = n_labels
        while stack:
            i, j = stack.pop()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < nx and 0 <= b < nz and free[a, b] and labels[a, b] < 0:
                    labels[a, b] = n_labels
                    stack.append((a, b))
        n_labels += 1
    return labels, xs, zs


def _unreachable_rooms(bounds, rooms, wall_pieces, placers, doors) -> set[int]:
    """Rooms whose free floor is not all in the main component, or whose doors are blocked."""
    labels, xs, zs = _free_floor_components(bounds, rooms, wall_pieces, placers)
    counts = np.bincount(labels[labels >= 0].ravel())
    if len(counts) == 0:
        return set(range(len(rooms)))
    main = int(np.argmax(counts))
    bad = set()
    for k, r in enumerate(rooms):
        rx0, rz0, rx1, rz1 = r.rect
        sub = labels[np.ix_((xs > rx0) & (xs < rx1), (zs > rz0) & (zs < rz1))]
        free_cells = np.count_nonzero(sub >= 0)
        # Small pockets (behind a bed, between chairs) are fine; most of the room must be reachable.
        if free_cells == 0 or np.count_nonzero(sub == main) < 0.75 * free_cells:
            bad.add(k)
    for d in doors:
        c = (d.lo + d.hi) / 2
        px, pz = (d.line, c) if d.axis == "x" else (c, d.line)
        i, j = int((px - bounds[0]) / 0.1), int((pz - bounds[1]) / 0.1)
        if labels[i, j] != main:
            bad.update(d.rooms)
    return bad


# ------------------------------------------------------------------------------------------
# The generator
# ------------------------------------------------------------------------------------------
def scene_name(seed: int, preset: str = "standard") -> str:
    """The scene id of the apartment generated from ``seed`` with ``preset``: apt_<seed> for the
    standard homes, apt_<preset>_<seed> for the others."""
    preset_named(preset)
    return f"apt_{int(seed):07d}" if preset == "standard" else f"apt_{preset}_{int(seed):07d}"


def generate_apartment(seed: int, split: str = "", scene_id: str | None = None, preset: str = "standard") -> Scene:
    """A procedurally generated single-floor apartment, a pure function of ``seed`` and ``preset``."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"scene seed must be a non-negative integer, got {seed!r}")
    layout = preset_named(preset)
    rng = np.random.default_rng([int(seed), 0xBE70D])
    for _attempt in range(20):
        plan, bounds = _floor_plan(rng, layout)
        _assign_room_types(plan, rng)
        doors = _doors(plan, rng)
        if _connected(len(plan), doors):
            break
    else:  # pragma: no cover - a BSP plan's adjacency graph is always connected
        raise RuntimeError(f"could not lay out a connected apartment for seed {seed}")
    palette = Palette(rng)
    f = Furniture(rng, palette)
    wall_height = snap(rng.uniform(2.5, 3.0))
    margin = 0.1
    bounds = (bounds[0] - margin, bounds[1] - margin, bounds[2] + margin, bounds[3] + margin)
    b = SceneBuilder(scene_id or scene_name(seed, preset), int(seed), tuple(snap(v) for v in bounds), wall_height,
                     split)
    b.ceiling_material = palette.material(sat=(0, 0.1), val=(0.8, 0.97), patterns=[Pattern.PLAIN, Pattern.NOISE], scale=(0.3, 1.0))

    floor_patterns = {"bathroom": [Pattern.CHECKER], "kitchen": [Pattern.CHECKER, Pattern.PLAIN, Pattern.NOISE],
                      "gym": [Pattern.NOISE, Pattern.PLAIN]}
    rooms = []
    for r in plan:
        pats = floor_patterns.get(r.room_type, [Pattern.PLANKS, Pattern.NOISE, Pattern.PLAIN, Pattern.CHECKER])
        mat = palette.material(sat=(0.0, 0.6), val=(0.25, 0.9), patterns=pats, scale=(0.15, 0.6))
        rooms.append(b.add_room(r.room_type, r.rect, mat))

    pieces = _wall_pieces(plan, doors)
    wall_mats = [palette.material(sat=(0.0, 0.35), val=(0.55, 0.97), patterns=[Pattern.PLAIN, Pattern.NOISE, Pattern.STRIPES], scale=(0.2, 1.0)) for _ in range(3)]
    for axis, line, lo, hi in pieces:
        m = wall_mats[int(rng.integers(len(wall_mats)))]
        if axis == "x":
            b.add_wall(line, lo, line, hi, m)
        else:
            b.add_wall(lo, line, hi, line, m)
    for d in doors:
        h = WALL_THICKNESS / 2
        lo = (d.line - h, d.height, d.lo) if d.axis == "x" else (d.lo, d.height, d.line - h)
        hi = (d.line + h, wall_height, d.hi) if d.axis == "x" else (d.hi, wall_height, d.line + h)
        b.add_box_object("wall", "door_lintel", -1, lo, hi, wall_mats[0])

    placers = []
    for k, r in enumerate(plan):
        room_doors = [d for d in doors if k in d.rooms]
        pl = RoomPlacer(k, r.rect, wall_height, room_doors, rng, f)
        _place_room_furniture(pl, r.room_type, rng, f)
        if layout.extra_clutter:  # drawn only where there is some: the standard homes' draws stay as they were
            for _ in range(int(rng.integers(0, layout.extra_clutter + 1))):
                template, placement = EXTRA_CLUTTER[int(rng.integers(len(EXTRA_CLUTTER)))]
                pl.try_place(getattr(f, template)(), placement)
        placers.append(pl)
    # Remove floor pieces (most recent first) until every room's floor is reachable.
    for _ in range(200):
        bad = _unreachable_rooms(b.bounds, plan, pieces, placers, doors)
        if not bad:
            break
        if not any(placers[k].remove_last_floor_piece() for k in sorted(bad)):
            break

    for k, pl in enumerate(placers):
        for piece, boxes in pl.placed:
            main = [Box(tuple(map(float, lo)), tuple(map(float, hi)), p.material) for lo, hi, p in boxes if p.category is None]
            if main:
                b.add_object(piece.category, piece.name, k, main)
            for lo, hi, p in boxes:
                if p.category is not None:
                    b.add_object(p.category, p.name or p.category, k, [Box(tuple(map(float, lo)), tuple(map(float, hi)), p.material)])
    area = sum(r.area for r in plan)
    return b.build({"area_m2": round(area, 2), "num_rooms": len(plan), "doors": len(doors)})
