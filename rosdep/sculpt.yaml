# rosdep keys for the pip packages our package.xml files name that rosdistro does not define
# (its rosdep/python.yaml has python3-numpy ... python3-open3d-pip, python3-rosbags-pip, not
# these). Register this file once, then rosdep resolves them like its own:
#   echo "yaml file://$PWD/rosdep/sculpt.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-sculpt.list
#   rosdep update && rosdep install --from-paths src --ignore-src -y
python3-fpsample-pip:
  debian:
    pip:
      packages: [fpsample]
  ubuntu:
    pip:
      packages: [fpsample]
python3-franky-control-pip:
  debian:
    pip:
      packages: [franky-control]
  ubuntu:
    pip:
      packages: [franky-control]
python3-franky-sim-pip:
  debian:
    pip:
      packages: [franky-sim]
  ubuntu:
    pip:
      packages: [franky-sim]
python3-safetensors-pip:
  debian:
    pip:
      packages: [safetensors]
  ubuntu:
    pip:
      packages: [safetensors]
python3-taichi-pip:
  debian:
    pip:
      packages: [taichi]
  ubuntu:
    pip:
      packages: [taichi]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
python3-viser-pip:
  debian:
    pip:
      packages: [viser]
  ubuntu:
    pip:
      packages: [viser]
python3-selenium-pip:
  debian:
    pip:
      packages: [selenium]
  ubuntu:
    pip:
      packages: [selenium]
python3-ray-pip:
  ubuntu:
    pip:
      packages: [ray]
  debian:
    pip:
      packages: [ray]
