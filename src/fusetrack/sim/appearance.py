"""The realistic look of the simulated camera (issue 10): what shoes, trousers and floors look like, and the camera
effects that make a frame hard (``camera.look = "realistic"``; ``"plain"``, the look before, is still the
default: docs/camera.md).

* **Shoes** (:data:`SHOE_PALETTE`): black, white, grey, brown, navy and coloured trainers; most two-tone (a sole of
  another colour), some with laces or a logo. A shoe is drawn as boxes: the upper, a sole box 6 mm larger around
  its bottom 2.5 cm (its sides hide the upper's there), a lace strip 4 mm above the upper's top, a logo patch 2 mm
  proud of each side. Each person gets a shoe and, **independently**, trousers (:data:`TROUSER_PALETTE`); a pair
  whose trousers are within ``CLOSE_DELTA_E`` (CIE76 ΔE in CIELAB) of the upper is of class "close to the
  trousers" (black on black); otherwise the shoe's class is "dark", "light" or "coloured".
* **Source of the palettes.** No published colorimetric statistics of footwear (measured colour distributions)
  were found. What was found: an Athletic Footwear Association survey of US sneaker owners (reported in The
  Oklahoman, 19 Nov 1989): 83 % of sneakers white, 18 % blue, 15 % black; Reebok's marketing chief (dealnews,
  2009, on Deng et al., J. Consumer Psychology 2010): "gray and black shoes are driving sales"; Deng et al.: buyers
  choose similar, near-monochrome colour combinations, with a contrasting sole or heel as the common exception.
  So the palette's weights favour white, black and grey, then blue/navy and brown, then a few saturated
  trainers; the BGR values are typical material colours picked by hand (not measured): leather black
  (~25 grey levels), white synthetic (~230), suede tan, denim blues.
* **Floors** (:func:`make_floor`): ceramic tiles with grout, wood planks with grain, a patterned carpet; the kind
  is drawn by seed (or set). **Floor clutter** in shoe-like colours: a bag (25 cm high, under the laser plane), a
  cable and a mat, placed beside the target's path so the robot sees them.
* **Camera effects** (:class:`FrameEffects`, the hooks of :meth:`fusetrack.sim.camera.SimCamera.render`): a soft
  contact shadow on the floor around each shoe; motion blur of a swinging foot over the shutter time; an
  auto-exposure gain that corrects part of the frame's mean brightness (a white wall or a dark mat shifts every
  colour's value); vignetting; then the renderer's light level and noise, and JPEG at ``realistic.jpeg_quality``.

Everything is drawn from generators seeded by the run's seed (spawn keys (4, ·), independent of the paths,
odometry, laser and camera-noise streams): the target's look, the other people's and the room's each from its own,
so forcing the target's class changes nothing else. A seed gives the same look every time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fusetrack.sim.scene import BGR, Box, Cylinder, Scene

if TYPE_CHECKING:  # pragma: no cover
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.truth import PreparedRun

#: A trouser colour within this CIE76 ΔE of the shoe's upper makes the pair "close to the trousers" [-].
CLOSE_DELTA_E = 25.0
#: Seed-sequence spawn key of the appearance stream (the run's other streams use 0-3).
APPEARANCE_STREAM = 4
#: Sole box: this much larger than the upper on each side [m], this high [m].
SOLE_MARGIN_M = 0.006
SOLE_HEIGHT_M = 0.025
#: Target mean brightness of the auto-exposure [grey levels], and its gain limits [-].
EXPOSURE_TARGET = 115.0
EXPOSURE_GAIN_RANGE = (0.6, 1.8)
#: Floor texture resolution [px per m].
FLOOR_PX_PER_M = 128


@dataclass(frozen=True)
class ShoeLook:
    """One shoe appearance: BGR colours of the upper, the sole, the laces and the logo (None: none), its class."""

    name: str
    upper: BGR
    sole: BGR
    lace: BGR | None = None
    logo: BGR | None = None
    weight: float = 1.0  # relative frequency in a random draw [-]

    @property
    def shade_class(self) -> str:
        """"dark", "light" or "coloured" by the upper's HSV value and saturation (OpenCV 8-bit)."""
        h, s, v = _hsv(self.upper)
        del h
        if v < 90:
            return "dark"
        return "coloured" if s >= 90 else "light"


#: Shoe appearances (module doc for the source); grouped by the class of their upper.
SHOE_PALETTE: tuple[ShoeLook, ...] = (
    # dark
    ShoeLook("black leather", (24, 24, 26), (30, 30, 32), weight=3.0),
    ShoeLook("black trainer, white sole", (32, 32, 35), (228, 228, 230), lace=(40, 40, 42), logo=(225, 225, 225),
             weight=3.0),
    ShoeLook("charcoal trainer", (52, 52, 55), (200, 200, 200), lace=(60, 60, 60), weight=1.5),
    ShoeLook("navy trainer, white sole", (75, 38, 25), (230, 230, 230), lace=(230, 230, 230), weight=1.5),
    ShoeLook("dark brown leather", (28, 45, 70), (25, 30, 40), weight=1.5),
    # light
    ShoeLook("white trainer", (232, 233, 235), (242, 242, 242), lace=(235, 235, 235), logo=(150, 150, 150),
             weight=4.0),
    ShoeLook("off-white canvas, gum sole", (205, 218, 226), (60, 120, 170), lace=(225, 225, 225), weight=1.5),
    ShoeLook("light grey runner", (170, 172, 168), (235, 235, 235), lace=(210, 210, 210), logo=(60, 60, 60),
             weight=2.0),
    ShoeLook("beige suede", (140, 180, 205), (230, 235, 240), weight=1.0),
    ShoeLook("grey trainer", (120, 120, 122), (220, 220, 220), lace=(130, 130, 130), weight=2.0),
    # coloured
    ShoeLook("red trainer, white sole", (40, 40, 190), (230, 230, 230), lace=(235, 235, 235), logo=(235, 235, 235),
             weight=1.0),
    ShoeLook("royal blue runner", (185, 95, 30), (225, 225, 225), lace=(220, 220, 220), logo=(230, 230, 230),
             weight=1.5),
    ShoeLook("tan suede boot", (60, 115, 165), (35, 45, 60), weight=1.5),
    ShoeLook("green trainer", (60, 150, 40), (230, 230, 230), lace=(225, 225, 225), weight=0.7),
    ShoeLook("orange runner, black sole", (30, 120, 230), (35, 35, 35), lace=(40, 40, 40), weight=0.7),
    ShoeLook("burgundy trainer", (55, 35, 115), (225, 225, 225), logo=(230, 230, 230), weight=0.7),
)

#: Trouser colours (BGR) with their weights: jeans, black, grey, khaki, brown, navy, olive.
TROUSER_PALETTE: tuple[tuple[str, BGR, float], ...] = (
    ("blue jeans", (120, 80, 45), 4.0),
    ("dark jeans", (75, 48, 32), 3.0),
    ("black", (30, 30, 32), 3.0),
    ("grey", (115, 115, 112), 2.0),
    ("khaki", (125, 165, 185), 1.5),
    ("brown", (45, 65, 95), 1.0),
    ("navy chinos", (70, 40, 28), 1.5),
    ("olive", (55, 95, 90), 0.8),
)

CLASSES = ("dark", "light", "coloured", "close to the trousers")


def _hsv(bgr: BGR) -> tuple[int, int, int]:
    import cv2

    h, s, v = cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0]
    return int(h), int(s), int(v)


def delta_e(a: BGR, b: BGR) -> float:
    """CIE76 colour difference of two BGR colours (OpenCV's 8-bit CIELAB rescaled to L in 0-100, a, b ± 127)."""
    import cv2

    lab = cv2.cvtColor(np.uint8([[a, b]]), cv2.COLOR_BGR2LAB).astype(np.float64)[0]
    lab[:, 0] *= 100.0 / 255.0
    lab[:, 1:] -= 128.0
    return float(np.linalg.norm(lab[0] - lab[1]))


@dataclass(frozen=True)
class PersonLook:
    """A person's shoes and trousers (BGR) and the pair's class."""

    shoe: ShoeLook
    trousers: BGR
    trouser_name: str

    @property
    def appearance_class(self) -> str:
        if delta_e(self.shoe.upper, self.trousers) < CLOSE_DELTA_E:
            return "close to the trousers"
        return self.shoe.shade_class


def _pick(rng: np.random.Generator, weights: list[float]) -> int:
    w = np.asarray(weights, dtype=np.float64)
    return int(rng.choice(len(w), p=w / w.sum()))


def draw_person_look(rng: np.random.Generator, appearance_class: str | None = None) -> PersonLook:
    """A shoe and, independently, trousers; with ``appearance_class`` the pair is drawn until it has that class
    ("close to the trousers": the trousers are the upper's colour, varied by a few grey levels)."""
    if appearance_class is not None and appearance_class not in CLASSES:
        raise ValueError(f"appearance class {appearance_class!r}: expected one of {', '.join(CLASSES)}")
    if appearance_class == "close to the trousers":
        shoe = SHOE_PALETTE[_pick(rng, [s.weight for s in SHOE_PALETTE])]
        tint = np.clip(np.asarray(shoe.upper) + rng.integers(-8, 9, 3), 0, 255)
        return PersonLook(shoe, tuple(int(x) for x in tint), "matching the shoes")
    for _ in range(1000):
        cands = [s for s in SHOE_PALETTE if appearance_class is None or s.shade_class == appearance_class]
        shoe = cands[_pick(rng, [s.weight for s in cands])]
        k = _pick(rng, [w for _, _, w in TROUSER_PALETTE])
        look = PersonLook(shoe, TROUSER_PALETTE[k][1], TROUSER_PALETTE[k][0])
        if appearance_class is None or look.appearance_class == appearance_class:
            return look
    raise RuntimeError(f"no pair of class {appearance_class!r} in the palettes")  # pragma: no cover


def make_floor(kind: str, rng: np.random.Generator) -> tuple[NDArray[np.uint8], float]:
    """A floor texture (H, W, 3) uint8 BGR of ``size`` metres per side, and ``size`` [m]: "tiles", "wood", "carpet"."""
    n = FLOOR_PX_PER_M
    if kind == "tiles":
        base = np.array([[205, 205, 200], [170, 188, 200], [120, 122, 125], [225, 225, 222]][rng.integers(4)], float)
        tile = base + rng.normal(0.0, 4.0, (n, n, 1)) + rng.normal(0.0, 3.0, (n, n, 3))
        # two 0.5 m tiles per metre, each a slightly different shade, 4 px (3 cm) grout of a darker grey
        half = n // 2
        for i in range(2):
            for j in range(2):
                tile[i * half:(i + 1) * half, j * half:(j + 1) * half] *= 1.0 + rng.normal(0.0, 0.03)
        grout = base * 0.6
        for g in (0, half):
            tile[g:g + 3, :] = grout
            tile[:, g:g + 3] = grout
        return np.clip(tile, 0, 255).astype(np.uint8), 1.0
    if kind == "wood":
        tile = np.zeros((n, n, 3))
        plank = n // 8  # 12.5 cm planks along world x (texture columns)
        for k in range(8):
            colour = np.array([75 + rng.uniform(-15, 20), 110 + rng.uniform(-20, 25), 150 + rng.uniform(-25, 30)])
            u = np.arange(n)[None, :]
            grain = 8.0 * np.sin(2 * np.pi * (u / rng.uniform(20, 60) + rng.uniform(0, 1, (plank, 1))))
            rows = slice(k * plank, (k + 1) * plank)
            tile[rows] = colour + grain[..., None] + rng.normal(0.0, 4.0, (plank, n, 1))
            tile[k * plank, :] = colour * 0.45  # the gap between planks
        return np.clip(tile, 0, 255).astype(np.uint8), 1.0
    if kind == "carpet":
        bases = [[90, 60, 50], [60, 60, 110], [70, 90, 70], [95, 95, 100]]
        base = np.array(bases[rng.integers(len(bases))], float)
        accent = np.array(bases[rng.integers(len(bases))], float) * rng.uniform(0.5, 1.4)
        v, u = np.mgrid[0:n, 0:n] / n
        # diamonds every 25 cm with a ring of the accent colour
        d = np.abs(((u * 4) % 1) - 0.5) + np.abs(((v * 4) % 1) - 0.5)
        ring = ((d > 0.3) & (d < 0.4))[..., None]
        tile = np.where(ring, accent, base) + rng.normal(0.0, 9.0, (n, n, 1)) + rng.normal(0.0, 5.0, (n, n, 3))
        return np.clip(tile, 0, 255).astype(np.uint8), 1.0
    raise ValueError(f"floor kind {kind!r}: expected tiles, wood or carpet")


def _shoe_boxes(box: Box, shoe: ShoeLook) -> list[Box]:
    """The boxes of one decorated shoe at the plain shoe ``box`` (module doc)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    out = [
        Box(box.x, box.y, box.yaw, box.length, box.width, box.height, shoe.upper, box.owner),
        Box(box.x, box.y, box.yaw, box.length + 2 * SOLE_MARGIN_M, box.width + 2 * SOLE_MARGIN_M,
            min(SOLE_HEIGHT_M, box.height), shoe.sole, box.owner),
    ]
    if shoe.lace is not None:  # from the middle towards the toe
        off = 0.12 * box.length
        out.append(Box(box.x + off * c, box.y + off * s, box.yaw, 0.35 * box.length, 0.35 * box.width,
                       box.height + 0.004, shoe.lace, box.owner))
    if shoe.logo is not None:  # a patch on each side, behind the middle
        off = -0.15 * box.length
        out.append(Box(box.x + off * c, box.y + off * s, box.yaw, 0.25 * box.length, box.width + 0.004,
                       0.6 * box.height, shoe.logo, box.owner))
    return out


class RealisticLook:
    """The realistic look of one prepared run (module doc): people's looks, floor, clutter, per-frame effects."""

    def __init__(self, run: PreparedRun, config: SimConfig) -> None:
        self.run = run
        self.settings = config.camera.realistic
        self.jpeg_quality = int(self.settings.jpeg_quality)
        self.people_config = config.people
        # people and the room from their own streams: forcing the target's class changes neither the room nor the
        # others' looks
        rng = np.random.default_rng(np.random.SeedSequence(int(run.seed), spawn_key=(APPEARANCE_STREAM, 0)))
        room = np.random.default_rng(np.random.SeedSequence(int(run.seed), spawn_key=(APPEARANCE_STREAM, 1)))
        target = run.scenario.target_id
        self.people: dict[int, PersonLook] = {}
        for w in sorted(run.scenario.walkers, key=lambda w: w.person_id):
            if w.person_id != target:
                self.people[w.person_id] = draw_person_look(rng)
        target_rng = np.random.default_rng(np.random.SeedSequence(int(run.seed), spawn_key=(APPEARANCE_STREAM, 2)))
        if run.scenario.walkers:  # the calibration session has nobody
            self.people[target] = draw_person_look(target_rng, self.settings.target_class)
        kind = self.settings.floor
        if kind == "random":
            kind = ("tiles", "wood", "carpet")[int(room.integers(3))]
        self.floor_kind = kind
        self.floor_tile, self.floor_tile_size = make_floor(kind, room)
        self.clutter = self._make_clutter(room) if self.settings.floor_clutter else []
        self._vignette: NDArray[np.float32] | None = None

    # ------------------------------------------------------------------ per run
    def _make_clutter(self, rng: np.random.Generator) -> list[Box]:
        """A bag, a cable and a mat beside the target's path (0.45-0.8 m to its side), in shoe-like colours; none in
        a scenario without people (the calibration session: no path to put them beside)."""
        if not self.run.scenario.walkers:
            return []
        target = self.run.scenario.target
        length = float(np.asarray(target.centre_arc(self.run.duration_s)))  # what he walks in the run [m]
        dark = [s.upper for s in SHOE_PALETTE if s.shade_class == "dark"]
        out = []
        for k, (name, size) in enumerate((("bag", (0.38, 0.16, 0.25)), ("cable", (1.6, 0.012, 0.008)),
                                          ("mat", (0.8, 0.5, 0.008)))):
            s_arc = rng.uniform(0.15, 0.85) * length
            p = target.path.point(np.array([s_arc]))[0]
            tg = target.path.tangent(np.array([s_arc]))[0]
            side = rng.choice([-1.0, 1.0]) * rng.uniform(0.45, 0.8)
            x, y = p[0] - side * tg[1], p[1] + side * tg[0]
            yaw = float(np.arctan2(tg[1], tg[0]) + rng.uniform(-0.5, 0.5))
            if name == "cable":
                colour = (20, 20, 20) if rng.random() < 0.6 else (225, 225, 225)
            else:
                colour = dark[int(rng.integers(len(dark)))] if rng.random() < 0.7 else \
                    SHOE_PALETTE[int(rng.integers(len(SHOE_PALETTE)))].upper
            del k
            out.append(Box(float(x), float(y), yaw, *size, colour, f"clutter:{name}"))
        return out

    def describe(self, person_id: int) -> dict:
        """The look of ``person_id`` as a JSON-ready dict."""
        p = self.people[person_id]
        return {"look": "realistic", "shoes": p.shoe.name, "shoe_upper": list(p.shoe.upper),
                "sole": list(p.shoe.sole), "trousers": p.trouser_name, "trouser_colour": list(p.trousers),
                "appearance_class": p.appearance_class, "floor": self.floor_kind}

    def reference_patch(self, person_id: int, size_px: int = 32, noise_sigma: float = 3.0,
                        seed: int = 7) -> NDArray[np.uint8]:
        """The "given" look of a person's shoes: a (size, size, 3) uint8 patch, upper, sole and laces in rows by
        their share of a shoe's visible area from above and behind (upper ~70 %, sole ~20 %, laces ~10 %), each
        under the renderer's shading range widened by the camera's exposure range (0.8 ``AMBIENT`` … 1.2 across
        the columns, saturating), with Gaussian noise."""
        from fusetrack.sim.camera import AMBIENT

        shoe = self.people[person_id].shoe
        parts = [(shoe.upper, 0.7), (shoe.sole, 0.2), (shoe.lace or shoe.upper, 0.1)]
        rows = np.concatenate([np.repeat(np.asarray(c, float)[None], max(1, round(f * size_px)), 0)
                               for c, f in parts])[:size_px]
        # the shading range, widened by the exposure range (light drift and auto-exposure, ±20 %)
        shade = np.linspace(0.8 * AMBIENT, 1.2, size_px)[None, :, None]
        img = rows[:, None, :] * shade
        rng = np.random.default_rng(seed)
        return np.clip(img + rng.normal(0.0, noise_sigma, img.shape), 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------ per frame
    def dress(self, scene: Scene) -> Scene:
        """``scene`` with the people's shoes decorated and trousers recoloured, the floor and the floor clutter."""
        cylinders = []
        for c in scene.cylinders:
            pid = _person_of(c.owner)
            if pid is not None and pid in self.people:
                c = Cylinder(c.x, c.y, c.radius, c.z0, c.z1, self.people[pid].trousers, c.owner)
            cylinders.append(c)
        boxes: list[Box] = []
        for b in scene.boxes:
            pid = _person_of(b.owner)
            boxes += _shoe_boxes(b, self.people[pid].shoe) if pid in self.people else [b]
        # the faces too (the calibration board): a Scene rebuilt without them lost the board
        return Scene(walls=scene.walls, cylinders=cylinders, boxes=boxes + self.clutter, faces=scene.faces,
                     floor_tile=self.floor_tile, floor_tile_size=self.floor_tile_size, light=scene.light)

    def effects(self, t_s: float) -> FrameEffects:
        """The camera effects of the frame at ``t_s`` [s] (shadows and blur of every walker's shoes)."""
        shoes_now, shoes_before, swinging = [], [], []
        dt = float(self.settings.exposure_s)
        for w in self.run.scenario.walkers:
            _, now = w.parts(t_s)
            _, before = w.parts(t_s - dt) if dt > 0 else (None, now)
            _, sw = w.feet(np.array([t_s]))
            shoes_now += now
            shoes_before += before
            swinging += [bool(x) for x in sw[0]]
        return FrameEffects(self, shoes_now, shoes_before, swinging)

    def vignette(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """Brightness factor (H, W, 1) float32: 1 at the centre, 1 − vignetting in the corners (r² fall-off)."""
        if self._vignette is None or self._vignette.shape[:2] != shape:
            h, w = shape
            v, u = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((u - (w - 1) / 2) ** 2 + (v - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
            self._vignette = (1.0 - float(self.settings.vignetting) * r2)[..., None].astype(np.float32)
        return self._vignette


def _person_of(owner: str) -> int | None:
    if owner.startswith("person:"):
        try:
            return int(owner.split(":", 1)[1])
        except ValueError:
            return None
    return None


class FrameEffects:
    """The hooks of :meth:`fusetrack.sim.camera.SimCamera.render` for one frame (module doc)."""

    def __init__(self, look: RealisticLook, shoes: list[Box], shoes_before: list[Box], swinging: list[bool]) -> None:
        self.look, self.shoes, self.before, self.swinging = look, shoes, shoes_before, swinging

    def _floor_xy(self, frame: Any, i0: int, i1: int, j0: int, j1: int) -> NDArray[np.float64]:
        """World floor points (h, w, 2) [m] seen by canvas pixels [i0:i1, j0:j1] (NaN where the ray goes up)."""
        xn, yn = frame.xn[j0:j1].astype(np.float64), frame.yn[i0:i1].astype(np.float64)
        d = (frame.rot[:, 0][None, None, :] * xn[None, :, None] + frame.rot[:, 1][None, None, :] * yn[:, None, None]
             + frame.rot[:, 2][None, None, :])
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d[..., 2] < -1e-9, -frame.o[2] / d[..., 2], np.nan)
        return frame.o[None, None, :2] + s[..., None] * d[..., :2]

    def _canvas_box(
        self, frame: Any, pts_world: NDArray[np.float64], grow: int = 0
    ) -> tuple[int, int, int, int] | None:
        """Canvas bounding box (i0, i1, j0, j1) of world points (N, 3), grown by ``grow`` px; None if not ahead."""
        pc = frame.to_cam(pts_world)
        if np.any(pc[:, 2] < 0.05):
            return None
        pix = frame.to_pixels(pc)
        j0, i0 = (np.floor(pix.min(axis=0)) - grow).astype(int)
        j1, i1 = (np.ceil(pix.max(axis=0)) + grow + 1).astype(int)
        j0, i0, j1, i1 = max(j0, 0), max(i0, 0), min(j1, frame.wc), min(i1, frame.hc)
        if j0 >= j1 or i0 >= i1:
            return None
        return i0, i1, j0, j1

    def on_floor(self, frame: Any) -> None:
        """A soft contact shadow: the floor darkened by ``shadow_strength`` at a shoe's edge, fading with distance
        (Gaussian, σ 3 cm) outside its footprint."""
        k = float(self.look.settings.shadow_strength)
        if k <= 0.0:
            return
        sigma, reach = 0.03, 0.10
        for b in self.shoes:
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            hl, hw = 0.5 * b.length + reach, 0.5 * b.width + reach
            corners = np.array([[b.x + a * hl * c - e * hw * s, b.y + a * hl * s + e * hw * c, 0.0]
                                for a in (-1, 1) for e in (-1, 1)])
            box = self._canvas_box(frame, corners, 1)
            if box is None:
                continue
            i0, i1, j0, j1 = box
            xy = self._floor_xy(frame, i0, i1, j0, j1)
            dx, dy = xy[..., 0] - b.x, xy[..., 1] - b.y
            along, across = dx * c + dy * s, -dx * s + dy * c
            out = np.hypot(np.maximum(np.abs(along) - 0.5 * b.length, 0), np.maximum(np.abs(across) - 0.5 * b.width, 0))
            factor = 1.0 - k * np.exp(-0.5 * (out / sigma) ** 2)
            factor = np.where(np.isfinite(factor), factor, 1.0)
            sub = frame.canvas[i0:i1, j0:j1]
            sub[:] = np.clip(np.rint(sub * factor[..., None]), 0, 255).astype(np.uint8)

    def on_canvas(self, frame: Any) -> None:
        """Motion blur of each swinging shoe: its canvas region averaged along its image motion over the shutter."""
        import cv2

        for b, b0, sw in zip(self.shoes, self.before, self.swinging, strict=False):
            if not sw:
                continue
            pc = frame.to_cam(np.array([[b.x, b.y, 0.5 * b.height], [b0.x, b0.y, 0.5 * b0.height]]))
            if np.any(pc[:, 2] < 0.05):
                continue
            p = frame.to_pixels(pc)
            motion = p[0] - p[1]
            n = int(round(float(np.hypot(*motion))))
            if n < 2:
                continue
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            hl, hw = 0.5 * b.length + 0.02, 0.5 * b.width + 0.02
            corners = np.array([[bx + a * hl * c - e * hw * s, by + a * hl * s + e * hw * c, z]
                                for bx, by in ((b.x, b.y), (b0.x, b0.y)) for a in (-1, 1) for e in (-1, 1)
                                for z in (0.0, b.height + 0.01)])
            box = self._canvas_box(frame, corners, n)
            if box is None:
                continue
            i0, i1, j0, j1 = box
            kernel = np.zeros((2 * n + 1, 2 * n + 1), np.float32)
            for t in np.linspace(-0.5, 0.5, 2 * n + 1):  # a line through the centre along the motion
                kernel[int(round(n + t * motion[1])), int(round(n + t * motion[0]))] = 1.0
            kernel /= kernel.sum()
            sub = frame.canvas[i0:i1, j0:j1]
            sub[:] = cv2.filter2D(sub, -1, kernel, borderType=cv2.BORDER_REFLECT)

    def on_image(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Auto-exposure (a gain towards ``EXPOSURE_TARGET`` mean grey, partly: ``auto_exposure``) and vignetting."""
        import cv2

        st = self.look.settings
        mean = float(np.mean(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)))
        gain = (EXPOSURE_TARGET / max(mean, 1.0)) ** float(st.auto_exposure)
        gain = float(np.clip(gain, *EXPOSURE_GAIN_RANGE))
        factor = self.look.vignette(image.shape[:2]) * np.float32(gain)
        return cv2.convertScaleAbs(image.astype(np.float32) * factor)
