<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS transports for large point clouds, used by `cloud2grid ros2` unless
     FASTRTPS_DEFAULT_PROFILES_FILE names another profile. Fast DDS' default shared-memory segment
     (512 KB) is smaller than one 640 x 480 cloud (4.9 MB), so such samples go over UDP in
     fragments and best-effort ones are mostly lost (measured: 0 to 14 of 30 reached a best-effort
     subscriber on this machine). A 64 MB segment carries them through shared memory between
     processes of one host (30 of 30), and larger UDP socket buffers help between hosts. Give the
     process publishing the clouds (the driver) the same profile:
         export FASTRTPS_DEFAULT_PROFILES_FILE=$(cloud2grid ros2 --fastdds-profile) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cloud2grid_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cloud2grid_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cloud2grid_large_data" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cloud2grid_shm</transport_id>
        <transport_id>cloud2grid_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
