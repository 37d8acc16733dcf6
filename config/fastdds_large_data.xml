<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for the cell: shared-memory transport with 256 MB segments, so 5 MB camera
     clouds between processes on one host are not fragmented over UDP and dropped (measured:
     ~50% of 640x480 clouds lost at 10 Hz over UDP, none with this profile). UDP stays for
     discovery and for other hosts. A killed node leaves the graph after a 5 s lease (default
     20 s), so clients notice a dead server and a restarted one is discovered afresh.
     Use: export FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_large_data.xml -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>268435456</segment_size>
      <maxMessageSize>268435456</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="sculpt_large_data" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
