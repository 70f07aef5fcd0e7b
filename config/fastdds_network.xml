<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for a graph split over two hosts, e.g. the vehicle computer and the shore
     laptop on one LAN (or the two network namespaces of test/netns_helpers.py). Name it in
     FASTDDS_DEFAULT_PROFILES_FILE on BOTH hosts, with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
     (rmw's LOCALHOST range adds Fast DDS's own shared-memory and UDP transports; OFF turns
     discovery off and rmw_fastrtps then ignores ROS_STATIC_PEERS too).

     Transports: UDPv4 only, bound to every interface (no allowlist), so DDS reaches the other
     host whatever the vehicle's interface is called or numbered. No shared memory: it only
     helps processes that share /dev/shm, and on one kernel (two network namespaces, or
     containers) it would carry the traffic past the network link being tested; every sample
     here crosses the IP stack, so what works here works between two real hosts. This profile
     binds DDS to every interface of the host: these wheels have no DDS-Security, so keep the
     vehicle on a trusted network (or firewall the DDS ports) when using it. Fast DDS lists the
     interfaces once, when a process starts, and skips those not RUNNING (no carrier, Wi-Fi not
     associated): start the nodes once the network is up, or restart them after.

     Discovery: SPDP multicast to 239.255.0.1 (port 7400 + 250 * domain) by default, on every
     interface; no multicast or default route is needed. Where multicast is blocked (many Wi-Fi
     access points, some routers), set ROS_STATIC_PEERS to the other host's address on at least
     one host: Fast DDS then announces to the peer by unicast as well as over multicast. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_network</transport_id>
        <type>UDPv4</type>
        <!-- a static peer without a port is tried on the discovery unicast ports of
             participant ids 0 .. maxInitialPeersRange - 1. Fast DDS's default is 4, but each
             ROS process is one participant and a host of this graph runs more than 4: with
             multicast blocked, the 5th and later processes of each host never matched (tried:
             7 a host, the last two never found each other). 32, as rmw's LOCALHOST range;
             costs, per peer and participant, one ~550-byte announcement to each port every
             leaseAnnouncement period (~35 packets/s; 2/s without peers). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robosalmon_network" is_default_profile="true">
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
          <transport_id>udp_network</transport_id>
        </userTransports>
        <!-- without this Fast DDS would add its built-in shared-memory transport again -->
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <!-- as in config/fastdds.xml: default is 5 announcements 100 ms apart, then one
                 every 3 s: two processes that start within ~0.5 s of each other can miss the
                 burst and wait ~3 s -->
            <initialAnnouncements>
              <count>30</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
            <!-- how long a silent peer is kept before its nodes are dropped (Fast DDS's
                 default, set here so the choice is visible; do not shorten it): a link that
                 drops out for a few seconds keeps its matches, reliable topics resend what is
                 still in their history and the graph goes on within ~50 ms of the link's
                 return. A longer outage drops the peer: rediscovery within ~1 s of the link's
                 return, but service calls pending across it never get their reply. -->
            <leaseDuration><sec>20</sec></leaseDuration>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
