<?xml version="1.0" encoding="UTF-8"?>
<!-- The package profile (src/cloud2grid/nodes/fastdds_large_data.xml) restricted to loopback: tests and
     benchmarks talk only to 127.0.0.1 (and shared memory). -->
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
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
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
