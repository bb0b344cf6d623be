<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of p3at_nmpc (FASTRTPS_DEFAULT_PROFILES_FILE; p3at launch and the
  tests set it when it is unset).

  Participant announcements are best effort.  With Fast DDS's defaults (5 initial announcements
  100 ms apart, then one every 3 s) a participant that missed the first burst - a node started
  while the machine is busy importing CasADi in three other processes - found a newly started
  controller only at the next periodic announcement: in 5 of 8 launches here the plant heard
  cmd_vel 2.2-2.6 s after the estimator did, while the controller's trajectory clock ran.  Ten
  initial announcements and one a second: 0 of 8.  Discovery stays as ROS_AUTOMATIC_DISCOVERY_RANGE
  sets it (LOCALHOST: nothing leaves the machine).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="p3at_nmpc_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
