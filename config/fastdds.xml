<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the graph (FASTDDS_DEFAULT_PROFILES_FILE; every robosalmon command and
     node uses it unless that variable names another file).

     Transports: shared memory and UDPv4 held to 127.0.0.1 (the interface allowlist), so no
     socket of the graph is bound beyond loopback: these wheels have no DDS-Security, and a
     vehicle on a lab network must not expose its control topics. With this profile the
     discovery range is left to SUBNET: rmw's LOCALHOST range adds Fast DDS's built-in
     transports, which bind 0.0.0.0 and every other interface. Two hosts (vehicle and shore)
     need a profile of their own: name it in FASTDDS_DEFAULT_PROFILES_FILE. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robosalmon" is_default_profile="true">
      <rtps>
        <!-- type propagation (XTypes type lookup) off: its dds.tls.* threads crashed nodes
             (SIGSEGV in libfastdds 3.2's type-lookup reply thread); every type of this graph
             is known to both ends, so nothing needs to be looked up -->
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.type_propagation</name>
              <value>disabled</value>
            </property>
          </properties>
        </propertiesPolicy>
        <userTransports>
          <transport_id>shm</transport_id>
          <transport_id>udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <!-- default is 5 announcements 100 ms apart, then one every 3 s: two processes that
                 start within ~0.5 s of each other can miss the burst and wait ~3 s -->
            <initialAnnouncements>
              <count>30</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
