"""``python -m gpc_ros``: the ``gpc-ros`` command line."""

import sys

from gpc_ros.cli.main import main

if __name__ == '__main__':
    sys.exit(main())
