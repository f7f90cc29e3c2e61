<?xml version="1.0" encoding="UTF-8"?>
<!-- triflex: an SROS2 least-privilege policy for the five nodes of one
     formation (docs/security.md).  UNTESTED HERE: the PyPI Jazzy wheels that
     triflex's .venv uses have a Fast DDS without DDS-Security ("This Fast
     DDS version doesn't have the security libraries"), so this file has never
     been run; it is for a full ROS 2 Jazzy install with DDS-Security.

     Agent i reads only its own measurements (agent<i>/range_bearing) and
     /clock, and writes only its own command (agent<i>/cmd_vel) and
     diagnostics.  The simulator writes the measurements, ground_truth and
     /clock and reads the commands.  The monitor reads ground_truth,
     diagnostics and /clock, and writes metrics.  Every node keeps what rclpy
     itself uses: /rosout, /parameter_events, and its own parameter services
     (triflex_bringup/run.py and the tests change parameters through them).
     Topic names are relative to the node's namespace, "/" here. -->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/triflex/simulator">
      <profiles>
        <profile ns="/" node="simulator">
          <topics publish="ALLOW">
            <topic>agent1/range_bearing</topic>
            <topic>agent2/range_bearing</topic>
            <topic>agent3/range_bearing</topic>
            <topic>ground_truth</topic>
            <topic>clock</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>agent1/cmd_vel</topic>
            <topic>agent2/cmd_vel</topic>
            <topic>agent3/cmd_vel</topic>
            <topic>parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/triflex/agent1">
      <profiles>
        <profile ns="/" node="agent1">
          <topics publish="ALLOW">
            <topic>agent1/cmd_vel</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>agent1/range_bearing</topic>
            <topic>clock</topic>
            <topic>parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/triflex/agent2">
      <profiles>
        <profile ns="/" node="agent2">
          <topics publish="ALLOW">
            <topic>agent2/cmd_vel</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>agent2/range_bearing</topic>
            <topic>clock</topic>
            <topic>parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/triflex/agent3">
      <profiles>
        <profile ns="/" node="agent3">
          <topics publish="ALLOW">
            <topic>agent3/cmd_vel</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>agent3/range_bearing</topic>
            <topic>clock</topic>
            <topic>parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/triflex/monitor">
      <profiles>
        <profile ns="/" node="monitor">
          <topics publish="ALLOW">
            <topic>metrics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>ground_truth</topic>
            <topic>diagnostics</topic>
            <topic>clock</topic>
            <topic>parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
