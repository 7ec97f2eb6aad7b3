"""Supervision (thesis chapter 10): the performance tuner (``tuner``: step measurement in
``step_response``, adjustment law 10.2.2, knobs, their reach in ``reach``), the operations
supervisor (``operations``: instability monitor with its ``noise_floor``, detuning, backup
switching; the backup PI in ``supervised`` and ``backup``), the ``supervisor`` that runs both on
one loop, its ``config``, and the measurement screen (``measurement_screen``, ``screen``).
ROS-free; may import ``gpc_ros.core``, ``gpc_ros.control`` and ``gpc_ros.estimation``.
"""
