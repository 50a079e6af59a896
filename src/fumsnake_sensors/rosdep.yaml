# rosdep rules for what camera_node needs and rosdistro does not define (rosdep/python.yaml
# has python3-opencv but no PyAV key). Register once on the robot:
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-fumsnake.list
#   rosdep update
python3-av:
  debian: [python3-av]
  ubuntu: [python3-av]
