"""
A tiny rclpy node for the harness's own tests (run by the venv python, not installed).

It publishes its ``text`` parameter on ``chatter`` at 20 Hz, offers ``~/reset``
(std_srvs/Trigger) and starts a ``sleep`` grandchild, so tests can check that stopping the process
group ends both.
"""

import os
import subprocess
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger


class Talker(Node):
    """Publish the ``text`` parameter and count ``~/reset`` calls."""

    def __init__(self):
        super().__init__('talker')
        self.declare_parameter('text', 'hello')
        self.resets = 0
        self.pub = self.create_publisher(String, 'chatter', 10)
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_timer(0.05, self.on_timer)

    def on_timer(self):
        """Publish the current text."""
        self.pub.publish(String(data=self.get_parameter('text').value))

    def on_reset(self, request, response):
        """Count the call and say how many there were."""
        self.resets += 1
        response.success = True
        response.message = 'reset %d' % self.resets
        return response


def main():
    """Run the talker until interrupted."""
    child = subprocess.Popen(['sleep', '300'])
    print('grandchild %d domain %s' % (child.pid, os.environ.get('ROS_DOMAIN_ID')), flush=True)
    rclpy.init(args=sys.argv)
    node = Talker()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        print('talker interrupted', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
