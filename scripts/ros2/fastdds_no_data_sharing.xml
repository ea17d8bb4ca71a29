<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS: data sharing off for every writer and reader (FASTDDS_DEFAULT_PROFILES_FILE=this).
     Fast DDS delivers fixed-size ("plain") types such as std_msgs/Int8 to readers on the same
     host through shared memory when it can; a RustDDS reader (vservo) takes nothing from there.
     Humble's MoveIt Servo publishes its status as std_msgs/Int8: on Fast DDS give its process
     this profile, or run it on rmw_cyclonedds_cpp. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="default_writer" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="default_reader" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
