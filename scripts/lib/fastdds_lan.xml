<?xml version="1.0" encoding="UTF-8"?>
<!-- triflex's Fast DDS profile for a LAN with multicast (scripts/node.sh
     --network lan, docs/hosts.md): UDPv4 only, on every interface, no shared
     memory, so the nodes of a formation talk over the network even when two
     of them share a machine.  Discovery by multicast (239.255.0.1) with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, which scripts/lib/env.sh sets.
     Every participant announces itself each 1 s, not Fast DDS's 3 s, as in
     fastdds_localhost.xml (why: docs/hosts.md).  Every writer heartbeats each
     50 ms, as in fastdds_localhost.xml (why there). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>triflex_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="triflex_lan" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>triflex_udp</transport_id>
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
