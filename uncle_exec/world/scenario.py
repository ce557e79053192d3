"""Scenario files (``scenarios/*.yaml``) validated into typed configuration.

World frame: z up, floor at z = 0; the robot faces +x, the gutter runs along y in front of it.
Every length is in metres, forces in newtons, times in seconds. Positions named ``*_base`` are in the
robot base frame (``T_world_base`` is a pure translation to ``robot.base_position``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from ..config import StrictModel, load_yaml
from ..paths import resolve_data_file

Vec3 = tuple[float, float, float]
Range = tuple[float, float]


def _check_range(r: Range, name: str) -> None:
    if r[0] > r[1]:
        raise ValueError(f"{name}: lower bound {r[0]} is above upper bound {r[1]}")


class RobotSection(StrictModel):
    """The Z1 on its pedestal: ``base_position`` is the arm's mounting face (world frame)."""

    base_position: Vec3 = (0.0, 0.0, 0.75)
    pedestal_size: Vec3 = Field((0.30, 0.30, 0.75), description="box under the arm: x, y, z full extents")
    visual: bool = Field(False, description="load the arm's visual meshes (slower build, nicer pictures)")
    gripper: Literal["w60", "w40"] = Field(
        "w60", description="jaw opening: w60 = the project's 0.06 m gripper, w40 = the paper's 0.04 m (w = 0.04 m)")


class GutterSection(StrictModel):
    """A tabletop gutter along y; ``front_x`` is its front wall's outer face, ``top_z`` its lip height."""

    front_x: float = Field(0.50, ge=0.2, le=1.0)
    top_z: float = Field(1.00, ge=0.3, le=2.0)
    width: float = Field(0.20, gt=0.05, le=0.6)
    depth: float = Field(0.15, gt=0.03, le=0.5)
    length: float = Field(1.20, gt=0.2, le=5.0)
    wall: float = Field(0.008, gt=0.001, le=0.05, description="wall thickness")
    table_height: float | None = Field(None, description="trestle height under the gutter (default: down to the floor)")


class PlantsSection(StrictModel):
    """Plants (crowns) evenly spaced along the gutter, each with leaves."""

    count: int = Field(3, ge=1, le=20)
    spacing: float = Field(0.18, gt=0.02, le=1.0)
    stem_radius: float = Field(0.0025, gt=0.0005, le=0.02)


class FruitSection(StrictModel):
    """Hanging strawberries.

    Fruit hang in ``clusters`` (round-robin assignment); neighbours in a cluster are ``gap`` apart
    (horizontal clearance between their widest sections); clusters are spread along y over ``y_span``.
    ``drop`` is how far the calyx hangs below the gutter lip; ``x_offset`` how far in front of the
    front wall the fruit axis hangs (beyond the fruit's own radius).
    """

    count: int = Field(5, ge=1, le=30)
    clusters: int = Field(5, ge=1, le=30)
    gap: Range = Field((0.03, 0.08), description="within-cluster clearance [m]")
    y_span: float = Field(0.30, gt=0.0, le=2.0)
    drop: Range = (0.04, 0.10)
    x_offset: Range = (0.003, 0.04)
    break_force: Range = Field((6.0, 9.0), description="peduncle pull-off force [N]")
    # The stalk where it enters the calyx: no measurement found; the stalk's own 1.5-3 mm (stems.peduncle_diameter)
    # up to a third wider where it flares into the calyx. Sets the junction's bending and twist strength
    # (uncle_exec.world.abscission); null = break on the straight pull force alone.
    junction_diameter: Range | None = Field((0.002, 0.004), description="stalk-calyx junction diameter d_j [m]")
    ripe_fraction: float = Field(1.0, ge=0.0, le=1.0)
    unripe_stages: tuple[float, float, float] = Field(
        (1.0, 1.0, 1.0), description="relative shares of green, white and turning among the unripe fruit")
    reach: Range = Field((0.35, 0.60), description="allowed centroid distance from the robot base [m]")
    peduncle_radius: float = Field(0.0015, gt=0.0003, le=0.01)

    @model_validator(mode="after")
    def _ranges(self) -> FruitSection:
        for name in ("gap", "drop", "x_offset", "break_force", "reach"):
            _check_range(getattr(self, name), name)
        if self.junction_diameter is not None:
            _check_range(self.junction_diameter, "junction_diameter")
            if not (0.0 < self.junction_diameter[0] and self.junction_diameter[1] <= 0.02):
                raise ValueError("junction_diameter must lie in (0, 0.02] m")
        if self.gap[0] < 0 or self.drop[0] <= 0 or self.x_offset[0] < 0 or self.break_force[0] <= 0:
            raise ValueError("gap, x_offset must be >= 0; drop and break_force must be > 0")
        if min(self.unripe_stages) < 0 or sum(self.unripe_stages) <= 0:
            raise ValueError(f"unripe_stages {self.unripe_stages}: shares must be >= 0 and not all 0")
        if self.clusters > self.count:
            raise ValueError(f"clusters ({self.clusters}) cannot exceed count ({self.count})")
        return self


class StemsSection(StrictModel):
    """Mechanics of the compliant plant (:mod:`uncle_exec.world.plant`): trusses and peduncles.

    Each cluster hangs from one truss stem (root on the gutter lip → knee → node); each fruit hangs from
    the node on its own peduncle of ``peduncle_links`` rigid links joined by spring–damper joints. Joint
    stiffness comes from the cantilever k = 3EI/L³ (I = πd⁴/64), so the discretised stem has the
    cantilever's tip stiffness. No measured strawberry peduncle stiffness exists: ``modulus``,
    diameters and ``damping_ratio`` are ranges, sampled per truss / per peduncle.
    """

    peduncle_links: int = Field(2, ge=2, le=3, description="rigid links per peduncle")
    peduncle_diameter: Range = Field((0.0015, 0.003), description="peduncle diameter d [m]")
    truss_diameter: Range = Field((0.003, 0.005), description="truss stem diameter [m]")
    modulus: Range = Field((1.0e7, 1.0e8), description="Young's modulus E of green stem tissue [Pa]")
    damping_ratio: Range = Field((0.05, 0.2), description="modal damping ratio of each joint")
    density: float = Field(1000.0, gt=100.0, le=2000.0, description="stem tissue density [kg/m³]")
    # The lumped stem (one joint, κ = k ℓ²) is small-deflection beam theory; its joint angle is the chord's
    # rotation δ/L. Linear theory overstates a cantilever's end-loaded deflection by ~10 % at δ/L = 1/3
    # (P L²/EI = 1; elastica 0.30 L, Bisshopp & Drucker, Q. Appl. Math. 3:272, 1945) and more beyond. A stem whose
    # sampled E would put its unloaded rest shape farther than that from the shape it hangs in is outside the model:
    # its joint is stiffened until the rest shape lies at this angle (the record says by how much). No measurement
    # of a strawberry truss's spring-back after picking was found; sweep it.
    rest_angle_max: float = Field(0.33, gt=0.0, le=3.0,
                                  description="largest angle [rad] between a stem joint's loaded and unloaded shape")

    @model_validator(mode="after")
    def _ranges(self) -> StemsSection:
        for name in ("peduncle_diameter", "truss_diameter", "modulus", "damping_ratio"):
            _check_range(getattr(self, name), name)
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"{name} must be > 0")
        return self


class LeavesSection(StrictModel):
    """Leaves (thin boxes) on each plant: ``per_plant`` above and behind the gutter lip, and
    ``hanging_per_plant`` hanging over the front edge in front of and between the fruit (rendered blades on
    stem petioles, :mod:`uncle_exec.world.foliage`)."""

    per_plant: int = Field(3, ge=0, le=12)
    size: Range = Field((0.05, 0.08), description="leaf length range [m]")
    thickness: float = Field(0.002, gt=0.0, le=0.02)
    hanging_per_plant: int = Field(0, ge=0, le=12, description="leaves hanging over the front edge per plant")
    hanging_depth: Range = Field((0.01, 0.08), description="blade top in front of the gutter's front face [m]")
    hanging_drop: Range = Field((0.0, 0.05), description="blade top below the gutter lip [m]")

    @model_validator(mode="after")
    def _ranges(self) -> LeavesSection:
        for name in ("size", "hanging_depth", "hanging_drop"):
            _check_range(getattr(self, name), name)
        return self


class CameraSection(StrictModel):
    """RGB-D camera (RealSense D435i colour stream intrinsics by default).

    ``mount: base`` places it at ``position_base`` looking at ``target_base`` (base frame);
    ``mount: wrist`` places it at ``wrist_offset`` (TCP frame, looking along the TCP's +z).
    """

    mount: Literal["base", "wrist"] = "base"
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fx: float = Field(615.0, gt=0.0)
    fy: float = Field(615.0, gt=0.0)
    cx: float | None = None
    cy: float | None = None
    near: float = Field(0.1, gt=0.0)
    far: float = Field(3.0, gt=0.0)
    position_base: Vec3 = (0.0, 0.0, 0.35)
    target_base: Vec3 = (0.45, 0.0, 0.16)
    wrist_offset: Vec3 = (0.0, -0.06, -0.08)
    noise: bool = Field(False, description="apply the depth noise model in perception")

    @model_validator(mode="after")
    def _clip(self) -> CameraSection:
        if self.near >= self.far:
            raise ValueError(f"near ({self.near}) must be below far ({self.far})")
        if self.mount == "base" and sum((a - b) ** 2 for a, b in zip(self.position_base, self.target_base)) < 1e-12:
            raise ValueError("target_base must differ from position_base (the camera would look nowhere)")
        return self


class BasketSection(StrictModel):
    """Open box for harvested fruit; ``position`` is the centre of its floor (world frame)."""

    position: Vec3 = (-0.05, -0.38, 0.55)
    size: Vec3 = Field((0.25, 0.20, 0.12), description="outer x, y, z extents")
    wall: float = Field(0.005, gt=0.0, le=0.05)


class PhysicsSection(StrictModel):
    """Simulation settings; ``break_window`` is how long the peduncle force must stay above the limit."""

    timestep: float = Field(1.0 / 240.0, gt=1e-5, le=0.05)
    solver_iterations: int = Field(50, ge=1, le=1000)
    gravity: float = Field(9.81, ge=0.0, le=20.0)
    fruit_damping: float = Field(0.6, ge=0.0, le=10.0, description="linear and angular damping of fruit")
    fruit_friction: float = Field(0.8, ge=0.0, le=5.0, description="PyBullet multiplies the two bodies' values")
    break_window: float = Field(0.02, ge=0.0, le=1.0)


class OcclusionSection(StrictModel):
    """Synthetic leaf-occlusion level alpha of the paper (0.0 … 0.4)."""

    alpha: float = Field(0.0, ge=0.0, le=0.4)


class Scenario(StrictModel):
    """A whole scene definition; every section has defaults."""

    name: str = "scenario"
    description: str = ""
    seed: int = Field(0, ge=0)
    robot: RobotSection = RobotSection()
    gutter: GutterSection = GutterSection()
    plants: PlantsSection = PlantsSection()
    fruit: FruitSection = FruitSection()
    stems: StemsSection = StemsSection()
    leaves: LeavesSection = LeavesSection()
    camera: CameraSection = CameraSection()
    basket: BasketSection = BasketSection()
    physics: PhysicsSection = PhysicsSection()
    occlusion: OcclusionSection = OcclusionSection()


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a scenario by path or by shipped name (``greenhouse``, ``dense_cluster``).

    Raises:
        ConfigError: missing file, bad YAML, unknown key, wrong type, out-of-range value (message
            names the file, the key and the expectation).
    """
    return load_yaml(resolve_data_file(path_or_name, "scenarios"), Scenario)
