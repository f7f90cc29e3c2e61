"""The clock readers of triflex_ros.clocks: the nanoseconds of ``Clock.now()``, cheaper.

No DDS graph: rclpy clocks alone (a ROS clock's simulated time set by hand, as the node's
time source sets it from /clock).
"""

import time

import pytest
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.time import Time

from triflex_ros.clocks import ns_reader

pytestmark = pytest.mark.pure


def test_a_steady_reader_reads_the_steady_clock():
    clock = Clock(clock_type=ClockType.STEADY_TIME)
    read = ns_reader(clock)
    before = clock.now().nanoseconds
    got = read()
    after = clock.now().nanoseconds
    assert before <= got <= after


def test_a_ros_reader_follows_the_clock_into_simulated_time_and_out():
    clock = ROSClock()
    read = ns_reader(clock)                 # made before the switch, as an agent makes it
    assert abs(read() - time.time_ns()) < 1_000_000_000           # system time, within 1 s
    clock._set_ros_time_is_active(True)     # what rclpy's TimeSource does under use_sim_time
    clock.set_ros_time_override(Time(seconds=12, nanoseconds=345))
    assert read() == 12_000_000_345 == clock.now().nanoseconds
    clock.set_ros_time_override(Time(seconds=13))
    assert read() == 13_000_000_000
    clock._set_ros_time_is_active(False)
    assert abs(read() - time.time_ns()) < 1_000_000_000
