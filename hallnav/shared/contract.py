"""The numbers of the perception contract, in one place (paper A §3-4).

Every package that reads a frame, a label, a network output or a message
takes these from here: the camera frame the network sees, the driveable
boundary's columns, the localisation classes, and the four tasks.
"""

from __future__ import annotations

INPUT_WIDTH, INPUT_HEIGHT = 640, 360        # the network's frame (paper A's camera, downscaled)
INPUT_SIZE = (INPUT_WIDTH, INPUT_HEIGHT)
NUM_COLUMNS = 64                            # driveable boundary: one value per column slice
COLUMN_WIDTH_PX = INPUT_WIDTH // NUM_COLUMNS  # 10 px
NUM_HALLWAY_CLASSES = 64                    # localisation outputs; output i is directed hallway ID i
MAX_HALLWAY_ID = NUM_HALLWAY_CLASSES - 1    # 0 is never a hallway, so IDs are 1..63
TASKS = ("hallway", "driveable", "intersection", "goal")

# Per-pixel classes of the optional dense labels (walkable-surface segmentation, paper B), by ID. "sky" is
# everything that is none of the others (sky, soffits, ceilings); the ground classes come first. A class map
# stores these IDs as uint8; SEG_UNLABELLED marks pixels a hand label leaves out (a loss ignores them).
SEG_CLASSES = ("sky", "floor", "grass", "wall", "person", "table", "chair", "pillar", "obstacle")
SEG_UNLABELLED = 255
WALKABLE_CLASSES = ("floor",)               # the walkable mask: pixels of these classes
OBJECT_CLASSES = ("person", "table", "chair", "pillar", "obstacle")  # the classes that get boxes
