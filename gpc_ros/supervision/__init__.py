"""Supervision (thesis chapter 10): the performance tuner (step measurement, adjustment law
10.2.2, knobs), the operations supervisor (instability monitor, detuning, backup switching) and
the measurement screen. ROS-free; may import ``gpc_ros.core``, ``gpc_ros.control`` and
``gpc_ros.estimation``.
"""
