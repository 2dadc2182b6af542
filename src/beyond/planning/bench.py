"""`beyond bench plan`: inflation and A* timings on synthetic 512 x 512 apartment maps, as one
JSON-able dict (median milliseconds over repeats, one process, one thread)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np

from beyond.planning.astar import inflate, plan

AGENT_RADIUS_M = 0.18
RESOLUTION_M = 0.05


def apartment_map(rng: np.random.Generator, size: int = 512, rooms=(3, 3), room_cells=(60, 90),
                  wall: int = 3, door: int = 18, furniture: int = 4, closed_rooms: int = 0,
                  offset=(90, 90)) -> np.ndarray:
    """Occupied (bool (size, size)) of a grid of rooms with walls ``wall`` cells thick, one door
    of ``door`` cells in each wall between rooms (the first ``closed_rooms`` rooms get none), and
    ``furniture`` random boxes per room; the rest of the map is free (unexplored space reads
    free on channel 22). Room (i, j) spans rows offset[0] + i * room_cells[0] .. + room_cells[0]."""
    occ = np.zeros((size, size), dtype=bool)
    ny, nx = rooms
    ry, rx = room_cells
    oy, ox = offset
    closed = {(i, j) for k, (i, j) in enumerate((i, j) for i in range(ny) for j in range(nx)) if k < closed_rooms}
    for i in range(ny + 1):  # horizontal walls
        y = oy + i * ry
        occ[y:y + wall, ox:ox + nx * rx + wall] = True
    for j in range(nx + 1):  # vertical walls
        x = ox + j * rx
        occ[oy:oy + ny * ry + wall, x:x + wall] = True
    doors = []
    for i in range(ny):
        for j in range(nx):
            y0, x0 = oy + i * ry, ox + j * rx
            # a door in the room's bottom and right walls when interior (drawn even where the room
            # stays closed, so that the random stream and the furniture do not depend on it)
            if i + 1 < ny:
                d = int(rng.integers(wall + 2, rx - door - 2))
                if (i, j) not in closed and (i + 1, j) not in closed:
                    doors.append((y0 + ry, x0 + d, wall, door))
            if j + 1 < nx:
                d = int(rng.integers(wall + 2, ry - door - 2))
                if (i, j) not in closed and (i, j + 1) not in closed:
                    doors.append((y0 + d, x0 + rx, door, wall))
            for _ in range(furniture):
                h, w = int(rng.integers(6, 20)), int(rng.integers(6, 20))
                fy = y0 + wall + int(rng.integers(4, max(5, ry - wall - h - 4)))
                fx = x0 + wall + int(rng.integers(4, max(5, rx - wall - w - 4)))
                occ[fy:fy + h, fx:fx + w] = True
    doors.append((oy + (ny - 1) * ry + ry // 2 - door // 2, ox, door, wall))  # a way out: bottom left
    m = 12  # open each door and keep furniture out of a corridor m cells deep on both sides
    for y, x, h, w in doors:
        if h == wall:
            occ[y - m:y + h + m, x:x + w] = False
        else:
            occ[y:y + h, x - m:x + w + m] = False
    return occ


def room_centre(i: int, j: int, room_cells=(60, 90), offset=(90, 90), wall: int = 3) -> tuple[int, int]:
    return offset[0] + i * room_cells[0] + room_cells[0] // 2 + wall // 2, offset[1] + j * room_cells[1] + room_cells[1] // 2 + wall // 2


def _free_near(obst: np.ndarray, cell) -> tuple[int, int]:
    free = np.argwhere(~obst)
    k = int(np.argmin(((free - np.asarray(cell)) ** 2).sum(axis=1)))
    return int(free[k, 0]), int(free[k, 1])


def bench_cases(seed: int = 0, radius_cells: float | None = None):
    """The benchmark's (name, occupied, start, goal) cases and the inflation radius in cells."""
    if radius_cells is None:
        radius_cells = (AGENT_RADIUS_M + 0.07) / RESOLUTION_M  # 0.25 m: agent plus a margin
    occ = apartment_map(np.random.default_rng(seed))
    occ_closed = apartment_map(np.random.default_rng(seed), closed_rooms=1)
    obst = inflate(occ, radius_cells)
    obst_c = inflate(occ_closed, radius_cells)
    cases = [
        # room (0, 0) to room (1, 2), about 200 cells, through two doors
        ("typical", occ, _free_near(obst, room_centre(0, 0)), _free_near(obst, room_centre(1, 2))),
        # the goal on a wall: plans to the reachable cell closest to it
        ("goal_on_wall", occ, _free_near(obst, room_centre(2, 2)), (90 + 60 + 1, 90 + 45)),
        # outside, corner to corner around the apartment
        ("long", occ, (10, 10), (500, 500)),
        # the goal inside the closed room (0, 0): the free component is flooded
        ("unreachable", occ_closed, _free_near(obst_c, room_centre(2, 2)), _free_near(obst_c, room_centre(0, 0))),
        # the same from outside the apartment: a full flood, then a long plan to the closest cell
        ("unreachable_far", occ_closed, (500, 10), _free_near(obst_c, room_centre(0, 0))),
    ]
    return cases, radius_cells


def bench_plan(repeats: int = 20, seed: int = 0) -> dict:
    """Median ms of ``inflate`` and ``plan`` (and of both) on 512 x 512 apartment maps: a typical
    room-to-room plan (~200 cells), a goal on a wall, a long plan across the map, and an
    unreachable goal (the free component is flooded) from inside and from outside the apartment."""
    cases, radius = bench_cases(seed)
    out = {
        "map": "512x512 apartment, 3x3 rooms, 0.05 m cells",
        "inflate_radius_cells": radius,
        "repeats": repeats,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "cases": {},
    }
    obst0 = inflate(cases[0][1], radius)
    plan(obst0, cases[0][2], cases[0][3])  # compile / load the numba cache outside the timings
    for name, occ, start, goal in cases:
        ti, tp = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            obst = inflate(occ, radius)
            t1 = time.perf_counter()
            res = plan(obst, start, goal)
            t2 = time.perf_counter()
            ti.append((t1 - t0) * 1e3)
            tp.append((t2 - t1) * 1e3)
        out["cases"][name] = {
            "start": list(start), "goal": list(goal), "target": list(res.target),
            "reached_goal": res.reached_goal, "path_cells": int(len(res.path)),
            "length_m": round(res.length_m(RESOLUTION_M), 3), "expanded": res.expanded,
            "inflate_ms": round(statistics.median(ti), 3),
            "plan_ms": round(statistics.median(tp), 3),
            "plan_ms_min": round(min(tp), 3),
            "total_ms": round(statistics.median([a + b for a, b in zip(ti, tp)]), 3),
        }
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench_plan(), indent=2))
