# OMPR contour control on the official ROS 2 Jazzy image (Ubuntu 24.04, apt ROS 2, real
# ros2cli and rosbag2). Keep in step with scripts/setup.sh and requirements/.
#
#   docker build -f docker/Dockerfile -t ompr .
#   docker run --rm ompr                                  # the test suite
#   docker run --rm -v $PWD/out:/ws/out ompr scripts/run_paper_experiments.sh --out out
FROM ros:jazzy

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv python3-pip python3-numpy python3-scipy python3-yaml \
        python3-colcon-common-extensions \
        ros-jazzy-rclpy ros-jazzy-std-msgs ros-jazzy-sensor-msgs ros-jazzy-geometry-msgs \
        ros-jazzy-nav-msgs ros-jazzy-trajectory-msgs ros-jazzy-diagnostic-msgs \
        ros-jazzy-rosgraph-msgs ros-jazzy-rosidl-default-generators \
        ros-jazzy-rmw-fastrtps-cpp ros-jazzy-ros2run ros-jazzy-ros2bag \
        ros-jazzy-rosbag2-storage-mcap ros-jazzy-visualization-msgs nodejs npm \
    && rm -rf /var/lib/apt/lists/*
# The browser test of the HTML report (tests/e2e/test_viewers.py) needs a Chromium binary
# (OMPR_CHROMIUM; Ubuntu's chromium package is a snap stub): docs/visualising.md.

WORKDIR /ws
COPY . /ws
# setup.sh sees /opt/ros/jazzy: a venv with the system site-packages plus the pinned
# Python tools of requirements/python-apt-jazzy.txt, then colcon build.
RUN scripts/setup.sh
CMD ["scripts/test.sh"]
