"""Procedural textures: wall facades, floors, ceilings, all from a seeded generator.

Every directed hallway must look different from the other 29 (paper A trains a
classifier on them), so each side of each hallway draws its own ``WallStyle``:
material, colour, door rhythm, windows, pilasters, a coloured band, a sign. A
hallway's two sides draw independently, so the two directions of travel see
mirror-different scenes.

Textures are plain uint8 RGB arrays, texel ``TEXEL_M`` metres square; row 0 is
the *top* of the wall's texture strip (height ``WALL_TEX_H_M``), so the row of
height z is ``(WALL_TEX_H_M - z) / TEXEL_M``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TEXEL_M = 0.025
WALL_TEX_H_M = 4.0
WALL_ROWS = int(round(WALL_TEX_H_M / TEXEL_M))

MATERIALS = ("brick", "concrete", "glass", "hedge")

_BRICK_HUES = [(150, 62, 45), (170, 90, 60), (120, 55, 40), (185, 120, 85), (140, 100, 80), (110, 70, 60)]
_CONCRETE = [(180, 178, 170), (200, 195, 180), (150, 150, 150), (205, 200, 190), (170, 160, 140), (140, 145, 150)]
_PAINT = [(200, 60, 50), (40, 90, 170), (230, 180, 40), (40, 140, 80), (120, 60, 150), (230, 120, 30),
          (20, 160, 170), (220, 220, 220), (40, 40, 40), (170, 30, 90), (90, 170, 40), (60, 60, 130)]


@dataclass
class WallStyle:
    """How one side of one hallway (or one face of an intersection) looks."""

    material: str
    colour: tuple[int, int, int]
    height_m: float
    door_spacing_m: float = 0.0  # 0 = no doors
    door_colour: tuple[int, int, int] = (90, 60, 40)
    door_phase_m: float = 0.0
    windows: bool = False
    window_spacing_m: float = 3.0
    pillar_spacing_m: float = 0.0
    pillar_colour: tuple[int, int, int] = (200, 200, 200)
    band_colour: tuple[int, int, int] | None = None
    band_z: tuple[float, float] = (0.0, 0.3)
    sign_text: str = ""
    sign_colour: tuple[int, int, int] = (20, 60, 140)
    mural: int = 0  # >0: a large landmark mural with this many shapes (intersection facades)
    seed: int = 0
    extra: dict = field(default_factory=dict)


def _pick(rng: np.random.Generator, items):
    return items[int(rng.integers(len(items)))]


def _jitter(rng: np.random.Generator, colour, amount: int = 25) -> tuple[int, int, int]:
    c = np.clip(np.array(colour) + rng.integers(-amount, amount + 1, 3), 0, 255)
    return tuple(int(x) for x in c)


def random_style(rng: np.random.Generator, material: str | None = None, sign_text: str = "") -> WallStyle:
    """A random facade; ``material`` forces one of MATERIALS."""
    material = material or _pick(rng, ("brick", "brick", "concrete", "concrete", "glass"))
    if material == "brick":
        colour, height = _jitter(rng, _pick(rng, _BRICK_HUES)), float(rng.uniform(3.2, 4.0))
    elif material == "concrete":
        colour, height = _jitter(rng, _pick(rng, _CONCRETE), 15), float(rng.uniform(3.2, 4.0))
    elif material == "glass":
        colour, height = _jitter(rng, (90, 120, 140), 30), float(rng.uniform(3.0, 3.8))
    else:
        colour, height = _jitter(rng, (50, 100, 40), 20), float(rng.uniform(0.9, 1.5))
    style = WallStyle(material=material, colour=colour, height_m=height, seed=int(rng.integers(1 << 30)))
    if material in ("brick", "concrete"):
        if rng.random() < 0.75:
            style.door_spacing_m = float(rng.uniform(3.5, 12.0))
            style.door_phase_m = float(rng.uniform(0, style.door_spacing_m))
            style.door_colour = _jitter(rng, _pick(rng, _PAINT), 30)
        style.windows = bool(rng.random() < 0.6)
        style.window_spacing_m = float(rng.uniform(2.0, 4.5))
        if rng.random() < 0.5:
            style.pillar_spacing_m = float(rng.uniform(2.5, 6.0))
            style.pillar_colour = _jitter(rng, _pick(rng, _CONCRETE), 20)
    if material != "hedge" and rng.random() < 0.7:
        style.band_colour = _jitter(rng, _pick(rng, _PAINT), 20)
        z0 = float(rng.choice([0.0, 0.9, 2.4]))
        style.band_z = (z0, z0 + float(rng.uniform(0.15, 0.5)))
    style.sign_text = sign_text
    style.sign_colour = _jitter(rng, _pick(rng, _PAINT), 20)
    return style


def _noise(rng: np.random.Generator, shape, sigma: float) -> np.ndarray:
    return rng.normal(0.0, sigma, shape).astype(np.float32)


def paint_wall(style: WallStyle, length_m: float) -> np.ndarray:
    """The (WALL_ROWS, cols, 3) uint8 texture of a wall ``length_m`` long in this style."""
    import cv2

    rng = np.random.default_rng(style.seed + int(length_m * 1000))
    cols = max(2, int(np.ceil(length_m / TEXEL_M)) + 1)
    rows = WALL_ROWS
    z = WALL_TEX_H_M - (np.arange(rows) + 0.5) * TEXEL_M  # height of each row
    x = (np.arange(cols) + 0.5) * TEXEL_M  # position along the wall
    img = np.empty((rows, cols, 3), np.float32)
    img[:] = np.array(style.colour, np.float32)
    Z = z[:, None]
    X = x[None, :]
    if style.material == "brick":
        course = np.floor(Z / 0.075)
        offset = (course % 2) * 0.11
        brick = np.floor((X + offset) / 0.22)
        mortar = (np.mod(Z, 0.075) < 0.012) | (np.mod(X + offset, 0.22) < 0.012)
        tint = (np.sin(brick * 12.9898 + course * 78.233) * 43758.5453) % 1.0
        img *= (0.82 + 0.3 * tint)[..., None]
        img[mortar] = (190, 185, 175)
    elif style.material == "concrete":
        panel = float(rng.uniform(1.2, 3.0))
        seams = (np.mod(X, panel) < 0.02) | (np.abs(Z - 1.5) < 0.01)
        img += _noise(rng, (rows, cols, 1), 6.0)
        img[np.broadcast_to(seams, (rows, cols))] *= 0.75
    elif style.material == "glass":
        sky = np.clip((Z - 0.4) / 3.0, 0, 1)
        img *= (0.7 + 0.6 * sky)[..., None]
        mull = float(rng.uniform(1.0, 1.8))
        frame = (np.mod(X, mull) < 0.06) | (np.abs(Z - 2.2) < 0.03) | (Z < 0.35)
        img[np.broadcast_to(frame, (rows, cols))] = (60, 60, 65)
    else:  # hedge
        leaves = rng.random((rows // 2 + 1, cols // 2 + 1)).astype(np.float32)
        leaves = cv2.resize(leaves, (cols, rows), interpolation=cv2.INTER_LINEAR)
        img *= (0.55 + 0.8 * leaves)[..., None]
        img *= np.clip(0.6 + Z / style.height_m * 0.6, 0.6, 1.15)[..., None]
    if style.pillar_spacing_m > 0:
        pil = np.mod(X, style.pillar_spacing_m) < 0.35
        m = np.broadcast_to(pil, (rows, cols))
        img[m] = np.array(style.pillar_colour, np.float32)
        edge = np.broadcast_to(np.abs(np.mod(X, style.pillar_spacing_m) - 0.35) < 0.03, (rows, cols))
        img[edge] *= 0.6
    if style.windows:
        pos = np.mod(X, style.window_spacing_m)
        win = (pos > 0.5) & (pos < 0.5 + min(1.4, style.window_spacing_m - 0.8)) & (Z > 1.0) & (Z < 2.2)
        glass_tone = np.clip(60 + 90 * (Z - 1.0), 40, 170)
        wimg = np.stack([glass_tone * 0.8, glass_tone * 0.9, glass_tone * 1.05], -1)
        wm = np.broadcast_to(win, (rows, cols))
        img[wm] = np.broadcast_to(wimg, (rows, cols, 3))[wm]
    if style.band_colour is not None:
        band = np.broadcast_to((Z >= style.band_z[0]) & (Z < style.band_z[1]), (rows, cols))
        img[band] = np.array(style.band_colour, np.float32)
    if style.door_spacing_m > 0 and length_m > 2.0:
        pos = np.mod(X - style.door_phase_m, style.door_spacing_m)
        door = (pos < 1.0) & (Z < 2.1)
        dm = np.broadcast_to(door, (rows, cols))
        img[dm] = np.array(style.door_colour, np.float32)
        frame = np.broadcast_to(door & ((pos < 0.05) | (pos > 0.95) | (Z > 2.04)), (rows, cols))
        img[frame] = (50, 50, 50)
        handle = np.broadcast_to((np.abs(pos - 0.85) < 0.03) & (np.abs(Z - 1.0) < 0.03), (rows, cols))
        img[handle] = (220, 220, 200)
    if style.mural > 0 and length_m > 1.5:
        _paint_mural(img, rng, style.mural, min(style.height_m, WALL_TEX_H_M))
    if style.sign_text and length_m > 1.5:
        _paint_sign(img, style, rng, length_m)
    top = int(np.clip((WALL_TEX_H_M - style.height_m) / TEXEL_M, 0, rows))
    img[:top] = 0  # above the wall: never sampled
    if style.material in ("brick", "concrete", "glass") and top + 3 < rows:
        img[top:top + 3] *= 0.55  # coping at the top edge
    return np.clip(img, 0, 255).astype(np.uint8)


def _paint_mural(img: np.ndarray, rng: np.random.Generator, shapes: int, height_m: float) -> None:
    """Big bright shapes: the landmark one sees at the far end of a hallway."""
    import cv2

    rows, cols = img.shape[:2]
    top = int((WALL_TEX_H_M - height_m) / TEXEL_M)
    canvas = img.copy()
    for _ in range(shapes):
        colour = tuple(float(c) for c in _PAINT[int(rng.integers(len(_PAINT)))])
        cx = int(rng.integers(0, cols))
        cy = int(rng.integers(top + 10, rows - 10)) if rows - 10 > top + 10 else rows // 2
        size = int(rng.integers(12, 45))
        kind = int(rng.integers(3))
        if kind == 0:
            cv2.circle(canvas, (cx, cy), size, colour, -1)
        elif kind == 1:
            cv2.rectangle(canvas, (cx - size, cy - size // 2), (cx + size, cy + size // 2), colour, -1)
        else:
            pts = np.array([[cx, cy - size], [cx - size, cy + size], [cx + size, cy + size]], np.int32)
            cv2.fillConvexPoly(canvas, pts, colour)
    img[:] = canvas


def _paint_sign(img: np.ndarray, style: WallStyle, rng: np.random.Generator, length_m: float) -> None:
    import cv2

    rows, cols = img.shape[:2]
    w, h = 32, 14  # texels: 0.8 m x 0.35 m
    x0 = int(rng.uniform(0.2, 0.8) * max(1, cols - w))
    z_top = 2.75
    y0 = int((WALL_TEX_H_M - z_top) / TEXEL_M)
    if y0 < 0 or y0 + h >= rows:
        return
    img[y0:y0 + h, x0:x0 + w] = np.array(style.sign_colour, np.float32)
    board = np.ascontiguousarray(img[y0:y0 + h, x0:x0 + w]).astype(np.uint8)
    cv2.putText(board, style.sign_text[:4], (2, h - 3), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 255), 1, cv2.LINE_AA)
    img[y0:y0 + h, x0:x0 + w] = board


def floor_colour(rng: np.random.Generator) -> tuple[int, int, int]:
    """Concrete walkway tint of one hallway."""
    base = _pick(rng, [(175, 172, 165), (190, 185, 175), (160, 158, 155), (185, 175, 160), (150, 150, 145),
                       (195, 190, 185), (170, 160, 150), (140, 135, 130)])
    return _jitter(rng, base, 12)


def speckle_tile(rng: np.random.Generator, size: int = 256, sigma: float = 7.0) -> np.ndarray:
    """A small float32 noise tile (tiled over rasters) for concrete and grass grain."""
    return rng.normal(0.0, sigma, (size, size)).astype(np.float32)


def tile_to(tile: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    reps = (shape[0] // tile.shape[0] + 1, shape[1] // tile.shape[1] + 1)
    return np.tile(tile, reps)[: shape[0], : shape[1]]
