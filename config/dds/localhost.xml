<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every participant of an lrmpc-launch run (discovery localhost, the
  default): UDPv4 on the loopback interface only, plus shared memory, and no builtin
  transports. Every unicast socket is then bound to 127.0.0.1; discovery multicast goes
  out on loopback only (one socket joined to the multicast group). lrmpc-launch passes
  this file to every node as FASTRTPS_DEFAULT_PROFILES_FILE with the discovery range left
  at SYSTEM_DEFAULT: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone still binds 0.0.0.0
  and the host's address (measured, docs/faults.md).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>lrmpc_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>lrmpc_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="lrmpc_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>lrmpc_udp_loopback</transport_id>
          <transport_id>lrmpc_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
