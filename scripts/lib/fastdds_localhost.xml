<?xml version="1.0" encoding="UTF-8"?>
<!-- triflex's default Fast DDS profile: DDS traffic stays on this machine.
     Shared memory and UDP on the loopback interface only (no socket is
     bound to another interface).  scripts/lib/env.sh selects it while
     ROS_AUTOMATIC_DISCOVERY_RANGE is LOCALHOST (its default) and no
     FASTRTPS_DEFAULT_PROFILES_FILE of your own is set (docs/hosts.md).
     Every participant announces itself each 1 s instead of Fast DDS's 3 s:
     a newcomer such as a `ros2 param set` whose first exchange with a node
     went unanswered is found at the next announcement, and that verb gives
     the parameter services only 5 s.  Measured with run.sh's six nodes,
     20 fresh participants each: slowest 3.4 s to a node's service at 3 s,
     1.5 s at 1 s (docs/hosts.md; scripts/benchmark.sh --only discovery).
     Every writer sends its heartbeat each 50 ms instead of 3 s while a reader
     has not acknowledged all it sent: a node that ends waits for its readers'
     acknowledgements (triflex_ros.runner.flush_publishers), and in Fast DDS 2.14
     they come only with a heartbeat; at 3 s every node of a run waited its full
     1 s limit at the end (scripts/run.sh fig4_triangle: 1.0 s per node, now
     10 to 60 ms). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>triflex_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>triflex_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="triflex_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>triflex_shm</transport_id>
        <transport_id>triflex_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="triflex_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
