rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 749866942
  starting_time:
    nanoseconds_since_epoch: 1798155543427155995
  message_count: 2
  topics_with_message_count:
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles: "- history: unknown\n  depth: 0\n  reliability: reliable\n\
        \  durability: volatile\n  deadline: &id001\n    sec: 9223372036\n    nsec:\
        \ 854775807\n  lifespan: *id001\n  liveliness: automatic\n  liveliness_lease_duration:\
        \ *id001\n  avoid_ros_namespace_conventions: false\n"
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 2
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - bag_0.mcap
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1798155543427155995
    duration:
      nanoseconds: 749866942
    message_count: 2
  custom_data: {}
  ros_distro: kilted
