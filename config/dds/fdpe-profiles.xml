<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS 2.9 profiles for FDPE (docs/dds.md explains every value).
  Load them explicitly: dds.profiles in the YAML config (DomainParticipantFactory::
  load_XML_profiles_file), or FASTRTPS_DEFAULT_PROFILES_FILE (load_profiles()). Without either,
  fdpe_dds uses built-in QoS equal to these (src/dds/qos.cpp; the test dds_profiles checks that
  the two agree). dds.heartbeat_ms and dds.liveliness_lease_s in the YAML config override the
  combine writer's heartbeat period and the combine liveliness lease given here.

  Profile names are fixed: fdpe_participant (dds.participant_profile may name another one),
  fdpe_{combine,trajectory,status,reference}_{writer,reader}. A missing endpoint profile falls
  back to the built-in QoS. Resource limits must stay consistent (max_samples >=
  max_instances * max_samples_per_instance, depth <= max_samples_per_instance) or Fast DDS
  refuses to create the endpoint.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>

    <!-- UDPv4 with 4 MB socket buffers (capped by net.core.rmem_max / wmem_max). With the
         default ~200 KB, a K=100 swarm on 2 cores dropped about 2 million datagrams per run at
         full receive buffers; 4 MB cut that by 3-4x (each drop waits for a heartbeat). -->
    <transport_descriptors>
      <!-- Loopback only: nothing a default swarm sends leaves the host (no discovery multicast
           on the host's other interfaces either). Multicast discovery works on lo. -->
      <transport_descriptor>
        <transport_id>fdpe_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <!-- Every interface: for swarms across hosts or containers (fdpe_participant_lan). -->
      <transport_descriptor>
        <transport_id>fdpe_udp_lan</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>fdpe_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>

    <!-- The default: UDPv4 only (on one host: loopback, multicast discovery). Shared memory is
         not used: with 100+ agent processes on 2 cores its inter-process locks time out under
         CPU starvation ("Interprocess mutex timeout", then an abort inside Fast DDS), while UDP
         showed the same ping-pong latency for these small messages and ran K=100 swarms
         cleanly. It also works in containers that do not share /dev/shm.
         Discovery: participants announce every 2 s (a restarted agent that its peers miss at first
         is found at the next announcement); the lease is 3600 s on purpose. This Fast
         DDS build keeps its assertions, and a remote participant's lease timer (firing once
         per lease) that races with that participant's removal aborts the process in
         PDP::check_remote_participant_liveliness. With a 60 s lease that hit about one agent
         per K=100 run as the agents left; with a 10 s lease, starving processes also dropped
         live participants. A dead agent is reported within the combine liveliness lease (5 s).
         Port allocation: with automatic participant ids every participant on a host probes
         ports upwards from id 0, and the default 100 mutation tries cap a host at about 100
         participants per domain; 250 tries let a K=100 swarm plus the data generator and
         monitors start. Beyond ~120 participants per domain the ports spill into the next
         domain's port range (domainIDGain 250): leave the next domain id unused, or give
         participants explicit ids; see docs/dds.md. -->
    <participant profile_name="fdpe_participant">
      <rtps>
        <userTransports><transport_id>fdpe_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>3600</sec></leaseDuration>
            <leaseAnnouncement><sec>2</sec></leaseAnnouncement>
            <initialAnnouncements>
              <count>5</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <mutation_tries>250</mutation_tries>
        </builtin>
      </rtps>
    </participant>

    <!-- The same on every interface (dds.participant_profile: fdpe_participant_lan): for swarms
         across hosts, containers (docker/) or network namespaces. -->
    <participant profile_name="fdpe_participant_lan">
      <rtps>
        <userTransports><transport_id>fdpe_udp_lan</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>3600</sec></leaseDuration>
            <leaseAnnouncement><sec>2</sec></leaseAnnouncement>
            <initialAnnouncements>
              <count>5</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <mutation_tries>250</mutation_tries>
        </builtin>
      </rtps>
    </participant>

    <!-- Shared memory plus loopback UDP (dds.participant_profile: fdpe_participant_shm). Fine
         for small swarms on one host; the data then bypasses the network stack. -->
    <participant profile_name="fdpe_participant_shm">
      <rtps>
        <userTransports><transport_id>fdpe_shm</transport_id><transport_id>fdpe_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>3600</sec></leaseDuration>
            <leaseAnnouncement><sec>2</sec></leaseAnnouncement>
            <initialAnnouncements>
              <count>5</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <mutation_tries>250</mutation_tries>
        </builtin>
      </rtps>
    </participant>

    <!-- Combine messages (vectors, and the rejoin protocol's hellos and re-requests): one small
         sample per agent and iteration, along graph edges only (partitions set in code).
         RELIABLE + TRANSIENT_LOCAL, KEEP_LAST 8: with VOLATILE, a writer that already holds
         samples positions every newly matched reader with a GAP, and a GAP that races the
         reader's own discovery desynchronises the pair in Fast DDS 2.9 (eProsima/Fast-DDS#6456):
         each later sample then carries a GAP over the whole history so far, and a 10-agent swarm
         fell from 900 to 15 rounds/s. Hellos precede matching and restarted agents match late,
         so FDPE must avoid it; a late reader now gets the last 8 samples, which the protocol
         drops as stale or duplicates. Older losses are re-requested by the protocol itself.
         Heartbeat 20 ms, NACK response 1 ms: a lost sample is repaired within tens of ms
         instead of the 3 s default; the reader answers a heartbeat after 0.5 ms (default 5 ms),
         which halves the round time on lossy links (docs/networks.md). Liveliness 5 s lease,
         asserted every 1 s (5 times per lease, so that a few lost assertions do not report a
         live neighbour lost): a dead neighbour is reported as
         lost and awaited for dds.rejoin_timeout_s. The writer offers MANUAL_BY_TOPIC and
         fdpe_dds asserts it every announcement_period from a small thread: Fast DDS 2.9 tracks
         AUTOMATIC liveliness per kind instead of per writer (eProsima/Fast-DDS#4373), so one
         live neighbour would keep a dead one "alive" until the participant lease ends. Readers
         request MANUAL_BY_TOPIC too: with AUTOMATIC requested, 2.9 does not track the writers
         one by one either. -->
    <data_writer profile_name="fdpe_combine_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>8</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>8</max_samples_per_instance>
          <allocated_samples>8</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <liveliness>
          <kind>MANUAL_BY_TOPIC</kind>
          <lease_duration><sec>5</sec></lease_duration>
          <announcement_period><sec>1</sec></announcement_period>
        </liveliness>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatPeriod><nanosec>20000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><nanosec>1000000</nanosec></nackResponseDelay>
      </times>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>

    <data_reader profile_name="fdpe_combine_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>8</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>8</max_samples_per_instance>
          <allocated_samples>8</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <liveliness>
          <kind>MANUAL_BY_TOPIC</kind>
          <lease_duration><sec>5</sec></lease_duration>
        </liveliness>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatResponseDelay><nanosec>500000</nanosec></heartbeatResponseDelay>
      </times>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_reader>

    <!-- Lockstep combine vectors (dds.combine_protocol: lockstep; docs/dds.md, "The lockstep
         combine protocol"): BEST_EFFORT and VOLATILE, because the protocol itself re-sends what a
         neighbour may miss and drops what is late. No liveliness of their own (AUTOMATIC,
         infinite lease): a BEST_EFFORT writer sends no heartbeats, so the reliable
         fdpe_combine writer of the same process, which carries hellos and re-requests, carries
         the agent's liveliness too. Unused under dds.combine_protocol: reliable. -->
    <data_writer profile_name="fdpe_vectors_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>8</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>8</max_samples_per_instance>
          <allocated_samples>8</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <kind>BEST_EFFORT</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>VOLATILE</kind></durability>
        <liveliness>
          <kind>AUTOMATIC</kind>
          <lease_duration><sec>DURATION_INFINITY</sec></lease_duration>
        </liveliness>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatPeriod><nanosec>20000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><nanosec>1000000</nanosec></nackResponseDelay>
      </times>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>

    <data_reader profile_name="fdpe_vectors_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>8</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>8</max_samples_per_instance>
          <allocated_samples>8</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <liveliness>
          <kind>AUTOMATIC</kind>
          <lease_duration><sec>DURATION_INFINITY</sec></lease_duration>
        </liveliness>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_reader>

    <!-- Trajectories: one sample per agent (keyed), kept for late joiners: RELIABLE +
         TRANSIENT_LOCAL, KEEP_LAST 1 per instance, up to 1024 agents. Samples can reach 6.4 MB
         (the IDL bounds), so memory is allocated per sample (DYNAMIC_REUSABLE) instead of
         preallocating max-size buffers. Heartbeat 500 ms on these durable topics: latency does
         not matter here, and the data generator's writers have 100+ readers each; a 20 ms
         heartbeat towards all of them saturated a 2-core host during start-up. Each agent's
         reader filters on its agent id, and the writer applies the filter on its side, so
         each agent receives only its own trajectory. -->
    <data_writer profile_name="fdpe_trajectory_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>4</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatPeriod><nanosec>500000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><nanosec>1000000</nanosec></nackResponseDelay>
      </times>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
      <!-- Fragments of at most 32 KiB (a flow controller of 32 KiB per 1 ms, which needs
           ASYNCHRONOUS): Fast DDS 2.9 fills a datagram with a full fragment and leaves no room
           for the content-filter inline QoS that writer-side filtering adds, so an agent whose
           filter the writer knows never gets a fragmented trajectory (src/dds/qos.cpp). -->
      <throughputController>
        <bytesPerPeriod>32768</bytesPerPeriod>
        <periodMillisecs>1</periodMillisecs>
      </throughputController>
    </data_writer>

    <data_reader profile_name="fdpe_trajectory_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>4</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_reader>

    <!-- Agent status (keyed by agent) and references (keyed by run_id): latest value per key
         for late joiners, same reliability and durability as trajectories; samples are small. -->
    <data_writer profile_name="fdpe_status_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>16</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatPeriod><nanosec>500000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><nanosec>1000000</nanosec></nackResponseDelay>
      </times>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>

    <data_reader profile_name="fdpe_status_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>16</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_reader>

    <data_writer profile_name="fdpe_reference_writer">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>16</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times>
        <heartbeatPeriod><nanosec>500000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><nanosec>1000000</nanosec></nackResponseDelay>
      </times>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>

    <data_reader profile_name="fdpe_reference_reader">
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1024</max_instances>
          <max_samples_per_instance>1</max_samples_per_instance>
          <allocated_samples>16</allocated_samples>
          <extra_samples>1</extra_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_reader>

  </profiles>
</dds>
