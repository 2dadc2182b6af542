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

# HM3D's ObjectNav categories (habitat-lab's HM3D ObjectNav datasets), in the order of their own
# task ids 0-5. Inside this project an observation's ``objectgoal`` is always the 21-category task
# id above; a dataset file written for a category set carries that set's ids for habitat-lab
# (``category_set_task_ids``).
HM3D_CATEGORIES: tuple[str, ...] = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
CATEGORY_SETS: dict[str, tuple[str, ...]] = {"mp3d": CATEGORY_NAMES, "hm3d": HM3D_CATEGORIES}


def require_category_set(name: str) -> tuple[str, ...]:
    """The categories of a category set (``mp3d``: the 21 above, ``hm3d``: HM3D's 6)."""
    if name not in CATEGORY_SETS:
        raise ValueError(f"unknown category set {name!r}; expected one of {', '.join(CATEGORY_SETS)}")
    return CATEGORY_SETS[name]


def category_set_task_ids(name: str) -> dict[str, int]:
    """{category: task id} as a dataset of category set ``name`` writes it (its order)."""
    return {c: i for i, c in enumerate(require_category_set(name))}


def category_set_of(task_ids: dict) -> str:
    """The category set whose ``category_set_task_ids`` a dataset file's
    ``category_to_task_category_id`` is (ValueError for any other mapping)."""
    for name in CATEGORY_SETS:
        if dict(task_ids) == category_set_task_ids(name):
            return name
    raise ValueError(f"category_to_task_category_id {dict(task_ids)!r} is none of the known category sets "
                     f"({', '.join(CATEGORY_SETS)})")


def task_id(category: str) -> int:
    """Task id of a goal category name, or NO_CATEGORY for anything else."""
    return CATEGORY_TO_TASK_ID.get(category, NO_CATEGORY)


def require_category(category: str) -> int:
    """Task id of a goal category; raises ValueError naming the valid ones if unknown."""
    if category not in CATEGORY_TO_TASK_ID:
        raise ValueError(f"unknown goal category {category!r}; expected one of {', '.join(CATEGORY_NAMES)}")
    return CATEGORY_TO_TASK_ID[category]
