"""Embedded synthetic scenes: labelled ground-truth meshes, deterministic from a seed.

The default scene ("house") follows the paper's synthetic House (§4.1, Table 1): a 16 × 8 × 12 m
house with a gable roof whose eaves overhang the walls, a balcony slab overhanging the south
façade, an inset doorway and an attached garage, in a 50 × 50 × 30 m scene with trees (crowns
over trunks), two neighbouring buildings, a main road crossing the scene, cars on the roadside
and in front of the house, lawn elsewhere. "lshape" is a smaller scene with an L-shaped,
flat-roofed building beside a road, so nothing is tuned to one geometry. "random" draws
randomised layouts (roof shapes, colours, roads, vegetation, cars) for training data.
"farm" is a long, low farm building (about 60 × 16 m, walls 5 m, ridge 9 m, gable roof with
0.8 m overhangs) with a road along it and trees beside it: the case where a large candidate set
tests the planner. "random_large" draws one large or long target building (footprints 30–80 m,
low or high, gable roofs with overhangs or flat roofs with cornices) with a road and trees
beside it, for planner benchmarks at scale. The two were added as new names so that the older
scenes and seeds stay byte-identical.

Scenes are triangle meshes with a label, an object instance and a base colour per face. Objects
are unions of closed primitives (boxes, prisms, cylinders, spheres); where two primitives touch,
their shared faces lie inside the solid and can never be seen — evaluation code must sample the
ground-truth surface where it is visible from free space, not every face.

Seeds jitter sizes and positions a little (and the "random" layout entirely); seed 0 of "house"
is the canonical scene used by missions/house.toml.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
from plyfile import PlyData, PlyElement

from planning import labels as L
from planning.errors import InputError
from planning.io_util import atomic_path

SCENE_NAMES = ("house", "lshape", "random", "farm", "random_large")


@dataclass(frozen=True, eq=False)
class SyntheticScene:
    """Ground truth of a synthetic site. Arrays: see module docstring and docs/CONTRACTS.md."""

    name: str
    seed: int
    vertices: np.ndarray          # (n, 3) float64, ENU metres
    triangles: np.ndarray         # (m, 3) int32
    face_labels: np.ndarray       # (m,) uint8
    face_instance: np.ndarray     # (m,) int32, 0 = terrain
    face_colors: np.ndarray       # (m, 3) uint8 base albedo
    target_instance: int
    target_seed_enu: np.ndarray   # (3,) a point on the target's roof
    extent_min: np.ndarray        # (3,)
    extent_max: np.ndarray        # (3,)

    # ------------------------------------------------------------------ queries
    def raycasting_scene(self):
        """open3d RaycastingScene over the whole mesh (geometry id 0; primitive id = face)."""
        rs = o3d.t.geometry.RaycastingScene()
        rs.add_triangles(o3d.core.Tensor(self.vertices.astype(np.float32)),
                         o3d.core.Tensor(self.triangles.astype(np.uint32)))
        return rs

    def face_normals(self) -> np.ndarray:
        v = self.vertices[self.triangles]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    def face_areas(self) -> np.ndarray:
        v = self.vertices[self.triangles]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def sample_surface(self, spacing_m: float, mask: np.ndarray | None = None,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Area-uniform random samples, about one per ``spacing_m``² of surface.

        Returns points (k, 3), normals (k, 3), face index (k,). ``mask`` selects faces.
        """
        faces = np.flatnonzero(np.ones(len(self.triangles), bool) if mask is None else mask)
        area = self.face_areas()[faces]
        rng = np.random.default_rng(seed)
        count = rng.poisson(area / spacing_m**2)
        face = np.repeat(faces, count)
        r1, r2 = rng.random(len(face)), rng.random(len(face))
        s = np.sqrt(r1)
        a, b, c = (self.vertices[self.triangles[face, i]] for i in range(3))
        pts = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
        return pts, self.face_normals()[face], face

    # ------------------------------------------------------------------ I/O
    def to_ply(self, path: str | Path) -> None:
        """Mesh PLY: vertex x y z; face vertex_indices, label, instance, red green blue.
        Scene metadata in comments (name, seed, target, extent)."""
        vert = np.empty(len(self.vertices), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
        vert["x"], vert["y"], vert["z"] = self.vertices.T
        face = np.empty(len(self.triangles), dtype=[("vertex_indices", "i4", (3,)),
                                                    ("label", "u1"), ("instance", "i4"),
                                                    ("red", "u1"), ("green", "u1"),
                                                    ("blue", "u1")])
        face["vertex_indices"] = self.triangles
        face["label"] = self.face_labels
        face["instance"] = self.face_instance
        face["red"], face["green"], face["blue"] = self.face_colors.T
        comments = [f"scene {self.name}", f"seed {self.seed}",
                    f"target_instance {self.target_instance}",
                    "target_seed_enu " + " ".join(f"{v:.4f}" for v in self.target_seed_enu),
                    "extent_min " + " ".join(f"{v:.4f}" for v in self.extent_min),
                    "extent_max " + " ".join(f"{v:.4f}" for v in self.extent_max)]
        with atomic_path(path) as tmp:
            PlyData([PlyElement.describe(vert, "vertex"), PlyElement.describe(face, "face")],
                    byte_order="<", comments=comments).write(str(tmp))

    @classmethod
    def from_ply(cls, path: str | Path) -> "SyntheticScene":
        src = str(path)
        try:
            ply = PlyData.read(src)
            v, f = ply["vertex"].data, ply["face"].data
        except FileNotFoundError:
            raise InputError("ground-truth mesh not found", source=src) from None
        except Exception as e:
            raise InputError(f"not a readable mesh PLY with vertex and face elements ({e})",
                             source=src) from None
        missing = [k for k in ("vertex_indices", "label") if k not in (f.dtype.names or ())]
        if missing:
            raise InputError(f"face properties missing: {', '.join(missing)}", source=src)
        meta = {}
        for c in ply.comments:
            key, _, rest = c.partition(" ")
            meta[key] = rest
        tri = np.stack(f["vertex_indices"]).astype(np.int32).reshape(-1, 3)
        vertices = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
        names = f.dtype.names
        colors = (np.stack([f["red"], f["green"], f["blue"]], axis=1).astype(np.uint8)
                  if "red" in names else L.colors_for(f["label"]))
        vec = lambda k, d: np.array([float(x) for x in meta[k].split()]) if k in meta else d
        return cls(name=meta.get("scene", Path(src).stem), seed=int(meta.get("seed", 0)),
                   vertices=vertices, triangles=tri, face_labels=f["label"].astype(np.uint8),
                   face_instance=(f["instance"].astype(np.int32) if "instance" in names
                                  else np.zeros(len(tri), np.int32)),
                   face_colors=colors, target_instance=int(meta.get("target_instance", -1)),
                   target_seed_enu=vec("target_seed_enu", np.full(3, np.nan)),
                   extent_min=vec("extent_min", vertices.min(axis=0)),
                   extent_max=vec("extent_max", vertices.max(axis=0)))


# ---------------------------------------------------------------------------------------------
# Construction


@dataclass
class _Builder:
    """Accumulates closed primitives with a label, instance and colour per face."""

    rng: np.random.Generator
    verts: list = field(default_factory=list)
    tris: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    inst: list = field(default_factory=list)
    cols: list = field(default_factory=list)
    n: int = 0
    next_instance: int = 1

    def new_instance(self) -> int:
        self.next_instance += 1
        return self.next_instance - 1

    def add(self, v: np.ndarray, t: np.ndarray, label: int, instance: int, color) -> None:
        self.verts.append(np.asarray(v, float))
        self.tris.append(np.asarray(t, np.int64) + self.n)
        self.n += len(v)
        k = len(t)
        self.labels.append(np.full(k, label, np.uint8))
        self.inst.append(np.full(k, instance, np.int32))
        self.cols.append(np.tile(np.asarray(color, np.uint8), (k, 1)))

    def add_o3d(self, mesh, label, instance, color) -> None:
        self.add(np.asarray(mesh.vertices), np.asarray(mesh.triangles), label, instance, color)

    def box(self, lo, hi, label, instance, color) -> None:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        m = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
        m.translate(lo)
        self.add_o3d(m, label, instance, color)

    def gable_roof(self, lo, hi, ridge_z, axis, label, instance, color) -> None:
        """Closed prism: base rectangle lo..hi at z = lo[2], ridge along ``axis`` (0 = x)."""
        x0, y0, z0 = lo
        x1, y1 = hi[0], hi[1]
        if axis == 0:
            ym = 0.5 * (y0 + y1)
            v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
                 (x0, ym, ridge_z), (x1, ym, ridge_z)]
            t = [(0, 2, 1), (0, 3, 2),            # bottom (down)
                 (0, 1, 5), (0, 5, 4),            # south slope
                 (3, 4, 5), (3, 5, 2),            # north slope
                 (0, 4, 3), (1, 2, 5)]            # gables
        else:
            xm = 0.5 * (x0 + x1)
            v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
                 (xm, y0, ridge_z), (xm, y1, ridge_z)]
            t = [(0, 2, 1), (0, 3, 2),
                 (1, 2, 5), (1, 5, 4),            # east slope
                 (0, 4, 5), (0, 5, 3),            # west slope
                 (0, 1, 4), (2, 3, 5)]            # gables
        self.add(np.array(v), np.array(t), label, instance, color)

    def tree(self, x, y, trunk_h, crown_r) -> None:
        inst = self.new_instance()
        trunk = o3d.geometry.TriangleMesh.create_cylinder(0.25, trunk_h + crown_r * 0.5,
                                                          resolution=10, split=1)
        trunk.translate((x, y, (trunk_h + crown_r * 0.5) / 2))
        self.add_o3d(trunk, L.TREE, inst, (95, 70, 45))
        crown = o3d.geometry.TriangleMesh.create_sphere(crown_r, resolution=10)
        # Slightly irregular crown: squash vertically, jitter radius per vertex.
        v = np.asarray(crown.vertices)
        v *= (1.0 + 0.12 * self.rng.standard_normal((len(v), 1))).clip(0.8, 1.25)
        v[:, 2] *= 0.85
        crown.vertices = o3d.utility.Vector3dVector(v + (x, y, trunk_h + crown_r * 0.85))
        g = self.rng.integers(90, 140)
        self.add_o3d(crown, L.TREE, inst, (30, g, 40))

    def car(self, x, y, heading_deg) -> None:
        inst = self.new_instance()
        color = self.rng.choice([(180, 20, 20), (20, 40, 150), (220, 220, 225), (30, 30, 30),
                                 (200, 170, 40), (110, 110, 120)])
        for lo, hi in (((-2.25, -0.9, 0.15), (2.25, 0.9, 0.95)),    # body
                       ((-1.2, -0.8, 0.95), (1.1, 0.8, 1.5))):      # cabin
            m = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
            m.translate(lo)
            m.rotate(o3d.geometry.get_rotation_matrix_from_xyz((0, 0, np.radians(heading_deg))),
                     center=(0, 0, 0))
            m.translate((x, y, 0))
            self.add_o3d(m, L.CAR, inst, color)

    def ground(self, x0, x1, y0, y1, label_at, cell_m=1.0) -> None:
        """Terrain at z = 0 as a grid of cells, label by cell centre (instance 0)."""
        xs = np.arange(x0, x1 + 1e-9, cell_m)
        ys = np.arange(y0, y1 + 1e-9, cell_m)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        nx, ny = len(xs), len(ys)
        v = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
        idx = np.arange(nx * ny).reshape(nx, ny)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        t = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        cx = 0.5 * (v[t[:, 0], 0] + v[t[:, 2], 0])
        cy = 0.5 * (v[t[:, 0], 1] + v[t[:, 2], 1])
        lab = label_at(cx, cy).astype(np.uint8)
        base = {L.STREET: (85, 85, 90), L.LOW_VEGETATION: (95, 150, 60), L.OTHER: (150, 140, 120),
                L.WATER: (40, 80, 140)}
        cols = np.array([base.get(int(x), (120, 120, 120)) for x in range(256)], np.uint8)[lab]
        self.verts.append(v)
        self.tris.append(t + self.n)
        self.n += len(v)
        self.labels.append(lab)
        self.inst.append(np.zeros(len(t), np.int32))
        self.cols.append(cols)

    def finish(self, name, seed, target_instance, target_seed, extent_min, extent_max):
        return SyntheticScene(
            name=name, seed=seed, vertices=np.concatenate(self.verts),
            triangles=np.concatenate(self.tris).astype(np.int32),
            face_labels=np.concatenate(self.labels), face_instance=np.concatenate(self.inst),
            face_colors=np.concatenate(self.cols), target_instance=target_instance,
            target_seed_enu=np.asarray(target_seed, float),
            extent_min=np.asarray(extent_min, float), extent_max=np.asarray(extent_max, float))


def _gable_house(b: _Builder, x0, y0, length, width, wall_h, ridge_h, overhang, axis,
                 wall_color, roof_color, label=L.BUILDING) -> int:
    inst = b.new_instance()
    b.box((x0, y0, 0), (x0 + length, y0 + width, wall_h), label, inst, wall_color)
    b.gable_roof((x0 - overhang, y0 - overhang, wall_h),
                 (x0 + length + overhang, y0 + width + overhang), ridge_h, axis, label, inst,
                 roof_color)
    return inst


def _house_scene(seed: int) -> SyntheticScene:
    rng = np.random.default_rng(seed)
    j = (lambda s: 0.0) if seed == 0 else (lambda s: float(rng.uniform(-s, s)))
    b = _Builder(rng=np.random.default_rng(seed + 1000))
    road_y0, road_y1 = -19.0 + j(1), -12.0 + j(1)                 # main road, along x

    def ground_label(x, y):
        lab = np.full(x.shape, L.LOW_VEGETATION)
        lab[(y >= road_y0) & (y <= road_y1)] = L.STREET
        # Driveway from the garage to the road.
        lab[(x >= 9.0) & (x <= 13.0) & (y > road_y1) & (y <= -3.5)] = L.STREET
        return lab

    b.ground(-25, 25, -25, 25, ground_label)

    # Target house: 16 x 8 m footprint, walls 7 m, ridge at 12 m along x, eaves 0.6 m.
    hx0, hy0, wall_h, ridge = -8.0, -4.0, 7.0, 12.0
    inst = b.new_instance()
    wall, roof = (225, 215, 190), (150, 60, 45)
    # Body split around an inset doorway (1.4 m wide, 2.4 m high, 0.9 m deep) in the south wall.
    dx0, dx1, depth, door_h = -3.7, -2.3, 0.9, 2.4
    b.box((hx0, hy0 + depth, 0), (hx0 + 16, hy0 + 8, wall_h), L.BUILDING, inst, wall)
    b.box((hx0, hy0, 0), (dx0, hy0 + depth, wall_h), L.BUILDING, inst, wall)
    b.box((dx1, hy0, 0), (hx0 + 16, hy0 + depth, wall_h), L.BUILDING, inst, wall)
    b.box((dx0, hy0, door_h), (dx1, hy0 + depth, wall_h), L.BUILDING, inst, wall)
    b.gable_roof((hx0 - 0.6, hy0 - 0.6, wall_h), (hx0 + 16.6, hy0 + 8.6), ridge, 0,
                 L.BUILDING, inst, roof)
    # Balcony slab overhanging the south facade at first-floor level, with a parapet.
    bx0, bx1 = 0.0, 5.5
    b.box((bx0, hy0 - 1.6, 3.0), (bx1, hy0, 3.25), L.BUILDING, inst, (190, 190, 185))
    b.box((bx0, hy0 - 1.6, 3.25), (bx1, hy0 - 1.45, 4.1), L.BUILDING, inst, (190, 190, 185))
    # Attached garage on the east side, flat roof at 3 m.
    b.box((8.0, -4.0, 0), (13.0, 2.0, 3.0), L.BUILDING, inst, (205, 200, 185))
    target = inst

    # Neighbouring buildings (prohibited airspace in the B / BCS variants).
    _gable_house(b, -23.0 + j(0.5), 8.0 + j(1), 10.0, 8.0, 6.0 + j(0.5), 9.5, 0.4, 0,
                 (200, 200, 205), (90, 90, 100))
    inst_n = b.new_instance()
    b.box((12.0 + j(1), 12.0 + j(1), 0), (22.0, 21.0, 8.0 + j(1)), L.BUILDING, inst_n,
          (170, 160, 150))

    # Trees: one in front of the south facade (hides part of it), others around.
    for x, y, h, r in ((-6.5, -9.0, 3.0, 2.4), (-19.0, -4.0, 4.0, 3.2), (4.0, 10.5, 3.5, 2.8),
                       (18.0, 4.0, 3.0, 2.5), (-12.0, 16.0, 4.0, 3.0), (21.0, -23.0, 3.0, 2.2)):
        b.tree(x + j(0.7), y + j(0.7), h + j(0.4), r + j(0.3))
    # Cars on the roadside and in front of the house (on the driveway).
    for x, y, hd in ((-14.0, road_y1 - 1.3, 0.0), (6.0, road_y1 - 1.3, 180.0),
                     (16.0, road_y0 + 1.3, 0.0), (11.0, -7.5, 90.0)):
        b.car(x + j(0.8), y, hd)

    return b.finish("house", seed, target, (0.0, 0.0, ridge - 0.1),
                    (-25, -25, 0), (25, 25, 30))


def _lshape_scene(seed: int) -> SyntheticScene:
    rng = np.random.default_rng(seed)
    j = (lambda s: 0.0) if seed == 0 else (lambda s: float(rng.uniform(-s, s)))
    b = _Builder(rng=np.random.default_rng(seed + 2000))
    road_x0, road_x1 = 9.0 + j(0.5), 15.0 + j(0.5)               # road along y, east side

    def ground_label(x, y):
        lab = np.full(x.shape, L.LOW_VEGETATION)
        lab[(x >= road_x0) & (x <= road_x1)] = L.STREET
        lab[(x >= -12) & (x <= 8) & (y >= -14) & (y <= -9)] = L.OTHER   # paved yard
        return lab

    b.ground(-20, 20, -20, 20, ground_label)
    inst = b.new_instance()
    h = 9.0 + j(1.0)
    wall, roof, cornice = (205, 185, 160), (120, 120, 125), (170, 160, 150)
    # L: a 14 x 6 m wing along x and a 6 x 10 m wing along y.
    b.box((-10.0, -6.0, 0), (4.0, 0.0, h), L.BUILDING, inst, wall)
    b.box((-10.0, 0.0, 0), (-4.0, 10.0, h), L.BUILDING, inst, wall)
    # Flat roof slab with a 0.5 m overhanging cornice.
    b.box((-10.5, -6.5, h), (4.5, 0.5, h + 0.4), L.BUILDING, inst, cornice)
    b.box((-10.5, 0.5, h), (-3.5, 10.5, h + 0.4), L.BUILDING, inst, cornice)
    b.box((-8.0, -4.0, h + 0.4), (-6.0, -2.0, h + 1.6), L.BUILDING, inst, roof)  # roof box
    target = inst
    b.tree(0.0 + j(0.5), 6.0 + j(0.5), 3.5, 2.6)
    b.tree(-15.0, -13.0, 3.0, 2.2)
    b.car(12.0, -5.0 + j(2), 90.0)
    b.car(2.0, -11.5, 0.0)
    return b.finish("lshape", seed, target, (-7.0, 5.0, h + 0.4 - 0.05), (-20, -20, 0),
                    (20, 20, 25))


def _random_scene(seed: int) -> SyntheticScene:
    """Randomised layout for segmentation training data (never the House itself)."""
    rng = np.random.default_rng(seed)
    b = _Builder(rng=np.random.default_rng(seed + 3000))
    half = 30.0
    roads = []
    for _ in range(rng.integers(1, 3)):
        axis = int(rng.integers(0, 2))
        c = float(rng.uniform(-half + 5, half - 5))
        w = float(rng.uniform(4, 9))
        roads.append((axis, c - w / 2, c + w / 2))

    def ground_label(x, y):
        lab = np.full(x.shape, L.LOW_VEGETATION)
        paved = rng.random() < 0.3
        if paved:
            lab[:] = L.OTHER
        for axis, a0, a1 in roads:
            coord = x if axis == 0 else y
            lab[(coord >= a0) & (coord <= a1)] = L.STREET
        return lab

    b.ground(-half, half, -half, half, ground_label)

    def on_road(x, y, pad):
        return any(a0 - pad <= (x if axis == 0 else y) <= a1 + pad for axis, a0, a1 in roads)

    placed: list[tuple[float, float, float, float]] = []
    first = None
    for _ in range(int(rng.integers(2, 6))):
        for _try in range(20):
            lx, wy = rng.uniform(6, 18), rng.uniform(5, 12)
            x0, y0 = rng.uniform(-half + 2, half - 2 - lx), rng.uniform(-half + 2, half - 2 - wy)
            boxes = [(x0, y0, x0 + lx, y0 + wy)]
            if any(on_road(px, py, 1.0) for px in (x0, x0 + lx) for py in (y0, y0 + wy)):
                continue
            if any(not (x0 > q[2] + 2 or x0 + lx < q[0] - 2 or y0 > q[3] + 2
                        or y0 + wy < q[1] - 2) for q in placed):
                continue
            placed += boxes
            wall = tuple(int(c) for c in rng.integers(120, 240, 3))
            roof = tuple(int(c) for c in rng.choice([(150, 60, 45), (90, 90, 100), (60, 60, 65),
                                                     (170, 100, 60), (120, 130, 110)]))
            wh = float(rng.uniform(3, 12))
            if rng.random() < 0.55:
                inst = _gable_house(b, x0, y0, lx, wy, wh, wh + rng.uniform(2, 5),
                                    rng.uniform(0.2, 0.8), int(rng.integers(0, 2)), wall, roof)
            else:
                inst = b.new_instance()
                b.box((x0, y0, 0), (x0 + lx, y0 + wy, wh), L.BUILDING, inst, wall)
                b.box((x0 - 0.3, y0 - 0.3, wh), (x0 + lx + 0.3, y0 + wy + 0.3, wh + 0.3),
                      L.BUILDING, inst, roof)
            if first is None:
                first = (inst, (x0 + lx / 2, y0 + wy / 2, wh))
            break
    for _ in range(int(rng.integers(2, 12))):
        x, y = rng.uniform(-half + 3, half - 3, 2)
        if not on_road(x, y, 1.0) and not any(q[0] - 3 < x < q[2] + 3 and q[1] - 3 < y < q[3] + 3
                                              for q in placed):
            b.tree(x, y, rng.uniform(2, 5), rng.uniform(1.5, 3.5))
    for axis, a0, a1 in roads:
        for _ in range(int(rng.integers(0, 5))):
            t = float(rng.uniform(-half + 3, half - 3))
            lane = float(rng.uniform(a0 + 1.2, a1 - 1.2)) if a1 - a0 > 2.6 else (a0 + a1) / 2
            if axis == 0:
                b.car(lane, t, 90.0)
            else:
                b.car(t, lane, 0.0)
    if first is None:
        inst = b.new_instance()
        b.box((-4, -4, 0), (4, 4, 6), L.BUILDING, inst, (200, 200, 200))
        first = (inst, (0.0, 0.0, 6.0))
    return b.finish("random", seed, first[0], first[1], (-half, -half, 0), (half, half, 30))


def _long_building_site(b: _Builder, rng, name: str, seed: int, length: float, width: float,
                        wall_h: float, ridge_h: float | None, overhang: float, road_gap: float,
                        n_trees: int) -> SyntheticScene:
    """A target building along x centred at the origin, a road parallel to it to the south,
    trees scattered along the north side and the ends. ``ridge_h`` None: flat roof with a
    cornice of ``overhang``."""
    hx = 0.5 * (length + 50.0)
    # 33 m: the exploration proxy's two rows of nadir images (simworld.raycast_proxy)
    # still overlap along the middle of the scene, so the roof is mapped everywhere.
    hy = 33.0
    road_y1 = -width / 2 - road_gap
    road_y0 = road_y1 - 6.5

    def ground_label(x, y):
        lab = np.full(x.shape, L.LOW_VEGETATION)
        lab[(y >= road_y0) & (y <= road_y1)] = L.STREET
        # Farmyard: paved apron in front of the building's east half.
        lab[(x >= 0.1 * length) & (x <= 0.45 * length) & (y > road_y1)
            & (y < -width / 2)] = L.OTHER
        return lab

    b.ground(-np.ceil(hx), np.ceil(hx), -np.ceil(hy), np.ceil(hy), ground_label)
    x0, y0 = -length / 2, -width / 2
    wall, roof = (205, 190, 165), tuple(int(c) for c in rng.choice(
        [(150, 60, 45), (90, 90, 100), (120, 130, 110), (170, 100, 60)]))
    if ridge_h is not None:
        inst = _gable_house(b, x0, y0, length, width, wall_h, ridge_h, overhang, 0, wall, roof)
        top = ridge_h
    else:
        inst = b.new_instance()
        b.box((x0, y0, 0), (x0 + length, y0 + width, wall_h), L.BUILDING, inst, wall)
        b.box((x0 - overhang, y0 - overhang, wall_h),
              (x0 + length + overhang, y0 + width + overhang, wall_h + 0.4), L.BUILDING, inst,
              roof)
        top = wall_h + 0.4
    # Trees: along the north side (some close enough to hide parts of the façade), and at
    # the ends; never on the road or inside the building.
    for _ in range(n_trees):
        for _try in range(20):
            x = float(rng.uniform(-hx + 4, hx - 4))
            y = float(rng.uniform(width / 2 + 4, hy - 4)) if rng.random() < 0.7 else \
                float(rng.uniform(road_y1 + 3, hy - 4))
            if abs(x) < length / 2 + 6 and abs(y) < width / 2 + 6:
                continue
            b.tree(x, y, float(rng.uniform(2.5, 5.0)), float(rng.uniform(2.0, 3.5)))
            break
    for _ in range(int(rng.integers(1, 4))):
        b.car(float(rng.uniform(-hx + 5, hx - 5)), road_y1 - 1.6, 0.0)
    return b.finish(name, seed, inst, (0.0, 0.0, top - 0.1), (-hx, -hy, 0), (hx, hy, 30))


def _farm_scene(seed: int) -> SyntheticScene:
    """The long, low farm building of the planner's hard case (seed 0: 60 × 16 m, walls 5 m,
    ridge 9 m, 0.8 m overhangs, a road 8 m south of it, seven trees)."""
    rng = np.random.default_rng(seed)
    j = (lambda s: 0.0) if seed == 0 else (lambda s: float(rng.uniform(-s, s)))
    b = _Builder(rng=np.random.default_rng(seed + 4000))
    return _long_building_site(b, np.random.default_rng(seed + 4100), "farm", seed,
                               60.0 + j(4), 16.0 + j(1), 5.0 + j(0.5), 9.0 + j(0.5), 0.8,
                               8.0 + j(1), 7)


def _random_large_scene(seed: int) -> SyntheticScene:
    """A large or long target: footprint 30–80 m × 10–25 m, walls 4–15 m, gable roof with
    0.4–1.2 m overhangs (60 %) or a flat roof with a cornice, a road and trees beside."""
    rng = np.random.default_rng(seed + 5000)
    b = _Builder(rng=np.random.default_rng(seed + 5100))
    length, width = float(rng.uniform(30, 80)), float(rng.uniform(10, 25))
    wall_h = float(rng.uniform(4, 15))
    ridge = wall_h + float(rng.uniform(2, 6)) if rng.random() < 0.6 else None
    return _long_building_site(b, rng, "random_large", seed, length, width, wall_h, ridge,
                               float(rng.uniform(0.4, 1.2)), float(rng.uniform(5, 12)),
                               int(rng.integers(3, 10)))


def build_scene(name: str = "house", seed: int = 0) -> SyntheticScene:
    """Build one of :data:`SCENE_NAMES` deterministically from ``seed``."""
    builders = {"house": _house_scene, "lshape": _lshape_scene, "random": _random_scene,
                "farm": _farm_scene, "random_large": _random_large_scene}
    if name not in builders:
        raise InputError(f"unknown scene {name!r}; allowed: {', '.join(SCENE_NAMES)}",
                         key="scene")
    return builders[name](int(seed))
