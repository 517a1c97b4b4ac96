"""ROS 2 over DDS without a ROS install: the messages, their conversions, and the bridge (``grasp ros2``)."""
