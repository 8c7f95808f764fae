<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp) default participant profile: a participant announces itself every
  0.5 s instead of every 3 s.

  Why: a subscriber that already runs when sim_node starts (a `ros2 topic echo`, a controller, a
  test) often completes the discovery of the new node only at its own next periodic announcement,
  so the node's first odometry reaches it up to 3 s after it was published. Only the participant
  that exists first matters: give this profile to the processes that start first (the tools
  that wait for sim_node, or sim_node when a controller joins later), e.g.

      export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/hsv_rom_sim/config/fastdds_quick_discovery.xml

  Measured on a 2-core host (benchmarks/node.py, startup_quick_discovery_s): see
  docs/architecture.md, "Start-up". Other middlewares ignore the variable.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="hsv_rom_sim_quick_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
