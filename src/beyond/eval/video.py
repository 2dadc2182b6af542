"""Episode videos and frames that say what they show.

Every frame has a header strip (``find: <category>``, the step, the geodesic distance to the goal,
the episode), a title over every panel, and two rows::

    | header: find: chair    step 12 / 500    distance to goal 3.41 m          episode 2/3 (id 17) |
    | RGB                    | depth                  | goal categories (ground truth)              |
    | categories (legend)    | agent's map  /  floor plan (ground truth)      | key, results so far|

The camera panels are ``height`` tall (4:3, letterboxed); the map panel is ``2 * height`` square,
between a legend of the 21 category colours (the target highlighted, categories not on the map
greyed) and a key of the map's marks. The agent is a black arrow with a white outline along its
heading: no category colour is near black (``category_colours`` are bright and saturated).

The map panel is the agent's own map when ``agent.debug_state()`` gives one (keys ``"map"``: a
(25, S, S) array in the agent's map frame, channels as in SPEC.md section 5, start heading up;
``"agent_cell"`` (r, c); ``"global_goal"`` and ``"local_goal"`` (r, c) or None; ``"path"`` (N, 2)
cells or None; ``"explored"`` (S, S); ``"heading"`` (rad, the compass by default); for the BEyond
agents ``"goal_history"`` [(r, c, age in steps)], drawn fading with age, and ``"gaussian"``
{"mean": (r, c), "contour": [(r, c)]}, the policy's last Gaussian), else the
ground-truth floor plan (``TopDownCanvas``) with the goal's view points. Every key is optional and
malformed values are skipped, so a half-built debug state never stops a run.

A video keeps one frame size throughout, title and end cards included: ``EpisodeVideo`` writes a
title card (``title_card()``, or ``start_episode(...)`` for the next episode of a multi-episode
video) and, with ``end_episode(info)``, the last frame held for ``hold_s`` seconds with the
episode's success / SPL and the running means over the episodes of the video so far.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from beyond.mapping import semantic_map as channels
from beyond.sim.categories import CATEGORY_NAMES, NUM_CATEGORIES
from beyond.sim.topdown import category_colours
from beyond.sim.visualize import (AGENT_COLOUR, AGENT_OUTLINE, TRAIL_COLOUR, VIEW_POINT_COLOUR, TopDownCanvas,
                                  depth_image, instance_image)

PANEL = 240  # camera panel height in pixels (default); the map panel is 2 * PANEL square

# The map's channels, as the mapping module defines them.
MAP_CHANNELS, OBSTACLE_CH, OCCUPIED_CH = channels.NUM_CHANNELS, channels.OBSTACLE, channels.OCCUPIED
TRAJECTORY_CH, AGENT_CH = channels.TRAJECTORY, channels.AGENT

# The agent's map.
FREE = (250, 250, 250)
UNKNOWN = (205, 205, 205)
OBSTACLE = (95, 95, 95)
TRAJECTORY = (40, 90, 230)
AGENT = AGENT_COLOUR
GLOBAL_GOAL = (20, 170, 40)
LOCAL_GOAL = (250, 150, 0)
PATH = (0, 190, 200)
TARGET = (255, 0, 255)
# The BEyond policy's decisions: every decision's goal, fading with age, and the last decision's
# Gaussian (its mean and 1-sigma ellipse, through the sigmoid and the decoding).
POLICY_GOAL = (0, 110, 30)
GAUSSIAN = (170, 0, 70)
HISTORY_HALF_LIFE = 20.0  # steps: a goal decided this long ago is drawn at half strength
# The ground-truth floor plan (``topdown_image``).
GT_FLOOR = (235, 235, 235)
GT_OBSTACLE = (90, 90, 90)

# Frame chrome.
BACKGROUND = (28, 29, 33)
BAR = (46, 48, 56)
TEXT = (238, 238, 238)
DIM = (120, 122, 130)
GOOD = (90, 220, 110)
BAD = (255, 120, 90)
HIGHLIGHT = (70, 60, 90)


def labels_image(obs: dict) -> np.ndarray:
    """Ground-truth labels as colours: goal categories (``semantic_category``) in the legend's
    category colours, black for none; else instance ids (``semantic``) in hashed colours; black if
    neither sensor is on."""
    h, w = obs["rgb"].shape[:2]
    if "semantic_category" in obs:
        return _category_image(np.asarray(obs["semantic_category"]).reshape(h, w))
    if "semantic" in obs:
        return instance_image(obs["semantic"])
    return np.zeros((h, w, 3), dtype=np.uint8)


def _predicted_labels(debug_state, shape) -> np.ndarray | None:
    """The agent's own labels (``debug_state["labels"]``, task ids, -1 none) in the category
    colours, when they come from a learned perception; else None (the ground-truth panel stays)."""
    if not isinstance(debug_state, Mapping) or debug_state.get("labels_source") != "learned":
        return None
    try:
        lab = np.asarray(debug_state["labels"]).reshape(shape)
    except (KeyError, TypeError, ValueError):
        return None
    return _category_image(lab)


def _category_image(lab: np.ndarray) -> np.ndarray:
    """(H, W) task ids in the legend's category colours, black for none (-1)."""
    img = np.zeros((*lab.shape, 3), dtype=np.uint8)
    ok = (lab >= 0) & (lab < NUM_CATEGORIES)
    img[ok] = category_colours()[lab[ok]]
    return img


def letterbox(img: np.ndarray, size: int = PANEL, fill=(0, 0, 0), width: int | None = None) -> np.ndarray:
    """``img`` scaled (nearest neighbour) to fit a ``size`` x ``size`` box (``size`` x ``width``
    with ``width``), centred on ``fill``."""
    return _fit(img, size, size if width is None else width, fill)[0]


def _fit(img: np.ndarray, box_h: int, box_w: int, fill):
    """(picture, (scale, row0, col0)): ``img`` letterboxed into a box_h x box_w box; a source
    pixel (r, c) lands at (row0 + r * scale, col0 + c * scale)."""
    h, w = img.shape[:2]
    scale = min(box_h / h, box_w / w)
    nh, nw = max(1, min(box_h, int(round(h * scale)))), max(1, min(box_w, int(round(w * scale))))
    rows = np.minimum((np.arange(nh) / scale).astype(int), h - 1)
    cols = np.minimum((np.arange(nw) / scale).astype(int), w - 1)
    out = np.empty((box_h, box_w, 3), dtype=np.uint8)
    out[:] = fill
    r0, c0 = (box_h - nh) // 2, (box_w - nw) // 2
    out[r0:r0 + nh, c0:c0 + nw] = img[rows][:, cols]
    return out, (scale, r0, c0)


def _cell(v, shape):
    try:
        r, c = int(round(float(v[0]))), int(round(float(v[1])))
    except (TypeError, ValueError, IndexError, KeyError):
        return None
    if 0 <= r < shape[0] and 0 <= c < shape[1]:
        return r, c
    return None


def _square(img, rc, radius, colour):
    r, c = rc
    img[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1] = colour


def agent_map_image(state: dict, target: int | None = None, crop: bool = True,
                    min_crop: int = 80, margin: int = 20) -> np.ndarray | None:
    """The agent's map (``state["map"]``, 25 x S x S) as an RGB picture, or None if there is no
    usable map. Obstacles grey, categories in their colours, the target category magenta and
    thickened, the trajectory (channel 23) blue, the path cyan, the local goal orange, the global
    goal green, the agent black in a white outline; with an ``"explored"`` (S, S) mask, unexplored
    cells light grey. ``crop``: only the square around what is drawn (at least ``min_crop`` cells,
    ``margin`` cells around it), so a large, mostly empty map stays readable."""
    drawn = _agent_map(state, target, crop, min_crop, margin, draw_agent=True)
    return None if drawn is None else drawn["image"]


def _agent_map(state, target, crop, min_crop, margin, draw_agent):
    """``agent_map_image`` with what the frame needs besides: the crop window, the agent's cell
    (in the cropped picture), the categories on the map and whether ``explored`` was given."""
    m = state.get("map") if isinstance(state, dict) else None
    if m is None:
        return None
    try:
        m = np.asarray(m)
    except Exception:  # noqa: BLE001 - anything odd: no map panel
        return None
    if m.ndim != 3 or m.shape[0] < NUM_CATEGORIES + 1 or m.shape[1] < 2 or m.shape[2] < 2:
        return None
    shape = m.shape[1:]

    # What there is to draw, and the window that holds it.
    explored = state.get("explored")
    if explored is not None:
        try:
            explored = np.asarray(explored).reshape(shape) > 0
        except (TypeError, ValueError):
            explored = None
    path_cells = []
    if state.get("path") is not None:
        try:
            p = np.asarray(state["path"], dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            p = np.zeros((0, 2))
        path_cells = [c for c in (_cell(rc, shape) for rc in p) if c is not None]
    goals = [(_cell(state[k], shape) if state.get(k) is not None else None, colour)
             for k, colour in (("local_goal", LOCAL_GOAL), ("global_goal", GLOBAL_GOAL))]
    history = _goal_history(state.get("goal_history"), shape)
    mean, contour = _gaussian(state.get("gaussian"), shape)
    agent = _cell(state["agent_cell"], shape) if state.get("agent_cell") is not None else None
    if agent is None and m.shape[0] > AGENT_CH and (m[AGENT_CH] > 0).any():
        agent = tuple(int(v) for v in np.argwhere(m[AGENT_CH] > 0)[0])
    content = np.any(m[:min(m.shape[0], AGENT_CH + 1)] > 0, axis=0)
    if explored is not None:
        content |= explored
    for c in [*path_cells, *(g for g, _ in goals if g is not None), *([agent] if agent else []),
              *(h[:2] for h in history), *contour, *([mean] if mean else [])]:
        content[c] = True
    window = _window(content, min_crop, margin) if crop and content.any() else (0, 0, *shape)
    dot = max(1, max(window[2], window[3]) // 120)  # markers stay visible at PANEL pixels

    img = np.empty(shape + (3,), dtype=np.uint8)
    img[:] = FREE
    if explored is not None:
        img[~explored] = UNKNOWN
    img[m[OBSTACLE_CH] > 0] = OBSTACLE
    colours = category_colours()
    present = []
    for k in range(NUM_CATEGORIES):
        mask = m[k + 1] > 0
        if mask.any():
            img[mask] = colours[k]
            present.append(k)
    if m.shape[0] > TRAJECTORY_CH:
        img[m[TRAJECTORY_CH] > 0] = TRAJECTORY
    if target is not None and 0 <= int(target) < NUM_CATEGORIES:
        tmask = m[int(target) + 1] > 0
        if tmask.any():
            grown = tmask.copy()
            for dr in range(-dot, dot + 1):
                for dc in range(-dot, dot + 1):
                    grown |= np.roll(np.roll(tmask, dr, 0), dc, 1)
            img[grown] = TARGET
    for r, c, age in history:  # oldest first: the newest on top
        a = 0.15 + 0.85 * 0.5 ** (age / HISTORY_HALF_LIFE)
        r0, r1, c0, c1 = max(r - dot, 0), r + dot + 1, max(c - dot, 0), c + dot + 1
        img[r0:r1, c0:c1] = ((1 - a) * img[r0:r1, c0:c1] + a * np.array(POLICY_GOAL)).astype(np.uint8)
    for c in path_cells:
        _square(img, c, dot // 2, PATH)
    if contour:
        for a, b in zip(contour, contour[1:] + contour[:1]):
            n = max(abs(a[0] - b[0]), abs(a[1] - b[1])) + 1
            for t in np.linspace(0.0, 1.0, n):
                _square(img, (int(round(a[0] + t * (b[0] - a[0]))), int(round(a[1] + t * (b[1] - a[1])))),
                        dot // 2, GAUSSIAN)
    if mean is not None:
        for k in range(-2 * dot, 2 * dot + 1):  # a cross
            for rc in ((mean[0] + k, mean[1]), (mean[0], mean[1] + k)):
                if 0 <= rc[0] < shape[0] and 0 <= rc[1] < shape[1]:
                    _square(img, rc, dot // 2, GAUSSIAN)
    for g, colour in goals:
        if g is not None:
            _square(img, g, 2 * dot, colour)
    if agent is not None and draw_agent:
        _square(img, agent, 2 * dot + 1, AGENT_OUTLINE)
        _square(img, agent, 2 * dot, AGENT)
    top, left, h, w = window
    return {"image": img[top:top + h, left:left + w], "present": present, "explored": explored is not None,
            "agent": None if agent is None else (agent[0] - top, agent[1] - left),
            "policy": bool(history) or mean is not None}


def _goal_history(value, shape) -> list[tuple[int, int, float]]:
    """Valid (row, col, age) entries of a ``goal_history`` inside the map (others skipped)."""
    out = []
    try:
        items = list(value) if value is not None else []
    except TypeError:
        return out
    for item in items:
        try:
            rc, age = _cell(item, shape), max(0.0, float(item[2]))
        except (TypeError, ValueError, IndexError):
            continue
        if rc is not None and np.isfinite(age):
            out.append((*rc, age))
    return out


def _gaussian(value, shape) -> tuple[tuple[int, int] | None, list[tuple[int, int]]]:
    """(mean cell or None, contour cells inside the map) of a ``gaussian`` entry."""
    if not isinstance(value, Mapping):
        return None, []
    mean = _cell(value["mean"], shape) if value.get("mean") is not None else None
    try:
        contour = [c for c in (_cell(p, shape) for p in value.get("contour") or []) if c is not None]
    except TypeError:
        contour = []
    return mean, contour


def _window(content: np.ndarray, min_size: int, margin: int) -> tuple[int, int, int, int]:
    """(top, left, side, side): the square around the True cells of ``content``, inside the map."""
    rows, cols = np.nonzero(content)
    r0, r1, c0, c1 = rows.min() - margin, rows.max() + margin + 1, cols.min() - margin, cols.max() + margin + 1
    h, w = content.shape
    side = int(min(max(r1 - r0, c1 - c0, min_size), h, w))
    rc, cc = (r0 + r1) // 2, (c0 + c1) // 2
    top = int(np.clip(rc - side // 2, 0, h - side))
    left = int(np.clip(cc - side // 2, 0, w - side))
    return top, left, side, side


# ---- text and marks (Pillow) ---------------------------------------------------------------------
@lru_cache(maxsize=32)
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=max(6, int(size)))


def _clip_text(draw, text: str, font, max_w: float) -> str:
    """``text``, cut with an ellipsis to fit ``max_w`` pixels."""
    if max_w <= 0:
        return ""
    if draw.textlength(text, font=font) <= max_w:
        return text
    while text and draw.textlength(text + "...", font=font) > max_w:
        text = text[:-1]
    return text + "..." if text else ""


def _arrow(draw, x: float, y: float, heading: float, length: float) -> None:
    """The agent: a black arrow with a white outline at (x, y) pixels, pointing along ``heading``
    (the compass: 0 = up the picture, positive = turned left)."""
    dy, dx = -np.cos(heading), -np.sin(heading)  # unit vector along the heading, in (row, col)
    py, px = -dx, dy  # perpendicular
    tip = (x + dx * length, y + dy * length)
    back = 0.6 * length
    left = (x - dx * back + px * back, y - dy * back + py * back)
    right = (x - dx * back - px * back, y - dy * back - py * back)
    notch = (x - dx * 0.25 * length, y - dy * 0.25 * length)
    draw.polygon([tip, left, notch, right], fill=AGENT, outline=AGENT_OUTLINE, width=max(2, int(length // 5)))


def _swatch(draw, x, y, size, colour, outline=(0, 0, 0)):
    draw.rectangle([x, y, x + size, y + size], fill=tuple(int(v) for v in colour), outline=outline)


def _target_of(task) -> int:
    return int(task.target)


def _number(v, fmt="{:.2f}") -> str:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return "?"
    return fmt.format(v) if np.isfinite(v) else "inf"


class _Layout:
    """Pixel boxes of the frame for camera panels ``h`` pixels tall."""

    def __init__(self, h: int):
        h = max(48, int(h) // 2 * 2)
        s = h / PANEL
        self.s = s
        self.cam_h = h
        self.cam_w = int(round(h * 4 / 3)) // 2 * 2
        self.header = max(20, int(round(40 * s)) // 2 * 2)
        self.title = max(12, int(round(22 * s)) // 2 * 2)
        self.map = 2 * h
        self.width = 3 * self.cam_w
        self.side_l = (self.width - self.map) // 2
        self.side_r = self.width - self.map - self.side_l
        self.cam_top = self.header + self.title  # first row of the camera panels
        self.row2 = self.cam_top + self.cam_h  # top of the second row's title bars
        self.map_top = self.row2 + self.title
        self.height = self.map_top + self.map
        self.f_header = int(round(20 * s))
        self.f_title = int(round(14 * s))
        self.f_small = int(round(13 * s))
        self.f_big = int(round(34 * s))
        self.f_card = int(round(22 * s))
        self.pad = max(3, int(round(8 * s)))


def frame_size(height: int = PANEL) -> tuple[int, int]:
    """(rows, columns) of every frame (cards included) for camera panels ``height`` pixels tall:
    (804, 960) at the default 240."""
    L = _Layout(height)
    return L.height, L.width


class EpisodeFrames:
    """Builds the frames of one episode: call ``frame(obs, debug_state, info)`` after reset and
    after every step. ``env`` gives the ground-truth floor plan for the fallback map panel and,
    when no ``info`` is given, the header's numbers (``env.task``). ``height``: the camera panels'
    height in pixels (the whole layout scales with it). ``episode_number`` / ``num_episodes``
    (1-based, optional): shown in the header and on the title card."""

    def __init__(self, env, height: int = PANEL, episode_number: int | None = None,
                 num_episodes: int | None = None):
        from beyond.sim.goals import view_point_array

        task = env.task
        self.task = task
        self.layout = _Layout(height)
        self.height = self.layout.height
        self.width = self.layout.width
        self.canvas = TopDownCanvas(task.assets.scene, view_points=view_point_array(task.goals))
        self.target = _target_of(task)
        self.episode_number = episode_number
        self.num_episodes = num_episodes
        colours = category_colours()
        base = self.canvas.base
        self._scene_categories = [k for k in range(NUM_CATEGORIES) if np.all(base == colours[k], axis=2).any()]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, 3) of every frame of this builder."""
        return self.height, self.width, 3

    # ---- the numbers --------------------------------------------------------------------------
    def status(self, info: Mapping | None = None) -> dict:
        """What the header shows: from ``info`` where it has it, else from the task."""
        info = info if isinstance(info, Mapping) else {}
        t = self.task
        ep = t.episode

        def get(key, fallback):
            if key in info:
                return info[key]
            try:
                return fallback()
            except Exception:  # noqa: BLE001 - a header must never stop a run
                return None

        return {
            "object_category": get("object_category", lambda: ep.object_category),
            "num_steps": get("num_steps", lambda: t.num_steps),
            "max_steps": get("max_steps", lambda: t.config.task.max_steps),
            "distance_to_goal": get("distance_to_goal", t.distance_to_goal),
            "episode_id": get("episode_id", lambda: ep.episode_id),
            "scene_id": get("scene_id", lambda: ep.scene_id),
            "start_distance": get("start_distance", lambda: t.start_distance),
        }

    # ---- panels -------------------------------------------------------------------------------
    def map_panel(self, debug_state: dict | None, heading: float | None = None) -> np.ndarray:
        """The map panel alone (``2 * height`` square), the agent drawn on it."""
        return self._map(debug_state, heading)[0]

    def _map(self, debug_state, heading):
        """(panel, agent (x, y, heading) in panel pixels or None, source info) for the map panel."""
        s = self.task.agent_state
        size = self.layout.map
        canvas = self.canvas.draw(s.position[0], s.position[2], s.yaw, agent=False)  # always: keeps the trail
        drawn = None
        if debug_state:
            try:
                drawn = _agent_map(debug_state, self.target, True, 80, 20, draw_agent=False)
            except Exception:  # noqa: BLE001 - a broken debug state falls back to the floor plan
                drawn = None
        if drawn is not None:
            panel, (scale, r0, c0) = _fit(drawn["image"], size, size, BACKGROUND)
            h = debug_state.get("heading", heading)
            try:
                h = float(np.asarray(h).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                h = None
            agent = None
            if drawn["agent"] is not None:
                r, c = drawn["agent"]
                agent = (c0 + (c + 0.5) * scale, r0 + (r + 0.5) * scale, h)
            src = {"kind": "agent", "present": drawn["present"], "explored": drawn["explored"],
                   "policy": drawn["policy"]}
        else:
            panel, (scale, r0, c0) = _fit(canvas, size, size, BACKGROUND)
            r, c = self.canvas.cell_of(s.position[0], s.position[2])
            agent = (c0 + c * scale, r0 + r * scale, s.yaw)  # world yaw: 0 = -z = up the floor plan
            trail = [(c0 + (tc + 0.5) * scale, r0 + (tr + 0.5) * scale) for tr, tc in self.canvas.trail]
            src = {"kind": "floor plan", "present": self._scene_categories, "explored": False, "trail": trail}
        return panel, agent, src

    # ---- frames -------------------------------------------------------------------------------
    def frame(self, obs: dict, debug_state: dict | None = None, info: Mapping | None = None,
              running: Mapping | None = None) -> np.ndarray:
        """One frame: header, camera panels, map with legend and key. ``info``: the env's info
        dict (else the task is read); ``running``: ``{"episodes", "success", "spl"}`` shown in the
        key column (results so far)."""
        return self._compose(obs, debug_state, info, running, end=None)

    def end_frame(self, obs: dict, debug_state: dict | None = None, info: Mapping | None = None,
                  running: Mapping | None = None) -> np.ndarray:
        """The episode's last frame with its result (``info``'s success / SPL, else the task's)
        over the camera row, and the running means ``running`` when given."""
        result = dict(info) if isinstance(info, Mapping) else {}
        if "success" not in result or "spl" not in result:
            try:
                result = {**self.task.get_metrics(), **result}
            except Exception:  # noqa: BLE001
                pass
        return self._compose(obs, debug_state, info, running, end=result)

    def _compose(self, obs, debug_state, info, running, end):
        from PIL import Image, ImageDraw

        L = self.layout
        out = np.empty((L.height, L.width, 3), dtype=np.uint8)
        out[:] = BACKGROUND
        cams = [("RGB", obs["rgb"]), ("depth (near = bright)", depth_image(obs["depth"])),
                ("goal categories (ground truth)", labels_image(obs))]
        predicted = _predicted_labels(debug_state, obs["rgb"].shape[:2])
        if predicted is not None:  # what a learned perception made of the frame, not the truth
            cams[2] = ("goal categories (agent's segmentation)", predicted)
        for i, (_, img) in enumerate(cams):
            x = i * L.cam_w
            out[L.cam_top:L.cam_top + L.cam_h, x:x + L.cam_w] = _fit(np.asarray(img), L.cam_h, L.cam_w, (0, 0, 0))[0]
        compass = obs.get("compass") if isinstance(obs, Mapping) else None
        try:
            compass = None if compass is None else float(np.asarray(compass).reshape(-1)[0])
        except (TypeError, ValueError, IndexError):
            compass = None
        panel, agent, src = self._map(debug_state, compass)
        out[L.map_top:L.map_top + L.map, L.side_l:L.side_l + L.map] = panel

        im = Image.fromarray(out)
        d = ImageDraw.Draw(im)
        st = self.status(info)
        self._header(d, st, ended=end is not None)
        # title bars
        titles = [(i * L.cam_w, L.header, L.cam_w, t) for i, (t, _) in enumerate(cams)]
        map_title = "agent's map" if src["kind"] == "agent" else "floor plan (ground truth)"
        titles += [(0, L.row2, L.side_l, "categories"), (L.side_l, L.row2, L.map, map_title),
                   (L.side_l + L.map, L.row2, L.side_r, "key")]
        for x, y, w, text in titles:
            d.rectangle([x, y, x + w - 1, y + L.title - 1], fill=BAR)
            d.line([x, y, x, y + L.title - 1], fill=BACKGROUND, width=2)
            font = _font(L.f_title)
            d.text((x + L.pad, y + L.title / 2), _clip_text(d, text, font, w - 2 * L.pad), font=font, fill=TEXT,
                   anchor="lm")
        trail = src.get("trail") or []
        if len(trail) > 1:  # the floor plan's trail as a line, not dots
            d.line([(x + L.side_l, y + L.map_top) for x, y in trail], fill=TRAIL_COLOUR, width=max(2, int(3 * L.s)),
                   joint="curve")
        if agent is not None:
            x, y, h = agent
            x, y = x + L.side_l, y + L.map_top
            if h is None:
                r = 6 * L.s
                d.ellipse([x - r, y - r, x + r, y + r], fill=AGENT, outline=AGENT_OUTLINE, width=2)
            else:
                _arrow(d, x, y, h, 24 * L.s)
        self._legend(d, src, st)
        self._key(d, src, st, running)
        if end is not None:
            self._end_box(im, end, running, st)
        return np.asarray(im)

    def _header(self, d, st, ended: bool):
        L = self.layout
        d.rectangle([0, 0, L.width - 1, L.header - 1], fill=(16, 17, 20))
        y = L.header / 2
        x = L.pad * 2
        big, mid = _font(L.f_header + 2), _font(L.f_header)
        cat = str(st["object_category"])
        tid = CATEGORY_NAMES.index(cat) if cat in CATEGORY_NAMES else None
        sw = int(L.f_header * 0.9)
        if tid is not None:
            _swatch(d, x, y - sw / 2, sw, category_colours()[tid], outline=TEXT)
            x += sw + L.pad
        text = f"find: {cat}"
        d.text((x, y), text, font=big, fill=TEXT, anchor="lm")
        x += d.textlength(text, font=big) + 3 * L.pad
        steps = st["num_steps"]
        step = f"step {steps}" if st["max_steps"] is None else f"step {steps} / {st['max_steps']}"
        d.text((x, y), step, font=mid, fill=TEXT, anchor="lm")
        x += max(d.textlength(step, font=mid), d.textlength("step 000 / 000", font=mid)) + 3 * L.pad
        dist = f"distance to goal {_number(st['distance_to_goal'])} m"
        d.text((x, y), dist, font=mid, fill=TEXT, anchor="lm")
        x += d.textlength(dist, font=mid) + 3 * L.pad
        right = f"episode id {st['episode_id']}"
        if self.episode_number is not None:
            right = f"episode {self.episode_number}" + (f"/{self.num_episodes}" if self.num_episodes else "") \
                    + f"  (id {st['episode_id']})"
        if ended:
            right = "episode over  |  " + right
        small = _font(L.f_title)
        right = _clip_text(d, right, small, L.width - x - 2 * L.pad)
        d.text((L.width - 2 * L.pad, y), right, font=small, fill=DIM if not ended else TEXT, anchor="rm")

    def _legend(self, d, src, st):
        L = self.layout
        colours = category_colours()
        font = _font(L.f_small)
        top, x0, w = L.map_top + L.pad // 2, 0, L.side_l
        note_h = int(L.f_small * 1.6)
        row = min(int(22 * L.s), (L.map - note_h - L.pad) / NUM_CATEGORIES)
        sw = int(row * 0.62)
        present = set(src["present"])
        for k, name in enumerate(CATEGORY_NAMES):
            y = top + k * row
            is_target = k == self.target
            if is_target:
                d.rectangle([x0 + 2, y, x0 + w - 3, y + row - 1], fill=HIGHLIGHT)
            colour = TARGET if (is_target and src["kind"] == "agent") else colours[k]
            on = k in present
            if not on:
                colour = tuple(int(0.35 * c + 0.65 * b) for c, b in zip(colour, BACKGROUND))
            _swatch(d, x0 + L.pad, y + (row - sw) / 2, sw, colour, outline=(0, 0, 0) if on else DIM)
            label = name + ("  < target" if is_target else "")
            d.text((x0 + L.pad + sw + L.pad, y + row / 2), _clip_text(d, label, font, w - sw - 3 * L.pad), font=font,
                   fill=TEXT if (on or is_target) else DIM, anchor="lm")
        note = "grey: none on the map" if src["kind"] == "agent" else "grey: not in this scene"
        d.text((x0 + L.pad, L.height - L.pad), _clip_text(d, note, font, w - 2 * L.pad), font=font, fill=DIM,
               anchor="ls")

    def _key(self, d, src, st, running):
        L = self.layout
        font = _font(L.f_small)
        x0, w = L.side_l + L.map, L.side_r
        row = int(22 * L.s)
        sw = int(row * 0.62)
        if src["kind"] == "agent":
            entries = [("agent (arrow: heading)", None), ("trajectory", TRAJECTORY), ("planned path", PATH),
                       ("local goal", LOCAL_GOAL), ("global goal", GLOBAL_GOAL),
                       (f"target: {st['object_category']}", TARGET), ("obstacle", OBSTACLE), ("free", FREE)]
            if src["explored"]:
                entries.append(("unexplored", UNKNOWN))
            if src.get("policy"):
                entries[4:4] = [("policy's goals (fading)", POLICY_GOAL), ("policy's Gaussian (1 sd)", GAUSSIAN)]
        else:
            entries = [("agent (arrow: heading)", None), ("trajectory", TRAIL_COLOUR),
                       ("goal view points", VIEW_POINT_COLOUR), ("obstacle", GT_OBSTACLE), ("floor", GT_FLOOR),
                       ("outside", (0, 0, 0))]
        y = L.map_top + L.pad // 2
        for label, colour in entries:
            cx, cy = x0 + L.pad + sw / 2, y + row / 2
            if colour is None:
                _arrow(d, cx, cy + sw * 0.1, 0.0, sw * 0.75)
            else:
                _swatch(d, x0 + L.pad, y + (row - sw) / 2, sw, colour, outline=DIM)
            d.text((x0 + L.pad + sw + L.pad, cy), _clip_text(d, label, font, w - sw - 3 * L.pad), font=font,
                   fill=TEXT, anchor="lm")
            y += row
        y += row
        st_font = _font(L.f_title)
        lines = [(f"start: {_number(st['start_distance'])} m from the goal", DIM)]
        if running and running.get("episodes"):
            n = int(running["episodes"])
            lines += [(f"so far, {n} episode{'s' if n != 1 else ''}:", TEXT),
                      (f"  success {_number(running.get('success'))}", TEXT),
                      (f"  SPL {_number(running.get('spl'))}", TEXT)]
        for text, colour in lines:
            if y + row > L.height:
                break
            d.text((x0 + L.pad, y + row / 2), _clip_text(d, text, st_font, w - 2 * L.pad), font=st_font, fill=colour,
                   anchor="lm")
            y += row

    def _end_box(self, im, result, running, st):
        from PIL import Image, ImageDraw

        L = self.layout
        box = (int(L.width * 0.12), L.cam_top + int(L.cam_h * 0.08), int(L.width * 0.88),
               L.cam_top + int(L.cam_h * 0.92))
        shade = Image.new("RGBA", im.size, (0, 0, 0, 0))
        ImageDraw.Draw(shade).rectangle(box, fill=(10, 10, 14, 225), outline=(200, 200, 200, 255), width=2)
        im.paste(Image.alpha_composite(im.convert("RGBA"), shade).convert("RGB"))
        d = ImageDraw.Draw(im)
        ok = bool(float(result.get("success", 0) or 0) > 0)
        lines = [("SUCCESS" if ok else "FAILURE", _font(L.f_big), GOOD if ok else BAD),
                 (f"success {_number(result.get('success'), '{:.0f}')}    SPL {_number(result.get('spl'))}    "
                  f"steps {result.get('num_steps', st['num_steps'])}    "
                  f"distance to goal {_number(result.get('distance_to_goal', st['distance_to_goal']))} m",
                  _font(L.f_card), TEXT)]
        if running and running.get("episodes"):
            n = int(running["episodes"])
            lines.append((f"mean over {n} episode{'s' if n != 1 else ''} so far:  success "
                          f"{_number(running.get('success'))}    SPL {_number(running.get('spl'))}",
                          _font(L.f_card), TEXT))
        heights = [f.size * 1.5 for _, f, _ in lines]
        y = (box[1] + box[3]) / 2 - sum(heights) / 2
        for (text, font, colour), h in zip(lines, heights):
            text = _clip_text(d, text, font, box[2] - box[0] - 4 * L.pad)
            d.text(((box[0] + box[2]) / 2, y + h / 2), text, font=font, fill=colour, anchor="mm")
            y += h

    def title_frame(self, info: Mapping | None = None) -> np.ndarray:
        """A title card: ``episode k/N: <episode_id>``, ``find: <category>``, ``scene <scene_id>``."""
        from PIL import Image, ImageDraw

        L = self.layout
        im = Image.new("RGB", (L.width, L.height), BACKGROUND)
        d = ImageDraw.Draw(im)
        st = self.status(info)
        head = f"episode id {st['episode_id']}"
        if self.episode_number is not None:
            head = f"episode {self.episode_number}" + (f" of {self.num_episodes}" if self.num_episodes else "") \
                   + f"  (id {st['episode_id']})"
        cat = str(st["object_category"])
        lines = [(head, _font(L.f_big), TEXT), (f"find: {cat}", _font(int(L.f_big * 1.3)), TEXT),
                 (f"scene {st['scene_id']}", _font(L.f_card), DIM),
                 (f"start: {_number(st['start_distance'])} m from the goal (geodesic)", _font(L.f_card), DIM)]
        heights = [f.size * 1.7 for _, f, _ in lines]
        y = L.height / 2 - sum(heights) / 2
        for i, ((text, font, colour), h) in enumerate(zip(lines, heights)):
            text = _clip_text(d, text, font, L.width - 8 * L.pad)
            d.text((L.width / 2, y + h / 2), text, font=font, fill=colour, anchor="mm")
            if i == 1 and cat in CATEGORY_NAMES:
                sw = int(font.size * 0.8)
                x = L.width / 2 - d.textlength(text, font=font) / 2 - sw - 2 * L.pad
                _swatch(d, x, y + h / 2 - sw / 2, sw, category_colours()[CATEGORY_NAMES.index(cat)], outline=TEXT)
            y += h
        return np.asarray(im)

    def trajectory_image(self) -> np.ndarray:
        """The ground-truth floor plan with the whole trajectory so far."""
        s = self.task.agent_state
        return self.canvas.draw(s.position[0], s.position[2], s.yaw)


def running_means(results: Sequence[Mapping]) -> dict:
    """``{"episodes", "success", "spl"}``: the mean success and SPL of ``results``."""
    n = len(results)
    if not n:
        return {"episodes": 0, "success": float("nan"), "spl": float("nan")}
    return {"episodes": n, "success": float(np.mean([float(r["success"]) for r in results])),
            "spl": float(np.mean([float(r["spl"]) for r in results]))}


def open_writer(path: str | Path, fps: int):
    """An imageio writer for ``path``: MP4 (ffmpeg, ``macro_block_size=1``) or, for ``.gif``, a GIF."""
    import imageio.v2 as imageio

    path = Path(path)
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be a positive integer, got {fps!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)
    return imageio.get_writer(path, fps=fps, macro_block_size=1)


class EpisodeVideo:
    """A video of one episode or, with ``start_episode``, of several in one file (imageio +
    ffmpeg; every frame, cards included, has the same even size).

    ``add(obs, debug_state, info)`` after reset and after every step; ``end_episode(info)`` holds
    the last frame with the result for ``hold_s`` seconds; ``start_episode(env, ...)`` after the
    next reset begins the next episode with a title card; ``title=True`` starts with one too.
    ``results``: the results of the episodes ended so far; ``count``: frames written."""

    def __init__(self, path: str | Path, env, fps: int = 8, *, height: int = PANEL, title: bool = False,
                 episode_number: int | None = None, num_episodes: int | None = None, hold_s: float = 1.0):
        self.path = Path(path)
        self.fps = fps
        self.height = height
        self.hold = max(1, int(round(fps * hold_s)))  # frames per title / end card
        self.count = 0
        self.results: list[dict] = []
        self._writer = None
        self._writer = open_writer(self.path, fps)
        self.frames: EpisodeFrames | None = None
        self.start_episode(env, episode_number, num_episodes, title=title)

    def start_episode(self, env, episode_number: int | None = None, num_episodes: int | None = None,
                      title: bool = True) -> None:
        """Begins the episode ``env`` was just reset to (the next one in this file), with a title
        card held ``hold_s`` seconds unless ``title=False``."""
        self.frames = EpisodeFrames(env, self.height, episode_number, num_episodes)
        self._last = None
        if title:
            self.title_card()

    def title_card(self, info: Mapping | None = None) -> None:
        self._hold(self.frames.title_frame(info))

    def add(self, obs: dict, debug_state: dict | None = None, info: Mapping | None = None) -> None:
        running = running_means(self.results) if self.results else None
        self._append(self.frames.frame(obs, debug_state, info, running))
        self._last = (obs, debug_state, info)

    def end_episode(self, info: Mapping | None = None, running: Mapping | None = None) -> dict:
        """Holds the last frame with the episode's success / SPL (``info``, else the task's) and the
        running means over the episodes of this video (``running``: ``{"episodes", "success",
        "spl"}`` to show other ones, e.g. over a whole evaluation). Returns the episode's result."""
        merged = dict(info) if isinstance(info, Mapping) else {}
        try:
            merged = {**self.frames.task.get_metrics(), "num_steps": self.frames.task.num_steps, **merged}
        except Exception:  # noqa: BLE001
            pass
        result = {"success": float(merged.get("success", 0.0)), "spl": float(merged.get("spl", 0.0)),
                  "num_steps": merged.get("num_steps")}
        self.results.append(result)
        running = running_means(self.results) if running is None else running
        if self._last is None:
            frame = self.frames.title_frame(info)
        else:
            obs, debug_state, _ = self._last
            frame = self.frames.end_frame(obs, debug_state, merged, running)
        self._hold(frame)
        return result

    def _hold(self, frame: np.ndarray) -> None:
        for _ in range(self.hold):
            self._append(frame)

    def _append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)
        self.count += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def safe_debug_state(agent) -> dict:
    """``agent.debug_state()``, or ``{}`` if it fails or is not a dict (videos must not crash a run)."""
    try:
        state = agent.debug_state()
    except Exception:  # noqa: BLE001
        return {}
    return state if isinstance(state, dict) else {}
