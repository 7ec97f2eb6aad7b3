"""Long-running checks of the stack (``make soak``): see :mod:`soak.run`."""
