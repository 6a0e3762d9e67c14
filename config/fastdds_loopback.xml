<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Loopback-only Fast DDS profile of the OMPR project (Fast DDS 2.14, ROS 2 Jazzy).
  Every socket binds to 127.0.0.1: one UDPv4 transport whitelisted to 127.0.0.1, one
  shared-memory transport, no built-in transports, discovery through the initial peer
  127.0.0.1. scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE here unless
  OMPR_ALLOW_NETWORK=1.

  User data goes through shared memory between processes of this host (no default
  unicast locator list: each transport announces its own, SHM and UDP 127.0.0.1, and
  Fast DDS prefers SHM for a reader on the same host); discovery stays on UDP 127.0.0.1.
  On 2026-12-17, in alternating runs with UDP for user data (docs/performance.md), the
  lock-step graph ran 21 % faster composed and 11 % faster as separate processes, and
  the plain ping-pong 4 % faster. Segments of 4 MiB (about 2000 steps of one node's
  messages, as the 4 MiB UDP socket buffers below; with 1 MiB the recorder lost 226
  messages in one of five composed benchmark runs; a Docker container needs
  `--shm-size` above its default 64 MiB for the graph's six participants and a test's)
  and port queues of 4096 messages (the recorder's port takes six per step; the default
  512 is 85 steps).

  Socket buffers of 4 MiB and a writer heartbeat every 50 ms: at 1 kHz the recorder takes
  six messages a step on one socket, and the kernel's default receive buffer (208 KiB)
  holds about 35 steps. A recorder descheduled for longer overflowed it; the reliable
  writers' next heartbeat (Fast DDS default: 3 s) came long after their KEEP_LAST history
  (100 samples, 0.1 s) had moved on, so the samples were lost, not repaired (docs/bags.md).
  Linux caps the buffers at net.core.rmem_max / wmem_max without an error.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>ompr_udp_loopback</transport_id>
        <type>UDPv4</type>
        <!-- discovery goes to the initial peer's ports of participant ids 0..N-1 only
             (Fast DDS default N = 4; there is no multicast here): with more than 4
             participants in a domain (the graph's 5 nodes plus a test or a tool), two
             participants of id >= 4 never discovered each other -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>ompr_shm</transport_id>
        <type>SHM</type>
        <segment_size>4194304</segment_size>
        <port_queue_capacity>4096</port_queue_capacity>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="ompr_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>ompr_udp_loopback</transport_id>
          <transport_id>ompr_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>

    <!-- reliable writers announce what they hold every 50 ms (default 3 s): a reader
         that missed a sample asks for it again while the writer still has it -->
    <data_writer profile_name="ompr_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
