<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile that keeps all DDS traffic on this machine:
  UDPv4 bound to 127.0.0.1 only, plus shared memory; builtin transports off.
  Discovery is unicast to 127.0.0.1 (no multicast locators at all); initial
  peers probe participant slots 0..31, so up to 32 processes per domain find
  each other (Fast DDS's default of 4 leaves the 5th and later ones apart).
  gesture_node.ros.environment points FASTRTPS_DEFAULT_PROFILES_FILE (read by Fast DDS
  2.x, ROS 2 Jazzy) and FASTDDS_DEFAULT_PROFILES_FILE (Fast DDS 3.x) at this
  file for its tests, benchmarks and `gesture run` unless the user set one.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>loopback_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>local_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="gesture_node_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>loopback_udp</transport_id>
          <transport_id>local_shm</transport_id>
        </userTransports>
        <builtin>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
