"""Recorded runs: reading and writing rosbag2 bags (``io`` and ``write``, with the bulk MCAP
reader ``mcap_reader``; rosbags and mcap only, no rclpy) and one module per ``gpc-ros bag``
command (``info``, ``report``, ``plot``, ``export``, ``play`` (its ROS-free plan),
``reestimate``, ``compare``, ``recover``), with what they share in ``command`` (arguments,
loading) and ``report_text`` (Markdown tables, strict JSON). ROS-free; may import everything
below it (``core`` up to ``scenario``), never ``nodes`` or ``cli``.
"""
