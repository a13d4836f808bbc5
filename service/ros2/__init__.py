"""ROS 2 robots over rmw_zenoh: camera topics in, ``vision_msgs`` detections out (docs/ros2.md).

Needs ``rosbags`` (``pip install fcm-people[ros2]``); it is imported only when ROS 2 robots are
configured.
"""

from service.ros2.config import Ros2Options, Ros2Robot
from service.ros2.front import Ros2Front

__all__ = ["Ros2Front", "Ros2Options", "Ros2Robot"]
