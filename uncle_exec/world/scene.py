"""The greenhouse world in PyBullet: gutter, plants, hanging strawberries, leaves, camera, basket, Z1.

World frame: z up, floor at z = 0, the robot at ``scenario.robot.base_position`` facing +x, the gutter
along y in front of it. Each fruit is a dynamic convex-hull body carrying its peduncle (a collision
cylinder up to the top of the peduncle), hanging by a ball joint with a spring–damper from a compliant
truss (:mod:`uncle_exec.world.plant`): pushing one fruit moves its truss-mates, fruit touch and press on
each other and on stems. The ball holds the fruit's weight (~0.2 N) and breaks when its reaction force
stays above the fruit's ``break_force`` (from the scenario) for ``physics.break_window`` seconds — a
single-step contact spike does not break it. The check runs in :meth:`World.step`, the only stepping
function, which also applies the plant's spring torques every step.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError
from scipy.spatial.transform import Rotation

from ..geometry import ObstacleSpec, make_pose, pose_to_pos_quat, transform_points
from .camera import CameraSpec, intrinsics
from .fruit import StrawberryShape, sample_shape
from .layout import StaticPart, base_camera_pose, place_fruit, static_parts, truss_lip_point, truss_root_part
from .abscission import utilisations
from .plant import Plant, build_truss, sample_params, truss_specs
from .scenario import Scenario, load_scenario

log = logging.getLogger(__name__)

RIPE_RGBA = (0.80, 0.04, 0.05, 1.0)
UNRIPE_RGBA = (0.85, 0.90, 0.62, 1.0)
UNRIPE_STAGES = ("green", "white", "turning")
# Colour of each ripeness stage (uniform over the fruit): the ripe red fills the colour detector's HSV red range;
# turning is a pale pink below its saturation floor (S = 0.37 < 110/255), white a cream, green a light green.
STAGE_RGBA = {"ripe": RIPE_RGBA, "turning": (0.95, 0.62, 0.60, 1.0), "white": UNRIPE_RGBA,
              "green": (0.50, 0.72, 0.30, 1.0)}
FRUIT_SPINNING_FRICTION = 0.045  # m^0.5 share of a contact's torsional friction (see _create_fruit)


@dataclass
class Fruit:
    """A hanging strawberry.

    Attributes:
        fruit_id: 0 … n−1; body_id: PyBullet body; shape: its geometry (fruit frame).
        T_world_fruit: (4,4) pose at build time (origin at the calyx).
        constraint_id: PyBullet peduncle constraint, None once detached.
        break_force: peduncle pull-off force [N] of a straight pull; ripe: colour / harvest target.
        junction_diameter: d_j [m] of the stalk–calyx junction (its bending and twist strength,
            :mod:`uncle_exec.world.abscission`); None: it breaks on the pull force alone.
        detach_force: the stalk's reaction force [N] when it broke (None while attached).
        cluster, plant: indices of its cluster and plant.
    """

    fruit_id: int
    body_id: int
    shape: StrawberryShape
    T_world_fruit: np.ndarray
    constraint_id: int | None
    break_force: float
    ripe: bool
    cluster: int = 0
    plant: int = 0
    stage: str = "ripe"
    junction_diameter: float | None = None
    detach_force: float | None = None
    _over_time: float = field(default=0.0, repr=False)


@dataclass
class StaticBody:
    """A static PyBullet body; ``kind`` is "gutter" | "table" | "stem" | "leaf" | "basket" | "base" | "floor"."""

    name: str
    kind: str
    body_id: int


def _create_static(client: int, part: StaticPart) -> int:
    import pybullet as p

    s = part.spec
    if s.shape == "box":
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=s.size.tolist(), physicsClientId=client) if part.collide else -1
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=s.size.tolist(), rgbaColor=part.rgba, physicsClientId=client)
    elif s.shape == "cylinder":
        r, h = float(s.size[0]), float(s.size[1])
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=h, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=h, rgbaColor=part.rgba, physicsClientId=client)
    else:  # pragma: no cover - layout only emits boxes and cylinders
        raise ValueError(f"unsupported static shape {s.shape}")
    pos, quat = pose_to_pos_quat(s.pose)
    return p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=pos.tolist(),
        baseOrientation=quat.tolist(),
        physicsClientId=client,
    )


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    t = v[f]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])  # area-weighted
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _inertia_about_centroid(shape: StrawberryShape) -> np.ndarray:
    """Diagonal (3,) of the solid's inertia tensor about its centroid, fruit axes [kg m²]."""
    return np.diag(shape.inertia()).copy()


def _hull_obj(hull: np.ndarray) -> str:
    """Path of an OBJ file holding the convex hull ``hull`` (V,3) (cached by content)."""
    import hashlib

    from scipy.spatial import ConvexHull

    from ..paths import cache_dir

    tri = ConvexHull(hull).simplices
    text = "".join(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in hull) + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tri)
    out = cache_dir() / "fruit_hulls" / (hashlib.sha1(text.encode()).hexdigest()[:16] + ".obj")
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, out)
    return str(out)


def _create_fruit(client: int, shape: StrawberryShape, T_world_fruit: np.ndarray, rgba, sc: Scenario,
                  peduncle: tuple[float, float] | None = None) -> int:
    """Dynamic body whose base frame sits at the solid centroid with the fruit's axes.

    ``peduncle`` = (radius, length) [m] adds the peduncle as a collision cylinder from the calyx
    straight up (world z at build): fruit and peduncle are one rigid body that pivots at the top of
    the peduncle (:mod:`uncle_exec.world.plant`).
    """
    import pybullet as p
    from scipy.spatial import ConvexHull

    v, f = shape.mesh()
    c = shape.centroid()
    vc = v - c
    hull = vc[ConvexHull(vc).vertices]
    if peduncle is None:
        col = p.createCollisionShape(p.GEOM_MESH, vertices=hull.tolist(), physicsClientId=client)
    else:
        r, L = peduncle
        u = T_world_fruit[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world up in fruit axes
        q = Rotation.align_vectors([u], [[0.0, 0.0, 1.0]])[0].as_quat().tolist()
        col = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_MESH, p.GEOM_CYLINDER], radii=[0.0, r], lengths=[0.0, L],
            fileNames=[_hull_obj(hull), ""], meshScales=[[1, 1, 1], [1, 1, 1]],
            collisionFramePositions=[[0, 0, 0], (-c + u * L / 2).tolist()],
            collisionFrameOrientations=[[0, 0, 0, 1], q], physicsClientId=client)
    vis = p.createVisualShape(
        p.GEOM_MESH,
        vertices=vc.tolist(),
        indices=f.reshape(-1).astype(int).tolist(),
        normals=_vertex_normals(vc, f).tolist(),
        rgbaColor=rgba,
        specularColor=[0.4, 0.4, 0.4],
        physicsClientId=client,
    )
    T_com = T_world_fruit @ make_pose(c)
    pos, quat = pose_to_pos_quat(T_com)
    body = p.createMultiBody(
        baseMass=shape.mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=pos.tolist(),
        baseOrientation=quat.tolist(),
        physicsClientId=client,
    )
    ph = sc.physics
    p.changeDynamics(
        body,
        -1,
        localInertiaDiagonal=_inertia_about_centroid(shape).tolist(),
        linearDamping=ph.fruit_damping,
        angularDamping=ph.fruit_damping,
        lateralFriction=ph.fruit_friction,
        # PyBullet multiplies the two bodies' spinning friction: 0.045 x 0.045 = 0.002 m between two fruit, and with
        # the pads' 0.038 m, 0.0017 m = (2/3) mu a for a 5 mm contact disc (urdf/harvest_gripper.urdf)
        spinningFriction=FRUIT_SPINNING_FRICTION,
        physicsClientId=client,
    )
    return body


def _draw_stages(ripe: np.ndarray, shares: tuple[float, float, float], rng: np.random.Generator) -> list[str]:
    """Ripeness stage per fruit: "ripe" where ``ripe``, else green / white / turning in proportion to ``shares``."""
    p = np.asarray(shares, float) / float(np.sum(shares))
    draws = rng.choice(len(UNRIPE_STAGES), size=len(ripe), p=p)
    return ["ripe" if r else UNRIPE_STAGES[int(d)] for r, d in zip(ripe, draws)]


class World:
    """A built scenario in its own PyBullet client. Create with :meth:`build`; release with :meth:`close`."""

    def __init__(self) -> None:  # use World.build
        self.client: int = -1
        self.scenario: Scenario
        self.seed: int = 0
        self.robot = None
        self.arm = None
        self.T_world_base = np.eye(4)
        self.fruits: list[Fruit] = []
        self.static_bodies: list[StaticBody] = []
        self.body_to_fruit: dict[int, int] = {}
        self.sim_time = 0.0
        self.build_seconds: dict[str, float] = {}
        self._parts: list[StaticPart] = []
        self._base_cam = np.eye(4)
        self.plant: Plant | None = None

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, scenario: Scenario | str | Path, seed: int | None = None, gui: bool = False) -> World:
        """Build the scene of ``scenario`` (a Scenario, a path or a shipped name) with ``seed``.

        ``seed`` overrides ``scenario.seed``. Independent random streams drive the fruit shapes, the
        layout and the leaves, so e.g. changing the leaf count leaves fruit shapes unchanged.

        Raises:
            UserError: bad scenario, no display for ``gui``, or fruit that cannot be placed.
        """
        import pybullet as p

        from ..robot import RobotModel

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        w = cls()
        w.scenario = sc
        w.seed = int(sc.seed if seed is None else seed)
        if w.seed < 0:
            raise UserError(f"seed must be >= 0, got {w.seed}")
        t0 = time.perf_counter()
        if gui:
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                raise UserError("--gui needs a display (DISPLAY is not set); use --render out.png instead")
            w.client = p.connect(p.GUI)
        else:
            w.client = p.connect(p.DIRECT)
        if w.client < 0:
            raise UserError("could not start PyBullet" + (" with a GUI" if gui else ""))
        cid = w.client
        ph = sc.physics
        p.setGravity(0.0, 0.0, -ph.gravity, physicsClientId=cid)
        p.setTimeStep(ph.timestep, physicsClientId=cid)
        p.setPhysicsEngineParameter(numSolverIterations=ph.solver_iterations, physicsClientId=cid)

        ss_shapes, ss_layout, ss_leaves, ss_props, ss_stems, ss_junction = np.random.SeedSequence(w.seed).spawn(6)
        rng_props = np.random.default_rng(ss_props)
        shapes = [sample_shape(np.random.default_rng(s)) for s in ss_shapes.spawn(sc.fruit.count)]

        w.T_world_base = make_pose(sc.robot.base_position)
        w._base_cam = base_camera_pose(sc)
        cam_for_layout = w._camera_at(w._base_cam) if sc.camera.mount == "base" else None
        placements = place_fruit(sc, shapes, np.random.default_rng(ss_layout), cam_for_layout)

        w._parts = static_parts(sc, np.random.default_rng(ss_leaves))
        calyces = {fid: pl.T_world_fruit[:3, 3].copy() for fid, pl in enumerate(placements)}
        lip = truss_lip_point(sc, 0.0)
        tspecs = truss_specs(float(lip[0]), float(lip[2]), calyces, {fid: pl.cluster for fid, pl in enumerate(placements)})
        for ts in tspecs:
            plant = next(pl.plant for pl in placements if pl.cluster == ts.cluster)
            w._parts.append(truss_root_part(sc, ts.cluster, plant, float(ts.root[1])))
        t1 = time.perf_counter()
        for part in w._parts:
            w.static_bodies.append(StaticBody(part.spec.name, part.kind, _create_static(cid, part)))
        t2 = time.perf_counter()

        w.robot = RobotModel.load(sc.robot.gripper)
        w.arm = w.robot.load_pybullet(cid, w.T_world_base, visual=sc.robot.visual)
        t3 = time.perf_counter()

        ripe = rng_props.random(len(shapes)) < sc.fruit.ripe_fraction
        breaks = rng_props.uniform(*sc.fruit.break_force, size=len(shapes))
        jd = sc.fruit.junction_diameter
        junctions = np.random.default_rng(ss_junction).uniform(*jd, size=len(shapes)) if jd is not None else None
        rng_stems = np.random.default_rng(ss_stems)
        tparams = [sample_params(ts, sc.stems, rng_stems) for ts in tspecs]
        ped = {fid: (tp.d_peduncle[fid] / 2, tp.peduncle_length(ts, fid)) for ts, tp in zip(tspecs, tparams)
               for fid in ts.calyces}
        ss_stage, ss_hang = np.random.SeedSequence(w.seed).spawn(8)[6:]  # streams of their own (5 is the junctions'): older scenes unchanged
        stages = _draw_stages(ripe, sc.fruit.unripe_stages, np.random.default_rng(ss_stage))
        if sc.leaves.hanging_per_plant:
            w._add_hanging_leaves(shapes, placements, ped, np.random.default_rng(ss_hang))
        for fid, (shape, pl) in enumerate(zip(shapes, placements)):
            body = _create_fruit(cid, shape, pl.T_world_fruit, STAGE_RGBA[stages[fid]], sc, ped[fid])
            w.fruits.append(
                Fruit(fid, body, shape, pl.T_world_fruit.copy(), None, float(breaks[fid]), bool(ripe[fid]), pl.cluster, pl.plant,
                      stages[fid], None if junctions is None else float(junctions[fid]))
            )
            w.body_to_fruit[body] = fid
        w.plant = Plant(cid)
        static_ids = [sb.body_id for sb in w.static_bodies]
        for ts, tp in zip(tspecs, tparams):
            n0 = len(w.plant.stems)
            info = {f.fruit_id: (f.body_id, f.shape.mass, f.T_world_fruit[:3, :3] @ f.shape.centroid() + f.T_world_fruit[:3, 3],
                                 np.diag(f.shape.inertia())) for f in w.fruits if f.fruit_id in ts.calyces}
            cons = build_truss(w.plant, ts, tp, info, sc.stems.density, ph.gravity, ph.timestep,
                              sc.stems.rest_angle_max)
            for st in w.plant.stems[n0:]:
                for sid in static_ids:  # the truss rests on the gutter lip: modelled by its root joint
                    p.setCollisionFilterPair(st.body_id, sid, -1, -1, 0, physicsClientId=cid)
            for fid, con in cons.items():
                w.fruits[fid].constraint_id = con
        t4 = time.perf_counter()
        w.build_seconds = {"layout": t1 - t0, "static": t2 - t1, "robot": t3 - t2, "fruit": t4 - t3, "total": t4 - t0}
        log.info("built %s (seed %d) in %.2f s: %s", sc.name, w.seed, t4 - t0, w.build_seconds)
        return w

    def _add_hanging_leaves(self, shapes, placements, ped: dict, rng: np.random.Generator) -> None:
        """Hang the scenario's front leaves clear of the fruit and their peduncles (:mod:`.foliage`)."""
        from .foliage import hanging_leaves

        pts = [transform_points(pl.T_world_fruit, s.mesh()[0]) for s, pl in zip(shapes, placements)]
        peds = [(pl.T_world_fruit[:3, 3], pl.T_world_fruit[:3, 3] + np.array([0.0, 0.0, ped[f][1]]), ped[f][0])
                for f, pl in enumerate(placements)]
        for part in hanging_leaves(self.scenario, rng, pts, peds):
            self._parts.append(part)
            self.static_bodies.append(StaticBody(part.spec.name, part.kind, _create_static(self.client, part)))

    # ------------------------------------------------------------------ camera
    def _camera_at(self, T_world_cam: np.ndarray) -> CameraSpec:
        c = self.scenario.camera
        cx = c.width / 2.0 if c.cx is None else c.cx
        cy = c.height / 2.0 if c.cy is None else c.cy
        return CameraSpec(c.width, c.height, intrinsics(c.fx, c.fy, cx, cy), T_world_cam.copy(), c.near, c.far, c.noise)

    def camera_spec(self) -> CameraSpec:
        """The robot's RGB-D camera now (a wrist camera follows the arm's current TCP pose)."""
        if self.scenario.camera.mount == "wrist":
            return self._camera_at(self.arm.tcp_pose_world() @ make_pose(self.scenario.camera.wrist_offset))
        return self._camera_at(self._base_cam)

    def overview_camera_spec(self, width: int = 640, height: int = 480) -> CameraSpec:
        """A camera beside and above the scene looking at the robot and the gutter (for pictures)."""
        from .camera import look_at

        base = self.T_world_base[:3, 3]
        target = np.array([self.scenario.gutter.front_x * 0.7, 0.0, base[2] + 0.12])
        eye = target + np.array([-0.45, 0.80, 0.40])
        f = 0.9 * width
        return CameraSpec(width, height, intrinsics(f, f, width / 2, height / 2), look_at(eye, target), 0.05, 5.0)

    # ------------------------------------------------------------------ physics
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps and break every peduncle overloaded for ``break_window`` s.

        Overloaded: the stalk–calyx junction's combined load (pull, bend, twist;
        :func:`~uncle_exec.world.abscission.utilisations`) at or above its strength, or, for a fruit
        without a junction diameter, the reaction force above ``break_force``."""
        import pybullet as p

        dt = self.scenario.physics.timestep
        window = self.scenario.physics.break_window
        for _ in range(int(n)):
            if self.plant is not None:
                self.plant.apply_springs()
            p.stepSimulation(physicsClientId=self.client)
            self.sim_time += dt
            on = [fr for fr in self.fruits if fr.constraint_id is not None]
            if not on:
                continue
            forces = np.array([p.getConstraintState(fr.constraint_id, physicsClientId=self.client)[:3] for fr in on])
            load = self._loads(on, forces)
            for fr, u, force in zip(on, load, forces):
                fr._over_time = fr._over_time + dt if u > 1.0 else 0.0
                if fr._over_time >= window - 1e-12:
                    p.removeConstraint(fr.constraint_id, physicsClientId=self.client)
                    fr.constraint_id = None
                    fr.detach_force = float(np.linalg.norm(force))
                    if self.plant is not None:
                        self.plant.release(fr.fruit_id)
                    log.info("fruit %d detached at t=%.3f s (junction load %.2f of its strength; reaction %.2f N, "
                             "pull-off %.2f N)", fr.fruit_id, self.sim_time, u, float(np.linalg.norm(force)),
                             fr.break_force)

    def _loads(self, fruits: list[Fruit], forces: np.ndarray) -> np.ndarray:
        """Junction utilisation (n,) of attached ``fruits`` given their ball reactions ``forces`` (n,3) as
        PyBullet reports them (the force on the fruit is minus that): ≥ 1 breaks (see :meth:`step`)."""
        key = tuple((fr.fruit_id, fr.break_force, fr.junction_diameter) for fr in fruits)
        if getattr(self, "_load_key", None) != key:  # per-fruit constants, rebuilt when a fruit comes off
            comb = [i for i, fr in enumerate(fruits) if fr.junction_diameter is not None and self.plant is not None]
            ids = [fruits[i].fruit_id for i in comb]
            self._load_key = key
            self._load_const = (np.array([fr.break_force for fr in fruits]), comb, ids,
                                np.array([self.plant.ei_of.get(f, 0.0) for f in ids]) if comb else None,
                                np.array([fruits[i].junction_diameter for i in comb]),
                                self.plant.length_of(ids) if comb else None)
        pull, comb, ids, ei, d, length = self._load_const
        out = np.linalg.norm(forces, axis=1) / pull
        if comb:
            couple, axis = self.plant.junction_state(ids)
            out[comb] = utilisations(-forces[comb], couple, axis, ei, pull[comb], d, length)
        return out

    def junction_utilisation(self, fid: int) -> float:
        """Current load of fruit ``fid``'s stalk–calyx junction as a fraction of its strength (0 once detached)."""
        import pybullet as p

        fr = self.fruits[fid]
        if fr.constraint_id is None:
            return 0.0
        f = np.array([p.getConstraintState(fr.constraint_id, physicsClientId=self.client)[:3]])
        return float(self._loads([fr], f)[0])

    def settle(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time."""
        self.step(int(round(seconds / self.scenario.physics.timestep)))

    def peduncle_force(self, fid: int) -> float:
        """Current reaction force [N] of fruit ``fid``'s peduncle (0 once detached)."""
        import pybullet as p

        fr = self.fruits[fid]
        if fr.constraint_id is None:
            return 0.0
        return float(np.linalg.norm(p.getConstraintState(fr.constraint_id, physicsClientId=self.client)[:3]))

    # ------------------------------------------------------------------ queries
    def fruit_pose(self, fid: int) -> np.ndarray:
        """Current T_world_fruit (4,4) (origin at the calyx)."""
        import pybullet as p

        fr = self.fruits[fid]
        pos, quat = p.getBasePositionAndOrientation(fr.body_id, physicsClientId=self.client)
        return make_pose(pos, quat) @ make_pose(-fr.shape.centroid())

    def fruit_velocity(self, fid: int) -> tuple[np.ndarray, np.ndarray]:
        """Linear (3,) [m/s] velocity of the centroid and angular (3,) [rad/s] velocity, world frame."""
        import pybullet as p

        lin, ang = p.getBaseVelocity(self.fruits[fid].body_id, physicsClientId=self.client)
        return np.array(lin), np.array(ang)

    def fruit_attached(self, fid: int) -> bool:
        """True while fruit ``fid`` still hangs on its peduncle."""
        return self.fruits[fid].constraint_id is not None

    def fruit_in_basket(self, fid: int) -> bool:
        """True when fruit ``fid``'s centroid lies inside the basket's inner volume."""
        b = self.scenario.basket
        c = self.fruit_pose(fid)[:3, 3] + self.fruit_pose(fid)[:3, :3] @ self.fruits[fid].shape.centroid()
        lo = np.array(b.position) + np.array([-b.size[0] / 2 + b.wall, -b.size[1] / 2 + b.wall, b.wall])
        hi = np.array(b.position) + np.array([b.size[0] / 2 - b.wall, b.size[1] / 2 - b.wall, b.size[2]])
        return bool(np.all(c >= lo) and np.all(c <= hi))

    def basket_drop_pose(self) -> np.ndarray:
        """A TCP pose (4,4) 0.12 m above the basket rim: approach (z) down, jaw axis (x) along world y."""
        b = self.scenario.basket
        T = np.eye(4)
        T[:3, 0] = (0.0, 1.0, 0.0)
        T[:3, 1] = (1.0, 0.0, 0.0)
        T[:3, 2] = (0.0, 0.0, -1.0)
        T[:3, 3] = np.array(b.position) + np.array([0.0, 0.0, b.size[2] + 0.12])
        return T

    def gt_surface_points(self, fid: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n,3) ground-truth surface points of fruit ``fid`` at its current pose, world frame."""
        return transform_points(self.fruit_pose(fid), self.fruits[fid].shape.surface_points(n, rng))

    def static_obstacle_specs(self) -> list[ObstacleSpec]:
        """Exact primitives of every static part (floor, pedestal, gutter, trestles, basket, leaves, truss roots)
        and of every truss and peduncle link at its current pose (kind "stem")."""
        import copy

        specs = [copy.deepcopy(part.spec) for part in self._parts]
        if self.plant is not None:
            specs.extend(self.plant.obstacle_specs())
        return specs

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        import pybullet as p

        if self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            finally:
                self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
