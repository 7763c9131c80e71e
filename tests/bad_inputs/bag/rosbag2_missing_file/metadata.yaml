rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  relative_file_paths:
    - run_0.db3
  compression_format: ""
  compression_mode: ""
