"""Greedy shortest-path follower (Habitat-lab style) on a geodesic DistanceField.

Actions are Habitat's ids: 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT (yaw += turn), 3 TURN_RIGHT
(yaw -= turn). The oracle is a pure function of the state (x, z, yaw):

1. STOP if the geodesic distance to the goal set is below ``goal_radius`` (or the goal is
   unreachable: infinite distance).
2. Near the goal (at most ``near_forward_steps`` forward steps away by the distance bound) an A*
   search over exact action sequences (simulated with ``move_forward``) finds the shortest action
   sequence ending within ``goal_radius``; its first action is returned. This is what lets a
   0.25 m / 30 deg agent land within 0.1 m of a single goal point, and the shortest-plan property
   makes successive calls consistent (no oscillation).
3. Otherwise every heading reachable by n = 0..ceil(180 / turn) left or right turns is scored by
   the geodesic progress of one forward step from it (with collision), minus ``turn_penalty`` per
   turn and ``collision_penalty`` if the step collides; the first action of the best is returned.
   Scores are consistent under turning (a turn toward the chosen heading keeps it the best).
4. If no heading makes progress, the best two-step sequence (turns, forward, turns, forward) is
   used; failing that, the best single step regardless of progress.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from beyond.heap import heap_pop, heap_push
from beyond.sim.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from beyond.sim.navigation import DistanceField, NavGrid, _field_at, _move_forward
from beyond.sim.scene import CompiledScene, Scene

MIN_PROGRESS = 1e-3  # metres: a forward step "makes progress" if it reduces the distance by more

__all__ = ["GreedyOracle", "OracleEpisode", "oracle_action_for", "apply_action"]


# ------------------------------------------------------------------------------------------
# numba kernels
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _first_action(n_turns_signed):
    if n_turns_signed > 0:
        return TURN_LEFT
    if n_turns_signed < 0:
        return TURN_RIGHT
    return MOVE_FORWARD


@njit(cache=True)
def _hash_slot(tx, tz, tk, used, qx, qz, k):
    """Open-addressing lookup: slot holding (qx, qz, k), or the empty slot where it belongs."""
    mask = used.shape[0] - 1
    h = (qx * 73856093) ^ (qz * 19349663) ^ (k * 83492791)
    s = h & mask
    while used[s] and not (tx[s] == qx and tz[s] == qz and tk[s] == k):
        s = (s + 1) & mask
    return s


@njit(cache=True)
def _astar_first_action(rects, radius, fld, nav, ox, oz, res, sptr, sxy, x, z, yaw, d0, goal_radius, step, turn,
                        n_head, max_cost, budget):
    """Shortest action sequence (unit cost per action) from (x, z, yaw) to a state with distance
    < goal_radius, by A* with the admissible bound ceil((d - goal_radius) / step) forward steps.
    Returns its first action, or -1 if none has cost <= max_cost within ``budget`` expansions."""
    h0 = int(np.ceil((d0 - goal_radius) / step - 1e-9))
    if h0 > max_cost:
        return -1
    cap = 3 * budget + 8
    px = np.empty(cap)
    pz = np.empty(cap)
    pd = np.empty(cap)
    pk = np.empty(cap, dtype=np.int64)
    pg = np.empty(cap, dtype=np.int64)
    pf = np.empty(cap, dtype=np.int64)
    size = 1
    while size < 4 * cap:
        size *= 2
    tx = np.empty(size, dtype=np.int64)
    tz = np.empty(size, dtype=np.int64)
    tk = np.empty(size, dtype=np.int64)
    tg = np.empty(size, dtype=np.int64)
    used = np.zeros(size, dtype=np.bool_)
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    px[0] = x
    pz[0] = z
    pd[0] = d0
    pk[0] = 0
    pg[0] = 0
    pf[0] = -1
    nn = 1
    s = _hash_slot(tx, tz, tk, used, int(np.round(x * 1e4)), int(np.round(z * 1e4)), 0)
    used[s] = True
    tx[s] = int(np.round(x * 1e4))
    tz[s] = int(np.round(z * 1e4))
    tk[s] = 0
    tg[s] = 0
    nh = 0
    heap_push(hk, hv, nh, float(h0), 0)
    nh += 1
    expanded = 0
    while nh > 0:
        key, u = heap_pop(hk, hv, nh)
        nh -= 1
        if pd[u] < goal_radius:
            return pf[u]
        if expanded >= budget:
            return -1
        expanded += 1
        for a in range(3):
            if a == 0:
                cx = px[u]
                cz = pz[u]
                cd = pd[u]
                ck = pk[u] + 1
            elif a == 1:
                cx = px[u]
                cz = pz[u]
                cd = pd[u]
                ck = pk[u] - 1
            else:
                cx, cz, col = _move_forward(rects, px[u], pz[u], yaw + pk[u] * turn, step, radius)
                if abs(cx - px[u]) + abs(cz - pz[u]) < 1e-6:
                    continue
                cd = _field_at(fld, nav, ox, oz, res, sptr, sxy, cx, cz)
                if not cd < np.inf:
                    continue
                ck = pk[u]
            g = pg[u] + 1
            h = 0
            if cd >= goal_radius:
                h = int(np.ceil((cd - goal_radius) / step - 1e-9))
            if g + h > max_cost:
                continue
            kk = ck
            if n_head > 0:
                kk = ck % n_head
            qx = int(np.round(cx * 1e4))
            qz = int(np.round(cz * 1e4))
            s = _hash_slot(tx, tz, tk, used, qx, qz, kk)
            if used[s] and tg[s] <= g:
                continue
            if nn >= cap:
                return -1
            used[s] = True
            tx[s] = qx
            tz[s] = qz
            tk[s] = kk
            tg[s] = g
            px[nn] = cx
            pz[nn] = cz
            pd[nn] = cd
            pk[nn] = ck
            pg[nn] = g
            if u == 0:
                pf[nn] = TURN_LEFT if a == 0 else (TURN_RIGHT if a == 1 else MOVE_FORWARD)
            else:
                pf[nn] = pf[u]
            # f = g + h, ties broken toward deeper nodes
            heap_push(hk, hv, nh, (g + h) - 1e-3 * g, nn)
            nh += 1
            nn += 1
    return -1


@njit(cache=True)
def _oracle_act(rects, radius, fld, nav, ox, oz, res, sptr, sxy, x, z, yaw, goal_radius, step, turn, n_max, n_head,
                turn_penalty, collision_penalty, per_action, max_cost, budget):
    d0 = _field_at(fld, nav, ox, oz, res, sptr, sxy, x, z)
    if not d0 < np.inf:
        return STOP
    if d0 < goal_radius:
        return STOP
    a = _astar_first_action(rects, radius, fld, nav, ox, oz, res, sptr, sxy, x, z, yaw, d0, goal_radius, step, turn,
                            n_head, max_cost, budget)
    if a >= 0:
        return a
    # Candidate headings: signed turn counts 0, +1, -1, ..., +n_max, -n_max (left first on ties).
    nc = 2 * n_max + 1
    ks = np.empty(nc, dtype=np.int64)
    cx = np.empty(nc)
    cz = np.empty(nc)
    cd = np.empty(nc)
    ccol = np.zeros(nc, dtype=np.bool_)
    ks[0] = 0
    for n in range(1, n_max + 1):
        ks[2 * n - 1] = n
        ks[2 * n] = -n
    for c in range(nc):
        nx_, nz_, col = _move_forward(rects, x, z, yaw + ks[c] * turn, step, radius)
        cx[c] = nx_
        cz[c] = nz_
        ccol[c] = col
        cd[c] = _field_at(fld, nav, ox, oz, res, sptr, sxy, nx_, nz_)
    best = -1
    best_score = -np.inf
    for c in range(nc):
        prog = d0 - cd[c]
        if not prog > MIN_PROGRESS:
            continue
        n = abs(ks[c])
        sc = prog / (n + 1) if per_action else prog
        sc -= turn_penalty * n + (collision_penalty if ccol[c] else 0.0)
        if sc > best_score + 1e-12:
            best_score = sc
            best = c
    if best >= 0:
        return _first_action(ks[best])
    # Two-step lookahead: turns, forward, turns, forward.
    best_score = -np.inf
    best_k = 0
    found = False
    for c in range(nc):
        if abs(cx[c] - x) + abs(cz[c] - z) < 1e-6:
            continue
        h1 = yaw + ks[c] * turn
        for c2 in range(nc):
            x2, z2, col2 = _move_forward(rects, cx[c], cz[c], h1 + ks[c2] * turn, step, radius)
            d2 = _field_at(fld, nav, ox, oz, res, sptr, sxy, x2, z2)
            prog = d0 - d2
            if not prog > MIN_PROGRESS:
                continue
            n = abs(ks[c]) + abs(ks[c2])
            sc = prog / (n + 2) if per_action else prog
            sc -= turn_penalty * n + collision_penalty * ((1.0 if ccol[c] else 0.0) + (1.0 if col2 else 0.0))
            if sc > best_score + 1e-12:
                best_score = sc
                best_k = ks[c]
                found = True
    if found:
        return _first_action(best_k)
    # Last resort: the single step with the best (non-positive) progress that moves at all.
    best_score = -np.inf
    best_k = 1
    for c in range(nc):
        if abs(cx[c] - x) + abs(cz[c] - z) < 1e-6:
            continue
        sc = d0 - cd[c] - turn_penalty * abs(ks[c])
        if sc > best_score:
            best_score = sc
            best_k = ks[c]
    return _first_action(best_k)


# ------------------------------------------------------------------------------------------
# Python API
# ------------------------------------------------------------------------------------------
def apply_action(navgrid: NavGrid, x: float, z: float, yaw: float, action: int, step: float = 0.25,
                 turn_deg: float = 30.0) -> tuple[float, float, float, bool]:
    """Simulates one Habitat action: returns (x, z, yaw, collided). STOP leaves the state unchanged."""
    if action == MOVE_FORWARD:
        nx, nz, col = _move_forward(navgrid.rects, float(x), float(z), float(yaw), float(step), navgrid.radius)
        return nx, nz, yaw, bool(col)
    if action == TURN_LEFT:
        return x, z, yaw + math.radians(turn_deg), False
    if action == TURN_RIGHT:
        return x, z, yaw - math.radians(turn_deg), False
    if action == STOP:
        return x, z, yaw, False
    raise ValueError(f"unknown action {action!r}; expected 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT")


def oracle_action_for(navgrid: NavGrid, field: DistanceField, x: float, z: float, yaw: float,
                      goal_radius: float = 0.1, step: float = 0.25, turn_deg: float = 30.0,
                      turn_penalty: float = 0.002, collision_penalty: float = 0.05, per_action: bool = False,
                      near_forward_steps: int = 4, near_max_actions: int = 14, near_budget: int = 3000) -> int:
    """The oracle's action (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT) at state (x, z, yaw); see module doc.
    ``per_action`` divides each candidate's progress by its action count (turns + 1), which favours
    walking at large heading errors over turning and lowers SPL; the default scores raw progress."""
    if not (math.isfinite(x) and math.isfinite(z) and math.isfinite(yaw)):
        raise ValueError(f"oracle state must be finite, got x={x}, z={z}, yaw={yaw}")
    if field.navgrid is not navgrid:
        raise ValueError("field was not computed on this navgrid")
    turn = math.radians(turn_deg)
    if not 0 < turn <= math.pi:
        raise ValueError(f"turn_deg must be in (0, 180], got {turn_deg}")
    n_max = int(math.ceil(math.pi / turn - 1e-9))
    n_head = int(round(2 * math.pi / turn))
    if abs(n_head * turn - 2 * math.pi) > 1e-9:
        n_head = 0  # headings do not wrap: A* keys on the raw turn count
    g = navgrid
    # A* runs only when at most near_forward_steps forward steps could reach the goal.
    max_cost = near_max_actions
    d_gate = goal_radius + near_forward_steps * step
    d0 = field.distance(x, z)
    if not d0 <= d_gate:
        max_cost = -1
    return int(_oracle_act(g.rects, g.radius, field.field, g.navigable, g.origin[0], g.origin[1], g.resolution,
                           field._sptr, field._sxy,
                           float(x), float(z), float(yaw), float(goal_radius), float(step), turn, n_max, n_head,
                           float(turn_penalty), float(collision_penalty), bool(per_action), int(max_cost),
                           int(near_budget)))


@dataclass
class OracleEpisode:
    """Result of ``GreedyOracle.rollout``: actions taken, positions (x, z, yaw) after each action
    (first row: the start), whether it called STOP within goal_radius, path length and SPL."""

    actions: list[int]
    states: np.ndarray
    success: bool
    path_length: float
    start_distance: float
    collisions: int = 0
    spl: float = field(init=False)

    def __post_init__(self):
        d0 = self.start_distance
        self.spl = float(d0 / max(d0, self.path_length)) if self.success and d0 > 0 else (1.0 if self.success else 0.0)


class GreedyOracle:
    """Greedy shortest-path follower toward the sources of ``field`` (see module docstring)."""

    def __init__(self, scene: CompiledScene | Scene, navgrid: NavGrid, field: DistanceField, goal_radius: float = 0.1,
                 step: float = 0.25, turn_deg: float = 30, turn_penalty: float = 0.002,
                 collision_penalty: float = 0.05, per_action: bool = False):
        self.scene = scene.compile() if isinstance(scene, Scene) else scene
        if field.navgrid is not navgrid:
            raise ValueError("field was not computed on this navgrid")
        if not goal_radius > 0:
            raise ValueError(f"goal_radius must be > 0, got {goal_radius}")
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        self.navgrid, self.field = navgrid, field
        self.goal_radius, self.step, self.turn_deg = float(goal_radius), float(step), float(turn_deg)
        self.turn_penalty, self.collision_penalty, self.per_action = turn_penalty, collision_penalty, per_action

    def act(self, x: float, z: float, yaw: float) -> int:
        """Habitat action id for the state (x, z, yaw)."""
        return oracle_action_for(self.navgrid, self.field, x, z, yaw, self.goal_radius, self.step, self.turn_deg,
                                 self.turn_penalty, self.collision_penalty, self.per_action)

    def distance(self, x: float, z: float) -> float:
        return self.field.distance(x, z)

    def rollout(self, x: float, z: float, yaw: float, max_steps: int = 500) -> OracleEpisode:
        """Follows the oracle from (x, z, yaw) until STOP or ``max_steps`` actions."""
        d0 = self.field.distance(x, z)
        states = [(x, z, yaw)]
        actions: list[int] = []
        length, collisions, success = 0.0, 0, False
        for _ in range(max_steps):
            a = self.act(x, z, yaw)
            actions.append(a)
            if a == STOP:
                success = self.field.distance(x, z) < self.goal_radius
                break
            nx, nz, yaw, col = apply_action(self.navgrid, x, z, yaw, a, self.step, self.turn_deg)
            length += math.hypot(nx - x, nz - z)
            collisions += int(col)
            x, z = nx, nz
            states.append((x, z, yaw))
        return OracleEpisode(actions, np.array(states), success, length, d0, collisions)
