"""Into the lab: mocap systems and ROS 2 topics bridged to swingfree's zenoh messages."""
