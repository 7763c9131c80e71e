rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  relative_file_paths: []
  compression_format: lz4
  compression_mode: file
