"""The 21 ObjectNav goal categories of the Habitat Challenge 2021 (task id and Matterport3D id)."""

from __future__ import annotations

# (name, task id, mp3d category id) in task-id order.
GOAL_CATEGORIES: tuple[tuple[str, int, int], ...] = (
    ("chair", 0, 3),
    ("table", 1, 5),
    ("picture", 2, 6),
    ("cabinet", 3, 7),
    ("cushion", 4, 8),
    ("sofa", 5, 10),
    ("bed", 6, 11),
    ("chest_of_drawers", 7, 13),
    ("plant", 8, 14),
    ("sink", 9, 15),
    ("toilet", 10, 18),
    ("stool", 11, 19),
    ("towel", 12, 20),
    ("tv_monitor", 13, 22),
    ("shower", 14, 23),
    ("bathtub", 15, 25),
    ("counter", 16, 26),
    ("fireplace", 17, 27),
    ("gym_equipment", 18, 33),
    ("seating", 19, 34),
    ("clothes", 20, 38),
)

NUM_CATEGORIES = len(GOAL_CATEGORIES)
CATEGORY_NAMES: tuple[str, ...] = tuple(name for name, _, _ in GOAL_CATEGORIES)
CATEGORY_TO_TASK_ID: dict[str, int] = {name: tid for name, tid, _ in GOAL_CATEGORIES}
CATEGORY_TO_MP3D_ID: dict[str, int] = {name: mid for name, _, mid in GOAL_CATEGORIES}

# Task id used for geometry that belongs to no goal category (walls, floors, clutter).
NO_CATEGORY = -1


def task_id(category: str) -> int:
    """Task id of a goal category name, or NO_CATEGORY for anything else."""
    return CATEGORY_TO_TASK_ID.get(category, NO_CATEGORY)


def require_category(category: str) -> int:
    """Task id of a goal category; raises ValueError naming the valid ones if unknown."""
    if category not in CATEGORY_TO_TASK_ID:
        raise ValueError(f"unknown goal category {category!r}; expected one of {', '.join(CATEGORY_NAMES)}")
    return CATEGORY_TO_TASK_ID[category]
