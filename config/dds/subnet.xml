<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of `lrmpc-launch --discovery subnet`: UDPv4 on one chosen interface
  only (lrmpc-launch writes its address, `--interface`, in place of {interface} into a
  copy of this file for the run), no shared memory and no builtin transports, so every
  sample crosses that interface's network stack and nothing is bound on the others.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>lrmpc_udp_interface</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>{interface}</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="lrmpc_subnet" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>lrmpc_udp_interface</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
