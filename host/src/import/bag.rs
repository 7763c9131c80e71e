//! `import bag`: ROS 2 bags (MCAP storage) → our recording format.
