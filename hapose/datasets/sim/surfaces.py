"""Surface classes of the simulated world and what each does to a LiDAR return."""

from __future__ import annotations

import numpy as np

# Per class: base reflectance (before the incidence term), range-noise sigma multiplier
# (vegetation is porous), extra drop-out probability (glass reflects away or lets the beam through).
CLASSES = {
    "road": (0.42, 1.0, 0.00),
    "sidewalk": (0.48, 1.0, 0.00),
    "kerb": (0.50, 1.0, 0.00),
    "terrain": (0.50, 1.5, 0.00),
    "building": (0.45, 1.0, 0.00),
    "glass": (0.10, 1.0, 0.50),
    "car": (0.35, 1.0, 0.03),
    "pole": (0.50, 1.0, 0.00),
    "sign": (0.95, 1.0, 0.00),
    "trunk": (0.40, 1.0, 0.00),
    "vegetation": (0.50, 3.0, 0.10),
    "wall": (0.45, 1.0, 0.00),
    "fence": (0.60, 1.0, 0.05),
}
CLASS_NAMES = tuple(CLASSES)
CLASS_ID = {name: i for i, name in enumerate(CLASS_NAMES)}

# Columns of CLASSES indexed by class id, ``(C,)`` float64 each.
BASE_REFLECTANCE = np.array([v[0] for v in CLASSES.values()], dtype=np.float64)
NOISE_MULTIPLIER = np.array([v[1] for v in CLASSES.values()], dtype=np.float64)
EXTRA_DROPOUT = np.array([v[2] for v in CLASSES.values()], dtype=np.float64)
