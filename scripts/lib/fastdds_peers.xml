<?xml version="1.0" encoding="UTF-8"?>
<!-- triflex's Fast DDS profile for unicast peers only (scripts/node.sh
     --network peers, docs/hosts.md): UDPv4 only, on every interface, no shared
     memory, and discovery by unicast alone.  The RMW sends discovery to the
     hosts of ROS_STATIC_PEERS (with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET,
     which scripts/lib/env.sh sets); the one unicast metatraffic locator
     below (any address, the well-known port) means no multicast locator is
     made, so a participant neither listens on nor announces 239.255.0.1:
     a host nobody lists, and that lists nobody, is not found even where
     multicast works (measured: tests/test_hosts.py).
     Every participant announces itself each 1 s, not Fast DDS's 3 s, as in
     fastdds_localhost.xml (why: docs/hosts.md); every writer heartbeats each
     50 ms, as there too. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>triflex_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="triflex_peers" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4/>
          </locator>
        </metatrafficUnicastLocatorList>
      </builtin>
      <userTransports>
        <transport_id>triflex_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="triflex_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
