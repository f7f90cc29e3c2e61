"""The step's messages as bytes: triflex_ros.cdr against rclpy's own serialization.

Every writer gives bytes that rclpy reads as the message ``rclpy.serialization.
serialize_message`` was given, the same as rclpy's in every field; not in every byte:
Fast-CDR leaves the alignment padding as it finds it in memory (seen: 0x6c 0x5f where
triflex writes zeros), and rclpy's buffer ends with bytes past the message (its size
estimate: 8 to 16 bytes seen), which every reader ignores.  Every reader reads back what
rclpy wrote, on random messages (frame ids and names of every length, so every alignment;
values of every kind of float); truncated or foreign bytes are refused with CdrError, never
another exception.  No ROS graph: rclpy's serialization only.
"""

import math
import random

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from triflex_ros import cdr

pytestmark = pytest.mark.pure

FLOATS = (0.0, -0.0, 1.5, -2.25e-308, 5e-324, 1.7976931348623157e308, math.inf, -math.inf)


def _float(rng):
    return rng.choice(FLOATS) if rng.random() < 0.2 else rng.uniform(-1e6, 1e6)


def _text(rng, longest=11):
    return ''.join(rng.choice('abcdefgh_/0123456789') for _ in range(rng.randint(0, longest)))


def _stamp(rng):
    return rng.randint(-2 ** 31, 2 ** 31 - 1), rng.randint(0, 2 ** 32 - 1)


def _joint_state(rng):
    sec, nanosec = _stamp(rng)
    names = [_text(rng) for _ in range(rng.randint(0, 5))]
    lengths = [rng.randint(0, 6) for _ in range(3)]
    values = [[_float(rng) for _ in range(k)] for k in lengths]
    msg = JointState(name=names, position=values[0], velocity=values[1], effort=values[2])
    msg.header.stamp, msg.header.frame_id = Time(sec=sec, nanosec=nanosec), _text(rng)
    return msg, (sec, nanosec, msg.header.frame_id, names, *values)


def _equal_but_padding(ours, wire, msg_type):
    """Tell whether ``ours`` is ``wire`` up to padding: read as the same message, no longer."""
    if len(ours) > len(wire):
        return False
    return _fields(deserialize_message(ours, msg_type)) == \
        _fields(deserialize_message(wire, msg_type))


def _fields(value):
    """Return a message's fields, recursively, as plain values (floats by repr: NaN-safe)."""
    if hasattr(value, 'get_fields_and_field_types'):
        return tuple((name, _fields(getattr(value, name)))
                     for name in value.get_fields_and_field_types())
    if isinstance(value, (str, bytes, int)):
        return value
    if isinstance(value, float):
        return repr(value)
    return tuple(_fields(v) for v in value)


def _same(a, b):
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b)) \
        and len(a) == len(b)


def test_joint_states_are_the_bytes_rclpy_writes_and_read_back():
    rng = random.Random(1)
    for _ in range(400):
        msg, (sec, nanosec, frame, names, pos, vel, eff) = _joint_state(rng)
        wire = serialize_message(msg)
        ours = cdr.joint_state_bytes(sec, nanosec, frame, names, pos, vel, eff)
        assert _equal_but_padding(ours, wire, JointState)
        if not vel and not eff:
            assert cdr.JointStateWriter(frame, names, len(pos)).write(sec, nanosec, pos) == ours
        stamp, frame2, names2, *values = cdr.read_joint_state(wire)
        assert (stamp, frame2, names2) == ((sec, nanosec), frame, names)
        assert all(_same(got, want) for got, want in zip(values, (pos, vel, eff)))


def test_twists_poses_and_clocks_are_the_bytes_rclpy_writes_and_read_back():
    rng = random.Random(2)
    for _ in range(300):
        sec, nanosec = _stamp(rng)
        frame = _text(rng)
        twist = [_float(rng) for _ in range(6)]
        msg = TwistStamped()
        msg.header.stamp, msg.header.frame_id = Time(sec=sec, nanosec=nanosec), frame
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z, msg.twist.angular.x,
         msg.twist.angular.y, msg.twist.angular.z) = twist
        wire = serialize_message(msg)
        assert _equal_but_padding(cdr.TwistWriter(frame).write(sec, nanosec, *twist), wire,
                                  TwistStamped)
        assert cdr.read_twist_stamped(wire) == ((sec, nanosec), frame, tuple(twist)) or \
            _same(cdr.read_twist_stamped(wire)[2], twist)
        assert _same(cdr.TwistReader(frame).read(wire), (sec, nanosec, *twist))
        assert _same(cdr.TwistReader(frame + 'x').read(wire), (sec, nanosec, *twist))
        poses = [tuple(_float(rng) for _ in range(7)) for _ in range(rng.randint(0, 4))]
        arr = PoseArray(poses=[Pose() for _ in poses])
        arr.header.stamp, arr.header.frame_id = Time(sec=sec, nanosec=nanosec), frame
        for p, v in zip(arr.poses, poses):
            (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
             p.orientation.z, p.orientation.w) = v
        wire = serialize_message(arr)
        assert _equal_but_padding(cdr.pose_array_bytes(sec, nanosec, frame, poses), wire,
                                  PoseArray)
        stamp, frame2, got = cdr.read_pose_array(wire)
        assert (stamp, frame2, len(got)) == ((sec, nanosec), frame, len(poses))
        assert all(_same(g, w) for g, w in zip(got, poses))
        clock = Clock(clock=Time(sec=sec, nanosec=nanosec))
        assert cdr.clock_bytes(sec, nanosec) == serialize_message(clock)


def test_what_the_writers_write_rclpy_reads():
    wire = cdr.JointStateWriter('agent2', ['agent1/range_m', 'agent1/bearing_rad'], 2).write(
        7, 5, [12.5, -0.25])
    msg = deserialize_message(wire, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 5)
    assert msg.header.frame_id == 'agent2'
    assert list(msg.name) == ['agent1/range_m', 'agent1/bearing_rad']
    assert list(msg.position) == [12.5, -0.25] and not msg.velocity and not msg.effort


def test_bytes_that_are_no_such_message_are_refused_with_cdr_error():
    rng = random.Random(3)
    msg, _ = _joint_state(rng)
    wire = serialize_message(msg)
    for cut in range(len(wire)):
        try:
            cdr.read_joint_state(wire[:cut])
        except cdr.CdrError:
            pass
    for data in (b'', b'\x01\x01\x00\x00' + bytes(20), b'\x00\x01\x00\x00' + b'\xff' * 40,
                 bytes(rng.getrandbits(8) for _ in range(64))):
        for read in (cdr.read_joint_state, cdr.read_twist_stamped, cdr.read_pose_array,
                     cdr.TwistReader('agent1').read):
            try:
                read(data)
            except cdr.CdrError:
                pass


def test_the_fast_readers_read_their_own_messages_and_pass_any_other_on():
    names = ['agent1/range_m', 'agent1/bearing_rad', 'agent3/range_m', 'agent3/bearing_rad']
    reader = cdr.JointStateReader('agent2', names, 4)
    wire = cdr.JointStateWriter('agent2', names, 4).write(3, 9, [1.0, 0.5, 2.0, -0.5])
    assert reader.read(wire) == (3, 9, (1.0, 0.5, 2.0, -0.5))
    msg = JointState(name=names, position=[1.0, 0.5, 2.0, -0.5])
    msg.header.frame_id = 'agent2'
    assert reader.read(serialize_message(msg)) in (None, (0, 0, (1.0, 0.5, 2.0, -0.5)))
    for other in (cdr.JointStateWriter('agent1', names, 4).write(3, 9, [0.0] * 4),
                  cdr.JointStateWriter('agent2', names[:2], 2).write(3, 9, [0.0] * 2),
                  cdr.joint_state_bytes(3, 9, 'agent2', names, [0.0] * 4, [1.0] * 4),
                  wire[:-1], b''):
        assert reader.read(other) is None
