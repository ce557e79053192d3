"""grasping stage: shape completion (``completion*``) and the UNCLE-Grasp decision layer.

Decision layer entry points: :func:`uncle_exec.grasping.decision.decide`, the strategies in
:mod:`uncle_exec.grasping.strategies`, thresholds in :class:`uncle_exec.grasping.params.DecisionParams`.
"""
