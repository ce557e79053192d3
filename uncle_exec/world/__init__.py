"""world stage: the greenhouse scene in PyBullet, procedural strawberries and scenario files.

``World.build(load_scenario("greenhouse"))`` gives the scene; ``sample_shape(rng)`` a strawberry.
"""

from .camera import CameraSpec
from .fruit import StrawberryShape, sample_shape
from .scenario import Scenario, load_scenario
from .scene import Fruit, StaticBody, World

__all__ = ["CameraSpec", "Fruit", "Scenario", "StaticBody", "StrawberryShape", "World", "load_scenario", "sample_shape"]
