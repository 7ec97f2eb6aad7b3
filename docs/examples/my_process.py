"""A stand-in for your process: y' = (K u - y) / tau at 20 Hz. Plain rclpy, no gpc_ros."""

import math

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64


class MyProcess(Node):
    def __init__(self) -> None:
        super().__init__('my_process')  # any name but the stack's own (plant, controller, ...)
        self.y, self.u, self.dt = 0.0, 0.0, 0.05
        self.y_pub = self.create_publisher(Float64, 'y', 10)
        self.create_subscription(Float64, 'u', self.on_u, 10)
        self.create_timer(self.dt, self.tick)

    def on_u(self, msg: Float64) -> None:
        self.u = msg.data  # apply u when it arrives, not at your next tick

    def tick(self) -> None:
        a = math.exp(-self.dt / 2.0)  # tau = 2 s, K = 1.5
        self.y = a * self.y + (1.0 - a) * 1.5 * self.u
        self.y_pub.publish(Float64(data=self.y))


def main() -> None:
    rclpy.init()
    node = MyProcess()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
