"""Listen to a formation's ``diagnostics`` from one host: the partition tests run it inside
a host's namespace to see what a node reports while another host is cut off.

``python tests/listen.py SECONDS`` prints one JSON line per status received within that
many wall seconds, as it arrives: ``{"wall": <time.time()>, "name": <node>, "message": ...,
"values": {key: value}}`` (the node's own strings), then exits.  The discovery set-up is
the environment's (``scripts/node.sh --network lan`` sets the same).
"""

import json
import sys
import time


def listen(seconds: float) -> None:
    """Print every diagnostic status heard on ``ROS_DOMAIN_ID`` for ``seconds`` wall seconds."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context

    from triflex_ros.interface import DIAGNOSTICS, DIAGNOSTICS_QOS

    def heard(msg):
        for status in msg.status:
            print(json.dumps({'wall': time.time(), 'name': status.name,
                              'message': status.message,
                              'values': {kv.key: kv.value for kv in status.values}}),
                  flush=True)

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('triflex_listen', context=context, enable_rosout=False,
                                 start_parameter_services=False)
        node.create_subscription(DiagnosticArray, DIAGNOSTICS, heard, DIAGNOSTICS_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    if len(sys.argv) != 2:
        sys.exit('usage: python tests/listen.py SECONDS')
    listen(float(sys.argv[1]))
