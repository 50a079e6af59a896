<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the FUM-Snake 5 stack (rmw_fastrtps_cpp, the Jazzy default).

  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix fumsnake_description)/share/fumsnake_description/config/fastdds.xml
  (robot.launch.py and sim.launch.py set it for their nodes; scripts/run_sim sets it too).

  One change from the Fast DDS defaults: reliable writers announce what they sent every 100 ms
  instead of every 3 s. Every stream of the stack is reliable; when a reader drops a sample (a
  recorder or a base station that was busy for a moment, a Wi-Fi hiccup), the reader cannot deliver
  the later samples of that stream until the lost one is repaired, and repair starts at the next
  heartbeat. With the default 3 s period a loaded board showed 3 s holes in recorded 25-100 Hz
  streams (every sample arrived, late, in a burst); with 100 ms the worst delivery delay measured
  was under 0.3 s. Heartbeats are only sent while a writer has unacknowledged samples, so an
  idle or healthy link costs nothing extra. QoS set in code (reliability, history, depth) still wins.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="fumsnake_stream_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
