rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths: []
  compression_format: zstd
  compression_mode: chunk
