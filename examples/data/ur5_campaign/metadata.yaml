rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 96940973824
  files:
  - duration:
      nanoseconds: 96940973824
    message_count: 5688
    path: ur5_campaign.mcap
    starting_time:
      nanoseconds_since_epoch: 1760000000002000128
  message_count: 5688
  relative_file_paths:
  - ur5_campaign.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1760000000002000128
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 2907
    topic_metadata:
      name: /joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2781
    topic_metadata:
      name: /tracker/point
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: 
        RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  version: 9
