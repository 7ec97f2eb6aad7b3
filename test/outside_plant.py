# mypy: disable-error-code="no-untyped-call,attr-defined"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""An outside plant written only against docs/outside-plant.md: plain rclpy, no gpc_ros.

First order plus dead time, tau dy/dt = -y + K u(t - L), simulated exactly on its own
wall-clock timer (``--rate`` Hz, optionally with ``--jitter`` s of random extra delay per step).
It publishes Float64 ``y`` (with ``--u-applied`` also ``u_applied``, best effort) and applies
Float64 ``u`` when it arrives. ``--state FILE`` keeps y, the delay line and the count of u
received, so a process killed and started again continues the same physical process. SIGUSR1
starts a burst of NaN readings (``--nan-s`` long).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import sys
import time
from collections import deque
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64


class Fopdt(Node):
    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('outside_fopdt')
        self.args = args
        self.dt = 1.0 / args.rate
        self.a = math.exp(-self.dt / args.tau)
        self.state = Path(args.state) if args.state else None
        self.y, self.u, self.u_count = 0.0, 0.0, 0
        self.line: deque[tuple[float, float]] = deque()  # (time applied, u), wall clock
        if self.state is not None and self.state.exists():
            saved = json.loads(self.state.read_text())
            self.y, self.u, self.u_count = saved['y'], saved['u'], saved['u_count']
            self.line.extend((t, u) for t, u in saved['line'])
        self.nan_until = 0.0
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.y_pub = self.create_publisher(Float64, 'y', qos)
        self.ua_pub = self.create_publisher(Float64, 'u_applied', qos) if args.u_applied else None
        self.create_subscription(Float64, 'u', self.on_u, 10)
        self.last = time.time()
        self.timer = self.create_timer(self.dt, self.step)

    def on_u(self, msg: Float64) -> None:
        self.u = msg.data  # applied at once
        self.u_count += 1
        self.line.append((time.time(), self.u))

    def delayed_u(self, now: float) -> float:
        # the u applied L seconds ago (the older entries are not needed any more)
        while len(self.line) > 1 and self.line[1][0] <= now - self.args.delay:
            self.line.popleft()
        if self.line and self.line[0][0] <= now - self.args.delay:
            return self.line[0][1]
        return 0.0

    def step(self) -> None:
        if self.args.jitter:
            time.sleep(random.uniform(0.0, self.args.jitter))
        now = time.time()
        # exact for u constant over the step; steps of any length (a paused process catches up)
        a = math.exp(-(now - self.last) / self.args.tau)
        self.y = a * self.y + self.args.gain * (1.0 - a) * self.delayed_u(now)
        self.last = now
        y = math.nan if now < self.nan_until else self.y
        self.y_pub.publish(Float64(data=y))
        if self.ua_pub is not None:
            self.ua_pub.publish(Float64(data=self.u))
        if self.state is not None:
            tmp = self.state.with_suffix('.tmp')
            line = list(self.line)
            saved = {'y': self.y, 'u': self.u, 'u_count': self.u_count, 'line': line}
            tmp.write_text(json.dumps(saved))
            os.replace(tmp, self.state)

    def nan_burst(self, *_: object) -> None:
        self.nan_until = time.time() + self.args.nan_s


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--rate', type=float, default=20.0)
    parser.add_argument('--jitter', type=float, default=0.0)
    parser.add_argument('--tau', type=float, default=1.0)
    parser.add_argument('--gain', type=float, default=1.0)
    parser.add_argument('--delay', type=float, default=0.2)
    parser.add_argument('--u-applied', action='store_true')
    parser.add_argument('--state', default='')
    parser.add_argument('--nan-s', type=float, default=0.5)
    args = parser.parse_args()
    rclpy.init()
    node = Fopdt(args)
    signal.signal(signal.SIGUSR1, node.nan_burst)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
