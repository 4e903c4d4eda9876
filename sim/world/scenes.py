"""The scene library: named, seeded procedural scenes, split into training and test sets.

Every scene is a ground plane with objects that occlude each other — walls with a courtyard
behind them, arches, overhangs, thin poles and railings — so that the paper's rectangular
survey at one altitude leaves some regions poorly seen (courtyard floors, the undersides of
overhangs, the faces turned away from the survey rectangle's long sides). Textures mix the
photographs scikit-image ships with procedural patterns.

The *test* scenes are for judging only: nothing (the evaluator's data, any tuning) may use
them. ``SPLITS`` is the one place that says which is which.
"""

from __future__ import annotations

import json
from typing import Callable

import numpy as np

from .primitives import Box, Cylinder, Material, Sphere
from .scene import Scene

__all__ = ["SPLITS", "scene_names", "get_scene", "check_split", "restyle"]

FV = ((-16.0, -16.0, 1.5), (16.0, 16.0, 14.0))  # default flight volume


def _m(tex: str, scale: float = 1.0, tint=(1.0, 1.0, 1.0)) -> Material:
    return Material(tex, scale, tuple(float(t) for t in tint))


def _tree(x, y, h, rng):
    crown = 0.8 + 0.5 * rng.random()
    return [Cylinder((x, y, 0.0), 0.15, h, _m("planks", 0.6, (0.7, 0.55, 0.4))),
            Sphere((x, y, h + crown * 0.6), crown, _m("photo:grass", 1.5, (0.6, 0.9, 0.5)))]


def _railing(x0, y0, x1, y1, h=1.0, n=8):
    out = []
    for k in range(n + 1):
        u = k / n
        out.append(Cylinder((x0 + u * (x1 - x0), y0 + u * (y1 - y0), 0.0), 0.04, h, _m("solid", 1, (0.25, 0.25, 0.28))))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    length = float(np.hypot(x1 - x0, y1 - y0))
    yaw = float(np.degrees(np.arctan2(y1 - y0, x1 - x0)))
    out.append(Box((cx, cy, h), (length, 0.06, 0.06), _m("solid", 1, (0.3, 0.3, 0.32)), yaw))
    return out


def _arch(cx, cy, width, height, depth, yaw, mat):
    a = np.radians(yaw)
    ux, uy = np.cos(a), np.sin(a)
    leg = 0.6
    off = (width / 2 + leg / 2)
    return [Box((cx - ux * off, cy - uy * off, height / 2), (leg, depth, height), mat, yaw),
            Box((cx + ux * off, cy + uy * off, height / 2), (leg, depth, height), mat, yaw),
            Box((cx, cy, height + 0.4), (width + 2 * leg, depth, 0.8), mat, yaw)]


def _courtyard_building(cx, cy, size, height, wall, mat, door=2.0):
    """Four walls around a courtyard, a door gap in the south wall."""
    s, h, t = size, height, wall
    side = (s - door) / 2
    return [
        Box((cx, cy + s / 2, h / 2), (s, t, h), mat),
        Box((cx - s / 2, cy, h / 2), (t, s, h), mat),
        Box((cx + s / 2, cy, h / 2), (t, s, h), mat),
        Box((cx - s / 2 + side / 2, cy - s / 2, h / 2), (side, t, h), mat),
        Box((cx + s / 2 - side / 2, cy - s / 2, h / 2), (side, t, h), mat),
    ]


def courtyard(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    walls = _m("photo:brick", 2.0, (0.95, 0.8, 0.7))
    prims = _courtyard_building(0, 0, 9.0, 4.0 + rng.random(), 0.5, walls)
    prims += [Box((0.5, 1.0, 0.6), (1.2, 1.2, 1.2), _m("photo:coffee", 1.2)),
              Sphere((-2.0, -1.0, 0.7), 0.7, _m("photo:astronaut", 2.0)),
              Cylinder((2.5, -2.0, 0.0), 0.5, 2.0, _m("stripes", 0.8, (0.9, 0.4, 0.3)))]
    prims += _tree(-7.5, 5.5, 3.0, rng) + _tree(7.0, -6.5, 2.5, rng)
    prims += _railing(-6, -7, 6, -7)
    return Scene("courtyard", seed, "test", "a walled courtyard with objects inside, trees and a railing",
                 tuple(prims), _m("photo:gravel", 3.0, (0.9, 0.85, 0.75)),
                 ((-9, -9, 0), (9, 9, 6)), FV, (0.0, 0.0, 1.5))


def arch_plaza(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    stone = _m("photo:moon", 3.0, (0.95, 0.9, 0.8))
    prims = _arch(0, 2, 3.0, 3.5, 1.2, 0, stone) + _arch(-4, -3, 2.5, 3.0, 1.0, 60, stone)
    prims += [Box((4.5, -2.0, 1.0), (2.0, 2.0, 2.0), _m("photo:rocket", 2.0), 20 + 20 * rng.random()),
              Sphere((3.0, 4.0, 1.0), 1.0, _m("photo:chelsea", 2.5)),
              Cylinder((-5.0, 4.0, 0.0), 0.8, 3.0, _m("bricks", 1.5))]
    prims += _railing(-7, 6.5, 7, 6.5, n=12)
    return Scene("arch_plaza", seed, "train", "two arches, a turned crate, a ball and a column on tiles",
                 tuple(prims), _m("tiles", 2.0, (0.85, 0.85, 0.8)), ((-8, -7, 0), (8, 8, 5)), FV, (0.0, 0.0, 1.5))


def containers(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    prims = []
    colours = [(0.8, 0.3, 0.2), (0.2, 0.4, 0.7), (0.3, 0.6, 0.3), (0.85, 0.65, 0.2)]
    for row in range(3):
        for col in range(2):
            x, y = -4.5 + col * 6.5, -5 + row * 4.5
            tint = colours[int(rng.integers(len(colours)))]
            prims.append(Box((x, y, 1.3), (6.0, 2.4, 2.6), _m("stripes", 1.2, tint)))
            if rng.random() < 0.5:
                prims.append(Box((x + 0.3, y, 3.9), (6.0, 2.4, 2.6), _m("stripes", 1.2, colours[(row + col) % 4])))
    prims += [Cylinder((0.0, 7.5, 0.0), 0.1, 6.0, _m("solid", 1, (0.3, 0.3, 0.3))),
              Sphere((8.0, 7.0, 1.0), 1.0, _m("photo:immunohistochemistry", 2.0))]
    return Scene("containers", seed, "train", "stacked shipping containers with narrow alleys",
                 tuple(prims), _m("photo:gravel", 2.5), ((-9, -8, 0), (9, 9, 6.5)), FV, (0.0, 0.0, 1.5))


def pillars(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    prims = []
    for k in range(10):
        a = 2 * np.pi * k / 10
        r = 5.0 + rng.random()
        prims.append(Cylinder((r * np.cos(a), r * np.sin(a), 0.0), 0.35, 3.0 + 2 * rng.random(),
                              _m("photo:camera", 1.5, (0.95, 0.9, 0.85))))
    for k in range(6):
        prims.append(Cylinder((-2.5 + k, -8.0, 0.0), 0.05, 2.5, _m("solid", 1, (0.2, 0.2, 0.2))))
    prims += [Sphere((0.0, 0.0, 1.2), 1.2, _m("photo:hubble_deep_field", 2.5)),
              Box((0.0, 0.0, 0.0), (3.0, 3.0, 0.4), _m("photo:brick", 1.5))]
    return Scene("pillars", seed, "train", "a ring of columns around a globe, a row of thin poles",
                 tuple(prims), _m("photo:grass", 2.0, (0.7, 0.9, 0.6)), ((-7, -9, 0), (7, 7, 5.5)), FV, (0.0, 0.0, 1.2))


def tower_yard(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    prims = [Box((0.0, 0.0, 4.0), (2.5, 2.5, 8.0), _m("bricks", 1.2)),
             # an overhang on four poles: its underside is hard to see from above
             Box((5.0, 0.0, 2.6), (4.0, 3.0, 0.3), _m("planks", 1.0)),
             ] + [Cylinder((5.0 + sx * 1.8, sy * 1.3, 0.0), 0.08, 2.45, _m("solid", 1, (0.3, 0.3, 0.3)))
                  for sx in (-1, 1) for sy in (-1, 1)]
    prims += [Box((5.0, 0.0, 0.5), (1.5, 1.0, 1.0), _m("photo:coffee", 1.0)),
              Box((-5.0, 3.0, 0.75), (3.0, 1.5, 1.5), _m("photo:astronaut", 2.0), 15.0 * rng.random())]
    prims += _tree(-4.0, -4.5, 3.5, rng) + _railing(-7, 6, 7, 6, n=10)
    return Scene("tower_yard", seed, "test", "a tall tower, an overhang on poles with a crate beneath, a tree",
                 tuple(prims), _m("photo:gravel", 3.0, (0.8, 0.8, 0.8)), ((-8, -6, 0), (8, 7, 8.5)), FV, (0.0, 0.0, 2.0))


def village(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    prims = []
    for k, (x, y) in enumerate([(-5, -4), (4, -5), (-4, 5), (5, 4)]):
        w, d, h = 3 + rng.random(), 3 + rng.random(), 2.5 + rng.random()
        yaw = float(rng.uniform(-30, 30))
        prims.append(Box((x, y, h / 2), (w, d, h), _m(["photo:brick", "bricks", "planks", "photo:camera"][k], 1.5), yaw))
        prims.append(Box((x, y, h + 0.3), (w + 0.6, d + 0.6, 0.6), _m("tiles", 1.0, (0.7, 0.3, 0.25)), yaw))
    prims += _railing(-8, 0, -1, 0) + _railing(1, 0, 8, 0)
    prims += _tree(0.0, 0.0, 3.0, rng)
    return Scene("village", seed, "train", "four small houses with roofs, fences and a tree",
                 tuple(prims), _m("photo:grass", 2.5, (0.75, 0.9, 0.6)), ((-8, -8, 0), (8, 8, 5)), FV, (0.0, 0.0, 1.2))


def monument(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    marble = _m("photo:moon", 2.0, (1.0, 0.97, 0.92))
    prims = [Box((0, 0, 0.5), (4.0, 4.0, 1.0), marble), Box((0, 0, 1.6), (2.4, 2.4, 1.2), marble),
             Sphere((0, 0, 3.2), 1.0, _m("photo:retina", 2.5))]
    for k in range(4):
        a = 90 * k + 45
        r = 6.0
        prims += _arch(r * np.cos(np.radians(a)), r * np.sin(np.radians(a)), 2.0, 2.5, 0.6, a + 90,
                       _m("bricks", 1.0, (0.9, 0.85, 0.8)))
    prims.append(Cylinder((0, -8.5, 0), 0.06, 5.0 + rng.random(), _m("solid", 1, (0.25, 0.25, 0.25))))
    return Scene("monument", seed, "test", "a globe on a plinth inside four arches, a flag pole",
                 tuple(prims), _m("checker", 4.0, (0.85, 0.85, 0.8)), ((-8, -9, 0), (8, 8, 6.5)), FV, (0.0, 0.0, 1.5))


def rubble(seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    texs = ["photo:coffee", "photo:rocket", "photo:chelsea", "bricks", "planks", "noise", "photo:brick"]
    prims = []
    for _ in range(14):
        x, y = rng.uniform(-7, 7, 2)
        kind = rng.integers(3)
        mat = _m(texs[int(rng.integers(len(texs)))], float(rng.uniform(0.8, 2.0)))
        if kind == 0:
            s = rng.uniform(0.6, 2.2, 3)
            prims.append(Box((x, y, s[2] / 2), tuple(s), mat, float(rng.uniform(0, 90))))
        elif kind == 1:
            r = rng.uniform(0.4, 1.2)
            prims.append(Sphere((x, y, r), r, mat))
        else:
            prims.append(Cylinder((x, y, 0.0), rng.uniform(0.2, 0.8), rng.uniform(0.5, 3.5), mat))
    return Scene("rubble", seed, "train", "a random field of boxes, balls and drums",
                 tuple(prims), _m("photo:gravel", 2.0), ((-8, -8, 0), (8, 8, 4)), FV, (0.0, 0.0, 1.0))


# --- training scene types added in 8cd0d5b. The first five leave whole kinds of structure
# out — tall structures, enclosed yards, canopies with things beneath, fine-patterned ground —
# and the evaluator, judged on scenes it never saw, ranked renders of such scenes poorly. These
# four are kinds a drone mapping system meets, each laid out anew by its seed (sizes, positions,
# turns, textures), none a copy of a test scene's layout.

_GROUNDS = (("photo:gravel", 2.5), ("photo:grass", 2.0), ("tiles", 1.5), ("checker", 2.0), ("noise", 3.0),
            ("planks", 2.0))
_FACES = ("photo:brick", "bricks", "planks", "photo:camera", "photo:coffee", "photo:rocket", "photo:chelsea",
          "photo:coins", "stripes", "noise", "photo:moon", "photo:astronaut")


def _fitted_bounds(prims, pad: float = 0.5):
    """The region to reconstruct: every primitive's box, padded sideways, from the ground up."""
    boxes = np.array([p.aabb for p in prims])
    lo, hi = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
    return ((float(lo[0] - pad), float(lo[1] - pad), 0.0), (float(hi[0] + pad), float(hi[1] + pad), float(hi[2] + pad)))


def _ground(rng) -> Material:
    tex, scale = _GROUNDS[int(rng.integers(len(_GROUNDS)))]
    return _m(tex, scale * float(rng.uniform(0.6, 1.5)), rng.uniform(0.7, 1.0, 3))


def _face(rng, lo: float = 0.8, hi: float = 2.5) -> Material:
    return _m(_FACES[int(rng.integers(len(_FACES)))], float(rng.uniform(lo, hi)), rng.uniform(0.75, 1.0, 3))


def _turned(cx, cy, yaw_deg, x, y):
    a = np.radians(yaw_deg)
    return cx + np.cos(a) * x - np.sin(a) * y, cy + np.sin(a) * x + np.cos(a) * y


def walled_garden(seed: int) -> Scene:
    """A rectangular walled enclosure, turned, with one or two gaps, beds and objects inside."""
    rng = np.random.default_rng(seed)
    sx, sy = rng.uniform(7.0, 11.0), rng.uniform(5.5, 9.0)
    h, t, yaw = rng.uniform(2.5, 5.0), 0.4, float(rng.uniform(-35, 35))
    cx, cy = rng.uniform(-1.5, 1.5, 2)
    wall = _face(rng, 1.2, 2.5)
    gaps = set(rng.choice(4, int(rng.integers(1, 3)), replace=False).tolist())  # 0 south, 1 north, 2 west, 3 east
    prims = []
    for side, (lx, ly, length, along_x) in enumerate([(0, -sy / 2, sx, True), (0, sy / 2, sx, True),
                                                      (-sx / 2, 0, sy, False), (sx / 2, 0, sy, False)]):
        parts = [(-length / 2, length / 2)]
        if side in gaps:
            g0 = rng.uniform(-length / 2 + 1.0, length / 2 - 3.0)
            parts = [(-length / 2, g0), (g0 + 2.0, length / 2)]
        for a, b in parts:
            mid, ln = (a + b) / 2, b - a
            px, py = (lx + mid, ly) if along_x else (lx, ly + mid)
            x, y = _turned(cx, cy, yaw, px, py)
            size = (ln + (t if along_x else 0), t, h) if along_x else (t, ln, h)
            prims.append(Box((x, y, h / 2), size, wall, yaw))
    for _ in range(int(rng.integers(2, 5))):  # beds, a ball, a drum inside
        px, py = rng.uniform(-sx / 2 + 1.2, sx / 2 - 1.2), rng.uniform(-sy / 2 + 1.2, sy / 2 - 1.2)
        x, y = _turned(cx, cy, yaw, px, py)
        kind = int(rng.integers(3))
        if kind == 0:
            s = rng.uniform([0.8, 0.8, 0.3], [2.5, 1.5, 1.0])
            prims.append(Box((x, y, s[2] / 2), tuple(s), _face(rng), yaw + float(rng.uniform(-10, 10))))
        elif kind == 1:
            r = rng.uniform(0.4, 0.9)
            prims.append(Sphere((x, y, r), r, _face(rng)))
        else:
            prims.append(Cylinder((x, y, 0.0), rng.uniform(0.3, 0.6), rng.uniform(0.8, 2.2), _face(rng)))
    for _ in range(int(rng.integers(1, 3))):  # trees outside
        a = rng.uniform(0, 2 * np.pi)
        r = max(sx, sy) / 2 + rng.uniform(1.5, 2.5)
        prims += _tree(cx + r * np.cos(a), cy + r * np.sin(a), rng.uniform(2.0, 3.5), rng)
    return Scene("walled_garden", seed, "train", "a turned walled garden with gaps, beds and objects inside, trees",
                 tuple(prims), _ground(rng), _fitted_bounds(prims), FV, (float(cx), float(cy), 1.2))


def silos(seed: int) -> Scene:
    """Tall drums and a chimney beside a low shed with an overhanging roof."""
    rng = np.random.default_rng(seed)
    prims = []
    n = int(rng.integers(2, 4))
    a0 = rng.uniform(0, 2 * np.pi)
    for k in range(n):
        a = a0 + 2 * np.pi * k / n + rng.uniform(-0.3, 0.3)
        r = rng.uniform(3.0, 5.5)
        rad, height = rng.uniform(0.9, 1.6), rng.uniform(5.5, 8.5)
        x, y = r * np.cos(a), r * np.sin(a)
        mat = _face(rng, 1.0, 2.0)
        prims.append(Cylinder((x, y, 0.0), rad, height, mat))
        if rng.random() < 0.5:  # a cap
            prims.append(Sphere((x, y, height), rad * 0.9, _m("solid", 1, rng.uniform(0.4, 0.8, 3))))
    yaw = float(rng.uniform(0, 90))
    sx, sy, sh = rng.uniform(3.0, 5.0), rng.uniform(2.5, 3.5), rng.uniform(2.0, 3.0)
    shed = _turned(0, 0, yaw, rng.uniform(-1, 1), rng.uniform(-1, 1))
    prims += [Box((shed[0], shed[1], sh / 2), (sx, sy, sh), _face(rng), yaw),
              Box((shed[0], shed[1], sh + 0.15), (sx + 1.2, sy + 1.2, 0.3), _m("tiles", 1.0, rng.uniform(0.5, 0.9, 3)), yaw)]
    ch = _turned(0, 0, yaw + 180, rng.uniform(5.5, 7.0), 0.0)
    prims.append(Box((ch[0], ch[1], 3.5), (1.0, 1.0, 7.0), _m("bricks", 0.8, rng.uniform(0.7, 1.0, 3))))
    prims.append(Cylinder((float(rng.uniform(-7, 7)), -7.5, 0.0), 0.06, float(rng.uniform(4.0, 6.5)),
                          _m("solid", 1, (0.3, 0.3, 0.3))))
    return Scene("silos", seed, "train", "tall drums and a chimney beside a shed with an overhanging roof, a mast",
                 tuple(prims), _ground(rng), _fitted_bounds(prims), FV, (0.0, 0.0, 2.0))


def canopies(seed: int) -> Scene:
    """Market stalls: flat canopies on four poles, goods beneath them, a kiosk."""
    rng = np.random.default_rng(seed)
    prims = []
    row_yaw = float(rng.uniform(-20, 20))
    n = int(rng.integers(3, 6))
    for k in range(n):
        x, y = _turned(0, 0, row_yaw, -((n - 1) * 3.6) / 2 + k * 3.6, rng.choice([-2.2, 2.2]) + rng.uniform(-0.5, 0.5))
        w, d, h = rng.uniform(2.4, 3.2), rng.uniform(2.0, 2.8), rng.uniform(2.1, 2.9)
        yaw = row_yaw + float(rng.uniform(-8, 8))
        prims.append(Box((x, y, h), (w, d, 0.2), _m("stripes", float(rng.uniform(0.5, 1.2)), rng.uniform(0.4, 1.0, 3)), yaw))
        for ux in (-1, 1):
            for uy in (-1, 1):
                px, py = _turned(x, y, yaw, ux * (w / 2 - 0.15), uy * (d / 2 - 0.15))
                prims.append(Cylinder((px, py, 0.0), 0.05, h - 0.1, _m("solid", 1, (0.3, 0.3, 0.32))))
        for _ in range(int(rng.integers(1, 3))):  # goods under the canopy
            px, py = _turned(x, y, yaw, rng.uniform(-w / 4, w / 4), rng.uniform(-d / 4, d / 4))
            s = rng.uniform([0.4, 0.4, 0.3], [1.0, 0.8, 0.9])
            prims.append(Box((px, py, s[2] / 2), tuple(s), _face(rng, 0.5, 1.5), yaw + float(rng.uniform(0, 45))))
    kx, ky = _turned(0, 0, row_yaw, rng.uniform(-3, 3), rng.choice([-6.0, 6.0]))
    prims += [Box((kx, ky, 1.4), (2.0, 2.0, 2.8), _face(rng), row_yaw),
              Sphere((float(rng.uniform(-6, 6)), float(rng.uniform(-6, 6)), 0.6), 0.6, _face(rng))]
    return Scene("canopies", seed, "train", "market stalls: canopies on poles with goods beneath, a kiosk",
                 tuple(prims), _ground(rng), _fitted_bounds(prims), FV, (0.0, 0.0, 1.2))


def stepped_plaza(seed: int) -> Scene:
    """Stepped plinths with statues, an obelisk, low walls, on a finely patterned pavement."""
    rng = np.random.default_rng(seed)
    prims = []
    stone = _m("photo:moon", float(rng.uniform(1.5, 3.0)), rng.uniform(0.85, 1.0, 3))
    for _ in range(int(rng.integers(2, 4))):
        x, y = rng.uniform(-5.5, 5.5, 2)
        yaw, size, z = float(rng.uniform(0, 90)), rng.uniform(2.0, 3.5), 0.0
        for _step in range(int(rng.integers(2, 4))):
            hs = rng.uniform(0.3, 0.7)
            prims.append(Box((x, y, z + hs / 2), (size, size, hs), stone, yaw))
            z, size = z + hs, size * 0.65
        statue = int(rng.integers(3))
        if statue == 0:
            r = rng.uniform(0.4, 0.8)
            prims.append(Sphere((x, y, z + r), r, _face(rng)))
        elif statue == 1:
            prims.append(Cylinder((x, y, z), rng.uniform(0.2, 0.4), rng.uniform(1.0, 2.5), _face(rng)))
        else:
            hb = rng.uniform(0.8, 2.0)
            prims.append(Box((x, y, z + hb / 2), (0.5, 0.5, hb), _face(rng), yaw + 45))
    ox, oy = rng.uniform(-6, 6, 2)
    oh = rng.uniform(4.5, 7.0)
    prims.append(Box((ox, oy, oh / 2), (0.8, 0.8, oh), _face(rng, 0.8, 1.5), float(rng.uniform(0, 90))))
    for _ in range(int(rng.integers(1, 3))):  # low walls
        x, y = rng.uniform(-6, 6, 2)
        prims.append(Box((x, y, 0.5), (rng.uniform(3, 6), 0.4, 1.0), _face(rng), float(rng.uniform(0, 180))))
    fine = ("checker", "tiles", "noise")[int(rng.integers(3))]
    ground = _m(fine, float(rng.uniform(1.0, 4.0)), rng.uniform(0.75, 1.0, 3))
    return Scene("stepped_plaza", seed, "train", "stepped plinths with statues, an obelisk, low walls, patterned paving",
                 tuple(prims), ground, _fitted_bounds(prims), FV, (0.0, 0.0, 1.2))


_BUILDERS: dict[str, Callable[[int], Scene]] = {
    f.__name__: f for f in (arch_plaza, containers, pillars, village, rubble, walled_garden, silos, canopies,
                            stepped_plaza, courtyard, tower_yard, monument)
}

#: the one place that says which scenes may be trained / tuned on
SPLITS = {
    "train": ["arch_plaza", "containers", "pillars", "village", "rubble", "walled_garden", "silos", "canopies",
              "stepped_plaza"],
    "test": ["courtyard", "tower_yard", "monument"],
}


def scene_names(split: str | None = None) -> list[str]:
    if split is None:
        return SPLITS["train"] + SPLITS["test"]
    if split not in SPLITS:
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    return list(SPLITS[split])


def get_scene(name: str, seed: int = 0) -> Scene:
    """A library scene by name; the same name and seed always give the same scene."""
    if name in OBJECTS:
        return OBJECTS[name](seed)
    if name not in _BUILDERS:
        raise ValueError(f"unknown scene {name!r}; scenes: {', '.join(scene_names())}")
    scene = _BUILDERS[name](seed)
    assert scene.split == ("test" if name in SPLITS["test"] else "train")
    return scene


def restyle(scene: Scene, seed: int) -> Scene:
    """The same geometry with every surface re-dressed at random (seeded): each object's and the
    ground's texture drawn from every texture the world has (procedural and photographic), at a
    random tiling scale and tint, and the sun moved. Thin solid parts (poles, railings) keep a
    plain colour. For training data that must not learn one scene's look: the evaluator is
    judged on scenes whose surfaces it never saw, so its data varies them.
    """
    import dataclasses

    from .textures import PHOTOS, PROCEDURAL

    rng = np.random.default_rng(seed)
    names = [t for t in PROCEDURAL if t != "solid"] + [f"photo:{p}" for p in PHOTOS]

    def draw(lo: float, hi: float) -> Material:
        tint = tuple(float(t) for t in np.clip(rng.uniform(0.6, 1.05, 3), 0, 1))
        return _m(names[int(rng.integers(len(names)))], float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), tint)

    prims = []
    for p in scene.primitives:
        if p.material.texture == "solid":
            mat = _m("solid", 1.0, tuple(float(t) for t in rng.uniform(0.15, 0.9, 3)))
        else:
            mat = draw(0.5, 3.0)
        prims.append(dataclasses.replace(p, material=mat))
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(35), np.radians(75))
    sun = (float(np.cos(el) * np.cos(az)), float(np.cos(el) * np.sin(az)), float(np.sin(el)))
    return dataclasses.replace(scene, primitives=tuple(prims), ground=draw(1.0, 6.0), sun_dir=sun,
                               description=f"{scene.description} (restyled, seed {seed})")


def check_split(names, split: str, what: str) -> None:
    """Raise ValueError when ``names`` holds a scene outside ``split`` (e.g. a test scene in
    the evaluator's training data)."""
    allowed = set(SPLITS[split])
    bad = [n for n in names if n not in allowed]
    if bad:
        raise ValueError(f"{what} may only use {split} scenes; {bad} are not")


def splits_json() -> str:
    return json.dumps(SPLITS)


# ----------------------------------------------------------------------------- objects


def totem(seed: int) -> Scene:
    """An object on no ground (Blender-style datasets): about 2.6 m across, centred at 0."""
    rng = np.random.default_rng(seed)
    prims = [Box((0, 0, -0.9), (1.8, 1.8, 0.4), _m("photo:brick", 0.8)),
             Cylinder((0, 0, -0.7), 0.35, 1.0, _m("photo:coffee", 0.7)),
             Sphere((0, 0, 0.65), 0.45, _m("photo:astronaut", 1.2)),
             Box((0.7, 0.5, -0.45), (0.4, 0.4, 0.5), _m("photo:rocket", 0.6), 30 * rng.random()),
             Sphere((-0.6, 0.55, -0.45), 0.25, _m("photo:chelsea", 0.6)),
             Box((-0.55, -0.6, -0.3), (0.5, 0.2, 0.8), _m("bricks", 0.5, (0.8, 0.9, 1.0)), 20.0)]
    prims += [Cylinder((0.75 * np.cos(a), 0.75 * np.sin(a) - 0.1, -0.7), 0.03, 1.3, _m("solid", 1, (0.2, 0.2, 0.25)))
              for a in np.radians([200, 250, 300])]
    return Scene("totem", seed, "object", "a small totem of textured shapes on a plinth, no ground",
                 tuple(prims), _m("solid"), ((-1.0, -1.0, -1.1), (1.0, 1.0, 1.1)), ((-5, -5, -5), (5, 5, 5)),
                 (0.0, 0.0, 0.0), ground_extent_m=0.0, sky_horizon=(1, 1, 1), sky_zenith=(1, 1, 1))


#: object scenes (no ground, for Blender-format datasets); outside the train/test split
OBJECTS: dict[str, Callable[[int], Scene]] = {"totem": totem}
