"""The shared vocabulary every other sub-package speaks: polynomials in q^-1 (``poly``), the
block contracts of one sample (``contracts``: ``Plant``, ``Controller``, ``Estimator`` and the
order they are called in), the config-field layer that turns frozen dataclasses into parameters
and back (``settings``), and the lazy import of SciPy (``lazy``). ROS-free; imports nothing of
gpc_ros outside ``core``.
"""
