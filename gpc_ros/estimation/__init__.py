"""Recursive estimation of the CARIMA model: the estimator, its checks (the parameter-estimation
supervisor) and batch identification. ROS-free; may import ``gpc_ros.core`` and
``gpc_ros.control``.
"""
