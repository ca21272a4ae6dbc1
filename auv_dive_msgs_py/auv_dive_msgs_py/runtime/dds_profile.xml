<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of the auv_dive nodes and tools (ros_env.ensure_ros_env sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file when neither it nor FASTDDS_DEFAULT_PROFILES_FILE
  is set; a user's own profile file is left alone).  Two defaults of Fast DDS 2.14 cost
  each graph run seconds of waiting (docs/graph.md, "Start-up and shut-down"):

  - participants announce themselves 5 times 100 ms apart, then every 3 s: a node whose
    imports finish after another's burst was often found only at the next 3 s announcement
    (the sim's graph checks passed 2.7 s later than the nodes were up);
  - a reliable writer asks for acknowledgements every 3 s: the sim's last messages were
    acknowledged only then (its wait for them took up to 2.7 s after its run).

  Only timing changes here: QoS, topics and what is delivered are the contract's.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="auv_dive_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="auv_dive_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
