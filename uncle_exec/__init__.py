"""uncle-exec: uncertainty-aware strawberry harvesting on a Unitree Z1.

Stages (one sub-package each, data flows one way):
world -> perception -> grasping -> planning -> execution; ``harvest.py`` runs them in sequence.
"""

__version__ = "0.1.0"
